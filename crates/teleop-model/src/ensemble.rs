//! Deep ensemble of Gaussian networks (the paper's baseline).
//!
//! Each of `M` members is the controller trunk with bottleneck `6L` and output
//! `[mean | variance]` (`2A`). Prediction combines members per dimension, either as a proper
//! Gaussian mixture ([`CombineMode::Mixture`]) or exactly as the published code does in
//! float32 numpy ([`CombineMode::PaperExact`]).

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::config::{ControllerConfig, ModelMetadata, NetworkKind, VarianceHead};
use crate::error::{Error, Result};
use crate::io::{infer_config, load_mlp, save_mlp};
use crate::network::{ForwardScratch, Mlp};
use crate::output::QuantileOutput;
use crate::train::{EpochReport, Objective, Trainer, TrainingData, ValidTrainOptions, adam_config};

/// Default number of members.
pub const DEFAULT_MEMBERS: usize = 5;

/// How member predictions are combined.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CombineMode {
    /// Per-dimension Gaussian mixture in `f64`: `mu* = mean_i mu_i`,
    /// `var* = mean_i (var_i + mu_i^2) - mu*^2` (computed as
    /// `mean_i var_i + mean_i (mu_i - mu*)^2`), interval `mu* +- k sqrt(var*)`.
    Mixture {
        /// Interval half-width in standard deviations, `> 0` (1 in the paper).
        k: f64,
    },
    /// The published code in float32 numpy semantics:
    /// `mean = np.mean(means, axis=0)`, `var = np.mean([m_i**2 + v_i]) - mean**2` where the
    /// first term is ONE scalar over all members and dimensions (numpy pairwise summation),
    /// half-width `sqrt(var)` (NaN if negative), size = mean half-width.
    PaperExact,
}

impl Default for CombineMode {
    fn default() -> Self {
        Self::Mixture { k: 1.0 }
    }
}

/// A combined ensemble prediction: its bounds and, beside them, what only
/// an ensemble has (its per-dimension half-widths and the paper's size).
///
/// In [`CombineMode::PaperExact`] every value is an `f32` result widened to `f64`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EnsemblePrediction {
    /// Combined mean and `mean -+ half_width`.
    pub output: QuantileOutput,
    /// Interval half-width (`k` sigma; NaN when the variance is negative).
    pub half_width: Vec<f64>,
    /// Mean half-width over dimensions (the paper's reported interval size).
    pub size: f64,
}

impl EnsemblePrediction {
    /// Whether `y` lies in `[lower, upper]` in every dimension (NaN bounds: not covered).
    pub fn covers(&self, y: &[f64]) -> bool {
        let o = &self.output;
        y.len() == o.mean.len()
            && y.iter()
                .zip(o.lower.iter().zip(&o.upper))
                .all(|(v, (lo, hi))| lo <= v && v <= hi)
    }
}

/// Reusable buffers for [`GaussianEnsemble::combine_into`] (and its
/// [`crate::Predictor`] implementation, which combines into `out`).
#[derive(Debug, Clone, Default)]
pub struct EnsembleScratch {
    trunk: ForwardScratch,
    raw: Vec<f32>,
    means: Vec<f32>,
    vars: Vec<f32>,
    flat: Vec<f32>,
    pub(crate) out: EnsemblePrediction,
}

impl EnsembleScratch {
    /// The combined prediction of the last [`crate::Predictor::predict_into`]
    /// (its half-widths and the paper's size, beside the bounds).
    pub fn prediction(&self) -> &EnsemblePrediction {
        &self.out
    }
}

/// `M` Gaussian members sharing dimensions and variance head.
#[derive(Debug, Clone, PartialEq)]
pub struct GaussianEnsemble {
    members: Vec<Mlp>,
    metadata: ModelMetadata,
    combine: CombineMode,
}

/// A trained ensemble with one loss history per member.
#[derive(Debug, Clone)]
pub struct TrainedEnsemble {
    /// The ensemble.
    pub model: GaussianEnsemble,
    /// Per member, one report per epoch.
    pub histories: Vec<Vec<EpochReport>>,
}

fn member_file(i: usize) -> String {
    format!("remapping_{i}_epoch_final.safetensors")
}

impl GaussianEnsemble {
    /// Builds an ensemble, checking every member against `metadata`'s dimensions.
    pub fn try_new(members: Vec<Mlp>, metadata: ModelMetadata) -> Result<Self> {
        if members.is_empty() {
            return Err(Error::IncompatibleMember {
                index: 0,
                reason: "an ensemble needs at least one member",
            });
        }
        metadata.config.validate()?;
        let shapes = metadata.config.layer_shapes(NetworkKind::Gaussian);
        for (index, m) in members.iter().enumerate() {
            if m.layers()
                .iter()
                .zip(&shapes)
                .any(|(l, &(o, i))| l.out_dim() != o || l.in_dim() != i)
            {
                return Err(Error::IncompatibleMember {
                    index,
                    reason: "layer shapes differ from the ensemble's dimensions",
                });
            }
        }
        let mut metadata = metadata;
        metadata.kind = NetworkKind::Gaussian;
        Ok(Self {
            members,
            metadata,
            combine: CombineMode::default(),
        })
    }

    /// `members` randomly initialised members (PyTorch default init), member `i` seeded by
    /// `seed + i`.
    pub fn init(
        config: ControllerConfig,
        members: usize,
        seed: u64,
        head: VarianceHead,
    ) -> Result<Self> {
        config.validate()?;
        let nets = (0..members as u64)
            .map(|i| {
                Mlp::init(
                    &config,
                    NetworkKind::Gaussian,
                    &mut ChaCha8Rng::seed_from_u64(seed.wrapping_add(i)),
                )
            })
            .collect();
        let mut meta = ModelMetadata::new(NetworkKind::Gaussian, config);
        meta.variance_head = head;
        meta.seed = Some(seed);
        Self::try_new(nets, meta)
    }

    /// Loads members from files. Our files carry dimensions and variance head; the authors'
    /// are inferred from shapes (`L` = bottleneck / 6, `A` = out / 2) with a raw variance.
    pub fn load_members<P: AsRef<Path>>(paths: &[P]) -> Result<Self> {
        let mut members = Vec::with_capacity(paths.len());
        let mut first: Option<ModelMetadata> = None;
        for (index, p) in paths.iter().enumerate() {
            let p = p.as_ref();
            let loaded = load_mlp(p)?;
            let meta = match loaded.metadata {
                Some(m) if m.kind != NetworkKind::Gaussian => {
                    return Err(Error::KindMismatch {
                        path: p.to_path_buf(),
                        expected: "gaussian",
                        got: m.kind.name(),
                    });
                }
                Some(m) => m,
                None => {
                    let mut m = ModelMetadata::new(
                        NetworkKind::Gaussian,
                        infer_config(p, &loaded.mlp, NetworkKind::Gaussian)?,
                    );
                    m.extra = loaded.raw_metadata;
                    m
                }
            };
            match &first {
                None => first = Some(meta),
                Some(f) if f.config != meta.config => {
                    return Err(Error::IncompatibleMember {
                        index,
                        reason: "dimensions differ from member 0",
                    });
                }
                Some(f) if f.variance_head != meta.variance_head => {
                    return Err(Error::IncompatibleMember {
                        index,
                        reason: "variance head differs from member 0",
                    });
                }
                Some(_) => {}
            }
            members.push(loaded.mlp);
        }
        let Some(mut meta) = first else {
            return Err(Error::IncompatibleMember {
                index: 0,
                reason: "an ensemble needs at least one member",
            });
        };
        meta.extra.remove("member");
        Self::try_new(members, meta)
    }

    /// Loads `remapping_{0,1,...}_epoch_final.safetensors` from `dir` (consecutive indices
    /// from 0, as many as exist).
    pub fn load_dir(dir: impl AsRef<Path>) -> Result<Self> {
        let dir = dir.as_ref();
        let paths: Vec<_> = (0..)
            .map(|i| dir.join(member_file(i)))
            .take_while(|p| p.is_file())
            .collect();
        if paths.is_empty() {
            return Err(Error::Io {
                path: dir.join(member_file(0)),
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    "no ensemble member files",
                ),
            });
        }
        Self::load_members(&paths)
    }

    /// Saves member `i` to `dir/remapping_{i}_epoch_final.safetensors` (atomically, with
    /// metadata including the variance head and the member index).
    pub fn save_dir(&self, dir: impl AsRef<Path>) -> Result<()> {
        for (i, m) in self.members.iter().enumerate() {
            let mut meta = self.metadata.clone();
            meta.extra.insert("member".into(), i.to_string());
            if let Some(s) = self.metadata.seed {
                meta.seed = Some(s.wrapping_add(i as u64));
            }
            save_mlp(&dir.as_ref().join(member_file(i)), m, &meta)?;
        }
        Ok(())
    }

    /// Dimensions.
    pub fn config(&self) -> &ControllerConfig {
        &self.metadata.config
    }
    /// Shared metadata.
    pub fn metadata(&self) -> &ModelMetadata {
        &self.metadata
    }
    /// How [`crate::Predictor::predict_into`] combines the members (default
    /// [`CombineMode::Mixture`] with `k = 1`); a checked `k > 0`.
    pub fn with_combine(mut self, mode: CombineMode) -> Result<Self> {
        check_combine(mode)?;
        self.combine = mode;
        Ok(self)
    }

    /// The combine mode of [`crate::Predictor::predict_into`].
    pub fn combine(&self) -> CombineMode {
        self.combine
    }

    /// Variance head.
    pub fn variance_head(&self) -> VarianceHead {
        self.metadata.variance_head
    }
    /// The members.
    pub fn members(&self) -> &[Mlp] {
        &self.members
    }

    /// Every member's `(mean, variance)` for one input, written to `means` and `vars`
    /// (`M * A` values each, member-major). Member forward passes are PyTorch-faithful `f32`.
    pub fn member_outputs_into(
        &self,
        state: &[f64],
        input: &[f64],
        scratch: &mut EnsembleScratch,
    ) -> Result<()> {
        let c = *self.config();
        if state.len() != c.state_dim {
            return Err(Error::DimensionMismatch {
                what: "state",
                expected: c.state_dim,
                got: state.len(),
            });
        }
        if input.len() != c.input_dim {
            return Err(Error::DimensionMismatch {
                what: "input",
                expected: c.input_dim,
                got: input.len(),
            });
        }
        let a = c.action_dim;
        let m = self.members.len();
        scratch.raw.resize(2 * a, 0.0);
        scratch.means.resize(m * a, 0.0);
        scratch.vars.resize(m * a, 0.0);
        let head = self.variance_head();
        for (i, net) in self.members.iter().enumerate() {
            net.forward_filled(
                |buf| {
                    for (b, v) in buf.iter_mut().zip(state.iter().chain(input)) {
                        *b = *v as f32;
                    }
                },
                &mut scratch.trunk,
                &mut scratch.raw,
            )?;
            scratch.means[i * a..(i + 1) * a].copy_from_slice(&scratch.raw[..a]);
            for (v, &r) in scratch.vars[i * a..(i + 1) * a]
                .iter_mut()
                .zip(&scratch.raw[a..])
            {
                *v = head.variance(r);
            }
        }
        Ok(())
    }

    /// Member means from the last [`Self::member_outputs_into`] (`M * A`, member-major).
    pub fn scratch_means<'s>(&self, scratch: &'s EnsembleScratch) -> &'s [f32] {
        &scratch.means
    }
    /// Member variances from the last [`Self::member_outputs_into`].
    pub fn scratch_variances<'s>(&self, scratch: &'s EnsembleScratch) -> &'s [f32] {
        &scratch.vars
    }

    /// Combined prediction for one input. Allocation-free once `scratch` and `out` are sized.
    pub fn combine_into(
        &self,
        state: &[f64],
        input: &[f64],
        mode: CombineMode,
        scratch: &mut EnsembleScratch,
        out: &mut EnsemblePrediction,
    ) -> Result<()> {
        check_combine(mode)?;
        self.member_outputs_into(state, input, scratch)?;
        let a = self.config().action_dim;
        out.output.resize(a);
        out.half_width.resize(a, 0.0);
        match mode {
            CombineMode::Mixture { k } => combine_mixture(&scratch.means, &scratch.vars, a, k, out),
            CombineMode::PaperExact => {
                combine_paper(&scratch.means, &scratch.vars, a, &mut scratch.flat, out)
            }
        }
        Ok(())
    }

    /// Convenience wrapper that allocates its result.
    pub fn predict(
        &self,
        state: &[f64],
        input: &[f64],
        mode: CombineMode,
    ) -> Result<EnsemblePrediction> {
        let mut out = EnsemblePrediction::default();
        self.combine_into(
            state,
            input,
            mode,
            &mut EnsembleScratch::default(),
            &mut out,
        )?;
        Ok(out)
    }
}

fn check_combine(mode: CombineMode) -> Result<()> {
    match mode {
        CombineMode::Mixture { k } if !(k > 0.0 && k.is_finite()) => Err(Error::InvalidParameter {
            name: "k",
            value: k,
            range: "(0, inf)",
        }),
        _ => Ok(()),
    }
}

/// Member `i`'s value of dimension `j`, for every member, widened.
fn of_members(values: &[f32], j: usize, a: usize) -> impl Iterator<Item = f64> + '_ {
    values.iter().skip(j).step_by(a).map(|&x| f64::from(x))
}

fn combine_mixture(means: &[f32], vars: &[f32], a: usize, k: f64, out: &mut EnsemblePrediction) {
    let m = (means.len() / a) as f64;
    for j in 0..a {
        let mu = of_members(means, j, a).sum::<f64>() / m;
        let spread = of_members(means, j, a)
            .map(|x| (x - mu).powi(2))
            .sum::<f64>()
            / m;
        let mean_var = of_members(vars, j, a).sum::<f64>() / m;
        let hw = k * (mean_var + spread).sqrt();
        out.output.mean[j] = mu;
        out.half_width[j] = hw;
        out.output.lower[j] = mu - hw;
        out.output.upper[j] = mu + hw;
    }
    out.size = out.half_width.iter().sum::<f64>() / a as f64;
}

fn combine_paper(
    means: &[f32],
    vars: &[f32],
    a: usize,
    flat: &mut Vec<f32>,
    out: &mut EnsemblePrediction,
) {
    let m = means.len() / a;
    flat.clear();
    flat.extend(means.iter().zip(vars).map(|(&mu, &v)| mu * mu + v));
    let combined_var = numpy_mean_f32(flat);
    for j in 0..a {
        // np.mean(axis=0): sequential f32 accumulation over members, then / M in f32.
        let mut s = 0.0f32;
        for i in 0..m {
            s += means[i * a + j];
        }
        let mu = s / m as f32;
        let var = combined_var - mu * mu;
        let hw = var.sqrt();
        out.output.mean[j] = f64::from(mu);
        out.half_width[j] = f64::from(hw);
        out.output.lower[j] = f64::from(mu - hw);
        out.output.upper[j] = f64::from(mu + hw);
    }
    flat.clear();
    flat.extend(out.half_width.iter().map(|&h| h as f32));
    out.size = f64::from(numpy_mean_f32(flat));
}

/// `np.mean` of a contiguous float32 array: numpy's pairwise summation in `f32`, then
/// division by the count in `f32`.
pub fn numpy_mean_f32(values: &[f32]) -> f32 {
    numpy_pairwise_sum_f32(values) / values.len() as f32
}

/// numpy's `pairwise_sum` for float32: plain loop below 8 elements, 8 accumulators up to
/// 128, recursive halving (rounded down to a multiple of 8) above.
pub fn numpy_pairwise_sum_f32(a: &[f32]) -> f32 {
    let n = a.len();
    if n < 8 {
        let mut res = 0.0f32;
        for &v in a {
            res += v;
        }
        res
    } else if n <= 128 {
        let mut r = [0.0f32; 8];
        r.copy_from_slice(&a[..8]);
        let full = n - n % 8;
        let mut i = 8;
        while i < full {
            for j in 0..8 {
                r[j] += a[i + j];
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for &v in &a[full..] {
            res += v;
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        numpy_pairwise_sum_f32(&a[..n2]) + numpy_pairwise_sum_f32(&a[n2..])
    }
}

/// Trains `members` Gaussian members with softplus variance heads; member `i` uses seed
/// `options.seed() + i` for both initialisation and data order. `progress` receives the
/// member index and its epoch report.
pub fn train_ensemble(
    config: ControllerConfig,
    data: &TrainingData,
    options: &ValidTrainOptions,
    members: usize,
    progress: &mut dyn FnMut(usize, &EpochReport),
) -> Result<TrainedEnsemble> {
    config.validate()?;
    if members == 0 {
        return Err(Error::InvalidParameter {
            name: "members",
            value: 0.0,
            range: ">= 1",
        });
    }
    let mut nets = Vec::with_capacity(members);
    let mut histories = Vec::with_capacity(members);
    let prepared = crate::train::PreparedData::new(data, options)?;
    for i in 0..members {
        let opts = options.with_seed(options.seed().wrapping_add(i as u64));
        let mut rng = ChaCha8Rng::seed_from_u64(opts.seed());
        let mlp = Mlp::init(&config, NetworkKind::Gaussian, &mut rng);
        let mut trainer = Trainer::try_new(
            mlp,
            Objective::GaussianNll,
            opts.threads(),
            adam_config(&opts),
        )?;
        let history = trainer.fit(prepared.data(), &opts, &mut rng, &mut |r| progress(i, r))?;
        nets.push(prepared.raw_input_network(trainer.mlp())?);
        histories.push(history);
    }
    let mut meta = ModelMetadata::new(NetworkKind::Gaussian, config);
    meta.variance_head = VarianceHead::Softplus;
    meta.seed = Some(options.seed());
    meta.epochs = Some(options.epochs());
    Ok(TrainedEnsemble {
        model: GaussianEnsemble::try_new(nets, meta)?,
        histories,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::paper_data_dir;
    use crate::train::TrainOptions;

    #[test]
    fn pairwise_sum_matches_numpy_structure() {
        // Below 8: left to right.
        let v = [1e8f32, 1.0, -1e8, 1.0];
        assert_eq!(numpy_pairwise_sum_f32(&v), ((1e8f32 + 1.0) + -1e8) + 1.0);
        // 35 values: 8 lanes over 32, tree, then the 3 leftovers in order.
        let v: Vec<f32> = (0..35).map(|i| 1.0 / (i as f32 + 1.0)).collect();
        let mut r = [0.0f32; 8];
        for (i, x) in v[..32].iter().enumerate() {
            r[i % 8] += x;
        }
        let mut want = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for x in &v[32..] {
            want += x;
        }
        assert_eq!(numpy_pairwise_sum_f32(&v).to_bits(), want.to_bits());
        // Large: close to the exact sum.
        let v: Vec<f32> = (0..10_000).map(|i| (i as f32 * 0.1).sin()).collect();
        let exact: f64 = v.iter().map(|&x| f64::from(x)).sum();
        assert!((f64::from(numpy_pairwise_sum_f32(&v)) - exact).abs() < 1e-3);
        assert_eq!(numpy_mean_f32(&[1.0, 2.0, 4.0]), 7.0 / 3.0);
    }

    #[test]
    fn paper_mode_pools_variance_over_members_and_dimensions() {
        // Two members, two dims. means = [[1, 3], [3, 5]], vars = [[1, 1], [1, 1]].
        let means = [1.0f32, 3.0, 3.0, 5.0];
        let vars = [1.0f32; 4];
        let mut out = EnsemblePrediction {
            output: QuantileOutput::new(2),
            half_width: vec![0.0; 2],
            size: 0.0,
        };
        let mut flat = Vec::new();
        combine_paper(&means, &vars, 2, &mut flat, &mut out);
        // mean = [2, 4]; pooled = mean(1+1, 9+1, 9+1, 25+1) = 12; var = [12 - 4, 12 - 16].
        assert_eq!(out.output.mean, vec![2.0, 4.0]);
        assert_eq!(out.half_width[0], 8f32.sqrt() as f64);
        assert!(out.half_width[1].is_nan());
        assert!(out.size.is_nan());
        assert!(!out.covers(&[2.0, 4.0]));
        // Mixture: per dimension var* = 1 + 1 = 2 for both.
        combine_mixture(&means, &vars, 2, 1.0, &mut out);
        assert!((out.half_width[0] - 2f64.sqrt()).abs() < 1e-12);
        assert!((out.half_width[1] - 2f64.sqrt()).abs() < 1e-12);
        assert!(out.covers(&[2.5, 3.0]));
    }

    #[test]
    fn loads_published_ensemble_and_predicts() {
        let Some(dir) = paper_data_dir() else { return };
        let e =
            GaussianEnsemble::load_dir(dir.join("models/7dof_goal_latent_prefs_ensemble")).unwrap();
        assert_eq!(e.members().len(), 5);
        assert_eq!(*e.config(), ControllerConfig::PAPER_7DOF);
        assert_eq!(e.variance_head(), VarianceHead::Raw);
        let s = [0.1, -0.4, 0.3, 1.2, -0.2, 0.5, 0.0];
        let u = [0.2, -0.1];
        let p = e.predict(&s, &u, CombineMode::PaperExact).unwrap();
        let q = e.predict(&s, &u, CombineMode::default()).unwrap();
        assert_eq!(p.output.mean.len(), 7);
        for j in 0..7 {
            assert!((p.output.mean[j] - q.output.mean[j]).abs() < 1e-6);
        }
        assert!(p.output.mean.iter().all(|v| v.is_finite()));
        let g =
            GaussianEnsemble::load_dir(dir.join("models/2d_nav_latent_prefs_ensemble")).unwrap();
        assert_eq!(*g.config(), ControllerConfig::GRIDWORLD);
        // A quantile file is not an ensemble member.
        assert!(
            GaussianEnsemble::load_members(&[
                dir.join("models/7dof_goal_latent_prefs_acqr/epoch_final.safetensors")
            ])
            .is_err()
        );
    }

    #[test]
    fn trained_ensemble_saves_and_loads_with_softplus_head() {
        let config = ControllerConfig::GRIDWORLD;
        let x: Vec<f32> = (0..600).map(|i| ((i * 7) % 13) as f32 / 13.0).collect();
        let y: Vec<f32> = x
            .chunks_exact(3)
            .flat_map(|r| [r[0] - r[1], r[2] * 0.5])
            .collect();
        let data = TrainingData::from_f32(&x, &y, 3, 2).unwrap();
        let opts = TrainOptions::default()
            .epochs(30)
            .batch_size(64)
            .seed(3)
            .check()
            .unwrap();
        let mut calls = 0;
        let t = train_ensemble(config, &data, &opts, 3, &mut |_, _| calls += 1).unwrap();
        assert_eq!(calls, 90);
        for h in &t.histories {
            assert!(h[h.len() - 1].train_loss < h[0].train_loss);
        }
        assert_ne!(t.model.members()[0], t.model.members()[1]);
        let dir = tempfile::tempdir().unwrap();
        t.model.save_dir(dir.path()).unwrap();
        let back = GaussianEnsemble::load_dir(dir.path()).unwrap();
        assert_eq!(back.members(), t.model.members());
        // Saving again (the reloaded copy, elsewhere) gives the same bytes per member.
        let again = tempfile::tempdir().unwrap();
        back.save_dir(again.path()).unwrap();
        for i in 0..3 {
            let read = |d: &Path| std::fs::read(d.join(member_file(i))).unwrap();
            assert_eq!(read(dir.path()), read(again.path()), "member {i}");
        }
        assert_eq!(back.variance_head(), VarianceHead::Softplus);
        let p = back
            .predict(&[0.5, 0.2], &[0.1], CombineMode::default())
            .unwrap();
        assert!(p.half_width.iter().all(|h| *h > 0.0));
    }

    #[test]
    fn wrong_lengths_are_errors() {
        let e = GaussianEnsemble::init(
            ControllerConfig::GRIDWORLD,
            DEFAULT_MEMBERS,
            0,
            VarianceHead::Softplus,
        )
        .unwrap();
        assert!(e.predict(&[0.0], &[0.0], CombineMode::PaperExact).is_err());
        assert!(
            e.predict(&[0.0, 0.0], &[0.0, 1.0], CombineMode::PaperExact)
                .is_err()
        );
        assert!(
            e.predict(&[0.0, 0.0], &[0.0], CombineMode::Mixture { k: 0.0 })
                .is_err()
        );
        assert!(
            GaussianEnsemble::try_new(
                Vec::new(),
                ModelMetadata::new(NetworkKind::Gaussian, ControllerConfig::GRIDWORLD)
            )
            .is_err()
        );
    }
}
