//! The figures of one user run (paper figs. 3-9): ACQR's calibration state
//! over the first trajectory, ACQR's against QR's intervals, and the path
//! with its flagged steps (GridWorld with its walls, 7-DoF seen from above).
//! Drawn for our simulators and for the authors' replayed runs alike.

use anyhow::Result;
use teleop_data::Transitions;
use teleop_sim::gridworld::{GridMap, SIZE};
use teleop_sim::{Gen3, joints_from_slice};

use crate::figures::{self, BetaLine};
use crate::figures::{Figure, FigureGroup};
use crate::keys::{Context, Env};
use crate::replay::TraceRow;

/// The rows of the first trajectory of `trace` (the first network's, when pooled).
pub(crate) fn first_trajectory(trace: &[TraceRow]) -> Vec<&TraceRow> {
    match trace.first() {
        Some(f) => trace
            .iter()
            .take_while(|r| r.trajectory == f.trajectory)
            .collect(),
        None => Vec::new(),
    }
}

/// The joint whose intended action varies most over `rows`.
fn busiest_joint(rows: &[&TraceRow]) -> usize {
    let dim = rows.first().map_or(0, |r| r.truth.len());
    (0..dim)
        .max_by(|&a, &b| {
            let var = |d: usize| {
                let m = rows.iter().map(|r| r.truth[d]).sum::<f64>() / rows.len() as f64;
                rows.iter().map(|r| (r.truth[d] - m).powi(2)).sum::<f64>()
            };
            var(a).total_cmp(&var(b))
        })
        .unwrap_or(0)
}

/// The plane position of row `i` of `data`: the GridWorld cell, or the end
/// effector (forward kinematics of the first seven state columns).
pub(crate) fn plane_point(env: Env, data: &Transitions, i: usize) -> Result<(f64, f64)> {
    match env {
        Env::GridWorld => Ok((data.state(i)[0], data.state(i)[1])),
        _ => {
            let q = joints_from_slice(&data.state(i)[..7])?;
            let p = Gen3::new().position(&q);
            Ok((p.x, p.y))
        }
    }
}

/// The cells of the GridWorld map of `context` that cannot be entered (the
/// obstacle, the hallway's and the tunnel's walls).
pub(crate) fn walls(context: Context) -> Vec<(f64, f64)> {
    let map = match context {
        Context::LatentPreferences => GridMap::LatentPreferences,
        Context::ControlPrecision => GridMap::ControlPrecision,
    };
    (0..SIZE)
        .flat_map(|x| (0..SIZE).map(move |y| (x, y)))
        .filter(|c| !map.is_free(*c))
        .map(|(x, y)| (f64::from(x), f64::from(y)))
        .collect()
}

/// The y axis of an action: a 7-DoF action is a joint velocity, a
/// GridWorld one a move in cells.
pub(crate) fn action_desc(env: Env, joint: usize) -> String {
    match env {
        Env::GridWorld => format!("action {joint} (cells/step)"),
        _ => format!("joint {joint} velocity (rad/s)"),
    }
}

/// What to draw for one user run.
pub(crate) struct RunFigures<'a> {
    /// `goal/latent_prefs alice` (ours) or `authors' goal/latent_prefs alice`.
    pub label: String,
    /// File stem of the figures.
    pub stem: String,
    pub env: Env,
    pub context: Context,
    /// The user's data, for the path.
    pub data: &'a Transitions,
    /// ACQR's trace, flagged at `lines[0]`.
    pub acqr: &'a [TraceRow],
    /// QR's trace.
    pub qr: &'a [TraceRow],
    /// The thresholds drawn on U_t; the first is the one `acqr` flags at.
    pub lines: Vec<BetaLine>,
    /// Ours or the authors'.
    pub group: FigureGroup,
    /// Methods whose rolling coverage over the whole run is drawn, by name.
    pub rolling: Vec<(String, &'a [TraceRow])>,
}

/// Steps of the rolling-coverage window.
pub(crate) const ROLLING_WINDOW: usize = 50;

/// The rows of the first network of a (possibly pooled) trace: pooled keys
/// start `net0/`, `net1/`, ...
fn first_network(trace: &[TraceRow]) -> Vec<&TraceRow> {
    if trace
        .first()
        .is_some_and(|r| r.trajectory.starts_with("net0/"))
    {
        trace
            .iter()
            .take_while(|r| r.trajectory.starts_with("net0/"))
            .collect()
    } else {
        trace.iter().collect()
    }
}

impl RunFigures<'_> {
    /// The three figures.
    pub fn draw(&self) -> Result<Vec<Figure>> {
        let (label, stem) = (&self.label, &self.stem);
        let a = first_trajectory(self.acqr);
        let q = first_trajectory(self.qr);
        let joint = busiest_joint(&a);
        let flagged: Vec<bool> = a.iter().map(|r| r.flagged).collect();
        let pts = (0..a.len())
            .map(|i| plane_point(self.env, self.data, i))
            .collect::<Result<Vec<_>>>()?;
        let flag_beta = self.lines.first().map_or(f64::NAN, |l| l.value);
        let flag_name = self.lines.first().map_or("beta", |l| l.name.as_str());
        let (x_desc, y_desc, map) = match self.env {
            Env::GridWorld => ("x (cell)", "y (cell)", Some(walls(self.context))),
            _ => ("x (m)", "y (m)", None),
        };
        let mut rolling = Vec::new();
        for (name, trace) in &self.rolling {
            let errs: Vec<bool> = first_network(trace).iter().map(|r| r.err).collect();
            rolling.push((
                name.clone(),
                conformal::rolling_coverage(&errs, ROLLING_WINDOW)?,
            ));
        }
        let mut out = vec![
            Figure {
                group: self.group,
                name: format!("{stem}_state"),
                caption: format!(
                    "{label}: ACQR's alpha_t, lambda_t and U_t over the first trajectory; steps with U_t above the {flag_name} ({flag_beta:.4}) in the orange band. What to look at: lambda_t rising after misses, and where U_t crosses the black line."
                ),
                svg: figures::calibration_state_svg(
                    &format!("{label}: calibration over time"),
                    &a,
                    &self.lines,
                )?,
            },
            Figure {
                group: self.group,
                name: format!("{stem}_intervals"),
                caption: format!(
                    "{label}: calibrated (ACQR) and uncalibrated (QR) intervals of action {joint} against the intended action (paper fig. 8). What to look at: where the black line leaves the pink (QR) band but stays in the orange (ACQR) one."
                ),
                svg: figures::intervals_svg(
                    &format!("{label}: intervals, action {joint}"),
                    &a,
                    &q,
                    joint,
                    &action_desc(self.env, joint),
                )?,
            },
            Figure {
                group: self.group,
                name: format!("{stem}_path"),
                caption: format!(
                    "{label}: the first trajectory ({}), flagged steps (U > {flag_name} {flag_beta:.4}) in orange. What to look at: where on the path the monitor asks for help (green: the start).",
                    if self.env == Env::GridWorld {
                        "GridWorld cells; walls and obstacle in grey"
                    } else {
                        "end effector seen from above"
                    },
                ),
                svg: figures::path_svg(
                    &format!("{label}: flagged steps"),
                    &pts,
                    &flagged,
                    x_desc,
                    y_desc,
                    map.as_deref(),
                )?,
            },
        ];
        if !rolling.is_empty() {
            out.push(Figure {
                group: self.group,
                name: format!("{stem}_rolling"),
                caption: format!(
                    "{label}: coverage over the last {ROLLING_WINDOW} steps, step by step over the whole run (every trajectory in order; the first network when pooled). The guarantee is long-run; this is what the user lives through. What to look at: dips below the dashed target and how long they last."
                ),
                svg: figures::rolling_coverage_svg(
                    &format!("{label}: rolling coverage ({ROLLING_WINDOW} steps)"),
                    &rolling,
                    0.9,
                )?,
            });
        }
        Ok(out)
    }
}

/// The setting of the first screen's figure: the paper's Alice against Bob
/// on 7-DoF goal reaching with latent preferences (fig. 4, Takeaway 2).
pub(crate) const GLANCE_SETTING: (Env, Context) = (Env::Goal, Context::LatentPreferences);

/// One user's first trajectory at the paper's beta, for the first screen.
pub(crate) fn glance_row(
    user: crate::keys::Who,
    env: Env,
    data: &Transitions,
    acqr: &[TraceRow],
) -> Result<figures::PairRow> {
    let rows = first_trajectory(acqr);
    Ok(figures::PairRow {
        name: match user {
            crate::keys::Who::Alice => "Alice".into(),
            crate::keys::Who::Bob => "Bob".into(),
            other => other.to_string(),
        },
        uncertainty: rows.iter().map(|r| r.uncertainty).collect(),
        flagged: rows.iter().map(|r| r.flagged).collect(),
        path: (0..rows.len())
            .map(|i| plane_point(env, data, i))
            .collect::<Result<_>>()?,
    })
}

/// The first screen's figure from the rows of [`glance_row`] (`source`:
/// `the authors' data` or `our simulators`), or nothing unless both Alice
/// and Bob ran.
pub(crate) fn glance_figure(
    source: &str,
    stem: &str,
    rows: &[figures::PairRow],
    beta: f64,
) -> Result<Option<Figure>> {
    if rows.len() < 2 {
        return Ok(None);
    }
    let (env, context) = GLANCE_SETTING;
    let setting = format!("{env}/{context}");
    Ok(Some(Figure {
        group: FigureGroup::Glance,
        name: format!("glance_{stem}"),
        caption: format!(
            "Alice against Bob on {setting}, {source}, the first trajectory of each at the paper's beta ({beta}, black \
             line): U_t (red, action units) over time; flagged steps (U_t > beta) in orange, along the bottom and on the \
             path (end effector from above, metres; green: the start). What to look at: Bob's indirect path is out of \
             distribution, so more of his U_t lies above beta and more of his path is orange (Takeaway 2)."
        ),
        svg: figures::pair_svg(
            &format!("Alice against Bob: {setting}, {source}"),
            rows,
            beta,
            "x (m)",
            "y (m)",
        )?,
    }))
}
