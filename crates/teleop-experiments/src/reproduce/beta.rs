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
use teleop_model::AnyPredictor;
use teleop_session::SessionSettings;
use teleop_sim::{Counts, GenerateSpec, generate};

use super::setting::{SeedKey, Setting};
use crate::keys::Who;
use crate::order_stats::{median, quantile};
use crate::replay::{ReplayOptions, replay_pooled};
use crate::reproduce::options::ReproduceOptions;
use crate::reproduce::progress::Progress;
use crate::results::{DERIVED_BETA_QUANTILE, DerivedBeta};

/// Replay options of `method` at `beta`.
pub(crate) fn replay_opts(method: MethodKind, beta: f64) -> Result<ReplayOptions> {
    let settings = SessionSettings::new()
        .method(method.spec())
        .beta(beta)
        .check()?;
    Ok(ReplayOptions::new(settings))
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
    pool: &[AnyPredictor],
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
