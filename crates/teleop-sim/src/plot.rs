//! Pictures of generated data (SVG): a handful of demonstrations of each
//! preference over the map (GridWorld) or the end-effector path seen from
//! above with the goals or the mug (7-DoF).

use std::path::Path;

use plotters::prelude::*;

use crate::cup::{MUG, MUG_RADIUS};
use crate::dataset::Dataset;
use crate::error::{Error, Result};
use crate::goal::Goal;
use crate::gridworld::{GOAL, GridMap, SIZE};
use crate::kinematics::{Gen3, joints_from_slice};
use crate::spec::{Context, Env};

const COLORS: [RGBColor; 2] = [RGBColor(31, 119, 180), RGBColor(214, 39, 40)];

fn plot_err(e: impl std::error::Error + Send + Sync + 'static) -> Error {
    Error::Plot {
        path: "<svg>".into(),
        source: Box::new(e),
    }
}

/// The first `per_group` trajectories of each group, with the group's index
/// in order of first appearance.
fn pick(data: &Dataset, per_group: usize) -> Vec<(usize, &crate::dataset::Trajectory)> {
    let mut groups: Vec<&str> = Vec::new();
    let mut counts: Vec<usize> = Vec::new();
    let mut out = Vec::new();
    for t in &data.trajectories {
        let g = match groups.iter().position(|g| *g == t.group()) {
            Some(g) => g,
            None => {
                groups.push(t.group());
                counts.push(0);
                groups.len() - 1
            }
        };
        if counts[g] < per_group {
            counts[g] += 1;
            out.push((g, t));
        }
    }
    out
}

/// Renders up to `per_group` demonstrations of each group of `data` (made
/// for `env` and `context`) as SVG text, 640 x 640 pixels.
pub fn render_svg(env: Env, context: Context, data: &Dataset, per_group: usize) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 640)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let picked = pick(data, per_group);
        match env {
            Env::GridWorld => {
                let map = match context {
                    Context::LatentPreferences => GridMap::LatentPreferences,
                    Context::ControlPrecision => GridMap::ControlPrecision,
                };
                let mut chart = ChartBuilder::on(&root)
                    .caption(format!("GridWorld, {}", context.name()), ("sans-serif", 20))
                    .margin(10)
                    .x_label_area_size(40)
                    .y_label_area_size(45)
                    .build_cartesian_2d(-0.5..(SIZE as f64 - 0.5), -0.5..(SIZE as f64 - 0.5))
                    .map_err(plot_err)?;
                chart
                    .configure_mesh()
                    .disable_mesh()
                    .x_desc("x (cell)")
                    .y_desc("y (cell)")
                    .draw()
                    .map_err(plot_err)?;
                let walls = (0..SIZE)
                    .flat_map(|x| (0..SIZE).map(move |y| (x, y)))
                    .filter(|c| !map.is_free(*c));
                chart
                    .draw_series(walls.map(|(x, y)| {
                        let (x, y) = (f64::from(x), f64::from(y));
                        Rectangle::new(
                            [(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)],
                            RGBColor(160, 160, 160).filled(),
                        )
                    }))
                    .map_err(plot_err)?;
                for (k, (g, t)) in picked.iter().enumerate() {
                    // Small offsets keep overlapping demos apart.
                    let off = (k as f64 % 7.0 - 3.0) * 0.05;
                    let mut pts: Vec<(f64, f64)> = t
                        .steps()
                        .iter()
                        .map(|s| (s.state[0] + off, s.state[1] + off))
                        .collect();
                    if let Some(last) = t.steps().last() {
                        pts.push((last.next_state[0] + off, last.next_state[1] + off));
                    }
                    chart
                        .draw_series(LineSeries::new(pts, COLORS[*g % 2].stroke_width(2)))
                        .map_err(plot_err)?;
                }
                chart
                    .draw_series([Circle::new(
                        (f64::from(GOAL.0), f64::from(GOAL.1)),
                        8,
                        GREEN.filled(),
                    )])
                    .map_err(plot_err)?;
            }
            Env::Goal | Env::Cup => {
                let arm = Gen3::new();
                let mut chart = ChartBuilder::on(&root)
                    .caption(
                        format!(
                            "{} {}: end effector from above (x, y), m",
                            env.name(),
                            context.name()
                        ),
                        ("sans-serif", 20),
                    )
                    .margin(10)
                    .x_label_area_size(35)
                    .y_label_area_size(45)
                    .build_cartesian_2d(0.3..0.9, -0.35..0.35)
                    .map_err(plot_err)?;
                chart
                    .configure_mesh()
                    .x_desc("x (m)")
                    .y_desc("y (m)")
                    .draw()
                    .map_err(plot_err)?;
                for (g, t) in &picked {
                    let mut pts = Vec::with_capacity(t.len());
                    for s in t.steps() {
                        let q = joints_from_slice(&s.state[..7])?;
                        let p = arm.position(&q);
                        pts.push((p.x, p.y));
                    }
                    chart
                        .draw_series(LineSeries::new(pts, COLORS[*g % 2].stroke_width(1)))
                        .map_err(plot_err)?;
                }
                if env == Env::Goal {
                    for (k, goal) in [Goal::Blue, Goal::Red].iter().enumerate() {
                        let [x, y] = goal.object();
                        chart
                            .draw_series([Circle::new((x, y), 10, COLORS[k].filled())])
                            .map_err(plot_err)?;
                    }
                } else {
                    let circle: Vec<(f64, f64)> = (0..=40)
                        .map(|i| {
                            let a = f64::from(i) / 40.0 * std::f64::consts::TAU;
                            (MUG[0] + MUG_RADIUS * a.cos(), MUG[1] + MUG_RADIUS * a.sin())
                        })
                        .collect();
                    chart
                        .draw_series(LineSeries::new(circle, BLACK.stroke_width(3)))
                        .map_err(plot_err)?;
                }
            }
        }
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

/// Writes [`render_svg`] to `path`, atomically.
pub fn plot_svg(
    env: Env,
    context: Context,
    data: &Dataset,
    per_group: usize,
    path: impl AsRef<Path>,
) -> Result<()> {
    let path = path.as_ref();
    let svg = render_svg(env, context, data, per_group)?;
    // Atomic: a reader never sees half a picture.
    teleop_data::write_atomic(path, |w| w.write_all(svg.as_bytes())).map_err(|e| Error::Plot {
        path: path.to_path_buf(),
        source: Box::new(e),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::{GenerateSpec, Who, generate};

    #[test]
    fn pictures_render_for_every_environment() {
        for env in [Env::GridWorld, Env::Goal, Env::Cup] {
            let mut spec = GenerateSpec::new(env, Context::LatentPreferences, Who::Train, 3);
            spec.counts = Some(crate::spec::Counts {
                first: 2,
                second: 2,
            });
            let data = generate(&spec).unwrap();
            let svg = render_svg(env, Context::LatentPreferences, &data, 2).unwrap();
            assert!(svg.starts_with("<svg") && svg.contains("polyline"));
        }
    }
}
