//! Any controller file, chosen by what the file is: [`AnyController`].
//!
//! - `.onnx`: an ONNX graph (cargo feature `onnx`; a plain chain loads into
//!   our own network, anything else runs with tract);
//! - safetensors, `.pt` or `.pth` with a sidecar `<weights>.json` beside it:
//!   your own chain MLP ([`ChainController`]);
//! - safetensors, `.pt` or `.pth` alone: the paper's network
//!   ([`QuantileController`]).
//!
//! Every tool that opens a controller file (replay, the server, the Python
//! package) opens it here, so they take the same files and say the same
//! [`Engine`].

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::chain::{ChainController, ChainScratch, OutputLayout, Sidecar};
use crate::controller::{ControllerScratch, QuantileController};
use crate::error::Result;
use crate::load_options::LoadOptions;
use crate::network::Mlp;
use crate::predictor::{Predictor, PredictorDims, PredictorKind, PredictorOutput};

/// The file extensions a controller is read from (`onnx` only in a build
/// with the `onnx` feature).
#[cfg(feature = "onnx")]
pub const CONTROLLER_EXTENSIONS: &[&str] = &["safetensors", "pt", "pth", "onnx"];
/// The file extensions a controller is read from (`onnx` only in a build
/// with the `onnx` feature).
#[cfg(not(feature = "onnx"))]
pub const CONTROLLER_EXTENSIONS: &[&str] = &["safetensors", "pt", "pth"];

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

/// A controller read from a file: the paper's network, a chain MLP, or an
/// ONNX graph. A [`Predictor`].
///
/// ```
/// use teleop_model::{AnyController, ControllerConfig, Engine, Predictor, QuantileController};
///
/// let dir = tempfile::tempdir()?;
/// let path = dir.path().join("net.safetensors");
/// QuantileController::init(ControllerConfig::GRIDWORLD, 1)?.save(&path)?;
/// let net = AnyController::load(&path)?;
/// assert_eq!(net.engine(), Engine::PaperNetwork);
/// assert_eq!(net.dims().action, 2);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone)]
pub enum AnyController {
    /// The paper's network.
    Paper(QuantileController),
    /// A chain MLP with its sidecar.
    Chain(ChainController),
    /// An ONNX graph.
    #[cfg(feature = "onnx")]
    Onnx(crate::onnx::OnnxController),
}

/// Reusable buffers of an [`AnyController`] (one per caller).
#[derive(Debug, Default)]
pub struct AnyScratch {
    paper: ControllerScratch,
    chain: ChainScratch,
    #[cfg(feature = "onnx")]
    onnx: crate::onnx::OnnxScratch,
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

impl AnyController {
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
            return crate::onnx::OnnxController::load_with(path, options).map(AnyController::Onnx);
            #[cfg(not(feature = "onnx"))]
            let _ = options;
            #[cfg(not(feature = "onnx"))]
            return Err(no_onnx(path));
        }
        if Sidecar::path_for(path).is_file() {
            return ChainController::load(path).map(AnyController::Chain);
        }
        QuantileController::load(path).map(AnyController::Paper)
    }

    /// [`Self::load`] of bytes already read (to hash and parse the same
    /// bytes), with the sidecar's, if one was found; `path` names the file
    /// in errors and its extension says the format.
    pub fn from_bytes(bytes: &[u8], path: &Path, sidecar: Option<&Sidecar>) -> Result<Self> {
        if is_onnx(path) {
            #[cfg(feature = "onnx")]
            return crate::onnx::OnnxController::from_bytes(bytes, path, &LoadOptions::default())
                .map(AnyController::Onnx);
            #[cfg(not(feature = "onnx"))]
            return Err(no_onnx(path));
        }
        match sidecar {
            Some(s) => ChainController::from_bytes(bytes, path, s).map(AnyController::Chain),
            None => QuantileController::from_bytes(bytes, path).map(AnyController::Paper),
        }
    }

    /// What computes the outputs.
    pub fn engine(&self) -> Engine {
        match self {
            AnyController::Paper(_) => Engine::PaperNetwork,
            AnyController::Chain(_) => Engine::Chain,
            #[cfg(feature = "onnx")]
            AnyController::Onnx(o) if o.is_native() => Engine::OnnxFastPath,
            #[cfg(feature = "onnx")]
            AnyController::Onnx(_) => Engine::OnnxTract,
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
            AnyController::Paper(q) => Some((q.mlp().clone(), OutputLayout::Quantile)),
            AnyController::Chain(c) => chain_network(c),
            #[cfg(feature = "onnx")]
            AnyController::Onnx(o) => match o.engine() {
                crate::onnx::OnnxEngine::Native(c) => chain_network(c),
                crate::onnx::OnnxEngine::Tract(_) => None,
            },
        }
    }

    /// The paper's network, when this is one.
    pub fn as_paper(&self) -> Option<&QuantileController> {
        match self {
            AnyController::Paper(q) => Some(q),
            _ => None,
        }
    }
}

fn chain_network(c: &ChainController) -> Option<(Mlp, OutputLayout)> {
    let (layers, acts) = c.layers();
    Mlp::chain(layers.to_vec(), acts.to_vec())
        .ok()
        .map(|m| (m, c.layout()))
}

impl From<QuantileController> for AnyController {
    fn from(q: QuantileController) -> Self {
        AnyController::Paper(q)
    }
}

impl From<ChainController> for AnyController {
    fn from(c: ChainController) -> Self {
        AnyController::Chain(c)
    }
}

impl Predictor for AnyController {
    type Scratch = AnyScratch;

    fn dims(&self) -> PredictorDims {
        match self {
            AnyController::Paper(q) => q.dims(),
            AnyController::Chain(c) => c.dims(),
            #[cfg(feature = "onnx")]
            AnyController::Onnx(o) => o.dims(),
        }
    }

    fn kind(&self) -> PredictorKind {
        match self {
            AnyController::Paper(q) => q.kind(),
            AnyController::Chain(c) => c.kind(),
            #[cfg(feature = "onnx")]
            AnyController::Onnx(o) => o.kind(),
        }
    }

    fn predict_into(
        &self,
        state: &[f64],
        input: &[f64],
        scratch: &mut AnyScratch,
        out: &mut PredictorOutput,
    ) -> Result<()> {
        match self {
            AnyController::Paper(q) => q.predict_into(state, input, &mut scratch.paper, out),
            AnyController::Chain(c) => c.predict_into(state, input, &mut scratch.chain, out),
            #[cfg(feature = "onnx")]
            AnyController::Onnx(o) => o.predict_into(state, input, &mut scratch.onnx, out),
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
        let a = AnyController::load(&paper).unwrap();
        assert_eq!(a.engine(), Engine::PaperNetwork);
        let info = a.info();
        assert_eq!((info.state_dim, info.input_dim, info.action_dim), (2, 1, 2));

        let mine = dir.path().join("mine.safetensors");
        let chain = match AnyController::load(&paper).unwrap() {
            AnyController::Paper(q) => ChainController::try_new(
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
        let b = AnyController::load(&mine).unwrap();
        assert_eq!(b.engine(), Engine::Chain);
        let bytes = std::fs::read(&mine).unwrap();
        let sidecar = Sidecar::read(&Sidecar::path_for(&mine)).unwrap();
        let c = AnyController::from_bytes(&bytes, &mine, Some(&sidecar)).unwrap();
        let (mut sa, mut sb, mut sc) = (
            AnyScratch::default(),
            AnyScratch::default(),
            AnyScratch::default(),
        );
        let (mut oa, mut ob, mut oc) = (
            PredictorOutput::default(),
            PredictorOutput::default(),
            PredictorOutput::default(),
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
        let err = AnyController::from_bytes(&bytes, &mine, Some(&wrong)).unwrap_err();
        assert!(err.to_string().contains("mine.safetensors"), "{err}");
    }

    // Without the feature, an ONNX file says how to get it: the default build's test,
    // crates/cteleop/tests/without_features.rs.
}
