//! Where a reproduction reports its progress.

/// Where a reproduction reports its progress (the binary draws bars).
pub trait Progress {
    /// A new stage with `total` units of work.
    fn start(&mut self, label: &str, total: u64);
    /// `n` units done; `message` is a short status (e.g. the loss).
    fn advance(&mut self, n: u64, message: &str);
    /// The stage is over.
    fn finish(&mut self);
}

/// Progress that goes nowhere.
#[derive(Debug, Default)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn start(&mut self, _: &str, _: u64) {}
    fn advance(&mut self, _: u64, _: &str) {}
    fn finish(&mut self) {}
}
