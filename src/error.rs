//! One error type for the library; every message says what is wrong and how to fix it.

use std::path::PathBuf;

pub type Result<T, E = Error> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("malformed SUMO network {path}: {msg} (rebuild it with scripts/build-net.sh)")]
    Net { path: PathBuf, msg: String },
    #[error("malformed route file {path}: {msg}")]
    Routes { path: PathBuf, msg: String },
    #[error("unknown scenario '{name}'; valid: {valid}")]
    UnknownScenario { name: String, valid: String },
    #[error("unknown policy '{name}'; valid: {valid}")]
    UnknownPolicy { name: String, valid: String },
    #[error("unknown belief updater '{name}'; valid: {valid}")]
    UnknownUpdater { name: String, valid: String },
    #[error("unknown world '{name}'; valid: {valid}")]
    UnknownWorld { name: String, valid: String },
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}")]
    Other(String),
}

impl Error {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}
