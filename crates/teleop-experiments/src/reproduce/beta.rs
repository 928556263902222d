//! A monitor threshold that fits the controller: beta derived from the
//! controller's own in-distribution data, without looking at a target user.
//!
//! The paper's beta (0.05 for goal reaching, 0.15 / 0.12 for cup grasping)
//! was tuned to the authors' controllers. Ours converge to intervals 5-10x
//! narrower, so at the paper's beta the monitor flags no step at all for an
//! in-distribution user, and the claim that the robot knows when it does not
//! know cannot be judged. Here each setting gets a second beta: the
//! [`DERIVED_BETA_QUANTILE`] quantile of `U_t` (paper eq. 11) when the
//! paper's ACQR calibrates on fresh trajectories of the *training
//! population* (a new draw, never the target users). About 5% of
//! in-distribution steps are then flagged by construction; what the takeaways
//! test is how the target users compare.
//!
//! A pooled GridWorld setting derives one beta per network, each from its own
//! held-out `U_t`: the networks are different controllers, and one whose
//! intervals blow up would otherwise set the threshold for all of them.

use anyhow::{Result, bail};
use conformal::MethodKind;
use serde::Serialize;
use teleop_sim::{Counts, GenerateSpec, generate};

use super::calibrate::replay_opts;
use super::setting::{SeedKey, Setting};
use super::{Progress, ReproduceOptions};
use crate::keys::{Context, Env, Who};
use crate::order_stats::{median, quantile};
use crate::replay::{ReplayModel, replay_pooled};

/// The quantile of the held-out `U_t` that becomes the derived beta.
pub const DERIVED_BETA_QUANTILE: f64 = 0.95;

/// Which threshold a result was computed at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum BetaSource {
    /// The paper's beta for the setting (section V).
    Paper,
    /// Derived from the controller's held-out training-population data.
    Derived,
}

impl BetaSource {
    /// Both, in report order.
    pub const ALL: [BetaSource; 2] = [BetaSource::Paper, BetaSource::Derived];

    /// How the report names it.
    pub fn label(self) -> &'static str {
        match self {
            BetaSource::Paper => "the paper's beta",
            BetaSource::Derived => "derived beta",
        }
    }
}

impl std::fmt::Display for BetaSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.label())
    }
}

/// A setting's two thresholds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DerivedBeta {
    /// Environment.
    pub env: Env,
    /// Uncertainty context.
    pub context: Context,
    /// The paper's beta.
    pub paper: f64,
    /// The derived beta (the median over networks, for a pooled setting).
    pub derived: f64,
    /// Each pooled network's own derived beta (empty for one network).
    pub per_network: Vec<f64>,
    /// The quantile of `U_t` it is.
    pub quantile: f64,
    /// Held-out training-population trajectories it was computed on (per
    /// network, for a pooled setting).
    pub held_out_trajectories: u64,
    /// Steps whose `U_t` entered the quantile (over every pooled network).
    pub held_out_steps: u64,
}

impl DerivedBeta {
    /// The derived threshold of network `k` of the setting's pool.
    pub fn for_network(&self, k: usize) -> f64 {
        self.per_network.get(k).copied().unwrap_or(self.derived)
    }
}

/// The held-out population's counts: a quarter of the training population's,
/// at least one trajectory of each preference it has.
fn held_out_counts(training: Counts) -> Counts {
    let f = |n: usize| if n == 0 { 0 } else { n.div_ceil(4) };
    Counts {
        first: f(training.first),
        second: f(training.second),
    }
}

/// Derives `setting`'s beta on a fresh draw of its training population,
/// calibrated by the paper's ACQR through the setting's pool of controllers.
pub(crate) fn derive(
    setting: &Setting,
    pool: &[ReplayModel],
    opts: &ReproduceOptions,
    progress: &mut dyn Progress,
) -> Result<DerivedBeta> {
    progress.start(&format!("derive beta {}", setting.label()), 1);
    let mut spec = GenerateSpec::new(
        setting.env,
        setting.context,
        Who::Train,
        SeedKey::HeldOut(*setting).seed(opts.seed),
    );
    spec.counts = Some(held_out_counts(setting.counts(spec.counts(), opts.quick)));
    let data = generate(&spec)?.to_transitions()?;
    let outcome = replay_pooled(
        pool,
        &data,
        &replay_opts(MethodKind::AcqrPaper, setting.beta)?,
    )?;
    // The trace holds each network's rows in turn, one per row of the data.
    let mut per_network = Vec::with_capacity(pool.len());
    for rows in outcome.trace.chunks(data.len().max(1)) {
        let u: Vec<f64> = rows.iter().map(|r| r.uncertainty).collect();
        let Some(beta) = quantile(&u, DERIVED_BETA_QUANTILE) else {
            bail!(
                "{}: no finite U_t on the held-out training population",
                setting.label()
            );
        };
        per_network.push(beta);
    }
    let Some(derived) = median(&per_network) else {
        bail!("{}: no network to derive beta for", setting.label());
    };
    if per_network.len() < 2 {
        per_network.clear();
    }
    progress.finish();
    Ok(DerivedBeta {
        env: setting.env,
        context: setting.context,
        paper: setting.beta,
        derived,
        per_network,
        quantile: DERIVED_BETA_QUANTILE,
        held_out_trajectories: data.trajectories().len() as u64,
        held_out_steps: outcome.trace.len() as u64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_held_out_population_is_a_quarter_with_the_same_preferences() {
        let c = held_out_counts(Counts {
            first: 60,
            second: 0,
        });
        assert_eq!((c.first, c.second), (15, 0));
        let c = held_out_counts(Counts {
            first: 7,
            second: 7,
        });
        assert_eq!((c.first, c.second), (2, 2));
    }
}
