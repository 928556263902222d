//! Heat maps over a 2-D grid (the joystick uncertainty map, paper fig. 1).

use anyhow::Result;
use plotters::prelude::*;

use super::err;

/// One panel: a value per grid cell, row-major over `ys` then `xs`
/// (`values[j * xs.len() + i]` at `(xs[i], ys[j])`).
#[derive(Debug, Clone, PartialEq)]
pub struct MapPanel {
    /// Panel title (its colour range is appended).
    pub title: String,
    /// One value per cell.
    pub values: Vec<f64>,
}

/// The panels side by side (`columns` per row), each on its own viridis
/// scale from its smallest to its largest finite value; `marks` are points
/// drawn on every panel (e.g. the inputs the user actually gave).
pub fn heatmaps_svg(
    title: &str,
    xs: &[f64],
    ys: &[f64],
    panels: &[MapPanel],
    columns: usize,
    marks: &[(f64, f64)],
) -> Result<String> {
    let columns = columns.max(1);
    let rows = panels.len().div_ceil(columns).max(1);
    let (cell_w, cell_h) = (250u32, 250u32);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(
            &mut svg,
            (cell_w * columns as u32, cell_h * rows as u32 + 30),
        )
        .into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let root = root.titled(title, ("sans-serif", 17)).map_err(err)?;
        let areas = root.split_evenly((rows, columns));
        let step = |v: &[f64]| {
            if v.len() > 1 {
                (v[1] - v[0]).abs()
            } else {
                1.0
            }
        };
        let (dx, dy) = (step(xs), step(ys));
        let span = |v: &[f64], d: f64| {
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min) - d / 2.0;
            let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max) + d / 2.0;
            if lo.is_finite() && hi > lo {
                (lo, hi)
            } else {
                (0.0, 1.0)
            }
        };
        let (x0, x1) = span(xs, dx);
        let (y0, y1) = span(ys, dy);
        for (panel, area) in panels.iter().zip(areas.iter()) {
            let finite = panel.values.iter().copied().filter(|v| v.is_finite());
            let lo = finite.clone().fold(f64::INFINITY, f64::min);
            let hi = finite.fold(f64::NEG_INFINITY, f64::max);
            let mut chart = ChartBuilder::on(area)
                .caption(
                    format!("{} [{lo:.3}, {hi:.3}]", panel.title),
                    ("sans-serif", 12),
                )
                .margin(4)
                .x_label_area_size(18)
                .y_label_area_size(30)
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(err)?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_labels(3)
                .y_labels(3)
                .label_style(("sans-serif", 9))
                .draw()
                .map_err(err)?;
            let range = if hi > lo { hi - lo } else { 1.0 };
            let cells = ys
                .iter()
                .enumerate()
                .flat_map(|(j, &y)| xs.iter().enumerate().map(move |(i, &x)| (i, j, x, y)));
            chart
                .draw_series(cells.filter_map(|(i, j, x, y)| {
                    let v = *panel.values.get(j * xs.len() + i)?;
                    let color = if v.is_finite() {
                        ViridisRGB::get_color_normalized((v - lo) / range, 0.0, 1.0)
                    } else {
                        RGBColor(255, 255, 255)
                    };
                    Some(Rectangle::new(
                        [(x - dx / 2.0, y - dy / 2.0), (x + dx / 2.0, y + dy / 2.0)],
                        color.filled(),
                    ))
                }))
                .map_err(err)?;
            chart
                .draw_series(marks.iter().map(|&p| Circle::new(p, 3, WHITE.filled())))
                .map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}
