//! `[fleet]`: the cell's telemetry to the line's Zenoh network, its endpoints and
//! who may stop it from afar.

use std::path::{Path, PathBuf};

use crate::raw;

use super::check::{Check, ConfigError, is_plain_name};

/// `[fleet]`: the cell's telemetry to the line's Zenoh network (off unless the
/// section is there or `run --fleet` asks for it).
#[derive(Debug, Clone, PartialEq)]
pub struct FleetSpec {
    /// The line the cell belongs to: its keys are `deltacell/<site>/<cell>/…`.
    pub site: String,
    /// Zenoh endpoints to connect to (the line's router), e.g. `tcp/10.0.0.2:7447`.
    pub connect: Vec<String>,
    /// Zenoh endpoints the cell listens on (a viewer may connect to it directly).
    pub listen: Vec<String>,
    /// Zenoh endpoints of the cell's control session, where `deltacell fleet stop`
    /// connects and authenticates (`remote_stop` only).
    pub control: Vec<String>,
    /// Zenoh link lease (ms): a cell whose link is silent this long is gone.
    pub lease_ms: u64,
    /// `deltacell fleet stop` may stop this cell, over its own authenticated
    /// endpoints (`control`) and only from a user of `users_file`.
    pub remote_stop: bool,
    /// `deltacell fleet set|switch|hold|resume` may change this cell, on the same
    /// terms as `remote_stop`: over `control`, from a user of `users_file`.
    pub remote_operate: bool,
    /// Zenoh user-password dictionary (`user:password` lines) of who may connect
    /// to the cell's control endpoints; required by `remote_stop`.
    pub users_file: Option<PathBuf>,
    /// The user the cell authenticates as to a router that asks (with
    /// `password_file`).
    pub user: Option<String>,
    /// The file holding that user's password (one line).
    pub password_file: Option<PathBuf>,
}

/// `[fleet] lease_ms` unless set: a silent link is gone within a second.
pub const DEFAULT_LEASE_MS: u64 = 1000;

/// The site a fleet without `[fleet] site` reports under.
pub const DEFAULT_SITE: &str = "line";

impl FleetSpec {
    /// A fleet that only connects to `endpoint` (`run --fleet ENDPOINT` without a
    /// `[fleet]` section).
    #[must_use]
    pub fn connecting_to(endpoint: &str) -> Self {
        Self {
            site: DEFAULT_SITE.to_string(),
            connect: vec![endpoint.to_string()],
            listen: Vec::new(),
            control: Vec::new(),
            lease_ms: DEFAULT_LEASE_MS,
            remote_stop: false,
            remote_operate: false,
            users_file: None,
            user: None,
            password_file: None,
        }
    }
}

/// Whether `endpoint` reads as a Zenoh TCP endpoint, `tcp/<host>:<port>`
/// (optionally with `#…` or `?…` settings): the one transport deltacell's Zenoh is
/// built with.
#[must_use]
pub fn is_tcp_endpoint(endpoint: &str) -> bool {
    let Some(rest) = endpoint.strip_prefix("tcp/") else {
        return false;
    };
    let addr = rest.split(['#', '?']).next().unwrap_or_default();
    match addr.rsplit_once(':') {
        Some((host, port)) => !host.is_empty() && port.parse::<u16>().is_ok(),
        None => false,
    }
}

/// `[fleet]`: a site and endpoints Zenoh can use; a remote stop only with a user
/// dictionary and an endpoint of the cell's own.
pub(super) fn fleet(c: &Check<'_>, path: &Path, f: &raw::Fleet) -> Result<FleetSpec, ConfigError> {
    let site = f.site.clone().unwrap_or_else(|| DEFAULT_SITE.to_string());
    if !is_plain_name(&site) || site.len() > 64 {
        return Err(c.fail(
            "fleet.site",
            format!("{site:?}: expected 1 to 64 characters of a-z, A-Z, 0-9, '-', '_' (it is a Zenoh key's part)"),
        ));
    }
    for (key, list) in [
        ("fleet.connect", &f.connect),
        ("fleet.listen", &f.listen),
        ("fleet.control", &f.control),
    ] {
        for (n, e) in list.iter().enumerate() {
            if !is_tcp_endpoint(e) {
                return Err(c.fail(
                    &format!("{key}[{n}]"),
                    format!("{e:?}: expected a Zenoh TCP endpoint, tcp/<host>:<port>"),
                ));
            }
        }
    }
    let lease_ms = c.range(
        "fleet.lease_ms",
        f.lease_ms.unwrap_or(DEFAULT_LEASE_MS as f64),
        100.0,
        false,
        60_000.0,
        "ms",
    )?;
    // Files are read relative to the config's folder, as a user reads them.
    let beside = |p: &str| path.parent().unwrap_or(Path::new(".")).join(p);
    let users_file = f.users_file.as_deref().map(beside);
    let password_file = f.password_file.as_deref().map(beside);
    if f.user.is_some() != password_file.is_some() {
        return Err(c.fail(
            if f.user.is_some() {
                "fleet.password_file"
            } else {
                "fleet.user"
            },
            "fleet.user and fleet.password_file go together: expected both or neither".to_string(),
        ));
    }
    for (key, on, what) in [
        ("fleet.remote_stop", f.remote_stop, "a remote stop"),
        ("fleet.remote_operate", f.remote_operate, "a remote change"),
    ] {
        if !on {
            continue;
        }
        if users_file.is_none() {
            return Err(c.fail(
                key,
                format!("true without fleet.users_file: {what} is taken only from a user who authenticates (a `user:password` file)"),
            ));
        }
        if f.control.is_empty() {
            return Err(c.fail(
                key,
                format!("true without fleet.control: {what} comes to the cell's own control endpoint, where the user authenticates"),
            ));
        }
    }
    if !f.remote_stop && !f.remote_operate && !f.control.is_empty() {
        return Err(c.fail(
            "fleet.control",
            "a control endpoint without fleet.remote_stop or fleet.remote_operate = true: expected both or neither"
                .to_string(),
        ));
    }
    for (key, file) in [
        ("fleet.users_file", &users_file),
        ("fleet.password_file", &password_file),
    ] {
        if let Some(file) = file
            && let Err(e) = std::fs::metadata(file)
        {
            return Err(c.fail(key, format!("{}: {e}", file.display())));
        }
    }
    Ok(FleetSpec {
        site,
        connect: f.connect.clone(),
        listen: f.listen.clone(),
        control: f.control.clone(),
        lease_ms: lease_ms.round() as u64,
        remote_stop: f.remote_stop,
        remote_operate: f.remote_operate,
        users_file,
        user: f.user.clone(),
        password_file,
    })
}
