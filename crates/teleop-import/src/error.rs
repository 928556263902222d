//! The importers' errors: each names the file and the feature, topic or array.

use std::path::PathBuf;

/// The cause a reader reported, kept whole (its own type and chain).
pub type Cause = Box<dyn std::error::Error + Send + Sync + 'static>;

/// What can go wrong reading a recording.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The file or folder cannot be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Not a recording this crate reads.
    #[error("{}: {reason}", path.display())]
    UnknownFormat {
        /// The file or folder.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A feature, topic or array that the mapping names is not there.
    #[error("{}: no {kind} {name:?} (it has: {available})", path.display())]
    Missing {
        /// The file.
        path: PathBuf,
        /// `feature`, `topic`, `array` or `joint`.
        kind: &'static str,
        /// Its name.
        name: String,
        /// What there is instead.
        available: String,
    },
    /// A feature, topic or array of the wrong type or shape, or holding bad values.
    #[error("{}: {kind} {name:?}: {reason}", path.display())]
    Bad {
        /// The file.
        path: PathBuf,
        /// `feature`, `topic`, `array` or `message`.
        kind: &'static str,
        /// Its name.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// The file is damaged (truncated, or not what its name says).
    #[error("{}: cannot be read as {format}: {source}", path.display())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What it was read as.
        format: &'static str,
        /// The reader's error.
        #[source]
        source: Cause,
    },
    /// An importer option out of range.
    #[error("{name} = {value}: {reason}")]
    InvalidOption {
        /// The option.
        name: &'static str,
        /// Its value.
        value: String,
        /// What it must be.
        reason: String,
    },
    /// The imported rows do not make a transitions table.
    #[error(transparent)]
    Table(#[from] teleop_data::Error),
}

/// Result with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}
