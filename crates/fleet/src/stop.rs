//! Asking one cell: its summary (`deltacell fleet summary`), or an orderly stop
//! (`deltacell fleet stop`), which the cell takes only on its control endpoint
//! from a user who authenticated there, and refuses otherwise (and logs it).

use std::time::Duration;

use zenoh::Wait as _;

use crate::FleetError;
use crate::keys::{self, Topic};
use crate::link::{self, Link};

/// How a cell answered.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Answer {
    /// What it replied.
    Ok(String),
    /// Its refusal (or why it could not do it).
    Refused(String),
    /// Nothing answered within the timeout.
    Silent,
}

/// Asks `<site>/<cell>/<topic>` through `link` (with `payload`, a request's
/// JSON, if any), waiting up to `timeout`.
///
/// # Errors
/// The session cannot be opened (no node reachable at the endpoints, or the
/// credentials refused: Zenoh does not tell these apart).
pub fn ask(
    link: &Link,
    site: &str,
    cell: &str,
    topic: Topic,
    payload: Option<String>,
    timeout: Duration,
) -> Result<Answer, FleetError> {
    let session = link::open(link)?;
    let get = session.get(keys::topic(site, cell, topic)).timeout(timeout);
    let get = match payload {
        Some(p) => get.payload(p),
        None => get,
    };
    let replies = get.wait().map_err(|e| FleetError::zenoh("query", e))?;
    let answer = match replies.recv() {
        Ok(r) => match r.result() {
            Ok(s) => Answer::Ok(s.payload().try_to_string().unwrap_or_default().to_string()),
            Err(e) => Answer::Refused(e.payload().try_to_string().unwrap_or_default().to_string()),
        },
        Err(_) => Answer::Silent,
    };
    let _ = session.close().wait();
    Ok(answer)
}
