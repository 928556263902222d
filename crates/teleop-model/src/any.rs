//! The one predictor type: [`AnyPredictor`], and the [`Engine`] derived from it.
//!
//! A controller file is chosen by what the file is:
//! - `.onnx`: an ONNX graph (cargo feature `onnx`; a plain chain loads into
//!   our own network, anything else runs with tract);
//! - safetensors, `.pt` or `.pth` with a sidecar `<weights>.json` beside it:
//!   your own chain MLP ([`ChainController`]);
//! - safetensors, `.pt` or `.pth` alone: the paper's network
//!   ([`QuantileController`]);
//! - several files: the members of a Gaussian ensemble ([`GaussianEnsemble`]).
//!
//! A session whose client computes its own predictions has a
//! [`ClientPredictor`]. Every tool (replay, the server, the ROS 2 bridge, the
//! Python package) holds its predictor as an [`AnyPredictor`], so they take
//! the same files and say the same [`Engine`]. Adding an engine is its own
//! file, a variant here and its line in `lib.rs`.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::chain::{ChainController, ChainScratch, OutputLayout, Sidecar};
use crate::controller::{ControllerScratch, QuantileController};
use crate::ensemble::{EnsembleScratch, GaussianEnsemble};
use crate::error::Result;
use crate::load_options::LoadOptions;
use crate::network::Mlp;
use crate::output::QuantileOutput;
use crate::predictor::{ClientPredictor, Predictor, PredictorDims, PredictorKind};

/// The file extensions a controller is read from (`onnx` only in a build
/// with the `onnx` feature).
#[cfg(feature = "onnx")]
pub const CONTROLLER_EXTENSIONS: &[&str] = &["safetensors", "pt", "pth", "onnx"];
/// [`CONTROLLER_EXTENSIONS`] in words, for errors.
#[cfg(feature = "onnx")]
pub const CONTROLLER_EXTENSIONS_TEXT: &str = "safetensors, pt, pth or onnx";
/// The file extensions a controller is read from (`onnx` only in a build
/// with the `onnx` feature).
#[cfg(not(feature = "onnx"))]
pub const CONTROLLER_EXTENSIONS: &[&str] = &["safetensors", "pt", "pth"];
/// [`CONTROLLER_EXTENSIONS`] in words, for errors.
#[cfg(not(feature = "onnx"))]
pub const CONTROLLER_EXTENSIONS_TEXT: &str = "safetensors, pt or pth";

/// What computes a predictor's outputs (the replay JSON's
/// `predictor.engine`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Engine {
    /// The paper's six-layer network (safetensors or a PyTorch checkpoint).
    PaperNetwork,
    /// A chain MLP described by its sidecar.
    Chain,
    /// An ONNX graph loaded into our own chain network (the fast path).
    OnnxFastPath,
    /// An ONNX graph run by tract.
    OnnxTract,
    /// The Gaussian ensemble baseline.
    Ensemble,
    /// Predictions computed by the client and sent with each decision.
    Client,
}

impl Engine {
    /// The name in JSON and reports.
    pub fn name(self) -> &'static str {
        match self {
            Engine::PaperNetwork => "paper-network",
            Engine::Chain => "chain",
            Engine::OnnxFastPath => "onnx-fast-path",
            Engine::OnnxTract => "onnx-tract",
            Engine::Ensemble => "ensemble",
            Engine::Client => "client",
        }
    }
}

/// What a predictor is, for reports: its engine, kind and widths.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PredictorInfo {
    /// What computes the outputs.
    pub engine: Engine,
    /// Quantile, point, ensemble or client.
    pub kind: PredictorKind,
    /// State width `S`.
    pub state_dim: usize,
    /// Input width `L`.
    pub input_dim: usize,
    /// Action width `A`.
    pub action_dim: usize,
}

impl PredictorInfo {
    /// The info of `p`, computed by `engine`.
    pub fn of<P: Predictor + ?Sized>(p: &P, engine: Engine) -> Self {
        let d = p.dims();
        Self {
            engine,
            kind: p.kind(),
            state_dim: d.state,
            input_dim: d.input,
            action_dim: d.action,
        }
    }
}

/// Any predictor: the paper's network, a chain MLP, an ONNX graph, a
/// Gaussian ensemble, or the client's own predictions. A [`Predictor`].
///
/// ```
/// use teleop_model::{AnyPredictor, ControllerConfig, Engine, Predictor, QuantileController};
///
/// let dir = tempfile::tempdir()?;
/// let path = dir.path().join("net.safetensors");
/// QuantileController::init(ControllerConfig::GRIDWORLD, 1)?.save(&path)?;
/// let net = AnyPredictor::load(&path)?;
/// assert_eq!(net.engine(), Engine::PaperNetwork);
/// assert_eq!(net.dims().action, 2);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone)]
pub enum AnyPredictor {
    /// The paper's network.
    Paper(QuantileController),
    /// A chain MLP with its sidecar.
    Chain(ChainController),
    /// An ONNX graph.
    #[cfg(feature = "onnx")]
    Onnx(crate::onnx::OnnxController),
    /// The Gaussian ensemble baseline.
    Ensemble(GaussianEnsemble),
    /// Predictions computed by the client and sent with each decision.
    Client(ClientPredictor),
}

/// Reusable buffers of an [`AnyPredictor`] (one per caller).
#[derive(Debug, Default)]
pub struct AnyScratch {
    paper: ControllerScratch,
    chain: ChainScratch,
    #[cfg(feature = "onnx")]
    onnx: crate::onnx::OnnxScratch,
    ensemble: EnsembleScratch,
}

impl AnyScratch {
    /// The ensemble's last combined prediction (its half-widths and the
    /// paper's size beside the bounds), after an ensemble predicted.
    pub fn ensemble(&self) -> &EnsembleScratch {
        &self.ensemble
    }
}

/// Whether `path` names an ONNX file.
pub fn is_onnx(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("onnx"))
}

#[cfg(not(feature = "onnx"))]
fn no_onnx(path: &Path) -> crate::error::Error {
    crate::error::Error::Onnx {
        path: path.to_path_buf(),
        reason: "this build reads no ONNX: build with `--features onnx`".into(),
    }
}

impl AnyPredictor {
    /// Loads the controller at `path`: ONNX by its extension, a chain MLP
    /// when its sidecar (`path` with `.json`) sits beside it, the paper's
    /// network otherwise.
    pub fn load(path: &Path) -> Result<Self> {
        Self::load_with(path, &LoadOptions::default())
    }

    /// [`Self::load`], with what an ONNX file does not say from `options`.
    pub fn load_with(path: &Path, options: &LoadOptions) -> Result<Self> {
        if is_onnx(path) {
            #[cfg(feature = "onnx")]
            return crate::onnx::OnnxController::load_with(path, options).map(AnyPredictor::Onnx);
            #[cfg(not(feature = "onnx"))]
            let _ = options;
            #[cfg(not(feature = "onnx"))]
            return Err(no_onnx(path));
        }
        if Sidecar::path_for(path).is_file() {
            return ChainController::load(path).map(AnyPredictor::Chain);
        }
        QuantileController::load(path).map(AnyPredictor::Paper)
    }

    /// The predictor of a replay's model files: one controller file
    /// ([`Self::load_with`]), or the members of an ensemble.
    pub fn load_files<P: AsRef<Path>>(files: &[P], options: &LoadOptions) -> Result<Self> {
        match files {
            [one] => Self::load_with(one.as_ref(), options),
            members => GaussianEnsemble::load_members(members).map(AnyPredictor::Ensemble),
        }
    }

    /// [`Self::load`] of bytes already read (to hash and parse the same
    /// bytes), with the sidecar's, if one was found; `path` names the file
    /// in errors and its extension says the format.
    pub fn from_bytes(bytes: &[u8], path: &Path, sidecar: Option<&Sidecar>) -> Result<Self> {
        if is_onnx(path) {
            #[cfg(feature = "onnx")]
            return crate::onnx::OnnxController::from_bytes(bytes, path, &LoadOptions::default())
                .map(AnyPredictor::Onnx);
            #[cfg(not(feature = "onnx"))]
            return Err(no_onnx(path));
        }
        match sidecar {
            Some(s) => ChainController::from_bytes(bytes, path, s).map(AnyPredictor::Chain),
            None => QuantileController::from_bytes(bytes, path).map(AnyPredictor::Paper),
        }
    }

    /// What computes the outputs.
    pub fn engine(&self) -> Engine {
        match self {
            AnyPredictor::Paper(_) => Engine::PaperNetwork,
            AnyPredictor::Chain(_) => Engine::Chain,
            #[cfg(feature = "onnx")]
            AnyPredictor::Onnx(o) if o.is_native() => Engine::OnnxFastPath,
            #[cfg(feature = "onnx")]
            AnyPredictor::Onnx(_) => Engine::OnnxTract,
            AnyPredictor::Ensemble(_) => Engine::Ensemble,
            AnyPredictor::Client(_) => Engine::Client,
        }
    }

    /// Engine, kind and widths.
    pub fn info(&self) -> PredictorInfo {
        PredictorInfo::of(self, self.engine())
    }

    /// The network as one chain [`Mlp`] and its output layout, for the fast
    /// batched pass ([`crate::forward_rows_fast`]): every engine but tract.
    pub fn batch_network(&self) -> Option<(Mlp, OutputLayout)> {
        match self {
            AnyPredictor::Paper(q) => Some((q.mlp().clone(), OutputLayout::Quantile)),
            AnyPredictor::Chain(c) => chain_network(c),
            #[cfg(feature = "onnx")]
            AnyPredictor::Onnx(o) => match o.engine() {
                crate::onnx::OnnxEngine::Native(c) => chain_network(c),
                crate::onnx::OnnxEngine::Tract(_) => None,
            },
            AnyPredictor::Ensemble(_) | AnyPredictor::Client(_) => None,
        }
    }

    /// The paper's network, when this is one.
    pub fn as_paper(&self) -> Option<&QuantileController> {
        match self {
            AnyPredictor::Paper(q) => Some(q),
            _ => None,
        }
    }

    /// Whether an ONNX controller's single output was read as `[lower | mean
    /// | upper]` only because its width is a multiple of 3
    /// (`OnnxController::output_guessed`, with the `onnx` feature).
    pub fn output_guessed(&self) -> bool {
        match self {
            #[cfg(feature = "onnx")]
            AnyPredictor::Onnx(o) => o.output_guessed(),
            _ => false,
        }
    }
}

fn chain_network(c: &ChainController) -> Option<(Mlp, OutputLayout)> {
    let (layers, acts) = c.layers();
    Mlp::chain(layers.to_vec(), acts.to_vec())
        .ok()
        .map(|m| (m, c.layout()))
}

impl From<QuantileController> for AnyPredictor {
    fn from(q: QuantileController) -> Self {
        AnyPredictor::Paper(q)
    }
}

impl From<ChainController> for AnyPredictor {
    fn from(c: ChainController) -> Self {
        AnyPredictor::Chain(c)
    }
}

impl From<GaussianEnsemble> for AnyPredictor {
    fn from(e: GaussianEnsemble) -> Self {
        AnyPredictor::Ensemble(e)
    }
}

impl From<ClientPredictor> for AnyPredictor {
    fn from(c: ClientPredictor) -> Self {
        AnyPredictor::Client(c)
    }
}

impl Predictor for AnyPredictor {
    type Scratch = AnyScratch;

    fn dims(&self) -> PredictorDims {
        match self {
            AnyPredictor::Paper(q) => q.dims(),
            AnyPredictor::Chain(c) => c.dims(),
            #[cfg(feature = "onnx")]
            AnyPredictor::Onnx(o) => o.dims(),
            AnyPredictor::Ensemble(e) => e.dims(),
            AnyPredictor::Client(c) => c.dims(),
        }
    }

    fn kind(&self) -> PredictorKind {
        match self {
            AnyPredictor::Paper(q) => q.kind(),
            AnyPredictor::Chain(c) => c.kind(),
            #[cfg(feature = "onnx")]
            AnyPredictor::Onnx(o) => o.kind(),
            AnyPredictor::Ensemble(e) => e.kind(),
            AnyPredictor::Client(c) => c.kind(),
        }
    }

    fn predict_into(
        &self,
        state: &[f64],
        input: &[f64],
        scratch: &mut AnyScratch,
        out: &mut QuantileOutput,
    ) -> Result<()> {
        match self {
            AnyPredictor::Paper(q) => q.predict_into(state, input, &mut scratch.paper, out),
            AnyPredictor::Chain(c) => c.predict_into(state, input, &mut scratch.chain, out),
            #[cfg(feature = "onnx")]
            AnyPredictor::Onnx(o) => o.predict_into(state, input, &mut scratch.onnx, out),
            AnyPredictor::Ensemble(e) => e.predict_into(state, input, &mut scratch.ensemble, out),
            AnyPredictor::Client(c) => c.predict_into(state, input, &mut (), out),
        }
    }

    fn quantile_controller(&self) -> Option<&QuantileController> {
        match self {
            AnyPredictor::Paper(q) => Some(q),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ControllerConfig;

    #[test]
    fn a_sidecar_beside_the_weights_makes_a_chain_and_bytes_load_alike() {
        let dir = tempfile::tempdir().unwrap();
        let paper = dir.path().join("paper.safetensors");
        QuantileController::init(ControllerConfig::GRIDWORLD, 3)
            .unwrap()
            .save(&paper)
            .unwrap();
        let a = AnyPredictor::load(&paper).unwrap();
        assert_eq!(a.engine(), Engine::PaperNetwork);
        let info = a.info();
        assert_eq!((info.state_dim, info.input_dim, info.action_dim), (2, 1, 2));

        let mine = dir.path().join("mine.safetensors");
        let chain = match AnyPredictor::load(&paper).unwrap() {
            AnyPredictor::Paper(q) => ChainController::try_new(
                &mine,
                q.mlp().layers().to_vec(),
                crate::network::ACTIVATIONS.to_vec(),
                2,
                1,
                crate::chain::OutputLayout::Quantile,
            )
            .unwrap(),
            _ => unreachable!(),
        };
        chain.save(&mine).unwrap();
        let b = AnyPredictor::load(&mine).unwrap();
        assert_eq!(b.engine(), Engine::Chain);
        let bytes = std::fs::read(&mine).unwrap();
        let sidecar = Sidecar::read(&Sidecar::path_for(&mine)).unwrap();
        let c = AnyPredictor::from_bytes(&bytes, &mine, Some(&sidecar)).unwrap();
        let (mut sa, mut sb, mut sc) = (
            AnyScratch::default(),
            AnyScratch::default(),
            AnyScratch::default(),
        );
        let (mut oa, mut ob, mut oc) = (
            QuantileOutput::default(),
            QuantileOutput::default(),
            QuantileOutput::default(),
        );
        a.predict_into(&[1.0, 2.0], &[0.5], &mut sa, &mut oa)
            .unwrap();
        b.predict_into(&[1.0, 2.0], &[0.5], &mut sb, &mut ob)
            .unwrap();
        c.predict_into(&[1.0, 2.0], &[0.5], &mut sc, &mut oc)
            .unwrap();
        assert_eq!(oa, ob, "the same layers chained by a sidecar");
        assert_eq!(ob, oc);
        // A sidecar that does not fit is an error naming the file.
        let wrong = Sidecar {
            state_dim: 5,
            ..sidecar
        };
        let err = AnyPredictor::from_bytes(&bytes, &mine, Some(&wrong)).unwrap_err();
        assert!(err.to_string().contains("mine.safetensors"), "{err}");
    }

    // Without the feature, an ONNX file says how to get it: the default build's test,
    // crates/cteleop/tests/without_features.rs.
}

#[cfg(test)]
mod extension_tests {
    #[test]
    fn the_extensions_in_words_are_the_list() {
        let words: Vec<&str> = super::CONTROLLER_EXTENSIONS_TEXT
            .split([',', ' '])
            .filter(|w| !w.is_empty() && *w != "or")
            .collect();
        assert_eq!(words, super::CONTROLLER_EXTENSIONS);
    }
}
