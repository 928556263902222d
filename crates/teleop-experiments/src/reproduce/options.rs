//! What a reproduction is asked to do.

use std::path::PathBuf;

use serde::Serialize;

/// Settings of a reproduction.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReproduceOptions {
    /// Smaller datasets and fewer epochs, same pipeline.
    pub quick: bool,
    /// Seed of every random choice.
    pub seed: u64,
    /// The authors' data folder, if any.
    pub paper_data: Option<PathBuf>,
    /// The web UI's labels folder, whose per-query timings fill our column
    /// of the Labeling Cost table, if any.
    pub labels: Option<PathBuf>,
}
