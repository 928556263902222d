//! Settings of DtACI, checked once.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::params::{DEFAULT_ALPHA, check_alpha, shared_getters, shared_setters};
use crate::score::ScoreFunction;

/// The step-size grid of Gibbs and Candes (2022), section 4:
/// `{0.001, 0.002, ..., 0.128}` (doubling).
pub const DTACI_DEFAULT_GAMMAS: [f64; 8] = [0.001, 0.002, 0.004, 0.008, 0.016, 0.032, 0.064, 0.128];

/// Default local interval length `I` from which `sigma` and `eta` follow.
pub const DTACI_DEFAULT_INTERVAL: usize = 100;

/// How DtACI turns its experts into one `alpha_t`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum DtAciOutput {
    /// `alpha_t = sum_k p_t^k alpha_t^k`, the weighted mean (deterministic;
    /// `meanAlphaSeq` of the authors' code). No exact coverage guarantee.
    Mean,
    /// `alpha_t = alpha_t^k` with probability `p_t^k` (Algorithm 1 of the
    /// paper), drawn from a generator seeded with `seed`.
    Sample {
        /// Seed of the built-in SplitMix64 generator.
        seed: u64,
    },
}

/// Unchecked settings of a [`DtAciCalibrator`](super::DtAciCalibrator); `check()` turns them into
/// [`DtAciValidParams`]. As JSON every field is optional (its default) and an
/// unknown field is an error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DtAciParams {
    alpha: f64,
    gammas: Vec<f64>,
    alpha_init: Option<f64>,
    interval_length: usize,
    sigma: Option<f64>,
    eta: Option<f64>,
    output: DtAciOutput,
    score: ScoreFunction,
    window: Option<usize>,
    reject_crossed: bool,
}

impl Default for DtAciParams {
    fn default() -> Self {
        Self {
            alpha: DEFAULT_ALPHA,
            gammas: DTACI_DEFAULT_GAMMAS.to_vec(),
            alpha_init: None,
            interval_length: DTACI_DEFAULT_INTERVAL,
            sigma: None,
            eta: None,
            output: DtAciOutput::Mean,
            score: ScoreFunction::default(),
            window: None,
            reject_crossed: false,
        }
    }
}

impl DtAciParams {
    shared_setters!(alpha, score, window, reject_crossed);

    /// Defaults: alpha 0.1, the paper's 8 step sizes, `I = 100` (so
    /// `sigma = 0.005`, `eta ~ 5.7`), the weighted-mean output, the
    /// multiplicative score, every score kept.
    pub fn new() -> Self {
        Self::default()
    }

    /// The experts' step sizes `gamma_k` (each > 0, at least one). Default
    /// [`DTACI_DEFAULT_GAMMAS`].
    pub fn gammas(mut self, gammas: &[f64]) -> Self {
        self.gammas = gammas.to_vec();
        self
    }

    /// Every expert's `alpha_1`, in (0, 1). Default: `alpha`.
    pub fn alpha_init(mut self, alpha_init: f64) -> Self {
        self.alpha_init = Some(alpha_init);
        self
    }

    /// The local interval length `I` (>= 2) for which the paper tunes
    /// `sigma = 1 / (2I)` and
    /// `eta = sqrt(3 / I) sqrt((ln(K I) + 2) / ((1 - a)^2 a^3 + a^2 (1 - a)^3))`.
    /// Default 100 (the authors' code uses 500: `sigma = 0.001`, `eta = 2.72`).
    pub fn interval_length(mut self, steps: usize) -> Self {
        self.interval_length = steps;
        self
    }

    /// Mixing weight `sigma` in [0, 1), overriding the value from `I`.
    pub fn sigma(mut self, sigma: f64) -> Self {
        self.sigma = Some(sigma);
        self
    }

    /// Exponential-weights learning rate `eta` > 0, overriding the value from `I`.
    pub fn eta(mut self, eta: f64) -> Self {
        self.eta = Some(eta);
        self
    }

    /// How the experts are combined. Default [`DtAciOutput::Mean`].
    pub fn output(mut self, output: DtAciOutput) -> Self {
        self.output = output;
        self
    }

    /// Checks every setting.
    pub fn check(self) -> Result<DtAciValidParams> {
        let a = self.alpha;
        check_alpha(a)?;
        if self.gammas.is_empty() {
            return Err(Error::EmptyGammaGrid);
        }
        if let Some(&g) = self.gammas.iter().find(|g| !(g.is_finite() && **g > 0.0)) {
            return Err(Error::InvalidGamma { value: g });
        }
        let alpha_init = self.alpha_init.unwrap_or(a);
        if !(alpha_init > 0.0 && alpha_init < 1.0) {
            return Err(Error::InvalidInitialAlpha { value: alpha_init });
        }
        if self.interval_length < 2 {
            return Err(Error::InvalidIntervalLength {
                value: self.interval_length,
            });
        }
        let i = self.interval_length as f64;
        let k = self.gammas.len() as f64;
        let sigma = self.sigma.unwrap_or(1.0 / (2.0 * i));
        if !(0.0..1.0).contains(&sigma) {
            return Err(Error::InvalidSigma { value: sigma });
        }
        let denom = (1.0 - a).powi(2) * a.powi(3) + a.powi(2) * (1.0 - a).powi(3);
        let eta = self
            .eta
            .unwrap_or_else(|| (3.0 / i).sqrt() * (((k * i).ln() + 2.0) / denom).sqrt());
        if !(eta.is_finite() && eta > 0.0) {
            return Err(Error::InvalidEta { value: eta });
        }
        self.score.check()?;
        if self.window == Some(0) {
            return Err(Error::InvalidWindow { value: 0 });
        }
        Ok(DtAciValidParams {
            alpha: a,
            gammas: self.gammas,
            alpha_init,
            sigma,
            eta,
            output: self.output,
            score: self.score,
            window: self.window,
            reject_crossed: self.reject_crossed,
        })
    }
}

/// Checked settings of DtACI; build with [`DtAciParams::check`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DtAciValidParams {
    pub(super) alpha: f64,
    pub(super) gammas: Vec<f64>,
    pub(super) alpha_init: f64,
    pub(super) sigma: f64,
    pub(super) eta: f64,
    pub(super) output: DtAciOutput,
    pub(super) score: ScoreFunction,
    pub(super) window: Option<usize>,
    pub(super) reject_crossed: bool,
}

impl DtAciValidParams {
    shared_getters!(alpha, score, window, reject_crossed);

    /// The experts' step sizes.
    pub fn gammas(&self) -> &[f64] {
        &self.gammas
    }
    /// Every expert's `alpha_1`.
    pub fn alpha_init(&self) -> f64 {
        self.alpha_init
    }
    /// Mixing weight.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }
    /// Exponential-weights learning rate.
    pub fn eta(&self) -> f64 {
        self.eta
    }
    /// How experts are combined.
    pub fn output(&self) -> DtAciOutput {
        self.output
    }
    pub(super) fn recheck(self) -> Result<Self> {
        DtAciParams::from(self).check()
    }

    /// The bound on the experts' *expected* miscoverage after `steps` steps
    /// whose weights moved by `drift = sum_t ||p_t - p_(t-1)||_1` in total:
    /// `|E_T / T - alpha| <= (1 + 1 / (2 gamma_min)) (2 + drift) / T`, see
    /// [`DtAciCalibrator`](super::DtAciCalibrator).
    pub fn expected_bound(&self, steps: u64, drift: f64) -> f64 {
        if steps == 0 {
            return f64::INFINITY;
        }
        let gmin = self.gammas.iter().copied().fold(f64::INFINITY, f64::min);
        (1.0 + 1.0 / (2.0 * gmin)) * (2.0 + drift) / steps as f64
    }
}

impl crate::param_guard::ParamGuard for DtAciParams {
    type Checked = DtAciValidParams;

    fn check(self) -> Result<DtAciValidParams> {
        DtAciParams::check(self)
    }

    fn with_alpha(self, alpha: f64) -> Self {
        self.alpha(alpha)
    }

    fn with_score(self, score: ScoreFunction) -> Self {
        self.score(score)
    }
}

impl crate::param_guard::CheckedParams for DtAciValidParams {
    fn alpha(&self) -> f64 {
        DtAciValidParams::alpha(self)
    }

    fn score(&self) -> ScoreFunction {
        DtAciValidParams::score(self)
    }

    fn window(&self) -> Option<usize> {
        DtAciValidParams::window(self)
    }
}

impl From<DtAciValidParams> for DtAciParams {
    fn from(p: DtAciValidParams) -> Self {
        Self {
            alpha: p.alpha,
            gammas: p.gammas,
            alpha_init: Some(p.alpha_init),
            interval_length: DTACI_DEFAULT_INTERVAL,
            sigma: Some(p.sigma),
            eta: Some(p.eta),
            output: p.output,
            score: p.score,
            window: p.window,
            reject_crossed: p.reject_crossed,
        }
    }
}
