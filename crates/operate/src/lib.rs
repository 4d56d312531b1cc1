//! The control path of a running cell: how `deltacell set`, `switch`, `hold`
//! and `resume` reach the supervisor of a cell.
//!
//! The supervisor listens on a Unix socket in the cell's own folder (the
//! iceoryx2 root of the cell: `0700`, this user's), itself `0600`: another user
//! cannot reach it, and one that could (root, a shared `ipc_dir`) is refused
//! by its peer credentials (`SO_PEERCRED`), in one line. A request is one JSON
//! line, its answer one JSON line: whether it was taken, and the line to show.
//! The supervisor polls the endpoint between its looks at the cell (no thread,
//! no lock); an answer may wait for the iteration boundary it names.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::time::Duration;

pub use deltacell_msgs::Cell;
use serde::{Deserialize, Serialize};

/// What an operator asks of a running cell.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum Request {
    /// New values of keys that may change in a running cell, from the next
    /// iteration on.
    Set {
        /// `KEY=VALUE`, as `--set` takes them.
        settings: Vec<String>,
        /// Set a model-based ILC's gains even if the theorem's check fails.
        #[serde(default)]
        unchecked: bool,
    },
    /// Another `[[controller]]` of the config, from the next iteration on.
    Switch {
        /// Its name.
        controller: String,
    },
    /// End the current iteration and hold the robot at the path's start.
    Hold,
    /// Go on after a hold, at the next iteration.
    Resume,
}

impl Request {
    /// The request as the records name it (`set controller.mbilc.kp=601`).
    #[must_use]
    pub fn describe(&self) -> String {
        match self {
            Self::Set { settings, .. } => settings.join(" "),
            Self::Switch { controller } => controller.clone(),
            Self::Hold => "hold".into(),
            Self::Resume => "resume".into(),
        }
    }
}

/// The supervisor's answer.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Answer {
    /// The request was taken (else nothing changed).
    pub ok: bool,
    /// What to show the operator, one line.
    pub line: String,
}

/// Where the control endpoint of `cell` is: in its own folder, named by its
/// prefix (which carries the cell's name and the user's id).
#[must_use]
pub fn endpoint_path(cell: &Cell) -> PathBuf {
    cell.root_path()
        .join(format!("{}control.sock", cell.prefix()))
}

/// A request that cannot be delivered, or a reply that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum OperateError {
    /// No supervisor listens there.
    #[error("no cell {cell:?} is running for this user here (no control endpoint at {}): start it with `deltacell run`", path.display())]
    NotRunning {
        /// The cell's name.
        cell: String,
        /// The endpoint looked for.
        path: PathBuf,
    },
    /// This user may not reach it.
    #[error("{}: {source}: a cell is operated by the user who runs it", path.display())]
    Denied {
        /// The endpoint.
        path: PathBuf,
        /// The OS's reason.
        source: std::io::Error,
    },
    /// The endpoint exists but did not answer as a supervisor does.
    #[error("the control endpoint {} did not answer: {why}", path.display())]
    NoAnswer {
        /// The endpoint.
        path: PathBuf,
        /// What went wrong.
        why: String,
    },
    /// The endpoint cannot be set up (the supervisor's side).
    #[error("control endpoint {}: {source}", path.display())]
    Bind {
        /// The endpoint.
        path: PathBuf,
        /// The OS's reason.
        source: std::io::Error,
    },
}

/// How long a request may wait for its answer: a change is answered at the
/// boundary it names, which a slow iteration of a realtime cell may take a
/// few seconds to reach.
pub const ANSWER_WITHIN: Duration = Duration::from_secs(60);

/// Sends `request` to the supervisor of `cell` and returns its answer.
///
/// # Errors
/// [`OperateError`]: no cell running, a place this user may not reach, no
/// answer.
pub fn send(cell: &Cell, request: &Request) -> Result<Answer, OperateError> {
    let path = endpoint_path(cell);
    let stream = UnixStream::connect(&path).map_err(|e| match e.kind() {
        std::io::ErrorKind::PermissionDenied => OperateError::Denied {
            path: path.clone(),
            source: e,
        },
        _ => OperateError::NotRunning {
            cell: cell.name().to_string(),
            path: path.clone(),
        },
    })?;
    let no_answer = |why: String| OperateError::NoAnswer {
        path: path.clone(),
        why,
    };
    stream
        .set_read_timeout(Some(ANSWER_WITHIN))
        .map_err(|e| no_answer(e.to_string()))?;
    let mut line = serde_json::to_string(request).expect("a request serialises");
    line.push('\n');
    (&stream)
        .write_all(line.as_bytes())
        .map_err(|e| no_answer(e.to_string()))?;
    let mut reply = String::new();
    BufReader::new(&stream)
        .read_line(&mut reply)
        .map_err(|e| no_answer(e.to_string()))?;
    serde_json::from_str(reply.trim()).map_err(|e| no_answer(format!("{e}: {reply:?}")))
}

/// The supervisor's end: a listening socket, polled.
#[derive(Debug)]
pub struct Endpoint {
    listener: UnixListener,
    path: PathBuf,
}

/// A request taken from the endpoint, to be answered (now or at the boundary
/// it waits for). Dropped unanswered, its operator reads "no answer".
#[derive(Debug)]
pub struct Pending {
    stream: UnixStream,
    /// What is asked.
    pub request: Request,
}

impl Pending {
    /// Answers and closes.
    pub fn answer(self, ok: bool, line: &str) {
        let mut text = serde_json::to_string(&Answer {
            ok,
            line: line.to_string(),
        })
        .expect("an answer serialises");
        text.push('\n');
        // An operator who has gone away misses the answer; the cell is unchanged by it.
        let _ = (&self.stream).write_all(text.as_bytes());
    }
}

/// How long the supervisor waits for a connected operator's request line.
const REQUEST_WITHIN: Duration = Duration::from_millis(500);

impl Endpoint {
    /// Listens at [`endpoint_path`] of `cell`, `0600`. A socket left by a
    /// supervisor that died is replaced; one that answers is another
    /// supervisor's (the caller has checked that none runs).
    ///
    /// # Errors
    /// [`OperateError::Bind`].
    pub fn bind(cell: &Cell) -> Result<Self, OperateError> {
        let path = endpoint_path(cell);
        let bind_error = |source| OperateError::Bind {
            path: path.clone(),
            source,
        };
        if path.exists() {
            std::fs::remove_file(&path).map_err(bind_error)?;
        }
        let listener = UnixListener::bind(&path).map_err(bind_error)?;
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600))
            .map_err(bind_error)?;
        listener.set_nonblocking(true).map_err(bind_error)?;
        Ok(Self { listener, path })
    }

    /// The socket's path.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The next request, if an operator of this user is connected; another
    /// user's, or a line that is not a request, is answered with its refusal
    /// here and not returned.
    pub fn poll(&self) -> Option<Pending> {
        let (stream, _) = self.listener.accept().ok()?;
        let _ = stream.set_nonblocking(false);
        let _ = stream.set_read_timeout(Some(REQUEST_WITHIN));
        let refuse = |stream: UnixStream, line: &str| {
            Pending {
                stream,
                request: Request::Hold,
            }
            .answer(false, line);
        };
        let me = nix::unistd::geteuid().as_raw();
        match nix::sys::socket::getsockopt(&stream, nix::sys::socket::sockopt::PeerCredentials) {
            Ok(c) if c.uid() == me => {}
            Ok(c) => {
                refuse(
                    stream,
                    &format!(
                        "refused: uid {} is not the cell's user (uid {me}): a cell is operated by the user who runs it",
                        c.uid()
                    ),
                );
                return None;
            }
            Err(e) => {
                refuse(stream, &format!("refused: the peer's credentials: {e}"));
                return None;
            }
        }
        let mut line = String::new();
        if BufReader::new(&stream).read_line(&mut line).is_err() {
            return None;
        }
        match serde_json::from_str::<Request>(line.trim()) {
            Ok(request) => Some(Pending { stream, request }),
            Err(e) => {
                refuse(stream, &format!("refused: not a request: {e}"));
                None
            }
        }
    }
}

impl Drop for Endpoint {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}
