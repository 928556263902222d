//! The model a replay runs ([`AnyPredictor`]), read from its files, and its scores on a recording.

use anyhow::{Context, Result, bail};
use conformal::{QuantilePrediction, ScoreFunction};

use teleop_data::Transitions;
use teleop_model::{AnyPredictor, LoadOptions, Predictor, QuantileOutput};

/// The model of a replay from its files: one controller file, or the
/// members of an ensemble ([`AnyPredictor::load_files`]).
pub fn load_replay_model(
    files: &[std::path::PathBuf],
    options: &LoadOptions,
) -> Result<AnyPredictor> {
    match files {
        [] => bail!("no model file"),
        [one] => AnyPredictor::load_with(one, options)
            .with_context(|| format!("loading {}", one.display())),
        members => {
            AnyPredictor::load_files(members, options).context("loading the ensemble members")
        }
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
pub(crate) fn check_columns(data: &Transitions, dims: teleop_model::PredictorDims) -> Result<()> {
    data.check_widths(dims.state, dims.input, dims.action)
        .with_context(|| {
            format!(
                "the model takes {} state, {} input and {} action columns",
                dims.state, dims.input, dims.action
            )
        })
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
    let mut out = QuantileOutput::new(a);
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
