//! The fleet's Zenoh keys: every cell under `deltacell/<site>/<cell>`.

/// The root of every key.
pub const ROOT: &str = "deltacell";

/// A cell's topics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// [`crate::CellStatus`], on change and every second.
    Status,
    /// Each completed iteration.
    Iteration,
    /// Each fault found, with its root cause.
    Fault,
    /// Queryable: the run's `summary.json`.
    Summary,
    /// Queryable: an orderly stop of the cell (as Ctrl-C).
    Stop,
    /// Queryable: an operator's change (`set`, `switch`, `hold`, `resume`), its
    /// request the query's payload (JSON).
    Operate,
}

impl Topic {
    /// The key's last part.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Status => "status",
            Self::Iteration => "iteration",
            Self::Fault => "fault",
            Self::Summary => "summary",
            Self::Stop => "stop",
            Self::Operate => "operate",
        }
    }

    fn of(name: &str) -> Option<Self> {
        [
            Self::Status,
            Self::Iteration,
            Self::Fault,
            Self::Summary,
            Self::Stop,
            Self::Operate,
        ]
        .into_iter()
        .find(|t| t.name() == name)
    }
}

/// `deltacell/<site>/<cell>`: the cell's liveliness token.
#[must_use]
pub fn cell(site: &str, cell: &str) -> String {
    format!("{ROOT}/{site}/{cell}")
}

/// `deltacell/<site>/<cell>/<topic>`.
#[must_use]
pub fn topic(site: &str, cell_name: &str, t: Topic) -> String {
    format!("{}/{}", cell(site, cell_name), t.name())
}

/// Every cell's topics.
pub const ALL_TOPICS: &str = "deltacell/*/*/*";
/// Every cell's liveliness token.
pub const ALL_CELLS: &str = "deltacell/*/*";

/// `<site>/<cell>` of a cell's key or topic key, and the topic if any.
#[must_use]
pub fn parse(key: &str) -> Option<(String, Option<Topic>)> {
    let mut parts = key.strip_prefix("deltacell/")?.split('/');
    let site = parts.next().filter(|s| !s.is_empty())?;
    let cell = parts.next().filter(|s| !s.is_empty())?;
    let topic = match parts.next() {
        None => None,
        Some(t) => Some(Topic::of(t)?),
    };
    if parts.next().is_some() {
        return None;
    }
    Some((format!("{site}/{cell}"), topic))
}

/// A `<site>/<cell>` argument checked as the config checks names.
///
/// # Errors
/// The argument is not two names of a-z, A-Z, 0-9, '-', '_'.
pub fn site_cell(arg: &str) -> Result<(String, String), crate::FleetError> {
    let ok = |s: &str| {
        !s.is_empty()
            && s.len() <= 64
            && s.chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    };
    match arg.split_once('/') {
        Some((site, cell)) if ok(site) && ok(cell) => Ok((site.into(), cell.into())),
        _ => Err(crate::FleetError::Input(format!(
            "{arg:?}: expected <site>/<cell>, each of a-z, A-Z, 0-9, '-', '_'"
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_round_trip() {
        let k = topic("line1", "cell-3", Topic::Iteration);
        assert_eq!(k, "deltacell/line1/cell-3/iteration");
        assert_eq!(
            parse(&k),
            Some(("line1/cell-3".into(), Some(Topic::Iteration)))
        );
        assert_eq!(parse(&cell("a", "b")), Some(("a/b".into(), None)));
        assert_eq!(parse("deltacell/a/b/nope"), None);
        assert_eq!(parse("other/a/b"), None);
        assert_eq!(parse("deltacell/a/b/status/x"), None);
    }

    #[test]
    fn a_site_cell_argument_is_checked() {
        assert_eq!(site_cell("l/c").unwrap(), ("l".into(), "c".into()));
        for bad in ["l", "l/", "/c", "l/c/d", "l/c*", "l/**"] {
            assert!(site_cell(bad).is_err(), "{bad}");
        }
    }
}
