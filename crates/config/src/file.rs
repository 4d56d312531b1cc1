//! A config file read as a bare TOML table, for the tools that rewrite one (the
//! benchmark's cells, `chaos --cell`) before it is validated.

use std::io;
use std::path::{Path, PathBuf};

use thiserror::Error;

/// A config file that cannot be read, or is not TOML.
#[derive(Debug, Error)]
pub enum ConfigFileError {
    /// It cannot be read.
    #[error("cannot read {}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// It is not TOML.
    #[error("{}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// Where and why.
        #[source]
        source: toml::de::Error,
    },
}

/// The file `path` as a TOML table, not validated.
///
/// # Errors
/// [`ConfigFileError`] naming the file.
pub fn read_table(path: &Path) -> Result<toml::Table, ConfigFileError> {
    std::fs::read_to_string(path)
        .map_err(|source| ConfigFileError::Read {
            path: path.to_path_buf(),
            source,
        })?
        .parse()
        .map_err(|source| ConfigFileError::Parse {
            path: path.to_path_buf(),
            source,
        })
}

#[cfg(test)]
mod tests {
    use std::error::Error as _;

    use super::*;

    #[test]
    fn a_missing_or_malformed_file_is_named_and_its_cause_is_the_source() {
        let dir =
            std::env::temp_dir().join(format!("deltacell-config-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let missing = dir.join("missing.toml");
        let e = read_table(&missing).unwrap_err();
        assert!(matches!(e, ConfigFileError::Read { .. }));
        assert_eq!(e.to_string(), format!("cannot read {}", missing.display()));
        assert!(e.source().is_some());
        let bad = dir.join("bad.toml");
        std::fs::write(&bad, "[cell\n").unwrap();
        let e = read_table(&bad).unwrap_err();
        assert!(matches!(e, ConfigFileError::Parse { .. }));
        assert_eq!(e.to_string(), bad.display().to_string());
        assert!(e.source().is_some());
        std::fs::write(&bad, "[cell]\nname = \"x\"\n").unwrap();
        assert_eq!(
            read_table(&bad).unwrap()["cell"]["name"].as_str(),
            Some("x")
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
