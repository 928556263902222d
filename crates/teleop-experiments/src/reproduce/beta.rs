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
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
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

/// Resamples of the derived beta's bootstrap over held-out trajectories.
pub(crate) const BETA_BOOTSTRAP_RESAMPLES: usize = 1000;

/// The derived beta of `u`: each network's `DERIVED_BETA_QUANTILE` of its
/// `U_t` over the trajectories `pick` (indices into `u[network]`), then the
/// median over networks.
fn beta_of(u: &[Vec<Vec<f64>>], pick: &[usize]) -> Option<f64> {
    let per_network: Vec<f64> = u
        .iter()
        .filter_map(|trajs| {
            let v: Vec<f64> = pick
                .iter()
                .flat_map(|&k| trajs[k].iter().copied())
                .collect();
            quantile(&v, DERIVED_BETA_QUANTILE)
        })
        .collect();
    median(&per_network)
}

/// A 95 % percentile-bootstrap interval of the derived beta: the held-out
/// trajectories (the independent units: steps within one are autocorrelated)
/// resampled with replacement, the same draw for every network. `u[n][k]` is
/// network `n`'s `U_t` on trajectory `k`.
pub(crate) fn bootstrap_interval(
    u: &[Vec<Vec<f64>>],
    resamples: usize,
    seed: u64,
) -> Option<(f64, f64)> {
    let k = u.first()?.len();
    if k < 2 {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut pick = vec![0; k];
    let betas: Vec<f64> = (0..resamples)
        .filter_map(|_| {
            pick.iter_mut().for_each(|p| *p = rng.random_range(0..k));
            beta_of(u, &pick)
        })
        .collect();
    Some((quantile(&betas, 0.025)?, quantile(&betas, 0.975)?))
}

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
    let mut by_trajectory = Vec::with_capacity(pool.len());
    for rows in outcome.trace.chunks(data.len().max(1)) {
        let u: Vec<f64> = rows.iter().map(|r| r.uncertainty).collect();
        by_trajectory.push(
            data.trajectories()
                .into_iter()
                .map(|range| u[range].to_vec())
                .collect::<Vec<_>>(),
        );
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
    let interval = bootstrap_interval(
        &by_trajectory,
        BETA_BOOTSTRAP_RESAMPLES,
        SeedKey::BetaBootstrap(*setting).seed(opts.seed),
    );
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
        interval,
        resamples: BETA_BOOTSTRAP_RESAMPLES as u64,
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

    #[test]
    fn the_bootstrap_resamples_trajectories_and_is_seeded() {
        // One network, ten trajectories whose U_t levels differ: the interval
        // brackets the full-data beta and spreads with the trajectories.
        let trajs: Vec<Vec<f64>> = (0..10)
            .map(|k| {
                (0..50)
                    .map(|i| 0.01 * f64::from(k) + 0.0001 * f64::from(i))
                    .collect()
            })
            .collect();
        let u = vec![trajs];
        let all: Vec<usize> = (0..10).collect();
        let full = beta_of(&u, &all).unwrap();
        let (lo, hi) = bootstrap_interval(&u, 400, 7).unwrap();
        assert!(lo < full && full <= hi && lo < hi, "{lo} {full} {hi}");
        assert_eq!(
            bootstrap_interval(&u, 400, 7),
            Some((lo, hi)),
            "same seed, same interval"
        );
        assert_ne!(bootstrap_interval(&u, 400, 8), Some((lo, hi)));
        // Identical trajectories: no spread to find.
        let same = vec![vec![vec![0.5; 20]; 6]];
        assert_eq!(bootstrap_interval(&same, 100, 1), Some((0.5, 0.5)));
        // One trajectory: no interval.
        assert_eq!(bootstrap_interval(&[vec![vec![0.1, 0.2]]], 100, 1), None);
    }
}
