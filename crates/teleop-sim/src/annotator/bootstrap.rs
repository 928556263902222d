//! Bootstrap intervals of a fitted annotator's parameters.
//!
//! Resamples steps with replacement (each step carries its own previous
//! label and H* input, so under the conditional likelihood the steps are
//! the independent units: a pairs bootstrap), refits the terms the point
//! fit chose on each resample, and reports percentile intervals. The click
//! grid and the start are kept from the full data.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::fit::{AnnotatorFit, click_grid, fit_terms};
use super::labels::Annotations;
use super::model::{AnnotatorModel, N_PARAMETERS};
use crate::error::Result;

/// The bootstrap replicates of one fit.
#[derive(Debug, Clone, PartialEq)]
pub struct Bootstrap {
    /// One refitted model per resample (resamples whose fit failed, a
    /// singular system, are left out).
    pub replicates: Vec<AnnotatorModel>,
    /// Resamples drawn.
    pub resamples: usize,
    /// The seed.
    pub seed: u64,
}

impl Bootstrap {
    /// Draws `resamples` resamples of `data` (seeded) and refits `fit`'s terms.
    pub fn run(
        data: &Annotations,
        fit: &AnnotatorFit,
        resamples: usize,
        seed: u64,
    ) -> Result<Self> {
        let grid = click_grid(data);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = data.steps.len();
        let mut replicates = Vec::with_capacity(resamples);
        for _ in 0..resamples {
            let sample = Annotations {
                steps: (0..n).map(|_| data.steps[rng.random_range(0..n)]).collect(),
                starts: data.starts.clone(),
                unmatched: 0,
            };
            if let Ok((m, _)) = fit_terms(&sample, fit.terms, grid) {
                replicates.push(m);
            }
        }
        Ok(Bootstrap {
            replicates,
            resamples,
            seed,
        })
    }

    /// The percentile interval (`level` = 0.95 for 2.5 % to 97.5 %) of each
    /// entry of [`AnnotatorModel::to_vector`].
    pub fn intervals(&self, level: f64) -> [(f64, f64); N_PARAMETERS] {
        let vectors: Vec<[f64; N_PARAMETERS]> =
            self.replicates.iter().map(|m| m.to_vector()).collect();
        std::array::from_fn(|i| {
            let mut v: Vec<f64> = vectors.iter().map(|x| x[i]).collect();
            v.sort_by(f64::total_cmp);
            (
                quantile(&v, (1.0 - level) / 2.0),
                quantile(&v, (1.0 + level) / 2.0),
            )
        })
    }
}

/// Linear-interpolated quantile of sorted values (NaN when empty).
fn quantile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let h = p.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}
