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
    /// The authors' `human_annotations/` folder that the fitted people of
    /// the input-scheme experiment are fitted to, when it is not the one in
    /// `paper_data` (a copy of the annotations alone is enough for them);
    /// [`ReproduceOptions::annotations_dir`] says which is used.
    pub annotations: Option<PathBuf>,
    /// The web UI's labels folder, whose per-query timings fill our column
    /// of the Labeling Cost table, if any.
    pub labels: Option<PathBuf>,
}

impl ReproduceOptions {
    /// Where the fitted people's annotations are: `annotations` if given,
    /// else `human_annotations/` of the authors' data, else none (no fitted
    /// people).
    pub fn annotations_dir(&self) -> Option<PathBuf> {
        self.annotations.clone().or_else(|| {
            self.paper_data
                .as_ref()
                .map(|p| p.join("human_annotations"))
        })
    }
}
