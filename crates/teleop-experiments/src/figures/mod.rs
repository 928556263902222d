//! SVG figures of a replay: calibration state over time, intervals against
//! the truth, the path with flagged steps, and coverage bars.

use anyhow::{Result, anyhow};
use plotters::prelude::*;

use crate::replay::TraceRow;

mod compact;
mod figure;
mod learning;
mod maps;
mod pair;
mod raster;
mod simplify;
mod timeline;
pub(crate) use compact::compact_svg;
pub use figure::{Figure, FigureGroup};
pub use learning::{LearningPanel, LearningSeries, learning_svg};
pub use maps::{MapPanel, heatmaps_svg};
pub use pair::{PairRow, pair_svg};
pub use timeline::{
    TradeoffSeries, flag_timeline_svg, labels_tradeoff_svg, residuals_svg, rolling_coverage_svg,
    strip_svg,
};

const BLUE: RGBColor = RGBColor(31, 119, 180);
const ORANGE: RGBColor = RGBColor(255, 127, 14);
const RED: RGBColor = RGBColor(214, 39, 40);
const PINK: RGBColor = RGBColor(227, 119, 194);
const GREY: RGBColor = RGBColor(150, 150, 150);
const GREEN: RGBColor = RGBColor(44, 160, 44);

type Chart<'a, 'b> = ChartContext<
    'a,
    SVGBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;
type Field = Box<dyn Fn(&TraceRow) -> f64>;

/// A threshold drawn across the U_t panel.
#[derive(Debug, Clone, PartialEq)]
pub struct BetaLine {
    /// `the paper's beta`, `derived beta`.
    pub name: String,
    /// Its value.
    pub value: f64,
}

/// Side of the GridWorld map in cells: its plots span -0.5 to this.
const GRID_EXTENT: f64 = 24.5;

pub(crate) fn err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("drawing a figure: {e}")
}

/// The dashed black target line from `x = 0` to `x_end`, with its legend
/// entry.
fn target_line(chart: &mut Chart<'_, '_>, x_end: f64, target: f64) -> Result<()> {
    chart
        .draw_series(DashedLineSeries::new(
            [(0.0, target), (x_end, target)],
            6,
            4,
            BLACK.stroke_width(1),
        ))
        .map_err(err)?
        .label(format!("target {target}"))
        .legend(|(x, y)| PathElement::new([(x, y), (x + 15, y)], BLACK));
    Ok(())
}

/// The series legend at `position` on a white box of opacity `fill`.
fn legend<'a, 'b: 'a>(
    chart: &mut Chart<'a, 'b>,
    position: SeriesLabelPosition,
    fill: f64,
) -> Result<()> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(fill))
        .border_style(GREY)
        .position(position)
        .draw()
        .map_err(err)
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    (lo - pad, hi + pad)
}

/// alpha_t, lambda_t and U_t over one trajectory, with the thresholds
/// `lines` and the flagged steps marked (paper figs. 3-6, right).
pub fn calibration_state_svg(
    title: &str,
    rows: &[&TraceRow],
    lines: &[BetaLine],
) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (720, 520)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let root = root.titled(title, ("sans-serif", 18)).map_err(err)?;
        let panels = root.split_evenly((3, 1));
        let n = rows.len().max(1) as f64;
        let series: [(&str, Field, RGBColor); 3] = [
            ("alpha_t", Box::new(|r: &TraceRow| r.alpha), BLUE),
            ("lambda_t", Box::new(|r: &TraceRow| r.lambda), ORANGE),
            ("U_t", Box::new(|r: &TraceRow| r.uncertainty), RED),
        ];
        // The panels' axes with their units: alpha_t is a probability,
        // lambda_t scales the score, U_t is in the action's units (eq. 11).
        let units = [
            "alpha_t (probability)",
            "lambda_t (score units)",
            "U_t (action units)",
        ];
        for ((panel, (name, f, color)), desc) in panels.iter().zip(series).zip(units) {
            let vals: Vec<(f64, f64)> = rows
                .iter()
                .enumerate()
                .map(|(i, r)| (i as f64, f(r)))
                .collect();
            let (mut lo, mut hi) = range(vals.iter().map(|v| v.1));
            if name == "U_t" {
                for l in lines.iter().filter(|l| l.value.is_finite()) {
                    lo = lo.min(l.value * 0.9);
                    hi = hi.max(l.value * 1.1);
                }
            }
            let mut chart = ChartBuilder::on(panel)
                .margin(6)
                .x_label_area_size(32)
                .y_label_area_size(60)
                .build_cartesian_2d(0.0..n, lo..hi)
                .map_err(err)?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_desc("time (steps)")
                .y_desc(desc)
                .x_labels(8)
                .y_labels(4)
                .draw()
                .map_err(err)?;
            // Flagged steps as a band along the bottom of every panel.
            let band = (hi - lo) * 0.04;
            chart
                .draw_series(
                    simplify::runs(rows.iter().map(|r| r.flagged))
                        .into_iter()
                        .filter(|run| run.2)
                        .map(|(a, b, _)| {
                            Rectangle::new(
                                [(a as f64, lo), (b as f64, lo + band)],
                                ORANGE.mix(0.6).filled(),
                            )
                        }),
                )
                .map_err(err)?;
            let columns = chart.plotting_area().dim_in_pixel().0 as usize;
            // Unbounded steps (infinite lambda or U) are drawn as gaps.
            let mut segment = Vec::new();
            for (x, y) in vals {
                if y.is_finite() {
                    segment.push((x, y));
                } else if !segment.is_empty() {
                    chart
                        .draw_series(LineSeries::new(
                            simplify::decimate(&std::mem::take(&mut segment), 0.0, n, columns),
                            color.stroke_width(2),
                        ))
                        .map_err(err)?;
                }
            }
            if !segment.is_empty() {
                chart
                    .draw_series(LineSeries::new(
                        simplify::decimate(&segment, 0.0, n, columns),
                        color.stroke_width(2),
                    ))
                    .map_err(err)?;
            }
            if name == "U_t" && !lines.is_empty() {
                for (k, l) in lines.iter().enumerate() {
                    // The threshold the band flags at is solid, the others dashed.
                    let style = if k == 0 { BLACK } else { GREY };
                    let ends = [(0.0, l.value), (n, l.value)];
                    let drawn = if k == 0 {
                        chart.draw_series(LineSeries::new(ends, style.stroke_width(1)))
                    } else {
                        chart.draw_series(DashedLineSeries::new(ends, 6, 4, style.stroke_width(1)))
                    };
                    drawn
                        .map_err(err)?
                        .label(format!("{} = {:.4}", l.name, l.value))
                        .legend(move |(x, y)| PathElement::new([(x, y), (x + 15, y)], style));
                }
                legend(&mut chart, SeriesLabelPosition::UpperRight, 0.8)?;
            }
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// Calibrated (ACQR) and uncalibrated (QR) intervals of joint `dim` against
/// the intended action over one trajectory (paper fig. 8); `y_desc` names
/// the action with its unit. With no `uncalibrated` rows only the
/// calibrated band is drawn (a replay of one method).
pub fn intervals_svg(
    title: &str,
    calibrated: &[&TraceRow],
    uncalibrated: &[&TraceRow],
    dim: usize,
    y_desc: &str,
) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (720, 360)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let n = calibrated.len().max(1) as f64;
        let (lo, hi) = range(
            calibrated
                .iter()
                .chain(uncalibrated)
                .flat_map(|r| [r.lower[dim], r.upper[dim], r.truth[dim]]),
        );
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..n, lo..hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("time (steps)")
            .y_desc(y_desc)
            .draw()
            .map_err(err)?;
        let band = |rows: &[&TraceRow],
                    color: RGBColor,
                    label: &str,
                    chart: &mut Chart<'_, '_>|
         -> Result<()> {
            let finite: Vec<(usize, f64, f64)> = rows
                .iter()
                .enumerate()
                .filter(|(_, r)| r.lower[dim].is_finite() && r.upper[dim].is_finite())
                .map(|(i, r)| (i, r.lower[dim], r.upper[dim]))
                .collect();
            let columns = chart.plotting_area().dim_in_pixel().0 as usize;
            chart
                .draw_series(simplify::band(&finite, n, columns).into_iter().map(
                    |(a, b, lo, hi)| Rectangle::new([(a, lo), (b, hi)], color.mix(0.35).filled()),
                ))
                .map_err(err)?
                .label(label)
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 15, y + 5)], color.mix(0.5).filled())
                });
            Ok(())
        };
        // Alone (a replay of one method, whatever it is), the band is just "calibrated".
        let name = if uncalibrated.is_empty() {
            "calibrated interval"
        } else {
            "calibrated (ACQR)"
        };
        band(calibrated, ORANGE, name, &mut chart)?;
        if !uncalibrated.is_empty() {
            band(uncalibrated, PINK, "uncalibrated (QR)", &mut chart)?;
        }
        let truth: Vec<(f64, f64)> = calibrated
            .iter()
            .enumerate()
            .map(|(i, r)| (i as f64 + 0.5, r.truth[dim]))
            .collect();
        let columns = chart.plotting_area().dim_in_pixel().0 as usize;
        chart
            .draw_series(LineSeries::new(
                simplify::decimate(&truth, 0.0, n, columns),
                BLACK.stroke_width(2),
            ))
            .map_err(err)?
            .label("intended action")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 15, y)], BLACK.stroke_width(2)));
        legend(&mut chart, SeriesLabelPosition::UpperRight, 0.8)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// A 2-D path (GridWorld cells or the end effector seen from above) with
/// flagged steps in orange, unflagged in blue; `walls`, for GridWorld, are
/// the cells that cannot be entered (drawn grey on the 25 x 25 map).
pub fn path_svg(
    title: &str,
    points: &[(f64, f64)],
    flagged: &[bool],
    x_desc: &str,
    y_desc: &str,
    walls: Option<&[(f64, f64)]>,
) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (520, 520)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (xr, yr) = match walls {
            Some(_) => ((-0.5, GRID_EXTENT), (-0.5, GRID_EXTENT)),
            None => {
                let (x0, x1) = range(points.iter().map(|p| p.0));
                let (y0, y1) = range(points.iter().map(|p| p.1));
                let half = ((x1 - x0).max(y1 - y0)) / 2.0;
                let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
                ((cx - half, cx + half), (cy - half, cy + half))
            }
        };
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(50)
            .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(x_desc)
            .y_desc(y_desc)
            .draw()
            .map_err(err)?;
        draw_walls(&mut chart, walls.unwrap_or_default())?;
        // A path may revisit a pixel: only consecutive repeats go.
        let mut line = points.to_vec();
        line.dedup_by_key(|p| chart.backend_coord(p));
        chart
            .draw_series(LineSeries::new(line, GREY.stroke_width(1)))
            .map_err(err)?;
        let marks = |want: bool| -> Vec<(f64, f64)> {
            let pts: Vec<(f64, f64)> = points
                .iter()
                .zip(flagged)
                .filter(|(_, f)| **f == want)
                .map(|(p, _)| *p)
                .collect();
            simplify::one_per_pixel(&pts, |p| chart.backend_coord(&p))
        };
        let (certain, uncertain) = (marks(false), marks(true));
        chart
            .draw_series(
                certain
                    .into_iter()
                    .map(|p| Circle::new(p, 3, BLUE.filled())),
            )
            .map_err(err)?
            .label("certain")
            .legend(|(x, y)| Circle::new((x + 7, y), 4, BLUE.filled()));
        chart
            .draw_series(
                uncertain
                    .into_iter()
                    .map(|p| Circle::new(p, 4, ORANGE.filled())),
            )
            .map_err(err)?
            .label("flagged: U > beta")
            .legend(|(x, y)| Circle::new((x + 7, y), 4, ORANGE.filled()));
        if let Some(first) = points.first() {
            chart
                .draw_series([Circle::new(*first, 6, GREEN.filled())])
                .map_err(err)?;
        }
        legend(&mut chart, SeriesLabelPosition::LowerRight, 0.8)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// Several 2-D paths on the GridWorld map (a D_train panel): each path in the
/// colour of its group (`0` blue, `1` red), `walls` grey.
pub fn grid_paths_svg(
    title: &str,
    paths: &[(usize, Vec<(f64, f64)>)],
    walls: &[(f64, f64)],
) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (520, 520)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(40)
            .build_cartesian_2d(-0.5..GRID_EXTENT, -0.5..GRID_EXTENT)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x (cell)")
            .y_desc("y (cell)")
            .draw()
            .map_err(err)?;
        draw_walls(&mut chart, walls)?;
        for (k, (group, pts)) in paths.iter().enumerate() {
            // Small offsets keep overlapping demonstrations apart.
            let off = (k % 7) as f64 * 0.05 - 0.15;
            let color = if *group == 0 { BLUE } else { RED };
            chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|(x, y)| (x + off, y + off)),
                    color.mix(0.6).stroke_width(2),
                ))
                .map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// The x-axis labels of a chart with one unit-wide slot per group: the
/// group's name at the middle of its slot, nothing elsewhere.
pub(crate) fn group_labels(names: Vec<String>) -> impl Fn(&f64) -> String {
    move |x| {
        let i = x.floor() as usize;
        if (x - i as f64 - 0.5).abs() < 0.26 {
            names.get(i).cloned().unwrap_or_default()
        } else {
            String::new()
        }
    }
}

/// GridWorld cells that cannot be entered, as grey squares.
fn draw_walls(chart: &mut Chart<'_, '_>, walls: &[(f64, f64)]) -> Result<()> {
    chart
        .draw_series(walls.iter().map(|&(x, y)| {
            Rectangle::new(
                [(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)],
                RGBColor(200, 200, 200).filled(),
            )
        }))
        .map_err(err)?;
    Ok(())
}

/// Grouped bars: one group per label, one bar per series, values in [0, 1],
/// with a dashed target line.
pub fn bars_svg(
    title: &str,
    groups: &[String],
    series: &[(String, Vec<f64>)],
    target: f64,
) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (720, 380)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let n = groups.len().max(1);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..n as f64, 0.0..1.3)
            .map_err(err)?;
        let labels = group_labels(groups.to_vec());
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(n * 2 + 1)
            .x_label_formatter(&labels)
            .y_desc("coverage (fraction of steps)")
            .draw()
            .map_err(err)?;
        let colors = [PINK, ORANGE, BLUE, GREEN, RED];
        let k = series.len().max(1) as f64;
        for (s, (name, values)) in series.iter().enumerate() {
            let color = colors[s % colors.len()];
            chart
                .draw_series(values.iter().enumerate().map(|(g, v)| {
                    let x0 = g as f64 + 0.1 + 0.8 * s as f64 / k;
                    Rectangle::new([(x0, 0.0), (x0 + 0.8 / k, *v)], color.filled())
                }))
                .map_err(err)?
                .label(name.clone())
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 15, y + 5)], color.filled())
                });
        }
        target_line(&mut chart, n as f64, target)?;
        legend(&mut chart, SeriesLabelPosition::UpperRight, 0.85)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}
