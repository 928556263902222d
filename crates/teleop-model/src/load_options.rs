//! What a controller file may leave unsaid, told by its user.

use crate::chain::OutputLayout;

/// How to read a controller where the file itself is silent: an ONNX graph
/// exported by `torch.onnx.export` carries no split of its input into state
/// and joystick widths, and its single output may be `[lower | mean |
/// upper]` or a point. What the file's metadata says wins; a value here that
/// contradicts it is an error naming [`LoadOptions::source`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoadOptions {
    /// Width of the state part of the input (S).
    pub state_dim: Option<usize>,
    /// Width of the joystick part of the input (L).
    pub input_dim: Option<usize>,
    /// Where the widths came from, for errors: "--state-dim/--input-dim",
    /// "the recording's columns".
    pub source: &'static str,
    /// What a single output holds.
    pub output: Option<OutputLayout>,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self {
            state_dim: None,
            input_dim: None,
            source: "the caller",
            output: None,
        }
    }
}
