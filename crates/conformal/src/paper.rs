//! The authors' published calibration loop, reproduced bit for bit.

use serde::{Deserialize, Serialize};

use crate::calibrator::{Calibrator, Pending, Step, check_version};
use crate::error::{Error, Result};
use crate::interval::{Interval, IntervalKind, QuantilePrediction, check_vector};
use crate::params::AcqrParams;
use crate::params::AcqrValidParams;
use crate::score::ScoreFunction;
use crate::store::ScoreStore;

/// Which published loop to reproduce.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PaperMethod {
    /// `calibrate_teleop_model_with_acqr`.
    Acqr,
    /// `calibrate_teleop_model_with_qr`: the same loop with lambda fixed at 1.
    Qr,
}

/// `decimal_ceil` of the published code: `np.round(s + 0.005, 2)`, where
/// numpy rounds by `rint(x * 100) / 100` with ties to even.
pub fn paper_round_up(score: f64) -> f64 {
    ((score + 0.005) * 100.0).round_ties_even() / 100.0
}

/// The published ACQR code's arithmetic, quirks included (see the data
/// README, "How the published numbers were computed"):
///
/// - predictions are the network's float32 outputs; half-widths
///   `q_hi - mean` and `mean - q_lo` and the score's `y - mean` are float32
///   differences, floored at eps in float64;
/// - scores are rounded up to 0.01 ([`paper_round_up`]);
/// - `lambda` starts at 1 and the quantile index is
///   `min(floor(q (1 + 1/n) n), n - 1)` into the sorted scores, with
///   `q = clip(1 - alpha_t, 0, 1)`;
/// - the one-step lag: `lambda` for step `t + 1` is computed with the `q`
///   from *before* the update with `err_t`;
/// - state is reset per trajectory (call [`Calibrator::reset`]).
///
/// Callers pass float32 values widened to f64 (the truth too: the published
/// code casts it with `torch.FloatTensor`). This mode has no coverage
/// guarantee; it exists to reproduce the published numbers.
#[derive(Debug, Clone)]
pub struct PaperAcqr {
    method: PaperMethod,
    params: AcqrValidParams,
    epsilon: f64,
    dim: usize,
    alpha_t: f64,
    q: f64,
    lambda: f64,
    t: u64,
    store: ScoreStore,
    pending: Pending,
    d_lo: Vec<f64>,
    d_hi: Vec<f64>,
    interval: Interval,
}

impl PaperAcqr {
    /// The published loop for `dim`-dimensional outputs. Uses `alpha`,
    /// `gamma` and the multiplicative score's `epsilon` from `params`; the
    /// published loop has no window, no other score and no other `alpha_1`,
    /// so asking for one is an error ([`Error::NotInPaperLoop`]).
    pub fn new(method: PaperMethod, params: AcqrValidParams, dim: usize) -> Result<Self> {
        if dim == 0 {
            return Err(Error::ZeroDimension);
        }
        let epsilon = paper_epsilon(&params)?;
        let mut c = Self {
            method,
            params,
            epsilon,
            dim,
            alpha_t: 0.0,
            q: 0.0,
            lambda: 1.0,
            t: 0,
            store: ScoreStore::new(),
            pending: Pending::new(dim),
            d_lo: vec![0.0; dim],
            d_hi: vec![0.0; dim],
            interval: Interval::new(dim),
        };
        c.reset();
        Ok(c)
    }

    /// Current `alpha_t`.
    pub fn alpha_t(&self) -> f64 {
        self.alpha_t
    }

    /// Which published loop this is.
    pub fn method(&self) -> PaperMethod {
        self.method
    }

    /// The hyper-parameters.
    pub fn params(&self) -> &AcqrValidParams {
        &self.params
    }

    /// The state, for saving (serde).
    pub fn state(&self) -> PaperAcqrState {
        PaperAcqrState {
            version: 1,
            method: self.method,
            params: self.params,
            dim: self.dim,
            alpha_t: self.alpha_t,
            q: self.q,
            lambda: self.lambda,
            t: self.t,
            scores: self.store.iter_arrival().collect(),
            pending: self.pending.snapshot(),
        }
    }

    /// Rebuilds the loop from a saved state; it continues exactly as the
    /// saved one would have.
    pub fn from_state(state: PaperAcqrState) -> Result<Self> {
        let invalid = |reason| Error::InvalidState { reason };
        check_version(state.version)?;
        let params = state.params.recheck()?;
        let mut c = Self::new(state.method, params, state.dim)?;
        if !(state.alpha_t.is_finite() && state.q.is_finite() && state.lambda.is_finite()) {
            return Err(invalid("alpha_t, q or lambda is not finite"));
        }
        c.alpha_t = state.alpha_t;
        c.q = state.q;
        c.lambda = state.lambda;
        c.t = state.t;
        c.store = ScoreStore::restored(None, state.scores)?;
        if let Some([lower, mean, upper]) = state.pending {
            c.interval(QuantilePrediction::new(&lower, &mean, &upper))
                .map_err(|_| invalid("the pending prediction is malformed"))?;
        }
        Ok(c)
    }
}

/// Everything a [`PaperAcqr`] knows, for saving and resuming.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PaperAcqrState {
    /// Format version of this record.
    pub version: u32,
    /// ACQR or QR loop.
    pub method: PaperMethod,
    /// Hyper-parameters.
    pub params: AcqrValidParams,
    /// Output dimension.
    pub dim: usize,
    /// Current `alpha_t`.
    pub alpha_t: f64,
    /// The quantile level `clip(1 - alpha_t, 0, 1)` of the next lambda (one step behind).
    pub q: f64,
    /// The expansion of the next interval.
    pub lambda: f64,
    /// Steps since the last reset.
    pub t: u64,
    /// Stored (rounded) scores, oldest first.
    pub scores: Vec<f64>,
    /// A prediction whose truth has not been observed yet, if any.
    pub pending: Option<[Vec<f64>; 3]>,
}

/// The published loop's one setting beyond alpha and gamma, its score floor;
/// [`Error::NotInPaperLoop`] for any setting that loop does not have.
pub(crate) fn paper_epsilon(params: &AcqrValidParams) -> Result<f64> {
    let epsilon = match params.score() {
        ScoreFunction::Multiplicative { epsilon } => epsilon,
        ScoreFunction::Additive => return Err(Error::NotInPaperLoop { setting: "score" }),
    };
    if params.window().is_some() {
        return Err(Error::NotInPaperLoop { setting: "window" });
    }
    if params.alpha_init().to_bits() != params.alpha().to_bits() {
        return Err(Error::NotInPaperLoop {
            setting: "alpha_init",
        });
    }
    Ok(epsilon)
}

/// The published loops' parameters: checked, and only what those loops have
/// (the method table's check of `acqr-paper` and `qr-paper`).
pub(crate) fn paper_params(params: AcqrParams) -> Result<AcqrValidParams> {
    let checked = params.check()?;
    paper_epsilon(&checked)?;
    Ok(checked)
}

impl crate::any::Runs for PaperAcqr {
    fn spec(&self) -> crate::ValidMethodSpec {
        use crate::method::Checked;
        crate::ValidMethodSpec(match self.method {
            PaperMethod::Acqr => Checked::AcqrPaper(self.params),
            PaperMethod::Qr => Checked::QrPaper(self.params),
        })
    }
}

fn f32_diff(a: f64, b: f64) -> f64 {
    f64::from(a as f32 - b as f32)
}

impl Calibrator for PaperAcqr {
    fn name(&self) -> &'static str {
        match self.method {
            PaperMethod::Acqr => "acqr-paper",
            PaperMethod::Qr => "qr-paper",
        }
    }

    fn dim(&self) -> usize {
        self.dim
    }

    fn interval(&mut self, p: QuantilePrediction<'_>) -> Result<&Interval> {
        p.check(self.dim, false)?;
        self.pending.set(&p);
        for d in 0..self.dim {
            let m = p.mean[d];
            self.d_hi[d] = f32_diff(p.upper[d], m).max(self.epsilon);
            self.d_lo[d] = f32_diff(m, p.lower[d]).max(self.epsilon);
            self.interval.lower[d] = m - self.lambda * self.d_lo[d];
            self.interval.upper[d] = m + self.lambda * self.d_hi[d];
        }
        self.interval.kind = IntervalKind::Bounded;
        self.interval.lambda = self.lambda;
        Ok(&self.interval)
    }

    fn observe(&mut self, truth: &[f64]) -> Result<Step> {
        if !self.pending.full {
            return Err(Error::NoPendingPrediction);
        }
        check_vector("truth", truth, self.dim)?;
        let i = &self.interval;
        let err = truth
            .iter()
            .zip(i.lower.iter().zip(&i.upper))
            .any(|(y, (lo, hi))| y < lo || y > hi);
        let mut up = f64::NEG_INFINITY;
        let mut down = f64::NEG_INFINITY;
        for d in 0..self.dim {
            let m = self.pending.mean[d];
            up = up.max(f32_diff(truth[d], m) / self.d_hi[d]);
            down = down.max(f32_diff(m, truth[d]) / self.d_lo[d]);
        }
        let score = paper_round_up(up.max(down));
        if !score.is_finite() {
            return Err(Error::NonFinite {
                what: "score",
                index: 0,
                value: score,
            });
        }
        // The interval is bounded, its lambda this loop's `lambda`.
        let step = Step::of(self.t, i, err, score, self.alpha_t);
        if self.method == PaperMethod::Acqr {
            self.store.push(score)?;
            let n = self.store.len();
            let nf = n as f64;
            // int((q * (1 + 1/n)) * n), truncation toward zero.
            let index = ((self.q * (1.0 + 1.0 / nf)) * nf) as usize;
            let index = index.min(n - 1);
            if let Some(l) = self.store.kth_smallest(index + 1) {
                self.lambda = l;
            }
            let e = if err { 1.0 } else { 0.0 };
            self.alpha_t += self.params.gamma() * (self.params.alpha() - e);
            self.q = (1.0 - self.alpha_t).clamp(0.0, 1.0);
        }
        self.t += 1;
        self.pending.full = false;
        Ok(step)
    }

    fn reset(&mut self) {
        self.store.clear();
        self.alpha_t = self.params.alpha();
        self.q = 1.0 - self.params.alpha();
        self.lambda = 1.0;
        self.t = 0;
        self.pending.full = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::AcqrParams;

    #[test]
    fn round_up_matches_numpy() {
        // Values checked with numpy: np.round(x + 0.005, 2).
        assert_eq!(paper_round_up(0.0), 0.0); // rint(0.5) = 0 (ties to even)
        assert_eq!(paper_round_up(0.011), 0.02);
        assert_eq!(paper_round_up(1.0), 1.0); // rint(100.5) = 100
        assert_eq!(paper_round_up(1.001), 1.01);
        assert_eq!(paper_round_up(-0.3), -0.3);
        assert_eq!(paper_round_up(2.999), 3.0);
    }

    #[test]
    fn lambda_lags_one_step_and_starts_at_one() {
        let params = AcqrParams::new().check().unwrap();
        let mut c = PaperAcqr::new(PaperMethod::Acqr, params, 1).unwrap();
        let p = QuantilePrediction::new(&[-1.0], &[0.0], &[1.0]);
        assert_eq!(c.interval(p).unwrap().lambda, 1.0);
        let s = c.observe(&[3.0]).unwrap();
        assert!(s.err);
        assert_eq!(s.score, 3.0);
        // n = 1: index min(int(0.9 * 2 * 1), 0) = 0 -> lambda = 3
        assert_eq!(c.interval(p).unwrap().lambda, 3.0);
        // The q used for that index was 0.9 (before the update with err).
        assert!((c.alpha_t() - (0.1 + 0.005 * (0.1 - 1.0))).abs() < 1e-15);
    }

    #[test]
    fn qr_keeps_lambda_at_one() {
        let params = AcqrParams::new().check().unwrap();
        let mut c = PaperAcqr::new(PaperMethod::Qr, params, 1).unwrap();
        let p = QuantilePrediction::new(&[-1.0], &[0.0], &[1.0]);
        for _ in 0..5 {
            assert_eq!(c.interval(p).unwrap().lambda, 1.0);
            c.observe(&[5.0]).unwrap();
        }
    }
}
