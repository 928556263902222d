//! Errors of the transitions reader and writer.

use std::path::PathBuf;

/// What can go wrong reading or writing a transitions table.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The CSV layer rejected a record (bad quoting, wrong field count).
    #[error("{path}: row {row}: {source}")]
    Csv {
        /// The file.
        path: PathBuf,
        /// 1-based data row (header excluded), 0 for the header.
        row: usize,
        /// The underlying error.
        source: csv::Error,
    },
    /// A row has a different number of cells than the header (or than the
    /// first row, when that one extended the header).
    #[error("{path}: row {row} has {got} cells, expected {expected} (truncated or malformed row)")]
    RowLength {
        /// The file.
        path: PathBuf,
        /// 1-based data row (header excluded).
        row: usize,
        /// Cells in the row.
        got: usize,
        /// Cells expected.
        expected: usize,
    },
    /// The file holds more data rows than the reader was allowed to take.
    #[error("{path}: more than {max} data rows")]
    TooManyRows {
        /// The file.
        path: PathBuf,
        /// The most rows allowed.
        max: usize,
    },
    /// The file has no header or no data rows.
    #[error("{path}: empty file (no header or no data rows)")]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// A header names a column outside the schema.
    #[error(
        "{path}: unknown column `{column}` (expected id columns {id_columns:?}, `t`, `s<i>`, `u<i>`, `a<i>`, `next_s<i>`)"
    )]
    UnknownColumn {
        /// The file.
        path: PathBuf,
        /// The column name.
        column: String,
        /// Accepted id column names.
        id_columns: &'static [&'static str],
    },
    /// A header names a column a fixed-layout file does not have.
    #[error("{path}: unknown column `{column}` (expected {expected:?})")]
    UnexpectedColumn {
        /// The file.
        path: PathBuf,
        /// The column name.
        column: String,
        /// The columns of the layout.
        expected: &'static [&'static str],
    },
    /// A numbered column family skips an index, or a required one is missing.
    #[error("{path}: missing column `{column}`")]
    MissingColumn {
        /// The file.
        path: PathBuf,
        /// The expected column.
        column: String,
    },
    /// The same column appears twice.
    #[error("{path}: duplicate column `{column}`")]
    DuplicateColumn {
        /// The file.
        path: PathBuf,
        /// The column name.
        column: String,
    },
    /// A cell is not a number, or not finite.
    #[error("{path}: row {row}, column `{column}`: {reason}: `{value}`")]
    BadValue {
        /// The file.
        path: PathBuf,
        /// 1-based data row (header excluded).
        row: usize,
        /// The column name.
        column: String,
        /// The cell text.
        value: String,
        /// Why it was rejected.
        reason: &'static str,
    },
    /// A row given to the builder has the wrong number of values.
    #[error("row {row}: {what} has {got} values, expected {expected}")]
    DimensionMismatch {
        /// 0-based row index.
        row: usize,
        /// Which part of the row (`state`, `input`, `ids`, ...).
        what: &'static str,
        /// Expected count.
        expected: usize,
        /// Given count.
        got: usize,
    },
    /// A value given to the builder is NaN or infinite.
    #[error("row {row}: {what}[{index}] is not finite ({value})")]
    NonFinite {
        /// 0-based row index.
        row: usize,
        /// Which part of the row.
        what: &'static str,
        /// Index within that part.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A row could not be written ([`crate::TransitionsWriter`]).
    #[error("row {row}: could not write: {source}")]
    Write {
        /// 0-based row index.
        row: usize,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A filter or a request selected no rows.
    #[error("{path}: no rows where `{column}` = `{value}`")]
    NoMatchingRows {
        /// The file.
        path: PathBuf,
        /// The column filtered on.
        column: String,
        /// The value asked for.
        value: String,
    },
}

/// Result with this crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
