//! The joystick uncertainty map (paper fig. 1): for one fixed robot state,
//! where in the joystick's 2-D input space the controller is unsure. Over a
//! grid of inputs, the calibrated interval (the quantile interval expanded
//! by a calibrated `lambda`, eq. 7) gives `U = ||upper - lower||_2` (eq. 11)
//! and each joint's interval width.

use anyhow::{Context as _, Result, bail};
use conformal::{Interval, QuantilePrediction, ScoreFunction};
use serde::Serialize;
use teleop_data::Transitions;
use teleop_model::{Predictor, QuantileOutput};

use crate::figures::{Figure, FigureGroup};
use crate::figures::{MapPanel, heatmaps_svg};
use crate::keys::{Context, Env, Who};
use crate::replay::TraceRow;

/// Grid points per joystick axis.
const GRID: usize = 21;

/// What a map showed, for results.json.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JoystickMapSummary {
    /// `goal/latent_prefs alice (ours)`.
    pub label: String,
    /// The calibrated lambda the map is drawn at.
    pub lambda: f64,
    /// Smallest and largest U over the grid.
    pub u_range: (f64, f64),
    /// The input with the largest U.
    pub most_uncertain_input: (f64, f64),
    /// The input with the smallest U.
    pub least_uncertain_input: (f64, f64),
    /// The grid's inputs per axis (both axes alike), for the figure claims
    /// (not written to results.json).
    #[serde(skip)]
    pub axis: Vec<f64>,
    /// U per grid input, row-major over u1 then u0 (`u[j * n + i]` at
    /// `(axis[i], axis[j])`; not written to results.json).
    #[serde(skip)]
    pub u: Vec<f64>,
}

/// Whether the report draws a map for this run: goal reaching and cup
/// grasping under latent preferences, the in-distribution user (the paper's
/// figure shows a grasping scene).
pub(crate) fn has_joystick_map(env: Env, context: Context, user: Who) -> bool {
    matches!(env, Env::Goal | Env::Cup)
        && context == Context::LatentPreferences
        && user == Who::Alice
}

/// The calibrated lambda a map is drawn at: the median of the finite
/// `lambda_t` of an ACQR run on the user's data.
pub(crate) fn calibrated_lambda(trace: &[TraceRow]) -> Option<f64> {
    let mut l: Vec<f64> = trace
        .iter()
        .map(|r| r.lambda)
        .filter(|x| x.is_finite())
        .collect();
    if l.is_empty() {
        return None;
    }
    l.sort_by(f64::total_cmp);
    Some(l[(l.len() - 1) / 2])
}

/// The grid: symmetric about 0, to 1.1 times the largest input magnitude in
/// `data` on either axis.
fn grid(data: &Transitions) -> Vec<f64> {
    let m = (0..data.len())
        .flat_map(|i| data.input(i)[..2].iter().map(|u| u.abs()))
        .fold(0.0f64, f64::max);
    let m = if m > 0.0 { 1.1 * m } else { 1.0 };
    (0..GRID)
        .map(|k| -m + 2.0 * m * k as f64 / (GRID - 1) as f64)
        .collect()
}

/// Draws the map of `model` at the first state of `data` (the start of the
/// user's first trajectory), at `lambda`.
pub(crate) fn joystick_map(
    label: &str,
    stem: &str,
    model: &impl Predictor,
    data: &Transitions,
    lambda: f64,
) -> Result<(Figure, JoystickMapSummary)> {
    let dims = model.dims();
    if dims.input != 2 || data.is_empty() {
        bail!("{label}: a joystick map needs a 2-D input and at least one row");
    }
    let state = &data.state(0)[..dims.state];
    let axis = grid(data);
    let score = ScoreFunction::default();
    let mut scratch = Default::default();
    let mut out = QuantileOutput::new(dims.action);
    let mut interval = Interval::new(dims.action);
    let mut u = Vec::with_capacity(GRID * GRID);
    let mut widths = vec![Vec::with_capacity(GRID * GRID); dims.action];
    for &y in &axis {
        for &x in &axis {
            model
                .predict_into(state, &[x, y], &mut scratch, &mut out)
                .with_context(|| format!("{label}: predicting at input ({x}, {y})"))?;
            score.interval(
                &QuantilePrediction::new(&out.lower, &out.mean, &out.upper),
                lambda,
                &mut interval,
            );
            u.push(interval.uncertainty());
            for (d, w) in widths.iter_mut().enumerate() {
                w.push(interval.upper[d] - interval.lower[d]);
            }
        }
    }
    let at = |k: usize| (axis[k % GRID], axis[k / GRID]);
    let (mut lo, mut hi) = (0, 0);
    for (k, v) in u.iter().enumerate() {
        if *v < u[lo] {
            lo = k;
        }
        if *v > u[hi] {
            hi = k;
        }
    }
    let mut panels = vec![MapPanel {
        title: "U (action units)".into(),
        values: u.clone(),
    }];
    panels.extend(widths.into_iter().enumerate().map(|(d, values)| MapPanel {
        title: format!("joint {d} width (rad/s)"),
        values,
    }));
    // The first input of each trajectory: what the user pushed at (or near)
    // this start state.
    let marks: Vec<(f64, f64)> = data
        .trajectories()
        .iter()
        .map(|r| (data.input(r.start)[0], data.input(r.start)[1]))
        .collect();
    let summary = JoystickMapSummary {
        label: label.to_string(),
        lambda,
        u_range: (u[lo], u[hi]),
        most_uncertain_input: at(hi),
        least_uncertain_input: at(lo),
        axis: axis.clone(),
        u: u.clone(),
    };
    let svg = heatmaps_svg(
        &format!("{label}: joystick uncertainty map (lambda = {lambda:.3})"),
        &axis,
        &axis,
        ("u0 (stick units)", "u1 (stick units)"),
        &panels,
        4,
        &marks,
    )?;
    let caption = format!(
        "Figure 1 counterpart, the joystick uncertainty map of {label}: at the start state of the user's first trajectory, U (eq. 11) and each joint's \
         calibrated interval width over a {GRID} x {GRID} grid of joystick inputs (u0 across, u1 up), at the median \
         lambda_t of ACQR on the user's data ({lambda:.3}); white dots: the user's first input of each trajectory. U runs \
         from {:.4} at ({:.2}, {:.2}) to {:.4} at ({:.2}, {:.2}). What to look at: where the white dots fall, on the dark \
         (certain) part of the U panel or the bright (uncertain) one; each panel has its own colour scale, its range in its title.",
        summary.u_range.0,
        summary.least_uncertain_input.0,
        summary.least_uncertain_input.1,
        summary.u_range.1,
        summary.most_uncertain_input.0,
        summary.most_uncertain_input.1,
    );
    Ok((
        Figure {
            group: FigureGroup::JoystickMap,
            name: format!("joystick_{stem}"),
            caption,
            svg,
        },
        summary,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(lambda: f64) -> TraceRow {
        TraceRow {
            trajectory: "0".into(),
            t: 0,
            err: false,
            alpha: 0.1,
            lambda,
            uncertainty: 1.0,
            flagged: false,
            labelled: true,
            label_prob: 1.0,
            lower: vec![],
            mean: vec![],
            upper: vec![],
            truth: vec![],
        }
    }

    #[test]
    fn the_calibrated_lambda_is_the_median_of_the_finite_ones() {
        let t: Vec<TraceRow> = [3.0, f64::INFINITY, 1.0, 2.0, f64::NAN]
            .into_iter()
            .map(row)
            .collect();
        assert_eq!(calibrated_lambda(&t), Some(2.0));
        assert_eq!(calibrated_lambda(&[row(f64::INFINITY)]), None);
    }
}
