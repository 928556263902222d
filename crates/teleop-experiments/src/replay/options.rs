//! What a replay is asked to do: its method, monitor and warm start.

use std::sync::Arc;

use anyhow::{Context, Result};
use conformal::{CalibratorState, MethodKind};
use teleop_model::TrainingData;
use teleop_session::ValidSessionSettings;

/// Settings of a replay.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayOptions {
    /// The method (a paper method reproduces the published arithmetic) and
    /// the monitor's threshold.
    pub settings: ValidSessionSettings,
    /// Ensemble interval half-width in standard deviations (default 1; the
    /// published arithmetic always uses 1).
    pub ensemble_k: f64,
    /// Held-out scores that warm-start the methods that take them (default none).
    pub warm_start: Vec<f64>,
    /// A saved calibrator to continue from (a returning user); `warm_start`
    /// is then ignored.
    pub resume: Option<CalibratorState>,
    /// With adaptation on in `settings` (`settings.adapt()`), the training
    /// population each round replays a share of (`state ++ input` and the
    /// action per row); needed unless the replay share is 0.
    pub adapt_population: Option<Arc<TrainingData>>,
}

impl ReplayOptions {
    /// Options for `settings`, with no warm start and `k = 1`.
    pub fn new(settings: ValidSessionSettings) -> Self {
        Self {
            settings,
            ensemble_k: 1.0,
            warm_start: Vec::new(),
            resume: None,
            adapt_population: None,
        }
    }

    /// Whether the published code's arithmetic is reproduced.
    pub fn paper_exact(&self) -> bool {
        self.settings.method().is_paper()
    }
}

/// The settings of a replay as `cteleop replay` and the Python package's
/// `replay` name them: `method` (with `paper_exact`, its published loop:
/// `acqr` and `qr` only), `alpha`, optional `gamma` and `epsilon` (the
/// method's defaults otherwise), and the monitor's `beta`.
pub fn replay_settings(
    method: MethodKind,
    paper_exact: bool,
    alpha: f64,
    gamma: Option<f64>,
    epsilon: Option<f64>,
    beta: f64,
) -> Result<ValidSessionSettings> {
    let kind = match paper_exact {
        true => method
            .paper()
            .with_context(|| format!("--paper-exact applies to acqr and qr only, not {method}"))?,
        false => method,
    };
    let mut spec = kind.spec().alpha(alpha);
    if let Some(g) = gamma {
        spec = spec.gamma(g)?;
    }
    if let Some(e) = epsilon {
        spec = spec.epsilon(e);
    }
    Ok(teleop_session::SessionSettings::new()
        .method(spec)
        .beta(beta)
        .check()?)
}
