//! Fine-tuning a trained controller on one user's answered steps ([`fine_tune`]): the
//! loop in which the controller learns its user (ConformalDAgger-style, issue 32).
//!
//! The copy starts from the controller's own weights (a warm start, never a fresh
//! init), trains with the loss it was trained with (MSE on the mean head, pinball on
//! the two quantile heads, the paper's eq. 3), and mixes into its rows a share of the
//! training population ("replay"), so the user's few hundred answers do not make it
//! forget the states the user has not visited yet. The epochs, the batch order and the
//! replay rows are fixed by the seed: the same answers and seed give the same bytes.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand::seq::index::sample;
use rand_chacha::ChaCha8Rng;

use crate::controller::QuantileController;
use crate::error::{Error, Result};

use super::data::TrainingData;
use super::options::{Objective, ValidTrainOptions, adam_config};
use super::trainer::Trainer;

/// The largest replay share: at least one row in ten of every round is the user's.
pub const REPLAY_SHARE_MAX: f64 = 0.9;

/// What one fine-tuning round made: the new weights and the loss on the round's rows
/// (the user's answers and the replay rows) before and after.
#[derive(Debug, Clone)]
pub struct FineTuned {
    /// The fine-tuned copy.
    pub model: QuantileController,
    /// The loss of the starting weights on the round's rows.
    pub loss_before: f64,
    /// The loss of the new weights on the same rows.
    pub loss_after: f64,
    /// Rows of the user's answers in the round.
    pub user_rows: usize,
    /// Rows of the training population replayed in the round.
    pub replay_rows: usize,
}

/// Fine-tunes a copy of `base` on `user` (the answered steps: `x` = state ++ input,
/// `y` = intended action) mixed with a `replay_share` of rows drawn from `replay`.
///
/// With share `r` the round holds `round(r / (1 - r) * n_user)` replay rows (all of
/// `replay` if it has fewer), drawn without replacement by `options.seed()`; `r = 0`
/// trains on the answers alone. The quantile level is `options.alpha()`, the epochs,
/// batch size and learning rate are the options'; inputs are not standardised (the
/// base network already takes raw inputs).
///
/// The round keeps the weights of its best epoch (the lowest loss on all its rows,
/// measured after each epoch), not its last: a warm-started Adam whose moments start
/// at zero takes a few noisy steps away from weights that already fit most of the
/// rows, and a round that then ends a little above where it began would throw away
/// the epochs in between that did better. A round none of whose epochs lowers the
/// loss on its own rows, or whose weights are not finite, is refused with
/// [`Error::Diverged`]: it has nothing to offer, and serving it could only hurt.
pub fn fine_tune(
    base: &QuantileController,
    user: &TrainingData,
    replay: Option<&TrainingData>,
    replay_share: f64,
    options: &ValidTrainOptions,
) -> Result<FineTuned> {
    if !(0.0..=REPLAY_SHARE_MAX).contains(&replay_share) {
        return Err(Error::InvalidParameter {
            name: "replay_share",
            value: replay_share,
            range: "0 to 0.9",
        });
    }
    let width = base.mlp().in_dim();
    let action = base.config().action_dim;
    for (what, data) in [("user rows", Some(user)), ("replay rows", replay)] {
        let Some(data) = data else { continue };
        if data.in_dim() != width || data.out_dim() != action {
            return Err(Error::DimensionMismatch {
                what: if what == "user rows" {
                    "fine-tuning rows (state ++ input, action)"
                } else {
                    "replay rows (state ++ input, action)"
                },
                expected: width,
                got: data.in_dim(),
            });
        }
    }
    if user.rows() == 0 {
        return Err(Error::NotEnoughData {
            what: "fine-tuning on the user's answers",
            needed: 1,
            got: 0,
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed());
    let wanted = if replay_share > 0.0 {
        (replay_share / (1.0 - replay_share) * user.rows() as f64).round() as usize
    } else {
        0
    };
    let (mut x, mut y) = (user.x().to_vec(), user.y().to_vec());
    let mut replay_rows = 0;
    if let Some(replay) = replay.filter(|_| wanted > 0) {
        let n = wanted.min(replay.rows());
        for i in sample(&mut rng, replay.rows(), n).into_iter() {
            x.extend_from_slice(&replay.x()[i * width..(i + 1) * width]);
            y.extend_from_slice(&replay.y()[i * action..(i + 1) * action]);
        }
        replay_rows = n;
    }
    let rows = TrainingData::from_f32(&x, &y, width, action)?;
    let mut trainer = Trainer::try_new(
        base.mlp().clone(),
        Objective::Quantile {
            alpha: options.alpha(),
        },
        options.threads(),
        adam_config(options),
    )?;
    let all: Vec<usize> = (0..rows.rows()).collect();
    let loss_before = trainer.loss(&rows, &all)?;
    // The epoch loop of `Trainer::fit` (no validation split: every row is the
    // user's or the population's), with the loss on all rows after each epoch.
    let mut order = all.clone();
    let mut best: Option<(f64, crate::network::Mlp)> = None;
    let mut last_loss = loss_before;
    for epoch in 0..options.epochs() {
        let lr = options.lr_at_epoch(epoch);
        order.shuffle(&mut rng);
        for batch in order.chunks(options.batch_size()) {
            trainer.step(&rows, batch, lr)?;
        }
        last_loss = trainer.loss(&rows, &all)?;
        let finite_weights = trainer
            .mlp()
            .layers()
            .iter()
            .all(|l| l.weight().iter().chain(l.bias()).all(|v| v.is_finite()));
        if !(last_loss.is_finite() && finite_weights) {
            break;
        }
        if last_loss < best.as_ref().map_or(loss_before, |b| b.0) {
            best = Some((last_loss, trainer.mlp().clone()));
        }
    }
    let Some((loss_after, mlp)) = best else {
        return Err(Error::Diverged {
            loss_before,
            loss_after: last_loss,
        });
    };
    let mut metadata = base.metadata().clone();
    metadata.seed = Some(options.seed());
    let model = QuantileController::try_new(mlp, metadata)?;
    Ok(FineTuned {
        model,
        loss_before,
        loss_after,
        user_rows: user.rows(),
        replay_rows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ControllerConfig, Predictor, TrainOptions, train_controller};

    /// A population whose action is `+u` on every joint where the first joint is
    /// below 0, and a user who drives where it is above 0 and means `-u` there.
    fn rows(sign: f32, n: usize, seed: u64) -> TrainingData {
        use rand::Rng;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for _ in 0..n {
            let mut s: [f32; 9] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            s[0] = -sign * s[0].abs();
            x.extend_from_slice(&s);
            y.extend((0..7).map(|j| sign * 0.1 * s[7 + j % 2]));
        }
        TrainingData::from_f32(&x, &y, 9, 7).unwrap()
    }

    fn base() -> (QuantileController, TrainingData) {
        let population = rows(1.0, 2000, 1);
        let options = TrainOptions::default()
            .epochs(30)
            .batch_size(256)
            .check()
            .unwrap();
        let net = train_controller(
            ControllerConfig::PAPER_7DOF,
            &population,
            &options,
            &mut |_| {},
        )
        .unwrap()
        .model;
        (net, population)
    }

    fn error_on(net: &QuantileController, data: &TrainingData) -> f64 {
        let mut total = 0.0;
        for r in 0..data.rows() {
            let x: Vec<f64> = data.x()[r * 9..(r + 1) * 9]
                .iter()
                .map(|&v| v as f64)
                .collect();
            let out = net.predict(&x[..7], &x[7..]).unwrap();
            for j in 0..7 {
                total += (out.mean[j] as f64 - data.y()[r * 7 + j] as f64).abs();
            }
        }
        total / (data.rows() * 7) as f64
    }

    #[test]
    fn a_round_learns_the_user_and_replay_keeps_the_population() {
        let (net, population) = base();
        let user = rows(-1.0, 100, 2);
        let held_out_user = rows(-1.0, 200, 3);
        let options = TrainOptions::default()
            .epochs(40)
            .batch_size(64)
            .lr(0.003)
            .threads(1)
            .check()
            .unwrap();
        let held_out_population = rows(1.0, 200, 4);
        let before = error_on(&net, &held_out_user);
        let tuned = fine_tune(&net, &user, Some(&population), 0.5, &options).unwrap();
        assert_eq!((tuned.user_rows, tuned.replay_rows), (100, 100));
        assert!(tuned.loss_after < tuned.loss_before);
        let after = error_on(&tuned.model, &held_out_user);
        assert!(
            after < 0.5 * before,
            "held-out user error {before} -> {after}"
        );
        // Without replay the population is forgotten more than with it.
        let alone = fine_tune(&net, &user, None, 0.0, &options).unwrap();
        let kept = error_on(&tuned.model, &held_out_population);
        let forgot = error_on(&alone.model, &held_out_population);
        assert!(
            kept < forgot,
            "population error {kept} with replay, {forgot} without"
        );
        // The same answers and seed give the same weights, bit for bit.
        let again = fine_tune(&net, &user, Some(&population), 0.5, &options).unwrap();
        assert_eq!(
            crate::io::to_safetensors_bytes(tuned.model.mlp(), tuned.model.metadata()),
            crate::io::to_safetensors_bytes(again.model.mlp(), again.model.metadata())
        );
        assert_eq!(tuned.model.dims(), net.dims());
    }

    #[test]
    fn bad_rounds_are_refused() {
        let (net, population) = base();
        let user = rows(-1.0, 40, 2);
        let options = TrainOptions::default()
            .epochs(5)
            .threads(1)
            .check()
            .unwrap();
        assert!(matches!(
            fine_tune(&net, &user, Some(&population), 0.95, &options),
            Err(Error::InvalidParameter {
                name: "replay_share",
                ..
            })
        ));
        let narrow = TrainingData::from_f32(&[0.0; 8], &[0.0; 7], 8, 7).unwrap();
        assert!(matches!(
            fine_tune(&net, &narrow, None, 0.0, &options),
            Err(Error::DimensionMismatch { .. })
        ));
        // A learning rate that blows the weights up is refused, not returned.
        let wild = TrainOptions::default()
            .epochs(5)
            .lr(1e30)
            .threads(1)
            .check()
            .unwrap();
        assert!(matches!(
            fine_tune(&net, &user, Some(&population), 0.5, &wild),
            Err(Error::Diverged { .. })
        ));
    }
}
