//! The paper's quantile controller: one network predicting `[q_lo | mean | q_hi]`.

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::config::{ControllerConfig, ModelMetadata, NetworkKind};
use crate::error::{Error, Result};
use crate::io::{
    LoadedMlp, infer_config, is_pytorch_checkpoint, load_mlp, load_mlp_bytes,
    load_mlp_pytorch_bytes, save_mlp,
};
use crate::network::{ForwardScratch, Mlp, Model};
use crate::output::QuantileOutput;

/// The quantile controller `f(state, input) -> (q_lo, mean, q_hi)`, each `A` wide.
///
/// Input is `state (S) ++ input (L)`, cast to `f32`; the trunk is described in
/// [`ControllerConfig`]; the output is split `[q_lo | mean | q_hi]`. The single-row forward
/// ([`Self::forward_into`]) reproduces PyTorch float32 CPU inference to about one ulp: each
/// dot product is accumulated in `f64` and each layer and activation output rounded to `f32`.
#[derive(Debug, Clone, PartialEq)]
pub struct QuantileController {
    mlp: Mlp,
    metadata: ModelMetadata,
}

/// Scratch for [`QuantileController::forward_into`]: the trunk's buffers plus the raw output
/// (and, for [`crate::Predictor::predict_into`], the `f32` prediction).
#[derive(Debug, Clone, Default)]
pub struct ControllerScratch {
    trunk: ForwardScratch,
    raw: Vec<f32>,
    /// The `f32` output of the [`crate::Predictor`] implementation.
    pub(crate) out: QuantileOutput<f32>,
}

impl QuantileController {
    /// Wraps a trunk, checking that its shapes are those of `metadata`'s dimensions and that
    /// `metadata.kind` is [`NetworkKind::Quantile`].
    pub fn try_new(mlp: Mlp, metadata: ModelMetadata) -> Result<Self> {
        metadata.config.validate()?;
        if metadata.kind != NetworkKind::Quantile {
            return Err(Error::IncompatibleMember {
                index: 0,
                reason: "metadata kind is not quantile",
            });
        }
        let shapes = metadata.config.layer_shapes(NetworkKind::Quantile);
        for (l, &(o, i)) in mlp.layers().iter().zip(&shapes) {
            if l.out_dim() != o || l.in_dim() != i {
                return Err(Error::DimensionMismatch {
                    what: "layer shape vs config",
                    expected: o * i,
                    got: l.out_dim() * l.in_dim(),
                });
            }
        }
        Ok(Self { mlp, metadata })
    }

    /// A randomly initialised controller (PyTorch default init) seeded by `seed`.
    pub fn init(config: ControllerConfig, seed: u64) -> Result<Self> {
        config.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mlp = Mlp::init(&config, NetworkKind::Quantile, &mut rng);
        let mut metadata = ModelMetadata::new(NetworkKind::Quantile, config);
        metadata.seed = Some(seed);
        Ok(Self { mlp, metadata })
    }

    /// Loads a controller. Our files carry their dimensions in the metadata; the authors'
    /// files are inferred from shapes (`L` = bottleneck / 3, `S` = in - `L`, `A` = out / 3).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        Self::from_loaded(load_mlp(path)?, path)
    }

    /// [`Self::load`] of a file's bytes, already read (read once, e.g. to hash
    /// and parse the same bytes); `name` names the file in errors, and its
    /// extension (`.pt`, `.pth`: a PyTorch checkpoint; otherwise safetensors)
    /// says how to read them.
    pub fn from_bytes(bytes: &[u8], name: impl AsRef<Path>) -> Result<Self> {
        let name = name.as_ref();
        let loaded = if is_pytorch_checkpoint(name) {
            load_mlp_pytorch_bytes(bytes, name)?
        } else {
            load_mlp_bytes(bytes, name)?
        };
        Self::from_loaded(loaded, name)
    }

    fn from_loaded(loaded: LoadedMlp, path: &Path) -> Result<Self> {
        let metadata = match loaded.metadata {
            Some(m) if m.kind != NetworkKind::Quantile => {
                return Err(Error::KindMismatch {
                    path: path.to_path_buf(),
                    expected: "quantile",
                    got: m.kind.name(),
                });
            }
            Some(m) => m,
            None => {
                let config = infer_config(path, &loaded.mlp, NetworkKind::Quantile)?;
                let mut m = ModelMetadata::new(NetworkKind::Quantile, config);
                m.extra = loaded.raw_metadata;
                m
            }
        };
        Ok(Self {
            mlp: loaded.mlp,
            metadata,
        })
    }

    /// Saves weights and metadata atomically (see [`crate::io::save_mlp`]).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        save_mlp(path.as_ref(), &self.mlp, &self.metadata)
    }

    /// The dimensions.
    pub fn config(&self) -> &ControllerConfig {
        &self.metadata.config
    }
    /// The metadata saved with the weights.
    pub fn metadata(&self) -> &ModelMetadata {
        &self.metadata
    }
    /// Mutable metadata (e.g. to record training information before saving).
    pub fn metadata_mut(&mut self) -> &mut ModelMetadata {
        &mut self.metadata
    }
    /// The trunk.
    pub fn mlp(&self) -> &Mlp {
        &self.mlp
    }

    fn check_lengths(&self, state: usize, input: usize) -> Result<()> {
        let c = self.config();
        if state != c.state_dim {
            return Err(Error::DimensionMismatch {
                what: "state",
                expected: c.state_dim,
                got: state,
            });
        }
        if input != c.input_dim {
            return Err(Error::DimensionMismatch {
                what: "input",
                expected: c.input_dim,
                got: input,
            });
        }
        Ok(())
    }

    fn run(
        &self,
        fill: impl FnOnce(&mut [f32]),
        scratch: &mut ControllerScratch,
        out: &mut QuantileOutput<f32>,
    ) -> Result<()> {
        let o = self.mlp.out_dim();
        if scratch.raw.len() != o {
            scratch.raw.resize(o, 0.0);
        }
        self.mlp
            .forward_filled(fill, &mut scratch.trunk, &mut scratch.raw)?;
        out.fill_from(&scratch.raw, self.config().action_dim);
        Ok(())
    }

    /// Forward pass of one `(state, input)` pair given in `f64` (cast to `f32` first, as
    /// `torch.FloatTensor` does). Allocation-free once `scratch` and `out` have been used.
    pub fn forward_into(
        &self,
        state: &[f64],
        input: &[f64],
        scratch: &mut ControllerScratch,
        out: &mut QuantileOutput<f32>,
    ) -> Result<()> {
        self.check_lengths(state.len(), input.len())?;
        let s = state.len();
        self.run(
            |buf| {
                for (b, v) in buf.iter_mut().zip(state.iter().chain(input)) {
                    *b = *v as f32;
                }
                debug_assert_eq!(buf.len(), s + input.len());
            },
            scratch,
            out,
        )
    }

    /// As [`Self::forward_into`] with `f32` inputs.
    pub fn forward_into_f32(
        &self,
        state: &[f32],
        input: &[f32],
        scratch: &mut ControllerScratch,
        out: &mut QuantileOutput<f32>,
    ) -> Result<()> {
        self.check_lengths(state.len(), input.len())?;
        self.run(
            |buf| {
                let (a, b) = buf.split_at_mut(state.len());
                a.copy_from_slice(state);
                b.copy_from_slice(input);
            },
            scratch,
            out,
        )
    }

    /// Convenience forward pass that allocates its result.
    pub fn predict(&self, state: &[f64], input: &[f64]) -> Result<QuantileOutput<f32>> {
        let mut out = QuantileOutput::new(self.config().action_dim);
        self.forward_into(state, input, &mut ControllerScratch::default(), &mut out)?;
        Ok(out)
    }

    /// Forward pass of many rows: `states` is `rows * S` values, `inputs` `rows * L`
    /// (row-major). Each row gives exactly what [`Self::forward_into`] gives.
    pub fn forward_batch(&self, states: &[f64], inputs: &[f64]) -> Result<QuantileOutput<f32>> {
        let c = *self.config();
        if !states.len().is_multiple_of(c.state_dim) {
            return Err(Error::RaggedRows {
                what: "states",
                len: states.len(),
                width: c.state_dim,
            });
        }
        let rows = states.len() / c.state_dim;
        if inputs.len() != rows * c.input_dim {
            return Err(Error::DimensionMismatch {
                what: "inputs (rows * input_dim)",
                expected: rows * c.input_dim,
                got: inputs.len(),
            });
        }
        let a = c.action_dim;
        let mut batch = QuantileOutput::new(rows * a);
        let mut scratch = ControllerScratch::default();
        let mut p = QuantileOutput::new(a);
        for (r, (s, u)) in states
            .chunks_exact(c.state_dim)
            .zip(inputs.chunks_exact(c.input_dim))
            .enumerate()
        {
            self.forward_into(s, u, &mut scratch, &mut p)?;
            batch.lower[r * a..(r + 1) * a].copy_from_slice(&p.lower);
            batch.mean[r * a..(r + 1) * a].copy_from_slice(&p.mean);
            batch.upper[r * a..(r + 1) * a].copy_from_slice(&p.upper);
        }
        Ok(batch)
    }

    /// Reference forward pass entirely in `f64` (for testing numerics): `[q_lo | mean | q_hi]`.
    pub fn forward_f64(&self, state: &[f64], input: &[f64]) -> Result<Vec<f64>> {
        self.check_lengths(state.len(), input.len())?;
        let x: Vec<f64> = state
            .iter()
            .chain(input)
            .map(|&v| f64::from(v as f32))
            .collect();
        self.mlp.forward_f64(&x)
    }
}

impl Model for QuantileController {
    fn in_dim(&self) -> usize {
        self.mlp.in_dim()
    }
    fn out_dim(&self) -> usize {
        self.mlp.out_dim()
    }
    fn forward(&self, x: &[f32], scratch: &mut ForwardScratch, out: &mut [f32]) -> Result<()> {
        self.mlp.forward_into(x, scratch, out)
    }
}

/// The authors' data for a unit test (the one rule of `teleop-testkit`).
#[cfg(test)]
pub(crate) fn paper_data_dir() -> Option<std::path::PathBuf> {
    teleop_testkit::paper_data("a test of the authors' controllers")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_state(k: usize) -> ([f64; 7], [f64; 2]) {
        let s = std::array::from_fn(|i| ((k * 7 + i) as f64 * 0.731).sin() * 1.5);
        let u = std::array::from_fn(|i| ((k * 2 + i) as f64 * 1.37).cos() * 0.3);
        (s, u)
    }

    #[test]
    fn loads_published_7dof_controller_and_runs_finite() {
        let Some(dir) = paper_data_dir() else { return };
        let p = dir.join("models/7dof_goal_latent_prefs_acqr/epoch_final.safetensors");
        let c = QuantileController::load(&p).unwrap();
        assert_eq!(*c.config(), ControllerConfig::PAPER_7DOF);
        let mut scratch = ControllerScratch::default();
        let mut out = QuantileOutput::new(7);
        for k in 0..200 {
            let (s, u) = sample_state(k);
            c.forward_into(&s, &u, &mut scratch, &mut out).unwrap();
            assert!(
                out.mean()
                    .iter()
                    .chain(out.lower())
                    .chain(out.upper())
                    .all(|v| v.is_finite())
            );
            let r = c.forward_f64(&s, &u).unwrap();
            let got: Vec<f32> = [out.lower(), out.mean(), out.upper()].concat();
            for (a, b) in got.iter().zip(&r) {
                assert!((f64::from(*a) - b).abs() < 1e-5, "f32 {a} vs f64 {b}");
            }
        }
    }

    #[test]
    fn loads_every_published_controller() {
        let Some(dir) = paper_data_dir() else { return };
        for (name, cfg) in [
            ("7dof_goal_latent_prefs_acqr", ControllerConfig::PAPER_7DOF),
            ("7dof_cup_controlprec_qr", ControllerConfig::PAPER_7DOF),
            ("2d_nav_latent_prefs_acqr", ControllerConfig::GRIDWORLD),
            ("2d_nav_controlprec_qr", ControllerConfig::GRIDWORLD),
        ] {
            let c = QuantileController::load(
                dir.join("models")
                    .join(name)
                    .join("epoch_final.safetensors"),
            )
            .unwrap();
            assert_eq!(*c.config(), cfg, "{name}");
            assert!(c.metadata().extra.contains_key("source"));
        }
    }

    #[test]
    fn published_controller_round_trips_bit_identically() {
        let Some(dir) = paper_data_dir() else { return };
        let c = QuantileController::load(
            dir.join("models/7dof_goal_latent_prefs_acqr/epoch_final.safetensors"),
        )
        .unwrap();
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("copy.safetensors");
        c.save(&p).unwrap();
        let back = QuantileController::load(&p).unwrap();
        for (a, b) in c.mlp().layers().iter().zip(back.mlp().layers()) {
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(a.weight()), bits(b.weight()));
            assert_eq!(bits(a.bias()), bits(b.bias()));
        }
        assert_eq!(back.metadata().kind, NetworkKind::Quantile);
        assert_eq!(*back.config(), *c.config());
        // Saving the reloaded copy again changes nothing (metadata included).
        let p2 = tmp.path().join("copy2.safetensors");
        back.save(&p2).unwrap();
        let again = QuantileController::load(&p2).unwrap();
        assert!(again == back, "second round trip differs");
    }

    #[test]
    fn ensemble_file_is_not_a_quantile_controller() {
        let Some(dir) = paper_data_dir() else { return };
        let p =
            dir.join("models/7dof_goal_latent_prefs_ensemble/remapping_0_epoch_final.safetensors");
        assert!(matches!(
            QuantileController::load(&p),
            Err(Error::ShapeMismatch { .. })
        ));
    }

    #[test]
    fn wrong_slice_lengths_are_errors_not_panics() {
        let c = QuantileController::init(ControllerConfig::PAPER_7DOF, 1).unwrap();
        let mut s = ControllerScratch::default();
        let mut out = QuantileOutput::new(7);
        assert!(matches!(
            c.forward_into(&[0.0; 6], &[0.0; 2], &mut s, &mut out),
            Err(Error::DimensionMismatch {
                what: "state",
                expected: 7,
                got: 6
            })
        ));
        assert!(matches!(
            c.forward_into(&[0.0; 7], &[0.0; 3], &mut s, &mut out),
            Err(Error::DimensionMismatch {
                what: "input",
                expected: 2,
                got: 3
            })
        ));
        assert!(c.forward_batch(&[0.0; 13], &[0.0; 4]).is_err());
        assert!(c.forward_batch(&[0.0; 14], &[0.0; 3]).is_err());
    }

    #[test]
    fn batch_forward_equals_single_forward_and_f32_path() {
        let c = QuantileController::init(ControllerConfig::PAPER_7DOF, 5).unwrap();
        let (mut states, mut inputs) = (Vec::new(), Vec::new());
        for k in 0..20 {
            let (s, u) = sample_state(k);
            states.extend(s);
            inputs.extend(u);
        }
        let b = c.forward_batch(&states, &inputs).unwrap();
        assert_eq!(b.mean.len() / 7, 20);
        let mut scratch = ControllerScratch::default();
        let mut p = QuantileOutput::new(7);
        let mut p32 = QuantileOutput::new(7);
        for k in 0..20 {
            let (s, u) = sample_state(k);
            c.forward_into(&s, &u, &mut scratch, &mut p).unwrap();
            let s32: Vec<f32> = s.iter().map(|&v| v as f32).collect();
            let u32: Vec<f32> = u.iter().map(|&v| v as f32).collect();
            c.forward_into_f32(&s32, &u32, &mut scratch, &mut p32)
                .unwrap();
            assert_eq!(p, p32);
            let (lo, m, hi) = b.row(k, 7).unwrap();
            assert_eq!((lo, m, hi), (p.lower(), p.mean(), p.upper()));
            // Model trait path gives the same raw output.
            let x: Vec<f32> = s32.iter().chain(&u32).copied().collect();
            let raw = c.forward_rows(&x).unwrap();
            assert_eq!(&raw[7..14], p.mean());
        }
        assert!(b.row(20, 7).is_none());
    }
}
