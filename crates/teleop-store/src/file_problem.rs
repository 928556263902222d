//! What is wrong with a file a client named, as the client may be told.

use std::fmt;

/// What is wrong with a file a client named.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FileProblem {
    /// No such file in the allowed folders.
    NotFound,
    /// The path (or a symlink in it) leads outside the allowed folders.
    OutsideFolders,
    /// Not a regular file (a FIFO, a device, a folder...).
    NotRegular,
    /// Larger than the limit, in bytes.
    TooLarge {
        /// The limit.
        limit: u64,
    },
    /// The file name does not end in the expected extension.
    WrongExtension {
        /// The extension expected, without the dot.
        expected: &'static str,
    },
    /// Open or read failed.
    Unreadable,
    /// The contents are not what was expected (a model or a transitions CSV).
    Malformed,
}

impl fmt::Display for FileProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FileProblem::NotFound => f.write_str("not found in the server's folders"),
            FileProblem::OutsideFolders => f.write_str("outside the server's folders"),
            FileProblem::NotRegular => f.write_str("not a regular file"),
            FileProblem::TooLarge { limit } => write!(f, "larger than the limit of {limit} bytes"),
            FileProblem::WrongExtension { expected } => write!(f, "not a .{expected} file"),
            FileProblem::Unreadable => f.write_str("cannot be read"),
            FileProblem::Malformed => f.write_str("not in the expected format"),
        }
    }
}
