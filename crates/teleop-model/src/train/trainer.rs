//! The [`Trainer`] (a network with its Adam state; a batch is cut into chunks run on
//! worker threads and reduced in chunk order), its epoch loop, and [`train_controller`].

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::adam::{Adam, AdamConfig};
use crate::chain::{ChainController, OutputLayout};
use crate::config::{ControllerConfig, NetworkKind};
use crate::controller::QuantileController;
use crate::error::{Error, Result};
use crate::network::{Activation, Mlp};

use super::chunk::{Chunk, ChunkResult};
use super::data::{PreparedData, TrainingData};
use super::kernels::{CHUNK_ROWS, Packed};
use super::options::{Objective, ValidTrainOptions, adam_config};

/// Losses of one epoch, passed to the progress callback and returned in the history.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochReport {
    /// Epoch number, 1-based.
    pub epoch: usize,
    /// Total epochs.
    pub epochs: usize,
    /// Mean training loss over the epoch's batches, weighted by batch size.
    pub train_loss: f64,
    /// Loss on the held-out rows after the epoch, if any are held out.
    pub validation_loss: Option<f64>,
    /// Learning rate used in this epoch.
    pub lr: f64,
}

/// A trained model with its per-epoch history.
#[derive(Debug, Clone)]
pub struct Trained<M> {
    /// The model.
    pub model: M,
    /// One report per epoch.
    pub history: Vec<EpochReport>,
}

/// A network with its optimiser state: one Adam step at a time on chosen rows.
#[derive(Debug, Clone)]
pub struct Trainer {
    mlp: Mlp,
    objective: Objective,
    adam: Adam,
    threads: usize,
    /// Per chunk of the batch, its result.
    chunks: Vec<ChunkResult>,
    /// Per worker thread, buffers reused from chunk to chunk (they stay in cache).
    scratch: Vec<Chunk>,
    /// Per layer, the weights packed for the forward and the backward (`W^T`) kernel.
    packed: Vec<(Packed, Packed)>,
    grads: Vec<f32>,
}

impl Trainer {
    /// Wraps `mlp` for training towards `objective`, with `threads` workers (`>= 1`) and Adam
    /// settings `adam`.
    pub fn try_new(
        mlp: Mlp,
        objective: Objective,
        threads: usize,
        adam: AdamConfig,
    ) -> Result<Self> {
        if let Objective::Quantile { alpha } = objective
            && !(alpha > 0.0 && alpha < 1.0)
        {
            return Err(Error::InvalidParameter {
                name: "alpha",
                value: alpha,
                range: "(0, 1)",
            });
        }
        if !mlp.out_dim().is_multiple_of(objective.output_factor()) {
            return Err(Error::DimensionMismatch {
                what: "network output (multiple of the head factor)",
                expected: mlp.out_dim() / objective.output_factor() * objective.output_factor(),
                got: mlp.out_dim(),
            });
        }
        if mlp.layers().len() > super::chunk::MAX_DEPTH {
            return Err(Error::DimensionMismatch {
                what: "layers (the trainer takes at most 64)",
                expected: super::chunk::MAX_DEPTH,
                got: mlp.layers().len(),
            });
        }
        let n = mlp.num_parameters();
        Ok(Self {
            adam: Adam::try_new(n, adam)?,
            objective,
            threads: threads.max(1),
            chunks: Vec::new(),
            scratch: Vec::new(),
            packed: Vec::new(),
            grads: vec![0.0; n],
            mlp,
        })
    }

    /// The network being trained.
    pub fn mlp(&self) -> &Mlp {
        &self.mlp
    }
    /// The network, consuming the trainer.
    pub fn into_mlp(self) -> Mlp {
        self.mlp
    }

    fn check(&self, data: &TrainingData, rows: &[usize]) -> Result<()> {
        if data.in_dim() != self.mlp.in_dim() {
            return Err(Error::DimensionMismatch {
                what: "training x width",
                expected: self.mlp.in_dim(),
                got: data.in_dim(),
            });
        }
        let a = self.mlp.out_dim() / self.objective.output_factor();
        if data.out_dim() != a {
            return Err(Error::DimensionMismatch {
                what: "training y width",
                expected: a,
                got: data.out_dim(),
            });
        }
        if rows.is_empty() {
            return Err(Error::NotEnoughData {
                what: "batch",
                needed: 1,
                got: 0,
            });
        }
        if let Some(&bad) = rows.iter().find(|&&r| r >= data.rows()) {
            return Err(Error::DimensionMismatch {
                what: "row index (must be < rows)",
                expected: data.rows(),
                got: bad,
            });
        }
        Ok(())
    }

    /// Runs all chunks of `rows` (forward, loss and optionally backward); returns the loss
    /// (mean over `rows * A` elements) and leaves the summed gradient in `self.grads`.
    fn evaluate(&mut self, data: &TrainingData, rows: &[usize], backward: bool) -> Result<f64> {
        self.check(data, rows)?;
        let n_chunks = rows.len().div_ceil(CHUNK_ROWS);
        while self.chunks.len() < n_chunks {
            self.chunks.push(ChunkResult {
                grads: vec![0.0; self.mlp.num_parameters()],
                loss_sum: 0.0,
            });
        }
        let elements = (rows.len() * data.out_dim()) as f64;
        let scale = (1.0 / elements) as f32;
        let layers = self.mlp.layers();
        self.packed.resize_with(layers.len(), Default::default);
        for (layer, (fwd, bwd)) in layers.iter().zip(&mut self.packed) {
            let (i, o, w) = (layer.in_dim(), layer.out_dim(), layer.weight());
            fwd.pack(o, i, |r, k| w[r * i + k], Some(layer.bias()));
            bwd.pack(i, o, |r, k| w[k * i + r], None);
        }
        let (mlp, objective, packed) = (&self.mlp, self.objective, &self.packed[..]);
        let chunks = &mut self.chunks[..n_chunks];
        let threads = self.threads.min(n_chunks);
        let per_thread = n_chunks.div_ceil(threads);
        while self.scratch.len() < n_chunks.div_ceil(per_thread) {
            self.scratch.push(Chunk::new(mlp));
        }
        let scratch = &mut self.scratch[..];
        let work = |first: usize, group: &mut [ChunkResult], c: &mut Chunk| {
            for (k, res) in group.iter_mut().enumerate() {
                let start = (first + k) * CHUNK_ROWS;
                let end = (start + CHUNK_ROWS).min(rows.len());
                c.run(
                    res,
                    mlp,
                    packed,
                    objective,
                    data,
                    &rows[start..end],
                    scale,
                    backward,
                );
            }
        };
        let mut groups = chunks.chunks_mut(per_thread).zip(scratch).enumerate();
        if threads <= 1 {
            if let Some((_, (group, c))) = groups.next() {
                work(0, group, c);
            }
        } else {
            let panicked = std::thread::scope(|s| {
                let first = groups.next();
                let handles: Vec<_> = groups
                    .map(|(g, (group, c))| s.spawn(move || work(g * per_thread, group, c)))
                    .collect();
                if let Some((_, (group, c))) = first {
                    work(0, group, c);
                }
                let failed: Vec<bool> = handles.into_iter().map(|h| h.join().is_err()).collect();
                failed.contains(&true)
            });
            if panicked {
                return Err(Error::WorkerPanicked);
            }
        }
        let chunks = &self.chunks[..n_chunks];
        let loss = chunks.iter().map(|c| c.loss_sum).sum::<f64>() / elements;
        if backward {
            self.grads.fill(0.0);
            for c in chunks {
                for (g, v) in self.grads.iter_mut().zip(&c.grads) {
                    *g += v;
                }
            }
        }
        Ok(loss)
    }

    /// Loss on `rows` without changing anything.
    pub fn loss(&mut self, data: &TrainingData, rows: &[usize]) -> Result<f64> {
        self.evaluate(data, rows, false)
    }

    /// Loss and gradient (flat, layer order `w0, b0, ..., w5, b5`) on `rows`.
    pub fn loss_and_gradient(
        &mut self,
        data: &TrainingData,
        rows: &[usize],
    ) -> Result<(f64, Vec<f32>)> {
        let loss = self.evaluate(data, rows, true)?;
        Ok((loss, self.grads.clone()))
    }

    /// One Adam step on `rows` with learning rate `lr`; returns the loss before the step.
    pub fn step(&mut self, data: &TrainingData, rows: &[usize], lr: f64) -> Result<f64> {
        let loss = self.evaluate(data, rows, true)?;
        let (adam, grads) = (&mut self.adam, &self.grads);
        self.mlp
            .update_parameters(|params| adam.step(params, grads, lr))?;
        Ok(loss)
    }

    /// The epoch loop: shuffle with a seeded RNG each epoch, step through batches, report.
    pub fn fit(
        &mut self,
        data: &TrainingData,
        options: &ValidTrainOptions,
        rng: &mut ChaCha8Rng,
        progress: &mut dyn FnMut(&EpochReport),
    ) -> Result<Vec<EpochReport>> {
        let mut all: Vec<usize> = (0..data.rows()).collect();
        let n_val = (options.validation_fraction() * data.rows() as f64).round() as usize;
        if n_val > 0 {
            all.shuffle(rng);
        }
        if n_val >= data.rows() {
            return Err(Error::NotEnoughData {
                what: "training after validation split",
                needed: n_val + 1,
                got: data.rows(),
            });
        }
        let (val, train) = all.split_at(n_val);
        let mut train = train.to_vec();
        let mut history = Vec::with_capacity(options.epochs());
        for epoch in 0..options.epochs() {
            let lr = options.lr_at_epoch(epoch);
            train.shuffle(rng);
            let mut sum = 0.0;
            for batch in train.chunks(options.batch_size()) {
                sum += self.step(data, batch, lr)? * batch.len() as f64;
            }
            let validation_loss = if val.is_empty() {
                None
            } else {
                Some(self.loss(data, val)?)
            };
            let report = EpochReport {
                epoch: epoch + 1,
                epochs: options.epochs(),
                train_loss: sum / train.len() as f64,
                validation_loss,
                lr,
            };
            progress(&report);
            history.push(report);
        }
        Ok(history)
    }
}

/// A network made by `init` from the seeded RNG, trained with the paper's loss at
/// `options.alpha()` (the RNG then orders the batches), with the input scaling folded
/// back into its first layer.
fn fit_quantile(
    init: impl FnOnce(&mut ChaCha8Rng) -> Result<Mlp>,
    data: &TrainingData,
    options: &ValidTrainOptions,
    progress: &mut dyn FnMut(&EpochReport),
) -> Result<(Mlp, Vec<EpochReport>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed());
    let mut trainer = Trainer::try_new(
        init(&mut rng)?,
        Objective::Quantile {
            alpha: options.alpha(),
        },
        options.threads(),
        adam_config(options),
    )?;
    let prepared = PreparedData::new(data, options)?;
    let history = trainer.fit(prepared.data(), options, &mut rng, progress)?;
    Ok((prepared.raw_input_network(trainer.mlp())?, history))
}

/// Trains a quantile controller from scratch: PyTorch-default init from `options.seed()`,
/// then [`Trainer::fit`] with the paper's loss at `options.alpha()`.
pub fn train_controller(
    config: ControllerConfig,
    data: &TrainingData,
    options: &ValidTrainOptions,
    progress: &mut dyn FnMut(&EpochReport),
) -> Result<Trained<QuantileController>> {
    config.validate()?;
    let (mlp, history) = fit_quantile(
        |rng| Ok(Mlp::init(&config, NetworkKind::Quantile, rng)),
        data,
        options,
        progress,
    )?;
    let mut meta = crate::config::ModelMetadata::new(NetworkKind::Quantile, config);
    meta.alpha = Some(options.alpha());
    meta.seed = Some(options.seed());
    meta.epochs = Some(options.epochs());
    let model = QuantileController::try_new(mlp, meta)?;
    Ok(Trained { model, history })
}

/// The shape of your own chain MLP: hidden widths, one activation after
/// every hidden layer, a linear output layer of `3A` (`[lower | mean | upper]`).
#[derive(Debug, Clone, PartialEq)]
pub struct ChainShape {
    /// State width `S`.
    pub state_dim: usize,
    /// Input width `L`.
    pub input_dim: usize,
    /// Action width `A`.
    pub action_dim: usize,
    /// Hidden layer widths, input side first (may be empty: one linear layer).
    pub hidden: Vec<usize>,
    /// The activation after each hidden layer.
    pub activation: Activation,
}

/// Trains a quantile chain MLP of `shape` from scratch with the paper's loss
/// (as [`train_controller`]: PyTorch-default init from `options.seed()`,
/// the same epochs, batches and Adam); save it with
/// [`ChainController::save`], which writes its sidecar.
pub fn train_chain(
    shape: &ChainShape,
    data: &TrainingData,
    options: &ValidTrainOptions,
    progress: &mut dyn FnMut(&EpochReport),
) -> Result<Trained<ChainController>> {
    let mut widths = vec![shape.state_dim + shape.input_dim];
    widths.extend(&shape.hidden);
    widths.push(3 * shape.action_dim);
    let mut activations = vec![shape.activation; shape.hidden.len()];
    activations.push(Activation::Identity);
    let (mlp, history) = fit_quantile(
        |rng| Mlp::init_chain(&widths, activations, rng),
        data,
        options,
        progress,
    )?;
    let model = ChainController::try_new(
        std::path::Path::new("<trained chain>"),
        mlp.layers().to_vec(),
        mlp.activations().to_vec(),
        shape.state_dim,
        shape.input_dim,
        OutputLayout::Quantile,
    )?;
    Ok(Trained { model, history })
}

#[cfg(test)]
mod tests {
    use rand::Rng;

    use super::*;
    use crate::train::TrainOptions;
    use crate::train::data::synthetic;

    #[test]
    fn gradient_does_not_depend_on_thread_count() {
        let config = ControllerConfig::PAPER_7DOF;
        let data = synthetic(1000, config, 2, 0.1);
        let mlp = Mlp::init(
            &config,
            NetworkKind::Quantile,
            &mut ChaCha8Rng::seed_from_u64(1),
        );
        let rows: Vec<usize> = (0..1000).rev().collect();
        let obj = Objective::Quantile { alpha: 0.1 };
        let g1 = Trainer::try_new(mlp.clone(), obj, 1, AdamConfig::default())
            .unwrap()
            .loss_and_gradient(&data, &rows)
            .unwrap();
        let g3 = Trainer::try_new(mlp, obj, 3, AdamConfig::default())
            .unwrap()
            .loss_and_gradient(&data, &rows)
            .unwrap();
        assert_eq!(g1.0.to_bits(), g3.0.to_bits());
        assert!(
            g1.1.iter()
                .zip(&g3.1)
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
    }

    #[test]
    fn same_seed_and_data_give_bit_identical_weights() {
        let config = ControllerConfig::PAPER_7DOF;
        let data = synthetic(700, config, 3, 0.1);
        let opts = TrainOptions::default()
            .epochs(3)
            .batch_size(256)
            .seed(17)
            .validation_fraction(0.2)
            .check()
            .unwrap();
        let a = train_controller(config, &data, &opts, &mut |_| {}).unwrap();
        let b = train_controller(config, &data, &opts, &mut |_| {}).unwrap();
        assert_eq!(a.model, b.model);
        let bits = |m: &QuantileController| {
            m.mlp()
                .layers()
                .iter()
                .flat_map(|l| {
                    l.weight()
                        .iter()
                        .chain(l.bias())
                        .map(|v| v.to_bits())
                        .collect::<Vec<_>>()
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&a.model), bits(&b.model));
        assert_eq!(a.history, b.history);
        let c = train_controller(config, &data, &opts.with_seed(18), &mut |_| {}).unwrap();
        assert_ne!(bits(&a.model), bits(&c.model));
    }

    #[test]
    fn same_seed_gives_byte_identical_files() {
        let config = ControllerConfig::PAPER_7DOF;
        let data = synthetic(600, config, 4, 0.1);
        let opts = TrainOptions::default()
            .epochs(2)
            .batch_size(256)
            .seed(5)
            .check()
            .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let mut files = Vec::new();
        for (k, threads) in [1usize, 2].into_iter().enumerate() {
            let o = TrainOptions::default()
                .epochs(opts.epochs())
                .batch_size(opts.batch_size())
                .seed(opts.seed())
                .threads(threads)
                .check()
                .unwrap();
            let t = train_controller(config, &data, &o, &mut |_| {}).unwrap();
            let p = dir.path().join(format!("run{k}.safetensors"));
            t.model.save(&p).unwrap();
            files.push(std::fs::read(&p).unwrap());
        }
        assert_eq!(files[0], files[1]);
    }

    #[test]
    fn training_lowers_loss_and_quantiles_cover_about_90_percent() {
        let config = ControllerConfig::try_new(2, 1, 16, 2).unwrap();
        let data = synthetic(3000, config, 5, 0.2);
        let opts = TrainOptions::default()
            .epochs(150)
            .batch_size(256)
            .seed(1)
            .validation_fraction(0.1)
            .check()
            .unwrap();
        let mut seen = 0;
        let trained = train_controller(config, &data, &opts, &mut |r| {
            seen += 1;
            assert!(r.validation_loss.is_some());
        })
        .unwrap();
        assert_eq!(seen, 150);
        let h = &trained.history;
        eprintln!(
            "loss: first {:.4}, last {:.4}",
            h[0].train_loss,
            h[h.len() - 1].train_loss
        );
        assert!(h[h.len() - 1].train_loss < 0.5 * h[0].train_loss);
        let mut covered = 0usize;
        let (mut total, mut misorder) = (0usize, 0usize);
        let mut scratch = crate::controller::ControllerScratch::default();
        let mut p = crate::output::QuantileOutput::<f32>::new(2);
        for (x, y) in data.x().chunks_exact(3).zip(data.y().chunks_exact(2)) {
            trained
                .model
                .forward_into_f32(&x[..2], &x[2..], &mut scratch, &mut p)
                .unwrap();
            for (j, &t) in y.iter().enumerate() {
                total += 1;
                if p.lower()[j] <= t && t <= p.upper()[j] {
                    covered += 1;
                }
                if p.lower()[j] > p.upper()[j] {
                    misorder += 1;
                }
            }
        }
        let cov = covered as f64 / total as f64;
        eprintln!("per-dimension coverage of [q_lo, q_hi]: {cov:.3}");
        assert!((0.85..=0.95).contains(&cov), "coverage {cov}");
        assert_eq!(misorder, 0);
        assert_eq!(trained.model.metadata().alpha, Some(0.1));
    }

    #[test]
    fn loss_rejects_data_of_the_wrong_width() {
        let data = TrainingData::from_f32(&[0.0; 6], &[0.0; 2], 3, 1).unwrap();
        let mlp = Mlp::init(
            &ControllerConfig::GRIDWORLD,
            NetworkKind::Quantile,
            &mut ChaCha8Rng::seed_from_u64(0),
        );
        let mut t = Trainer::try_new(
            mlp,
            Objective::Quantile { alpha: 0.1 },
            1,
            AdamConfig::default(),
        )
        .unwrap();
        assert!(t.loss(&data, &[0, 1]).is_err()); // y width 1 but A = 2
    }

    #[test]
    fn standardising_lets_training_use_a_tiny_input() {
        // GridWorld-shaped net; the action is the sign of a 1e-2-scale input, as the
        // joystick input u of the 7-DoF data.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for _ in 0..2000 {
            let u = 0.02 * (rng.random::<f32>() - 0.5);
            x.extend([rng.random::<f32>() * 20.0, rng.random::<f32>() * 20.0, u]);
            let a = if u > 0.0 { 1.0 } else { -1.0 };
            y.extend([a, -a]);
        }
        let data = TrainingData::from_f32(&x, &y, 3, 2).unwrap();
        let loss = |standardize: bool| {
            let options = TrainOptions::default()
                .epochs(60)
                .batch_size(256)
                .seed(1)
                .standardize_inputs(standardize)
                .check()
                .unwrap();
            train_controller(ControllerConfig::GRIDWORLD, &data, &options, &mut |_| {})
                .unwrap()
                .history
                .last()
                .unwrap()
                .train_loss
        };
        let (raw, standardized) = (loss(false), loss(true));
        assert!(
            standardized < 0.5 * raw,
            "standardised {standardized} vs raw {raw}"
        );
    }
}

#[cfg(test)]
mod chain_tests {
    use super::*;
    use crate::train::TrainOptions;
    use crate::train::data::synthetic;

    #[test]
    fn a_relu_chain_trains_and_is_deterministic() {
        let config = ControllerConfig::try_new(3, 2, 8, 2).unwrap();
        let data = synthetic(600, config, 5, 0.1);
        let shape = ChainShape {
            state_dim: 3,
            input_dim: 2,
            action_dim: 2,
            hidden: vec![16, 16],
            activation: Activation::Relu,
        };
        let options = TrainOptions::default()
            .epochs(30)
            .batch_size(64)
            .seed(3)
            .check()
            .unwrap();
        let a = train_chain(&shape, &data, &options, &mut |_| {}).unwrap();
        let b = train_chain(&shape, &data, &options, &mut |_| {}).unwrap();
        assert_eq!(a.model, b.model, "same seed, same weights");
        let (first, last) = (a.history[0].train_loss, a.history[29].train_loss);
        assert!(last < 0.5 * first, "the loss falls: {first} -> {last}");
        assert_eq!(a.model.dims().action, 2);
        let (layers, acts) = a.model.layers();
        assert_eq!(layers.len(), 3);
        assert_eq!(
            acts,
            [Activation::Relu, Activation::Relu, Activation::Identity]
        );
        // Nothing hidden and a zero width are refused.
        let zero = ChainShape {
            hidden: vec![0],
            ..shape
        };
        assert!(train_chain(&zero, &data, &options, &mut |_| {}).is_err());
    }
}
