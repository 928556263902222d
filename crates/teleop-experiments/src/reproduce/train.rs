//! Stage 1: train each setting's quantile controllers and its ensemble on the
//! simulated training population.

use std::path::{Path, PathBuf};

use anyhow::{Context as _, Result};
use teleop_data::Transitions;
use teleop_model::{
    ControllerConfig, GaussianEnsemble, QuantileController, TrainOptions, TrainingData,
    ValidTrainOptions, train_controller, train_ensemble,
};

use super::setting::{SeedKey, Setting, split};
use crate::keys::Env;
use crate::reproduce::options::ReproduceOptions;
use crate::reproduce::progress::Progress;

/// Adam steps of a full run's training (at least the authors' epochs).
const FULL_STEPS: usize = 2000;
/// Adam steps of a quick run's training.
const QUICK_STEPS: usize = 400;
/// Initial Adam learning rate (divided by 10 halfway through; see [`train`]).
const TRAIN_LR: f64 = 0.003;

/// A setting's trained models.
pub(crate) struct Trained {
    /// The setting's pool of controllers (one on 7-DoF; the first is saved as
    /// `controller.safetensors`, the others as `controller_NN.safetensors`).
    pub controllers: Vec<QuantileController>,
    /// The 5-member Gaussian ensemble baseline.
    pub ensemble: GaussianEnsemble,
}

/// The controller's inputs (`state ++ input`) and targets of every row of
/// every table, in order.
pub(crate) fn training_data<'a>(
    tables: impl IntoIterator<Item = &'a Transitions>,
    c: &ControllerConfig,
) -> Result<TrainingData> {
    let (s, l, a) = (c.state_dim, c.input_dim, c.action_dim);
    let (mut x, mut y) = (Vec::new(), Vec::new());
    for t in tables {
        let (tx, ty) = t.rows_for(s, l, a)?;
        x.extend(tx);
        y.extend(ty);
    }
    Ok(TrainingData::from_f64(&x, &y, s + l, a)?)
}

/// Where a setting's models are saved under `out`.
pub(crate) fn model_dir(out: &Path, setting: &Setting) -> PathBuf {
    out.join("models").join(setting.label().replace('/', "_"))
}

/// Trains `setting`'s controllers and ensemble on `data` and saves them under `out/models`.
pub(crate) fn train(
    setting: &Setting,
    data: &Transitions,
    opts: &ReproduceOptions,
    out: &Path,
    progress: &mut dyn Progress,
) -> Result<Trained> {
    let config = setting.config();
    let td = training_data([data], &config)?;
    let (paper_epochs, batch) = setting.training();
    // The authors' epochs were sized for their datasets; ours differ in
    // size, so train for at least a fixed number of Adam steps.
    let batches = td.rows().div_ceil(batch).max(1);
    // GridWorld's net is tiny: it trains fully even in a quick run.
    let min_steps = if opts.quick && setting.env != Env::GridWorld {
        QUICK_STEPS
    } else {
        FULL_STEPS
    };
    let epochs = min_steps
        .div_ceil(batches)
        .max(if opts.quick { 1 } else { paper_epochs });
    let seed = SeedKey::Training(*setting).seed(opts.seed);
    // Not the authors' recipe (constant lr 0.01 on raw inputs): on our simulated data it
    // leaves the quantile heads far from converged (7-DoF training loss ~1e-3 against ~1e-4),
    // their intervals wide or input-independent, and the QR baseline's coverage a matter of
    // chance (0.004 to 0.997 across runs and seeds). Inputs are standardised (folded back into the first
    // layer), and the rate starts at 0.003 and drops by the authors' lr_gamma = 0.1 halfway
    // (their configs name a step schedule that their loop never applied). Measurements:
    // docs/reproduction.md, "Training converges".
    let options_on = |threads: usize| {
        TrainOptions::default()
            .epochs(epochs)
            .batch_size(batch)
            .lr(TRAIN_LR)
            .lr_step_size(epochs.div_ceil(2).max(1))
            .lr_gamma(0.1)
            .standardize_inputs(true)
            .threads(threads)
            .seed(seed)
            .check()
    };
    let options = options_on(2)?;
    let controllers = if setting.pooled_nets() > 1 {
        train_pool(setting, config, &td, &options_on(1)?, seed, progress)?
    } else {
        progress.start(
            &format!("train QR controller {}", setting.label()),
            epochs as u64,
        );
        let trained =
            train_controller(config, &td, &options.with_seed(split(seed, 0)), &mut |e| {
                progress.advance(1, &format!("loss {:.4}", e.train_loss));
            })?;
        progress.finish();
        vec![trained.model]
    };
    let members = teleop_model::DEFAULT_MEMBERS;
    progress.start(
        &format!("train 5-member ensemble {}", setting.label()),
        (epochs * members) as u64,
    );
    let ensemble = train_ensemble(config, &td, &options, members, &mut |_, r| {
        progress.advance(1, &format!("nll {:.3}", r.train_loss));
    })?;
    progress.finish();
    let dir = model_dir(out, setting);
    std::fs::create_dir_all(dir.join("ensemble"))
        .with_context(|| format!("creating {}", dir.display()))?;
    for (r, c) in controllers.iter().enumerate() {
        let name = if r == 0 {
            "controller.safetensors".to_string()
        } else {
            format!("controller_{r:02}.safetensors")
        };
        c.save(dir.join(name))?;
    }
    ensemble.model.save_dir(dir.join("ensemble"))?;
    Ok(Trained {
        controllers,
        ensemble: ensemble.model,
    })
}

/// Trains the setting's [`Setting::pooled_nets`] controllers, a few at a time on separate threads (each net
/// single-threaded: the tiny GridWorld net gains nothing from splitting its batches). Net `r`
/// has seed `split(seed, r)`; the result does not depend on the number of workers, since a
/// trainer's result does not depend on its thread count.
fn train_pool(
    setting: &Setting,
    config: ControllerConfig,
    td: &TrainingData,
    options: &ValidTrainOptions,
    seed: u64,
    progress: &mut dyn Progress,
) -> Result<Vec<QuantileController>> {
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get().clamp(1, 8));
    let nets = setting.pooled_nets();
    progress.start(
        &format!("train {nets} QR controllers {}", setting.label()),
        nets,
    );
    let seeds: Vec<u64> = (0..nets).map(|r| split(seed, r)).collect();
    let mut controllers = Vec::with_capacity(seeds.len());
    for group in seeds.chunks(workers) {
        let results: Vec<Option<teleop_model::Result<QuantileController>>> =
            std::thread::scope(|s| {
                let handles: Vec<_> = group
                    .iter()
                    .map(|&net_seed| {
                        s.spawn(move || {
                            train_controller(config, td, &options.with_seed(net_seed), &mut |_| {})
                                .map(|t| t.model)
                        })
                    })
                    .collect();
                handles.into_iter().map(|h| h.join().ok()).collect()
            });
        for r in results {
            let Some(r) = r else {
                anyhow::bail!("a GridWorld training thread panicked");
            };
            controllers.push(r?);
            progress.advance(1, "");
        }
    }
    progress.finish();
    Ok(controllers)
}
