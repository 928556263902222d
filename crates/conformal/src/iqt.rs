//! Intermittent quantile tracking (IQT; Zhao, Simmons, Admoni, Ramdas and
//! Bajcsy, "Conformalized Interactive Imitation Learning: Handling Expert
//! Shift & Intermittent Feedback", ICLR 2025): quantile tracking per output
//! dimension that learns only from the steps that were labelled, each
//! weighted by the inverse of the probability that it was going to be asked.
//!
//! Per dimension `d`, with the score of that dimension alone `s_(t,d)`
//! ([`ScoreFunction::score_of`]), its miss `err_(t,d) = 1{s_(t,d) > q_(t,d)}`,
//! the label indicator `O_t` (1 when the step was labelled) and its
//! probability `p_t`, fixed before the answer:
//!
//! `q_(t+1,d) = q_(t,d) + eta_(t,d) (O_t / p_t) (err_(t,d) - alpha / D)`
//!
//! (the quantile-tracking step of conformal PID control, their eq. 3, made
//! unbiased for the missing labels: `E[O_t / p_t | past] = 1`). The interval
//! of dimension `d` is the score function's bounds at `q_(t,d)`; each
//! dimension targets `alpha / D` (`D` dimensions), so by the union bound the
//! truth falls outside the whole interval at most `alpha` of the time in the
//! long run. `eta_(t,d) = lr x` the range of the last `lr_window` scores of
//! dimension `d` (the fallback `scale` until two differ), or
//! `lr x scale` when `lr_window` is 0.
//!
//! The guarantee, with a fixed step (`lr_window = 0`, `eta = lr x scale`),
//! scores in `[0, B]`, `q_1` in that range and every `p_t >= p_min > 0`: each
//! `q_(t,d)` stays in `[-eta a / p_min, B + eta (1 - a) / p_min]` (`a =
//! alpha / D`: a step moves it by at most `eta / p_min`, and only towards
//! the band), so for every sequence and every draw of the labels
//!
//! `|(1/T) sum_t (O_t / p_t) (err_(t,d) - a)| <= (B + eta / p_min) / (eta T)`,
//!
//! and, the labels drawn with probability `p_t` independently of the truth
//! given the past, the same bound holds for `|E[(1/T) sum_t err_(t,d)] - a|`:
//! the miscoverage over *all* steps, labelled or not. With `p_t = 1` this is
//! conformal PID's Proposition 1, bit for bit the same updates.

use serde::{Deserialize, Serialize};

use crate::calibrator::{Calibrator, Pending, Step, check_version, finite_score, restored};
use crate::error::{Error, Result};
use crate::interval::{Interval, IntervalKind, QuantilePrediction};
use crate::params::{DEFAULT_ALPHA, check_alpha, shared_getters, shared_setters};
use crate::score::ScoreFunction;
use crate::store::ScoreStore;

/// Default relative learning rate: `eta = 0.1 x` the recent score range.
pub const IQT_DEFAULT_LR: f64 = 0.1;

/// Default number of recent scores, per dimension, whose range scales the
/// learning rate.
pub const IQT_DEFAULT_LR_WINDOW: usize = 300;

/// Unchecked settings of an [`IqtCalibrator`]; `check()` turns them into
/// [`IqtValidParams`]. As JSON every field is optional (its default) and an
/// unknown field is an error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IqtParams {
    alpha: f64,
    lr: f64,
    lr_window: usize,
    scale: f64,
    q_init: Option<f64>,
    score: ScoreFunction,
    reject_crossed: bool,
}

impl Default for IqtParams {
    fn default() -> Self {
        Self {
            alpha: DEFAULT_ALPHA,
            lr: IQT_DEFAULT_LR,
            lr_window: IQT_DEFAULT_LR_WINDOW,
            scale: 1.0,
            q_init: None,
            score: ScoreFunction::default(),
            reject_crossed: false,
        }
    }
}

impl IqtParams {
    shared_setters!(alpha, score, reject_crossed, lr, scale, q_init);

    /// Defaults: alpha 0.1 (0.1 / D per dimension), relative learning rate
    /// 0.1 over the range of the last 300 scores of each dimension (fallback
    /// scale 1), `q_1` = 1 for the multiplicative score (the network's own
    /// interval) and 0 for the additive one.
    pub fn new() -> Self {
        Self::default()
    }

    /// Scores per dimension whose range scales the step (0: the fixed step
    /// `lr x scale`, the one the guarantee is stated for). Default 300.
    pub fn lr_window(mut self, window: usize) -> Self {
        self.lr_window = window;
        self
    }

    /// Checks every setting.
    pub fn check(self) -> Result<IqtValidParams> {
        check_alpha(self.alpha)?;
        self.score.check()?;
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(Error::InvalidLearningRate { value: self.lr });
        }
        if !(self.scale.is_finite() && self.scale > 0.0) {
            return Err(Error::InvalidScale { value: self.scale });
        }
        let q_init = self.q_init.unwrap_or(match self.score {
            ScoreFunction::Multiplicative { .. } => 1.0,
            ScoreFunction::Additive => 0.0,
        });
        if !q_init.is_finite() {
            return Err(Error::InvalidInitialQuantile { value: q_init });
        }
        Ok(IqtValidParams {
            alpha: self.alpha,
            lr: self.lr,
            lr_window: self.lr_window,
            scale: self.scale,
            q_init,
            score: self.score,
            reject_crossed: self.reject_crossed,
        })
    }
}

/// Checked settings of an [`IqtCalibrator`]; build with [`IqtParams::check`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IqtValidParams {
    alpha: f64,
    lr: f64,
    lr_window: usize,
    scale: f64,
    q_init: f64,
    score: ScoreFunction,
    reject_crossed: bool,
}

impl IqtValidParams {
    shared_getters!(alpha, score, reject_crossed);

    /// The learning rate.
    pub fn lr(&self) -> f64 {
        self.lr
    }

    /// The learning-rate window (0: a fixed step).
    pub fn lr_window(&self) -> usize {
        self.lr_window
    }

    /// The initial quantile.
    pub fn q_init(&self) -> f64 {
        self.q_init
    }

    /// The bound of the module docs on `|(1/T) sum (O_t / p_t)(err_(t,d) - a)|`
    /// after `steps` steps with a fixed step (`lr_window = 0`), scores in
    /// `[0, score_bound]` and every label probability at least `p_min`;
    /// `None` with an adaptive step, and for `p_min <= 0`: a policy that
    /// may never ask a step (asking only on flagged ones) is outside the
    /// guarantee.
    pub fn tracking_bound(&self, steps: u64, score_bound: f64, p_min: f64) -> Option<f64> {
        if self.lr_window != 0 || steps == 0 || p_min <= 0.0 || p_min.is_nan() {
            return None;
        }
        let eta = self.lr * self.scale;
        Some((score_bound + eta / p_min) / (eta * steps as f64))
    }

    /// Re-checks parameters read back from a saved state.
    fn recheck(self) -> Result<Self> {
        IqtParams::from(self).check()
    }
}

impl From<IqtValidParams> for IqtParams {
    fn from(p: IqtValidParams) -> Self {
        Self {
            alpha: p.alpha,
            lr: p.lr,
            lr_window: p.lr_window,
            scale: p.scale,
            q_init: Some(p.q_init),
            score: p.score,
            reject_crossed: p.reject_crossed,
        }
    }
}

crate::param_guard::guarded!(IqtParams => IqtValidParams);

/// Intermittent quantile tracking (see the module docs): a quantile per
/// output dimension, learned from the labelled steps only.
#[derive(Debug, Clone)]
pub struct IqtCalibrator {
    params: IqtValidParams,
    dim: usize,
    /// `q_(t,d)`.
    q: Vec<f64>,
    /// Labelled steps since the last reset.
    t: u64,
    /// Per dimension, the recent scores of the learning-rate window (none
    /// with a fixed step).
    recent: Vec<ScoreStore>,
    pending: Pending,
    interval: Interval,
    /// Scratch: this step's per-dimension scores.
    scores: Vec<f64>,
}

/// Everything an [`IqtCalibrator`] knows, for saving and resuming.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IqtState {
    /// Format version of this record.
    pub version: u32,
    /// Hyper-parameters.
    pub params: IqtValidParams,
    /// Output dimension.
    pub dim: usize,
    /// The quantile of each dimension.
    pub q: Vec<f64>,
    /// Labelled steps since the last reset.
    pub t: u64,
    /// Per dimension, the recent scores of the learning-rate window, oldest
    /// first (empty with a fixed step).
    pub recent: Vec<Vec<f64>>,
    /// A prediction whose step has not ended yet, if any.
    pub pending: Option<[Vec<f64>; 3]>,
}

impl IqtCalibrator {
    /// A fresh calibrator for `dim`-dimensional outputs.
    pub fn new(params: IqtValidParams, dim: usize) -> Result<Self> {
        if dim == 0 {
            return Err(Error::ZeroDimension);
        }
        let recent = if params.lr_window == 0 {
            Vec::new()
        } else {
            (0..dim)
                .map(|_| ScoreStore::with_window(params.lr_window))
                .collect::<Result<_>>()?
        };
        Ok(Self {
            q: vec![params.q_init; dim],
            t: 0,
            recent,
            pending: Pending::new(dim),
            interval: Interval::new(dim),
            scores: vec![0.0; dim],
            params,
            dim,
        })
    }

    /// The hyper-parameters.
    pub fn params(&self) -> &IqtValidParams {
        &self.params
    }

    /// The quantile `q_(t,d)` of each dimension.
    pub fn quantiles(&self) -> &[f64] {
        &self.q
    }

    /// Labelled steps since the last reset.
    pub fn steps(&self) -> u64 {
        self.t
    }

    /// `eta_(t,d)`: `lr x` the range of dimension `d`'s recent scores, or
    /// `lr x scale`.
    fn eta(&self, d: usize) -> f64 {
        let scale = self.recent.get(d).map_or(self.params.scale, |r| {
            match (r.kth_smallest(1), r.kth_smallest(r.len())) {
                (Some(lo), Some(hi)) if hi > lo => hi - lo,
                _ => self.params.scale,
            }
        });
        self.params.lr * scale
    }

    /// The state, for saving (serde).
    pub fn state(&self) -> IqtState {
        IqtState {
            version: 1,
            params: self.params,
            dim: self.dim,
            q: self.q.clone(),
            t: self.t,
            recent: self
                .recent
                .iter()
                .map(|r| r.iter_arrival().collect())
                .collect(),
            pending: self.pending.snapshot(),
        }
    }

    /// Rebuilds a calibrator from a saved state; it continues exactly as the
    /// saved one would have.
    pub fn from_state(state: IqtState) -> Result<Self> {
        let invalid = |reason| Error::InvalidState { reason };
        check_version(state.version)?;
        let params = state.params.recheck()?;
        let mut c = Self::new(params, state.dim)?;
        if state.q.len() != c.dim || state.q.iter().any(|q| !q.is_finite()) {
            return Err(invalid("a quantile is missing or not finite"));
        }
        let windows = if params.lr_window == 0 { 0 } else { c.dim };
        if state.recent.len() != windows {
            return Err(invalid("the recent scores do not match the window"));
        }
        c.recent = state
            .recent
            .into_iter()
            .map(|r| ScoreStore::restored(Some(params.lr_window), r))
            .collect::<Result<_>>()?;
        c.q = state.q;
        c.t = state.t;
        if let Some(p) = restored(&state.pending, c.dim)? {
            c.build_interval(p);
        }
        Ok(c)
    }

    fn build_interval(&mut self, p: QuantilePrediction<'_>) {
        self.pending.set(&p);
        let score = self.params.score;
        for d in 0..self.dim {
            (self.interval.lower[d], self.interval.upper[d]) = score.bounds_of(&p, d, self.q[d]);
        }
        let bounded = self
            .interval
            .lower
            .iter()
            .zip(&self.interval.upper)
            .all(|(l, h)| l <= h);
        self.interval.kind = if bounded {
            IntervalKind::Bounded
        } else {
            IntervalKind::Empty
        };
        // One number for the step's record: the widest dimension's.
        self.interval.lambda = self.q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    }

    /// Ends the step: `weight` = `1 / p_t` of a labelled step.
    fn learn(&mut self, truth: &[f64], weight: f64) -> Result<Step> {
        let pending = self.pending.answered_by(truth, self.dim)?;
        let score = self.params.score;
        for d in 0..self.dim {
            self.scores[d] = finite_score(score.score_of(&pending, d, truth[d]))?;
        }
        let overall = finite_score(score.score(&pending, truth))?;
        let err = !self.interval.contains(truth);
        let step = Step::of(self.t, &self.interval, err, overall, f64::NAN);
        let a = self.params.alpha / self.dim as f64;
        for d in 0..self.dim {
            let e = if self.scores[d] > self.q[d] { 1.0 } else { 0.0 };
            // `(e - a) * weight`: with weight 1 (every step labelled) exactly
            // the quantile tracker's step.
            self.q[d] += self.eta(d) * ((e - a) * weight);
        }
        for (r, &s) in self.recent.iter_mut().zip(&self.scores) {
            r.push(s)?;
        }
        self.t += 1;
        self.pending.full = false;
        Ok(step)
    }
}

impl crate::any::Runs for IqtCalibrator {
    fn spec(&self) -> crate::ValidMethodSpec {
        crate::ValidMethodSpec(crate::method::Checked::Iqt(self.params))
    }
}

impl Calibrator for IqtCalibrator {
    fn name(&self) -> &'static str {
        "iqt"
    }

    crate::calibrator::weighted_steps!(interval);

    fn reset(&mut self) {
        self.q.fill(self.params.q_init);
        self.t = 0;
        for r in &mut self.recent {
            r.clear();
        }
        self.pending.full = false;
        self.interval.set_unbounded();
    }
}

#[cfg(test)]
mod tests;
