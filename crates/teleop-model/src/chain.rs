//! Your own MLP: any chain of linear layers, each followed by an activation,
//! read from safetensors (or a PyTorch checkpoint) with a small JSON sidecar
//! that says how the tensors chain, and run by the same exact forward pass
//! as the paper's network.
//!
//! The sidecar is the weight file's name with `.json` (`net.safetensors` ->
//! `net.json`):
//!
//! ```json
//! {"state_dim": 7, "input_dim": 2,
//!  "layers": ["body.0", "body.2", "head"],
//!  "activations": ["relu", "relu", "identity"],
//!  "output": "quantile"}
//! ```
//!
//! Layer `k` is the tensors `<layers[k]>.weight` (`out x in`) and
//! `<layers[k]>.bias`; the input is the state then the input; `output` is
//! `quantile` (`3A` values: `[lower | mean | upper]`, the paper's layout) or
//! `point` (`A` values: a point predictor, calibrated with the additive score
//! around a zero-width interval).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::io::TensorFile;
use crate::network::{Activation, ForwardScratch, Linear, forward_chain};
use crate::predictor::{PredictorDims, PredictorKind};

/// How a network's output is laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OutputLayout {
    /// `3A` values: lower quantile, mean, upper quantile.
    Quantile,
    /// `A` values: the action alone.
    Point,
}

impl OutputLayout {
    /// Its name in a sidecar, in ONNX metadata and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            OutputLayout::Quantile => "quantile",
            OutputLayout::Point => "point",
        }
    }
}

/// The sidecar of a chain MLP's weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sidecar {
    /// State width `S`.
    pub state_dim: usize,
    /// Input width `L`.
    pub input_dim: usize,
    /// Tensor name prefixes of the layers, input first.
    pub layers: Vec<String>,
    /// The activation after each layer.
    pub activations: Vec<Activation>,
    /// The output layout.
    pub output: OutputLayout,
}

impl Sidecar {
    /// Where the sidecar of `weights` lives: the same name with `.json`.
    pub fn path_for(weights: &Path) -> PathBuf {
        weights.with_extension("json")
    }

    /// Reads and parses the sidecar at `path`.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses a sidecar's text; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        serde_json::from_str(text).map_err(|e| Error::Sidecar {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })
    }
}

/// A chain MLP with its widths and output layout: a [`crate::Predictor`].
#[derive(Debug, Clone, PartialEq)]
pub struct ChainController {
    layers: Vec<Linear>,
    activations: Vec<Activation>,
    dims: PredictorDims,
    layout: OutputLayout,
}

/// Reusable buffers of a [`ChainController`].
#[derive(Debug, Default)]
pub struct ChainScratch {
    forward: ForwardScratch,
    out: Vec<f32>,
}

impl ChainController {
    /// A chain of `layers` and `activations` whose input is `S + L` wide and
    /// whose output has the width `layout` needs; every mismatch is an error
    /// naming `path` and the layer.
    pub fn try_new(
        path: &Path,
        layers: Vec<Linear>,
        activations: Vec<Activation>,
        state_dim: usize,
        input_dim: usize,
        layout: OutputLayout,
    ) -> Result<Self> {
        let bad = |reason: String| Error::Sidecar {
            path: path.to_path_buf(),
            reason,
        };
        if layers.is_empty() || layers.len() != activations.len() {
            return Err(bad(format!(
                "{} layers and {} activations: one activation per layer, at least one layer",
                layers.len(),
                activations.len()
            )));
        }
        if layers[0].in_dim() != state_dim + input_dim {
            return Err(bad(format!(
                "the first layer takes {} inputs, state_dim + input_dim is {}",
                layers[0].in_dim(),
                state_dim + input_dim
            )));
        }
        for (k, w) in layers.windows(2).enumerate() {
            if w[1].in_dim() != w[0].out_dim() {
                return Err(bad(format!(
                    "layer {} takes {} inputs, layer {k} gives {}",
                    k + 1,
                    w[1].in_dim(),
                    w[0].out_dim()
                )));
            }
        }
        let out = layers[layers.len() - 1].out_dim();
        let action = match layout {
            OutputLayout::Quantile if out.is_multiple_of(3) => out / 3,
            OutputLayout::Point => out,
            OutputLayout::Quantile => {
                return Err(bad(format!(
                    "a quantile output is 3A wide ([lower | mean | upper]); the last layer gives {out}"
                )));
            }
        };
        Ok(Self {
            layers,
            activations,
            dims: PredictorDims {
                state: state_dim,
                input: input_dim,
                action,
            },
            layout,
        })
    }

    /// Loads the weights at `path` (safetensors, or `.pt`/`.pth`) chained as
    /// its sidecar (`path` with `.json`) says.
    pub fn load(path: &Path) -> Result<Self> {
        let sidecar = Sidecar::read(&Sidecar::path_for(path))?;
        Self::load_with(path, &sidecar)
    }

    /// Loads the weights at `path` chained as `sidecar` says.
    pub fn load_with(path: &Path, sidecar: &Sidecar) -> Result<Self> {
        Self::from_tensors(&TensorFile::open(path)?, path, sidecar)
    }

    /// [`Self::load_with`] of a weight file's bytes, already read; `path`
    /// names it in errors and its extension says the format.
    pub fn from_bytes(bytes: &[u8], path: &Path, sidecar: &Sidecar) -> Result<Self> {
        Self::from_tensors(&TensorFile::from_bytes(bytes, path)?, path, sidecar)
    }

    fn from_tensors(file: &TensorFile, path: &Path, sidecar: &Sidecar) -> Result<Self> {
        let mut layers = Vec::with_capacity(sidecar.layers.len());
        for name in &sidecar.layers {
            let (wkey, bkey) = (format!("{name}.weight"), format!("{name}.bias"));
            let (wshape, weight) = file.read_f32(&wkey)?;
            let [out, inp] = wshape[..] else {
                return Err(Error::ShapeMismatch {
                    path: path.to_path_buf(),
                    key: wkey,
                    expected: vec![0, 0],
                    got: wshape,
                });
            };
            let (bshape, bias) = file.read_f32(&bkey)?;
            if bshape != [out] {
                return Err(Error::ShapeMismatch {
                    path: path.to_path_buf(),
                    key: bkey,
                    expected: vec![out],
                    got: bshape,
                });
            }
            layers.push(Linear::try_new(out, inp, weight, bias)?);
        }
        Self::try_new(
            path,
            layers,
            sidecar.activations.clone(),
            sidecar.state_dim,
            sidecar.input_dim,
            sidecar.output,
        )
    }

    /// Saves the weights at `path` (safetensors, layers named `layer{k}`)
    /// and its sidecar beside it, each written atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut tensors = Vec::with_capacity(2 * self.layers.len());
        for (k, l) in self.layers.iter().enumerate() {
            tensors.push((
                format!("layer{k}.weight"),
                vec![l.out_dim(), l.in_dim()],
                l.weight(),
            ));
            tensors.push((format!("layer{k}.bias"), vec![l.out_dim()], l.bias()));
        }
        crate::io::write_atomic(
            path,
            &crate::io::safetensors_bytes(tensors, &Default::default()),
        )?;
        let sidecar = Sidecar {
            state_dim: self.dims.state,
            input_dim: self.dims.input,
            layers: (0..self.layers.len())
                .map(|k| format!("layer{k}"))
                .collect(),
            activations: self.activations.clone(),
            output: self.layout,
        };
        let text = serde_json::to_string_pretty(&sidecar).map_err(|e| Error::Sidecar {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        crate::io::write_atomic(&Sidecar::path_for(path), format!("{text}\n").as_bytes())
    }

    /// The widths.
    pub fn dims(&self) -> PredictorDims {
        self.dims
    }

    /// The output layout.
    pub fn layout(&self) -> OutputLayout {
        self.layout
    }

    /// What kind of predictor this is: quantile or point.
    pub fn kind(&self) -> PredictorKind {
        match self.layout {
            OutputLayout::Quantile => PredictorKind::Quantile,
            OutputLayout::Point => PredictorKind::Point,
        }
    }

    /// The layers and their activations.
    pub fn layers(&self) -> (&[Linear], &[Activation]) {
        (&self.layers, &self.activations)
    }

    /// The `f32` forward pass of `state ++ input` into the scratch; returns the raw output.
    pub fn forward<'s>(
        &self,
        state: &[f64],
        input: &[f64],
        scratch: &'s mut ChainScratch,
    ) -> Result<&'s [f32]> {
        let out_dim = self.layers[self.layers.len() - 1].out_dim();
        scratch.out.resize(out_dim, 0.0);
        let (s, l) = (self.dims.state, self.dims.input);
        if state.len() != s || input.len() != l {
            return Err(Error::DimensionMismatch {
                what: "state + input",
                expected: s + l,
                got: state.len() + input.len(),
            });
        }
        forward_chain(
            &self.layers,
            &self.activations,
            |buf| {
                for (b, v) in buf.iter_mut().zip(state.iter().chain(input)) {
                    *b = *v as f32;
                }
            },
            &mut scratch.forward,
            &mut scratch.out,
        )?;
        Ok(&scratch.out)
    }
}

impl crate::predictor::Predictor for ChainController {
    type Scratch = ChainScratch;

    fn dims(&self) -> PredictorDims {
        self.dims
    }

    fn kind(&self) -> PredictorKind {
        ChainController::kind(self)
    }

    /// The network's float32 outputs, widened to `f64`; a point predictor's
    /// interval is the point itself.
    fn predict_into(
        &self,
        state: &[f64],
        input: &[f64],
        scratch: &mut ChainScratch,
        out: &mut crate::output::QuantileOutput,
    ) -> Result<()> {
        crate::predictor::check_f32_range("state", state)?;
        crate::predictor::check_f32_range("input", input)?;
        let a = self.dims.action;
        let raw = self.forward(state, input, scratch)?;
        out.resize(a);
        let widen = |dst: &mut Vec<f64>, src: &[f32]| {
            for (d, v) in dst.iter_mut().zip(src) {
                *d = f64::from(*v);
            }
        };
        match self.layout {
            OutputLayout::Quantile => {
                widen(&mut out.lower, &raw[..a]);
                widen(&mut out.mean, &raw[a..2 * a]);
                widen(&mut out.upper, &raw[2 * a..]);
            }
            OutputLayout::Point => {
                widen(&mut out.lower, raw);
                widen(&mut out.mean, raw);
                widen(&mut out.upper, raw);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::forward_chain_f64;
    use crate::output::QuantileOutput;
    use crate::predictor::Predictor;

    fn layer(out: usize, inp: usize, seed: u32) -> Linear {
        let w = (0..out * inp)
            .map(|k| (((k as u32).wrapping_mul(2654435761) ^ seed) % 1000) as f32 / 1000.0 - 0.5)
            .collect();
        let b = (0..out).map(|k| k as f32 * 0.01 - 0.02).collect();
        Linear::try_new(out, inp, w, b).unwrap()
    }

    #[test]
    fn a_relu_chain_predicts_as_its_f64_reference_rounded() {
        let layers = vec![layer(16, 9, 1), layer(16, 16, 2), layer(21, 16, 3)];
        let acts = vec![Activation::Relu, Activation::Sigmoid, Activation::Identity];
        let net = ChainController::try_new(
            Path::new("net.safetensors"),
            layers.clone(),
            acts.clone(),
            7,
            2,
            OutputLayout::Quantile,
        )
        .unwrap();
        assert_eq!(net.dims().action, 7);
        let (s, u) = ([0.1, -0.2, 0.3, 0.0, 0.5, -0.6, 0.7], [0.25, -0.5]);
        let mut out = QuantileOutput::default();
        net.predict_into(&s, &u, &mut ChainScratch::default(), &mut out)
            .unwrap();
        let x: Vec<f64> = s.iter().chain(&u).map(|v| f64::from(*v as f32)).collect();
        let reference = forward_chain_f64(&layers, &acts, &x);
        for (k, r) in reference.iter().enumerate() {
            let ours = [&out.lower, &out.mean, &out.upper][k / 7][k % 7];
            assert!(
                (ours - r).abs() <= 1e-6 * (1.0 + r.abs()),
                "{k}: {ours} vs {r}"
            );
        }
    }

    #[test]
    fn saved_chains_load_back_bit_for_bit_and_bad_sidecars_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let net = ChainController::try_new(
            Path::new("x"),
            vec![layer(16, 9, 1), layer(21, 16, 3)],
            vec![Activation::Relu, Activation::Identity],
            7,
            2,
            OutputLayout::Quantile,
        )
        .unwrap();
        let path = dir.path().join("net.safetensors");
        net.save(&path).unwrap();
        assert_eq!(ChainController::load(&path).unwrap(), net);
        let side = Sidecar::path_for(&path);
        let good = std::fs::read_to_string(&side).unwrap();
        for (text, why) in [
            (
                good.replace("layer1", "head"),
                "missing tensor `head.weight`",
            ),
            (
                good.replace("\"relu\"", "\"swish\""),
                "unknown variant `swish`",
            ),
            (
                good.replace("\"state_dim\": 7", "\"state_dim\": 6"),
                "first layer takes 9 inputs",
            ),
            (good.replace("\"output\"", "\"outputs\""), "unknown field"),
            ("{".to_string(), "EOF"),
        ] {
            std::fs::write(&side, text).unwrap();
            let err = ChainController::load(&path).unwrap_err().to_string();
            assert!(err.contains(why), "{why}: {err}");
        }
        std::fs::remove_file(&side).unwrap();
        assert!(matches!(
            ChainController::load(&path),
            Err(Error::Io { .. })
        ));
    }

    #[test]
    fn a_point_predictor_has_a_zero_width_interval() {
        let net = ChainController::try_new(
            Path::new("p.safetensors"),
            vec![layer(4, 3, 5)],
            vec![Activation::Identity],
            2,
            1,
            OutputLayout::Point,
        )
        .unwrap();
        assert_eq!(net.kind(), PredictorKind::Point);
        let mut out = QuantileOutput::default();
        net.predict_into(&[0.3, 0.4], &[1.0], &mut ChainScratch::default(), &mut out)
            .unwrap();
        assert_eq!(out.lower, out.mean);
        assert_eq!(out.upper, out.mean);
        assert_eq!(out.mean.len(), 4);
    }

    #[test]
    fn a_chain_that_does_not_fit_is_an_error_naming_the_layer() {
        let p = Path::new("bad.safetensors");
        let relu = |n| vec![Activation::Relu; n];
        let cases = [
            (
                vec![layer(8, 9, 1), layer(21, 7, 2)],
                relu(2),
                "layer 1 takes 7 inputs, layer 0 gives 8",
            ),
            (
                vec![layer(8, 5, 1), layer(21, 8, 2)],
                relu(2),
                "first layer takes 5 inputs",
            ),
            (vec![layer(8, 9, 1), layer(20, 8, 2)], relu(2), "3A wide"),
            (vec![layer(8, 9, 1)], relu(2), "1 layers and 2 activations"),
        ];
        for (layers, acts, why) in cases {
            let err = ChainController::try_new(p, layers, acts, 7, 2, OutputLayout::Quantile)
                .unwrap_err()
                .to_string();
            assert!(
                err.contains(why) && err.contains("bad.safetensors"),
                "{err}"
            );
        }
    }
}
