//! Why a label save was refused: what the client sent, never what the
//! server holds.

use teleop_store::names::NameProblem;

/// Most characters of a save's `person`.
pub(crate) const MAX_PERSON_LEN: usize = 64;

/// Why a label save was refused: what the client sent, never what the server holds.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LabelProblem {
    /// The body is larger than the route takes.
    #[error("the body is over {max} bytes")]
    TooLarge {
        /// The limit, bytes.
        max: usize,
    },
    /// The body could not be read to its end.
    #[error("the body could not be read")]
    Unreadable,
    /// The body is not JSON of a label save's shape.
    #[error("not a label save: {detail}")]
    Malformed {
        /// Where and what the JSON parser found (of the body, as sent).
        detail: String,
    },
    /// `labels` is empty.
    #[error("no labels to save")]
    Empty,
    /// `person` is outside its character set.
    #[error("person must be 1 to {MAX_PERSON_LEN} characters from A-Z a-z 0-9 - _")]
    Person,
    /// A name does not print as itself ([`teleop_store::names`]).
    #[error("{}{field}: {problem}", at(*.index))]
    Name {
        /// `person`, `source`, `group` or `traj`.
        field: &'static str,
        /// The label (0-based) for `group` and `traj`.
        index: Option<usize>,
        /// What is wrong with it.
        problem: NameProblem,
    },
    /// The first label has no state, input or action values.
    #[error("label 0: {what} has no values")]
    NoValues {
        /// `state`, `input` or `action`.
        what: &'static str,
    },
    /// A label's widths differ from the first label's.
    #[error("label {index}: {what} has {got} values, the first label's has {expected}")]
    Width {
        /// The label (0-based).
        index: usize,
        /// `state`, `input`, `action` or `next_state`.
        what: &'static str,
        /// The first label's width.
        expected: usize,
        /// This label's width.
        got: usize,
    },
    /// A label holds a value that is not finite.
    #[error("label {index}: {what} holds a value that is not finite")]
    NonFinite {
        /// The label (0-based).
        index: usize,
        /// `state`, `input`, `action` or `next_state`.
        what: &'static str,
    },
    /// A label's seconds are negative or not finite, or the save's total is not finite.
    #[error("label {index}: seconds must be finite and non-negative (and their sum finite)")]
    Seconds {
        /// The label (0-based).
        index: usize,
    },
}

fn at(index: Option<usize>) -> String {
    index.map_or_else(String::new, |i| format!("label {i}: "))
}
