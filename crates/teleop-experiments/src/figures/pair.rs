//! The report's first-screen figure (issue 33, item 1): two users side by
//! side in rows, each with U_t against the threshold beta over their first
//! trajectory and the path with its flagged steps. Small enough to sit
//! beside the headline table.

use anyhow::Result;
use plotters::prelude::*;

use super::{BLUE, GREEN, GREY, ORANGE, RED, err, range, simplify};

/// One user's row of [`pair_svg`].
#[derive(Debug, Clone, PartialEq)]
pub struct PairRow {
    /// `Alice`, `Bob`.
    pub name: String,
    /// U_t per step of the first trajectory.
    pub uncertainty: Vec<f64>,
    /// Whether each step was flagged (U_t > beta).
    pub flagged: Vec<bool>,
    /// The path in the plane, one point per step.
    pub path: Vec<(f64, f64)>,
}

/// Each row: U_t over the steps with `beta` (solid black) and the flagged
/// steps as an orange band, then the path with flagged steps in orange;
/// `x_desc`/`y_desc` name the path's axes with their units.
pub fn pair_svg(
    title: &str,
    rows: &[PairRow],
    beta: f64,
    x_desc: &str,
    y_desc: &str,
) -> Result<String> {
    let mut svg = String::new();
    {
        let n_rows = rows.len().max(1);
        // Short rows: the figure shares the first screen with the scorecard.
        let height = 30 + 135 * n_rows as u32;
        let root = SVGBackend::with_string(&mut svg, (640, height)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let root = root.titled(title, ("sans-serif", 14)).map_err(err)?;
        let bands = root.split_evenly((n_rows, 1));
        for (row, band_area) in rows.iter().zip(bands.iter()) {
            let (left, right) = band_area.split_horizontally(460);
            let n = row.uncertainty.len().max(1) as f64;
            let (mut lo, mut hi) = range(row.uncertainty.iter().copied());
            if beta.is_finite() {
                lo = lo.min(beta * 0.9);
                hi = hi.max(beta * 1.1);
            }
            let share =
                row.flagged.iter().filter(|f| **f).count() as f64 / row.flagged.len().max(1) as f64;
            let mut chart = ChartBuilder::on(&left)
                .caption(
                    format!("{}: U_t, {:.0} % of steps flagged", row.name, 100.0 * share),
                    ("sans-serif", 12),
                )
                .margin(4)
                .x_label_area_size(26)
                .y_label_area_size(56)
                .build_cartesian_2d(0.0..n, lo..hi)
                .map_err(err)?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_desc("time (steps)")
                .y_desc("U_t (action units)")
                .x_labels(6)
                .y_labels(4)
                .label_style(("sans-serif", 10))
                .axis_desc_style(("sans-serif", 11))
                .draw()
                .map_err(err)?;
            let strip = (hi - lo) * 0.06;
            chart
                .draw_series(
                    simplify::runs(row.flagged.iter().copied())
                        .into_iter()
                        .filter(|r| r.2)
                        .map(|(a, b, _)| {
                            Rectangle::new(
                                [(a as f64, lo), (b as f64, lo + strip)],
                                ORANGE.mix(0.7).filled(),
                            )
                        }),
                )
                .map_err(err)?;
            let columns = chart.plotting_area().dim_in_pixel().0 as usize;
            // Unbounded steps (an infinite U_t) are gaps in the line.
            let line: Vec<(f64, f64)> = row
                .uncertainty
                .iter()
                .enumerate()
                .map(|(t, u)| (t as f64, *u))
                .collect();
            for segment in line.split(|p| !p.1.is_finite()) {
                if !segment.is_empty() {
                    chart
                        .draw_series(LineSeries::new(
                            simplify::decimate(segment, 0.0, n, columns),
                            RED.stroke_width(2),
                        ))
                        .map_err(err)?;
                }
            }
            if beta.is_finite() {
                chart
                    .draw_series(LineSeries::new(
                        [(0.0, beta), (n, beta)],
                        BLACK.stroke_width(1),
                    ))
                    .map_err(err)?;
            }
            let (x0, x1) = range(row.path.iter().map(|p| p.0));
            let (y0, y1) = range(row.path.iter().map(|p| p.1));
            // Equal scales on both axes, so the path's shape is true.
            let half = (x1 - x0).max(y1 - y0) / 2.0;
            let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
            let mut chart = ChartBuilder::on(&right)
                .caption(format!("{}: path", row.name), ("sans-serif", 12))
                .margin(4)
                .x_label_area_size(26)
                .y_label_area_size(44)
                .build_cartesian_2d(cx - half..cx + half, cy - half..cy + half)
                .map_err(err)?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_desc(x_desc)
                .y_desc(y_desc)
                .x_labels(3)
                .y_labels(3)
                .label_style(("sans-serif", 9))
                .axis_desc_style(("sans-serif", 10))
                .draw()
                .map_err(err)?;
            let mut line = row.path.clone();
            line.dedup_by_key(|p| chart.backend_coord(p));
            chart
                .draw_series(LineSeries::new(line, GREY.stroke_width(1)))
                .map_err(err)?;
            for (want, color, r) in [(false, BLUE, 2), (true, ORANGE, 3)] {
                let pts: Vec<(f64, f64)> = row
                    .path
                    .iter()
                    .zip(&row.flagged)
                    .filter(|(_, f)| **f == want)
                    .map(|(p, _)| *p)
                    .collect();
                chart
                    .draw_series(
                        simplify::one_per_pixel(&pts, |p| chart.backend_coord(&p))
                            .into_iter()
                            .map(|p| Circle::new(p, r, color.filled())),
                    )
                    .map_err(err)?;
            }
            if let Some(first) = row.path.first() {
                chart
                    .draw_series([Circle::new(*first, 4, GREEN.filled())])
                    .map_err(err)?;
            }
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_user_has_both_panels_with_labelled_axes() {
        let row = |name: &str, flag: bool| PairRow {
            name: name.into(),
            uncertainty: vec![0.1, 0.3, f64::INFINITY, 0.2],
            flagged: vec![false, flag, true, false],
            path: vec![(0.0, 0.0), (0.1, 0.1), (0.2, 0.1), (0.3, 0.0)],
        };
        let svg = pair_svg(
            "goal/latent_prefs",
            &[row("Alice", false), row("Bob", true)],
            0.25,
            "x (m)",
            "y (m)",
        )
        .unwrap();
        assert!(svg.contains("Alice: U_t, 25 % of steps flagged"), "{svg}");
        assert!(svg.contains("Bob: U_t, 50 % of steps flagged"));
        assert!(svg.contains("Bob: path"));
        assert_eq!(svg.matches("U_t (action units)").count(), 2);
        assert_eq!(svg.matches("\nx (m)\n").count(), 2, "{svg}");
    }
}
