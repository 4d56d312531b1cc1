//! One Zenoh session's settings, from `[fleet]` or the command line: explicit
//! endpoints only (no multicast or gossip scouting: a line is wired, not
//! discovered), connections retried in the background (a router that is not up yet
//! or went away is reconnected to, every second at most), a short link lease (a
//! silent peer is gone within `lease_ms`), and Zenoh's user-password
//! authentication where configured.

use std::path::{Path, PathBuf};

use crate::FleetError;

/// What a session is to the line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Connects to routers and may listen (a cell, a viewer without `--listen`).
    Peer,
    /// Routes for every node connected to it (a viewer with `--listen`: the line's
    /// router).
    Router,
    /// Connects to one node and routes nothing (`deltacell fleet stop`, `summary`).
    Client,
}

/// A session's settings.
#[derive(Debug, Clone)]
pub struct Link {
    /// Its mode.
    pub mode: Mode,
    /// Endpoints to connect to (`tcp/<host>:<port>`).
    pub connect: Vec<String>,
    /// Endpoints to listen on.
    pub listen: Vec<String>,
    /// Link lease (ms).
    pub lease_ms: u64,
    /// The user this session authenticates as, and its password.
    pub user: Option<(String, String)>,
    /// The `user:password` dictionary a node connecting to this one must match.
    pub users_file: Option<PathBuf>,
    /// Zenoh's shared memory (where this build has it): off unless asked for, so
    /// that a payload travels through shared memory only where meant to.
    pub shared_memory: bool,
}

impl Link {
    /// A session with these endpoints, no authentication, a 1 s lease.
    #[must_use]
    pub fn new(mode: Mode, connect: Vec<String>, listen: Vec<String>) -> Self {
        Self {
            mode,
            connect,
            listen,
            lease_ms: deltacell_config::DEFAULT_LEASE_MS,
            user: None,
            users_file: None,
            shared_memory: false,
        }
    }

    /// Authenticates as `user` with the password in `password_file` (its first
    /// line).
    ///
    /// # Errors
    /// The file cannot be read or is empty.
    pub fn with_user(mut self, user: &str, password_file: &Path) -> Result<Self, FleetError> {
        let text = std::fs::read_to_string(password_file).map_err(|source| FleetError::Read {
            path: password_file.to_path_buf(),
            source,
        })?;
        let password = text.lines().next().unwrap_or_default().trim().to_string();
        if password.is_empty() {
            return Err(FleetError::Input(format!(
                "{}: expected the password on its first line",
                password_file.display()
            )));
        }
        self.user = Some((user.to_string(), password));
        Ok(self)
    }

    /// The Zenoh configuration.
    ///
    /// # Errors
    /// A value Zenoh refuses (an endpoint it cannot parse).
    pub fn config(&self) -> Result<zenoh::Config, FleetError> {
        let mut c = zenoh::Config::default();
        let mode = match self.mode {
            Mode::Peer => "peer",
            Mode::Router => "router",
            Mode::Client => "client",
        };
        let mut settings: Vec<(&str, String)> = vec![
            ("mode", json(&mode)),
            ("connect/endpoints", json(&self.connect)),
            ("listen/endpoints", json(&self.listen)),
            ("scouting/multicast/enabled", "false".into()),
            ("scouting/gossip/enabled", "false".into()),
            ("transport/link/tx/lease", self.lease_ms.to_string()),
            ("transport/link/tx/keep_alive", "4".into()),
            (
                "transport/shared_memory/enabled",
                self.shared_memory.to_string(),
            ),
        ];
        if self.mode != Mode::Client {
            // Keep trying (in the background) an endpoint that does not answer.
            settings.push(("connect/timeout_ms", "-1".into()));
            settings.push(("connect/exit_on_failure", "false".into()));
            settings.push((
                "connect/retry",
                "{period_init_ms: 200, period_max_ms: 1000, period_increase_factor: 2}".into(),
            ));
        }
        if let Some((user, password)) = &self.user {
            settings.push(("transport/auth/usrpwd/user", json(user)));
            settings.push(("transport/auth/usrpwd/password", json(password)));
        }
        if let Some(f) = &self.users_file {
            settings.push((
                "transport/auth/usrpwd/dictionary_file",
                json(&f.display().to_string()),
            ));
        }
        for (key, value) in settings {
            c.insert_json5(key, &value)
                .map_err(|e| FleetError::Input(format!("zenoh setting {key} = {value}: {e}")))?;
        }
        Ok(c)
    }
}

/// A setting's value as JSON text.
fn json<T: serde::Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).expect("settings serialize")
}

/// Opens a session.
///
/// # Errors
/// Zenoh refuses the settings or cannot listen (an endpoint in use); a client that
/// reaches no node.
pub fn open(link: &Link) -> Result<zenoh::Session, FleetError> {
    use zenoh::Wait as _;
    let config = link.config()?;
    zenoh::open(config).wait().map_err(|e| {
        FleetError::zenoh(
            format!(
                "session (connect {:?}, listen {:?})",
                link.connect, link.listen
            ),
            e,
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_peer_retries_and_scouts_nothing() {
        let l = Link::new(Mode::Peer, vec!["tcp/127.0.0.1:7447".into()], vec![]);
        let c = l.config().unwrap();
        let get = |k: &str| c.get_json(k).unwrap();
        assert_eq!(get("mode"), "\"peer\"");
        assert_eq!(get("scouting/multicast/enabled"), "false");
        assert_eq!(get("scouting/gossip/enabled"), "false");
        assert_eq!(get("transport/link/tx/lease"), "1000");
        assert!(get("connect/endpoints").contains("tcp/127.0.0.1:7447"));
        assert_eq!(get("transport/shared_memory/enabled"), "false");
    }

    #[test]
    fn a_bad_endpoint_is_refused_with_its_key() {
        let l = Link::new(Mode::Peer, vec!["no endpoint".into()], vec![]);
        let e = l.config().unwrap_err().to_string();
        assert!(e.contains("connect/endpoints"), "{e}");
    }

    #[test]
    fn a_password_file_gives_its_first_line() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("pw");
        std::fs::write(&f, "s3cret\nignored\n").unwrap();
        let l = Link::new(Mode::Client, vec![], vec![])
            .with_user("alice", &f)
            .unwrap();
        assert_eq!(l.user, Some(("alice".into(), "s3cret".into())));
        std::fs::write(&f, "\n").unwrap();
        assert!(
            Link::new(Mode::Client, vec![], vec![])
                .with_user("a", &f)
                .is_err()
        );
    }
}
