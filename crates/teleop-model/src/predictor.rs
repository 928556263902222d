//! What a calibrated session asks of any controller: [`Predictor`].
//!
//! A predictor maps a robot state (`S` values) and a low-dimensional input
//! (`L` values) to a lower bound, a point prediction and an upper bound per
//! action dimension (`A` each), in `f64`, ready for the calibrator. The
//! paper's quantile network ([`QuantileController`]) and the ensemble
//! baseline ([`GaussianEnsemble`]) implement it; so can any other model.

use std::fmt::Debug;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::config::ControllerConfig;
use crate::controller::{ControllerScratch, QuantileController};
use crate::ensemble::{EnsembleScratch, GaussianEnsemble};
use crate::error::{Error, Result};
use crate::output::QuantileOutput;

/// The widths a predictor works with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct PredictorDims {
    /// Robot state width `S`.
    pub state: usize,
    /// Low-dimensional input width `L` (the joystick's 2 axes).
    pub input: usize,
    /// Action width `A` (7 joint velocities on the arm).
    pub action: usize,
}

impl From<&ControllerConfig> for PredictorDims {
    fn from(c: &ControllerConfig) -> Self {
        Self {
            state: c.state_dim,
            input: c.input_dim,
            action: c.action_dim,
        }
    }
}

impl PredictorDims {
    /// The network's input width `S + L` (state, then input).
    pub fn input_width(&self) -> usize {
        self.state + self.input
    }
}

/// What kind of model a predictor is (reports and the replay JSON say which).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PredictorKind {
    /// A quantile regressor: `[q_lo | mean | q_hi]` (the paper's controller).
    Quantile,
    /// The Gaussian ensemble: `mean -+ k sigma`.
    Ensemble,
    /// Predictions computed elsewhere (the client's own controller), given
    /// with each decision ([`ClientPredictor`]).
    Client,
    /// A point predictor: its interval has zero width, so it is calibrated
    /// with the additive score (`mean -+ lambda_t`, lambda in action units).
    Point,
}

impl PredictorKind {
    /// The name in JSON and reports.
    pub fn name(self) -> &'static str {
        match self {
            PredictorKind::Quantile => "quantile",
            PredictorKind::Ensemble => "ensemble",
            PredictorKind::Client => "client",
            PredictorKind::Point => "point",
        }
    }
}

/// Anything that predicts `(lower, mean, upper)` for a state and an input.
///
/// `predict_into` checks the lengths (typed errors, never a panic) and
/// writes `A` values into each field of `out`; `Scratch` holds whatever
/// buffers the model needs, so that a steady-state call allocates nothing.
///
/// ```
/// use teleop_model::{ControllerConfig, Predictor, QuantileOutput, QuantileController};
///
/// let net = QuantileController::init(ControllerConfig::PAPER_7DOF, 1)?;
/// assert_eq!(net.dims().input_width(), 9);
/// let mut scratch = Default::default();
/// let mut out = QuantileOutput::default();
/// net.predict_into(&[0.0; 7], &[0.5, -0.2], &mut scratch, &mut out)?;
/// assert_eq!(out.mean.len(), 7);
/// assert!(net.predict_into(&[0.0; 6], &[0.5, -0.2], &mut scratch, &mut out).is_err());
/// # Ok::<(), teleop_model::Error>(())
/// ```
pub trait Predictor {
    /// Reusable buffers of one caller (one per session).
    type Scratch: Default + Debug + Send;

    /// The widths `S`, `L` and `A`.
    fn dims(&self) -> PredictorDims;

    /// What kind of model this is.
    fn kind(&self) -> PredictorKind;

    /// Predicts for one `(state, input)` into `out`.
    fn predict_into(
        &self,
        state: &[f64],
        input: &[f64],
        scratch: &mut Self::Scratch,
        out: &mut QuantileOutput,
    ) -> Result<()>;

    /// The quantile network behind this predictor, when it is one whose
    /// weights we can fine-tune on a user's answers ([`crate::fine_tune`]):
    /// the paper's controller. Other kinds (chain MLPs, ONNX graphs, the
    /// ensemble, the client's predictions) say `None` and cannot adapt.
    fn quantile_controller(&self) -> Option<&QuantileController> {
        None
    }
}

/// A shared or borrowed predictor predicts as the predictor itself.
macro_rules! forward_predictor {
    ($($ty:ty),*) => {$(
        impl<P: Predictor + ?Sized> Predictor for $ty {
            type Scratch = P::Scratch;

            fn dims(&self) -> PredictorDims {
                (**self).dims()
            }

            fn kind(&self) -> PredictorKind {
                (**self).kind()
            }

            fn predict_into(
                &self,
                state: &[f64],
                input: &[f64],
                scratch: &mut Self::Scratch,
                out: &mut QuantileOutput,
            ) -> Result<()> {
                (**self).predict_into(state, input, scratch, out)
            }

            fn quantile_controller(&self) -> Option<&QuantileController> {
                (**self).quantile_controller()
            }
        }
    )*};
}

forward_predictor!(Arc<P>, &P, Box<P>);

/// The predictor of a session whose controller runs somewhere else: the
/// client computes `(lower, mean, upper)` itself and hands them over with
/// each decision (`teleop_session::Session::decide_with`). It declares the
/// widths (`S` and `L` may be 0 when the client logs no state or input) and
/// cannot predict on its own: [`Predictor::predict_into`] is an
/// [`Error::ClientPredictions`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClientPredictor {
    dims: PredictorDims,
}

/// The largest width a client predictor may declare.
pub const MAX_CLIENT_WIDTH: usize = 4096;

impl ClientPredictor {
    /// A client predictor of these widths: `action` in 1 to
    /// [`MAX_CLIENT_WIDTH`], `state` and `input` at most that.
    pub fn new(dims: PredictorDims) -> Result<Self> {
        for (what, v, min) in [
            ("action_dim", dims.action, 1),
            ("state_dim", dims.state, 0),
            ("input_dim", dims.input, 0),
        ] {
            if !(min..=MAX_CLIENT_WIDTH).contains(&v) {
                return Err(Error::InvalidWidth {
                    what,
                    value: v,
                    max: MAX_CLIENT_WIDTH,
                });
            }
        }
        Ok(Self { dims })
    }
}

impl Predictor for ClientPredictor {
    type Scratch = ();

    fn dims(&self) -> PredictorDims {
        self.dims
    }

    fn kind(&self) -> PredictorKind {
        PredictorKind::Client
    }

    fn predict_into(
        &self,
        _state: &[f64],
        _input: &[f64],
        _scratch: &mut (),
        _out: &mut QuantileOutput,
    ) -> Result<()> {
        Err(Error::ClientPredictions)
    }
}

/// Checks that every value fits the `f32` a network computes in: finite
/// and at most `f32::MAX` in magnitude (a larger one would become infinite).
pub fn check_f32_range(what: &'static str, values: &[f64]) -> Result<()> {
    match values
        .iter()
        .position(|v| !(v.is_finite() && v.abs() <= f64::from(f32::MAX)))
    {
        Some(index) => Err(Error::OutOfF32Range {
            what,
            index,
            value: values[index],
        }),
        None => Ok(()),
    }
}

/// Checks that `state` and `input` fit `f32`, then runs `forward` on the
/// scratch with its output slot taken out of it (the forward pass borrows the
/// rest of the scratch) and put back; returns that output.
fn with_own_output<'s, S, O: Default>(
    state: &[f64],
    input: &[f64],
    scratch: &'s mut S,
    slot: fn(&mut S) -> &mut O,
    forward: impl FnOnce(&mut S, &mut O) -> Result<()>,
) -> Result<&'s O> {
    check_f32_range("state", state)?;
    check_f32_range("input", input)?;
    let mut out = std::mem::take(slot(scratch));
    let r = forward(scratch, &mut out);
    *slot(scratch) = out;
    r?;
    Ok(slot(scratch))
}

impl Predictor for QuantileController {
    type Scratch = ControllerScratch;

    fn dims(&self) -> PredictorDims {
        self.config().into()
    }

    fn kind(&self) -> PredictorKind {
        PredictorKind::Quantile
    }

    /// The network's float32 outputs, widened to `f64` (exactly).
    fn predict_into(
        &self,
        state: &[f64],
        input: &[f64],
        scratch: &mut ControllerScratch,
        out: &mut QuantileOutput,
    ) -> Result<()> {
        let p = with_own_output(
            state,
            input,
            scratch,
            |s| &mut s.out,
            |s, p| self.forward_into(state, input, s, p),
        )?;
        out.resize(p.mean().len());
        for (o, v) in [
            (&mut out.lower, p.lower()),
            (&mut out.mean, p.mean()),
            (&mut out.upper, p.upper()),
        ] {
            for (x, y) in o.iter_mut().zip(v) {
                *x = f64::from(*y);
            }
        }
        Ok(())
    }

    fn quantile_controller(&self) -> Option<&QuantileController> {
        Some(self)
    }
}

impl Predictor for GaussianEnsemble {
    type Scratch = EnsembleScratch;

    fn dims(&self) -> PredictorDims {
        self.config().into()
    }

    fn kind(&self) -> PredictorKind {
        PredictorKind::Ensemble
    }

    /// The combined `mean -+ half-width` of [`GaussianEnsemble::combine`].
    fn predict_into(
        &self,
        state: &[f64],
        input: &[f64],
        scratch: &mut EnsembleScratch,
        out: &mut QuantileOutput,
    ) -> Result<()> {
        let p = with_own_output(
            state,
            input,
            scratch,
            |s| &mut s.out,
            |s, p| self.combine_into(state, input, self.combine(), s, p),
        )?;
        out.clone_from(&p.output);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantile_output_is_the_networks_widened() {
        let net = QuantileController::init(ControllerConfig::PAPER_7DOF, 3).unwrap();
        let (s, u) = ([0.1; 7], [0.2, -0.3]);
        let f32_out = net.predict(&s, &u).unwrap();
        let mut out = QuantileOutput::default();
        net.predict_into(&s, &u, &mut ControllerScratch::default(), &mut out)
            .unwrap();
        for d in 0..7 {
            assert_eq!(out.lower[d], f64::from(f32_out.lower()[d]));
            assert_eq!(out.mean[d], f64::from(f32_out.mean()[d]));
            assert_eq!(out.upper[d], f64::from(f32_out.upper()[d]));
        }
    }

    #[test]
    fn values_beyond_f32_are_refused() {
        let net = QuantileController::init(ControllerConfig::GRIDWORLD, 3).unwrap();
        let mut out = QuantileOutput::default();
        let mut scratch = ControllerScratch::default();
        for bad in [1e39, -1e39, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                net.predict_into(&[bad, 0.0], &[0.0], &mut scratch, &mut out),
                Err(Error::OutOfF32Range {
                    what: "state",
                    index: 0,
                    ..
                })
            ));
        }
        assert!(
            net.predict_into(&[f64::from(f32::MAX), 0.0], &[0.0], &mut scratch, &mut out)
                .is_ok()
        );
    }

    #[test]
    fn ensemble_predicts_through_its_combine_mode() {
        let e = GaussianEnsemble::init(
            ControllerConfig::GRIDWORLD,
            3,
            5,
            crate::config::VarianceHead::Softplus,
        )
        .unwrap();
        assert_eq!(e.kind(), PredictorKind::Ensemble);
        let mut out = QuantileOutput::default();
        e.predict_into(&[1.0, 2.0], &[0.5], &mut Default::default(), &mut out)
            .unwrap();
        let direct = e
            .predict(&[1.0, 2.0], &[0.5], crate::ensemble::CombineMode::default())
            .unwrap();
        assert_eq!(out, direct.output);
    }
}
