//! Figures over time and over trajectories: the per-scheme flag timelines
//! (paper figs. 5 and 11, middle), rolling coverage, and the distribution of
//! per-trajectory coverage.

use anyhow::Result;
use plotters::prelude::*;

use super::{BLUE, GREEN, GREY, ORANGE, PINK, RED, err, group_labels, legend, target_line};

const SERIES: [RGBColor; 5] = [ORANGE, PINK, BLUE, GREEN, RED];

/// One row per labelled sequence (e.g. an input scheme), one cell per step:
/// orange where flagged, light grey where not.
pub fn flag_timeline_svg(title: &str, rows: &[(String, Vec<bool>)]) -> Result<String> {
    let mut svg = String::new();
    {
        let height = 70 + 34 * rows.len().max(1) as u32;
        let root = SVGBackend::with_string(&mut svg, (720, height)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let steps = rows.iter().map(|r| r.1.len()).max().unwrap_or(1).max(1) as f64;
        let n = rows.len().max(1) as f64;
        let names: Vec<String> = rows.iter().map(|r| r.0.clone()).collect();
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(26)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..steps, 0.0..n)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("time (steps)")
            .y_labels(rows.len() * 2 + 1)
            .y_label_formatter(&move |y| {
                let i = y.floor() as usize;
                if (y - i as f64 - 0.5).abs() < 0.26 {
                    // Row 0 at the top, as read.
                    names
                        .get(names.len().saturating_sub(1 + i))
                        .cloned()
                        .unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .draw()
            .map_err(err)?;
        for (k, (_, flags)) in rows.iter().enumerate() {
            let y = n - 1.0 - k as f64;
            chart
                .draw_series(
                    super::simplify::runs(flags.iter().copied())
                        .into_iter()
                        .map(|(a, b, f)| {
                            let color = if f {
                                ORANGE.filled()
                            } else {
                                RGBColor(225, 225, 225).filled()
                            };
                            Rectangle::new([(a as f64, y + 0.15), (b as f64, y + 0.85)], color)
                        }),
                )
                .map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// Lines of coverage over time (each a rolling window), with the target.
pub fn rolling_coverage_svg(
    title: &str,
    series: &[(String, Vec<f64>)],
    target: f64,
) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (720, 340)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let steps = series.iter().map(|s| s.1.len()).max().unwrap_or(1).max(1) as f64;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(26)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..steps, 0.0..1.05)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("time (steps)")
            .y_desc("rolling coverage (fraction of steps)")
            .draw()
            .map_err(err)?;
        for (k, (name, values)) in series.iter().enumerate() {
            let color = SERIES[k % SERIES.len()];
            let line: Vec<(f64, f64)> = values
                .iter()
                .enumerate()
                .map(|(t, v)| (t as f64, *v))
                .collect();
            let columns = chart.plotting_area().dim_in_pixel().0 as usize;
            chart
                .draw_series(LineSeries::new(
                    super::simplify::decimate(&line, 0.0, steps, columns),
                    color.stroke_width(2),
                ))
                .map_err(err)?
                .label(name.clone())
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 15, y)], color.stroke_width(2))
                });
        }
        target_line(&mut chart, steps, target)?;
        legend(&mut chart, SeriesLabelPosition::LowerRight, 0.85)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// One column of dots per group (each dot a trajectory's coverage, spread
/// sideways by a fixed pattern so equal values stay visible), the median as
/// a black bar, and the target line.
pub fn strip_svg(title: &str, groups: &[(String, Vec<f64>)], target: f64) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (720, 360)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let n = groups.len().max(1);
        let names: Vec<String> = groups.iter().map(|g| g.0.clone()).collect();
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..n as f64, 0.0..1.05)
            .map_err(err)?;
        let labels = group_labels(names);
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(n * 2 + 1)
            .x_label_formatter(&labels)
            .y_desc("coverage (fraction of a trajectory's steps)")
            .draw()
            .map_err(err)?;
        for (g, (_, values)) in groups.iter().enumerate() {
            chart
                .draw_series(values.iter().enumerate().map(|(k, v)| {
                    let spread = ((k * 37) % 29) as f64 / 29.0 - 0.5;
                    Circle::new(
                        (g as f64 + 0.5 + 0.6 * spread, *v),
                        2,
                        BLUE.mix(0.5).filled(),
                    )
                }))
                .map_err(err)?;
            let mut sorted = values.clone();
            sorted.sort_by(f64::total_cmp);
            if let Some(m) = sorted.get(sorted.len().saturating_sub(1) / 2) {
                chart
                    .draw_series(LineSeries::new(
                        [(g as f64 + 0.15, *m), (g as f64 + 0.85, *m)],
                        BLACK.stroke_width(3),
                    ))
                    .map_err(err)?;
            }
        }
        chart
            .draw_series(DashedLineSeries::new(
                [(0.0, target), (n as f64, target)],
                6,
                4,
                GREY.stroke_width(1),
            ))
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// One curve or point set of [`labels_tradeoff_svg`].
pub struct TradeoffSeries {
    /// Legend name.
    pub name: String,
    /// `(fraction of steps labelled, coverage over every step)` points.
    pub points: Vec<(f64, f64)>,
    /// Colour index (one per method).
    pub color: usize,
    /// Dashed line (another policy of the same method).
    pub dashed: bool,
    /// Markers only, no line (a policy with one setting).
    pub markers: bool,
}

/// Coverage over every step against the fraction of steps labelled, one
/// curve per method and policy, with the target.
pub fn labels_tradeoff_svg(title: &str, series: &[TradeoffSeries], target: f64) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (720, 380)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let low = series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.1))
            .filter(|y| y.is_finite())
            .fold(0.8f64, f64::min)
            .max(0.0)
            - 0.02;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..1.02, low..1.01)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("fraction of steps labelled (labels / steps)")
            .y_desc("coverage (fraction of every step)")
            .draw()
            .map_err(err)?;
        for s in series {
            let color = SERIES[s.color % SERIES.len()];
            let pts: Vec<(f64, f64)> = s
                .points
                .iter()
                .copied()
                .filter(|p| p.1.is_finite())
                .collect();
            let style = color.stroke_width(2);
            let anno = if s.markers {
                chart
                    .draw_series(pts.iter().map(|&p| Cross::new(p, 6, style)))
                    .map_err(err)?
            } else if s.dashed {
                chart
                    .draw_series(DashedLineSeries::new(pts.clone(), 5, 4, style))
                    .map_err(err)?
            } else {
                chart
                    .draw_series(LineSeries::new(pts.clone(), style).point_size(3))
                    .map_err(err)?
            };
            let (dashed, markers) = (s.dashed, s.markers);
            anno.label(s.name.clone()).legend(move |(x, y)| {
                if markers {
                    Cross::new((x + 7, y), 4, color.stroke_width(2)).into_dyn()
                } else if dashed {
                    PathElement::new([(x, y), (x + 5, y)], color.stroke_width(2)).into_dyn()
                } else {
                    PathElement::new([(x, y), (x + 15, y)], color.stroke_width(2)).into_dyn()
                }
            });
        }
        target_line(&mut chart, 1.02, target)?;
        legend(&mut chart, SeriesLabelPosition::LowerRight, 0.85)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// A fitted annotator's residuals (label minus the model's one-step mean),
/// one panel per stick axis over the annotated steps, each step a dot
/// coloured by the part of the model that most likely produced it: blue an
/// ordinary click, red a lapse, grey a hold (the label repeated).
pub fn residuals_svg(title: &str, steps: &[teleop_sim::annotator::StepResidual]) -> Result<String> {
    use teleop_sim::annotator::StepKind;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (720, 480)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let root = root.titled(title, ("sans-serif", 16)).map_err(err)?;
        let panels = root.split_evenly((2, 1));
        let n = steps.len().max(1) as f64;
        let kinds = [
            (StepKind::Click, BLUE, "click"),
            (StepKind::Lapse, RED, "lapse"),
            (StepKind::Hold, GREY, "hold (label repeated)"),
        ];
        for (axis, panel) in panels.iter().enumerate() {
            let (lo, hi) = super::range(steps.iter().map(|s| s.residual[axis]));
            let mut chart = ChartBuilder::on(panel)
                .caption(format!("stick axis u{axis}"), ("sans-serif", 13))
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(64)
                .build_cartesian_2d(0.0..n, lo..hi)
                .map_err(err)?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_desc("time (steps)")
                .y_desc("residual (stick units)")
                .draw()
                .map_err(err)?;
            chart
                .draw_series(DashedLineSeries::new(
                    [(0.0, 0.0), (n, 0.0)],
                    6,
                    4,
                    BLACK.stroke_width(1),
                ))
                .map_err(err)?;
            for (kind, color, name) in kinds {
                chart
                    .draw_series(
                        steps
                            .iter()
                            .enumerate()
                            .filter(|(_, s)| s.kind == kind)
                            .map(|(t, s)| {
                                Circle::new((t as f64, s.residual[axis]), 2, color.filled())
                            }),
                    )
                    .map_err(err)?
                    .label(name)
                    .legend(move |(x, y)| Circle::new((x + 7, y), 3, color.filled()));
            }
            legend(&mut chart, SeriesLabelPosition::UpperRight, 0.85)?;
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}
