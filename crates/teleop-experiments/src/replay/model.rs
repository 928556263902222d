//! The models a replay runs, read from their files, and their scores on a recording.

use std::path::Path;

use anyhow::{Context, Result, bail};
use conformal::{QuantilePrediction, ScoreFunction};

use teleop_data::Transitions;
use teleop_model::{
    AnyController, Engine, GaussianEnsemble, LoadOptions, Predictor, PredictorInfo, PredictorKind,
    PredictorOutput, QuantileController,
};

/// The models a replay runs.
#[derive(Debug, Clone)]
pub enum ReplayModel {
    /// A controller file: the paper's network, your own chain MLP, or an
    /// ONNX graph (see [`AnyController`]).
    Controller(AnyController),
    /// Ensemble members.
    Ensemble(GaussianEnsemble),
}

impl From<QuantileController> for ReplayModel {
    fn from(q: QuantileController) -> Self {
        ReplayModel::Controller(AnyController::Paper(q))
    }
}

impl ReplayModel {
    /// The widths the model reads and predicts.
    pub fn dims(&self) -> teleop_model::PredictorDims {
        match self {
            ReplayModel::Controller(m) => m.dims(),
            ReplayModel::Ensemble(e) => e.dims(),
        }
    }

    /// What kind of predictor this is.
    pub fn kind(&self) -> PredictorKind {
        match self {
            ReplayModel::Controller(m) => m.kind(),
            ReplayModel::Ensemble(e) => e.kind(),
        }
    }

    /// Engine, kind and widths (the replay JSON's `predictor`).
    pub fn info(&self) -> PredictorInfo {
        match self {
            ReplayModel::Controller(m) => m.info(),
            ReplayModel::Ensemble(e) => PredictorInfo::of(e, Engine::Ensemble),
        }
    }

    /// The paper's network, when this is one.
    pub fn as_paper(&self) -> Option<&QuantileController> {
        match self {
            ReplayModel::Controller(m) => m.as_paper(),
            ReplayModel::Ensemble(_) => None,
        }
    }

    /// Whether an ONNX controller's single output was read as `[lower | mean
    /// | upper]` only because its width is a multiple of 3
    /// (`teleop_model::OnnxController::output_guessed`, with the `onnx` feature).
    pub fn output_guessed(&self) -> bool {
        match self {
            #[cfg(feature = "onnx")]
            ReplayModel::Controller(AnyController::Onnx(o)) => o.output_guessed(),
            _ => false,
        }
    }

    /// The controller at `path`, whatever it is ([`AnyController::load`]):
    /// ONNX (with the `onnx` feature), a chain MLP when a sidecar (`path`
    /// with `.json`) sits beside it, the paper's network otherwise.
    pub fn load(path: &Path) -> Result<Self> {
        Self::load_with(path, &LoadOptions::default())
    }

    /// [`Self::load`], with what an ONNX file does not say from `options`.
    pub fn load_with(path: &Path, options: &LoadOptions) -> Result<Self> {
        AnyController::load_with(path, options)
            .map(ReplayModel::Controller)
            .with_context(|| format!("loading {}", path.display()))
    }

    /// The nonconformity scores of this model on `data` (see [`model_scores`]).
    pub fn scores(&self, data: &Transitions, score: ScoreFunction) -> Result<Vec<f64>> {
        match self {
            ReplayModel::Controller(m) => model_scores(m, data, score),
            ReplayModel::Ensemble(e) => model_scores(e, data, score),
        }
    }
}

/// The model of a replay from its files: one controller file (any
/// [`AnyController`]), or the members of an ensemble.
pub fn load_replay_model(
    files: &[std::path::PathBuf],
    options: &LoadOptions,
) -> Result<ReplayModel> {
    match files {
        [] => bail!("no model file"),
        [one] => ReplayModel::load_with(one, options),
        members => Ok(ReplayModel::Ensemble(
            GaussianEnsemble::load_members(members).context("loading the ensemble members")?,
        )),
    }
}

/// What a recording tells a controller file that does not say how its input
/// splits (an ONNX graph from `torch.onnx.export`): the recording's state
/// width, the rest of the input being the joystick's. For a second try after
/// [`needs_split`] (a recording may hold more input columns than a model
/// reads, so it never contradicts a model that says its own split).
pub fn load_options_from(data: &Transitions) -> LoadOptions {
    LoadOptions {
        state_dim: Some(data.dims().state),
        input_dim: None,
        source: "the recording's columns",
        output: None,
    }
}

/// Whether loading failed only because an ONNX graph does not say how its
/// input splits ([`teleop_model::Error::OnnxSplitUnknown`]): load again with
/// [`load_options_from`] the recording.
pub fn needs_split(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        matches!(
            c.downcast_ref::<teleop_model::Error>(),
            Some(teleop_model::Error::OnnxSplitUnknown { .. })
        )
    })
}

/// Checks that `data` has the columns the model needs.
pub(super) fn check_columns(data: &Transitions, dims: teleop_model::PredictorDims) -> Result<()> {
    let d = data.dims();
    for (what, have, need) in [
        ("state", d.state, dims.state),
        ("input", d.input, dims.input),
        ("action", d.action, dims.action),
    ] {
        if have < need {
            bail!(
                "{}: the model needs {need} {what} columns, the file has {have}",
                data.source().display()
            );
        }
    }
    Ok(())
}

/// The nonconformity scores (`score`) of `model` on every row of `data`, in
/// row order: the warm start of a persistent method or split CQR's
/// calibration set.
pub fn model_scores(
    model: &impl Predictor,
    data: &Transitions,
    score: ScoreFunction,
) -> Result<Vec<f64>> {
    let dims = model.dims();
    check_columns(data, dims)?;
    let (s, l, a) = (dims.state, dims.input, dims.action);
    let mut scratch = Default::default();
    let mut out = PredictorOutput::new(a);
    let mut scores = Vec::with_capacity(data.len());
    for i in 0..data.len() {
        model
            .predict_into(
                &data.state(i)[..s],
                &data.input(i)[..l],
                &mut scratch,
                &mut out,
            )
            .with_context(|| format!("{}: row {}", data.source().display(), i + 1))?;
        let p = QuantilePrediction::new(&out.lower, &out.mean, &out.upper);
        scores.push(score.score(&p, &data.action(i)[..a]));
    }
    Ok(scores)
}
