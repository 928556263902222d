//! Heat maps over a 2-D grid (the joystick uncertainty map, paper fig. 1).

use anyhow::Result;
use plotters::prelude::*;

use std::fmt::Write as _;

use super::err;
use super::raster::{Rgb, insert_before_end};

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
/// drawn on every panel (e.g. the inputs the user actually gave);
/// `axes` name the x and y axes with their units.
pub fn heatmaps_svg(
    title: &str,
    xs: &[f64],
    ys: &[f64],
    axes: (&str, &str),
    panels: &[MapPanel],
    columns: usize,
    marks: &[(f64, f64)],
) -> Result<String> {
    let columns = columns.max(1);
    let rows = panels.len().div_ceil(columns).max(1);
    let (cell_w, cell_h) = (250u32, 250u32);
    let mut svg = String::new();
    let mut overlay = String::new();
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
                .x_label_area_size(30)
                .y_label_area_size(40)
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(err)?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_labels(3)
                .y_labels(3)
                .x_desc(axes.0)
                .y_desc(axes.1)
                .label_style(("sans-serif", 9))
                .axis_desc_style(("sans-serif", 10))
                .draw()
                .map_err(err)?;
            let range = if hi > lo { hi - lo } else { 1.0 };
            // The cells as one PNG of a pixel per cell (raster.rs: thousands
            // of rectangles per panel made the report megabytes), placed on
            // the plotting area's pixels; the marks go on top of it.
            let (w, h) = (
                ((x1 - x0) / dx).round().max(1.0) as u32,
                ((y1 - y0) / dy).round().max(1.0) as u32,
            );
            let mut img = Rgb::new(w, h, [255, 255, 255]);
            for (j, &y) in ys.iter().enumerate() {
                for (i, &x) in xs.iter().enumerate() {
                    let Some(&v) = panel.values.get(j * xs.len() + i) else {
                        continue;
                    };
                    if !v.is_finite() {
                        continue;
                    }
                    let c = ViridisRGB::get_color_normalized((v - lo) / range, 0.0, 1.0);
                    // Row 0 of the image is the top of the panel (the largest y).
                    let (px, py) = ((x - x0) / dx - 0.5, (y1 - y) / dy - 0.5);
                    img.set(px.round() as u32, py.round() as u32, [c.0, c.1, c.2]);
                }
            }
            let (ax, ay) = chart.backend_coord(&(x0, y1));
            let (bx, by) = chart.backend_coord(&(x1, y0));
            overlay.push_str(&img.svg_image(ax, ay, bx - ax, by - ay)?);
            let mut seen = std::collections::HashSet::new();
            for p in marks {
                let (cx, cy) = chart.backend_coord(p);
                if seen.insert((cx, cy)) {
                    let _ = writeln!(
                        overlay,
                        "<circle cx=\"{cx}\" cy=\"{cy}\" r=\"3\" fill=\"#FFFFFF\"/>"
                    );
                }
            }
        }
        root.present().map_err(err)?;
    }
    insert_before_end(&mut svg, &overlay);
    Ok(svg)
}
