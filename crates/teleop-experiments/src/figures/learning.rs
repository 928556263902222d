//! The controller learning its user over a session (issue 32): four panels
//! over the session's steps, one line per query arm (its mean over seeds)
//! with a band of one standard deviation.

use anyhow::Result;
use plotters::prelude::*;

use super::{BLUE, GREEN, GREY, ORANGE, RED, err, legend, range};

/// One arm's line in every panel: per bin, `(mean, sd)` of each panel's
/// quantity, in the order of [`learning_svg`]'s `panels`.
pub struct LearningSeries {
    /// Legend name.
    pub name: String,
    /// Bin centres, as a fraction of the session's steps.
    pub x: Vec<f64>,
    /// Per panel, per bin: mean and SD over seeds.
    pub y: Vec<Vec<(f64, f64)>>,
}

/// A panel: its y-axis description and an optional target line.
pub struct LearningPanel {
    /// The y-axis, with its unit.
    pub y_desc: String,
    /// A dashed horizontal line (coverage's 1 - alpha, the label budget).
    pub target: Option<f64>,
    /// A share of the steps: its band is clipped to [0, 1].
    pub share: bool,
}

const COLORS: [RGBColor; 4] = [GREY, BLUE, ORANGE, GREEN];

/// Panels side by side in a 2 x 2 grid, x the fraction of the session's
/// steps; each arm's mean as a line and mean -+ SD as a light band.
pub fn learning_svg(
    title: &str,
    panels: &[LearningPanel],
    series: &[LearningSeries],
) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let root = root.titled(title, ("sans-serif", 16)).map_err(err)?;
        let cells = root.split_evenly((2, 2));
        for (p, (panel, area)) in panels.iter().zip(cells.iter()).enumerate() {
            let clip = |y: f64| if panel.share { y.clamp(0.0, 1.0) } else { y };
            let (lo, hi) = range(
                series
                    .iter()
                    .flat_map(|s| {
                        s.y[p]
                            .iter()
                            .flat_map(|(m, sd)| [clip(m - sd), clip(m + sd)])
                    })
                    .chain(panel.target),
            );
            let lo = if lo > 0.0 && lo < 0.5 * hi { 0.0 } else { lo };
            let mut chart = ChartBuilder::on(area)
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(52)
                .build_cartesian_2d(0.0..1.0, lo..hi)
                .map_err(err)?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_desc("fraction of the session's steps")
                .y_desc(panel.y_desc.as_str())
                .draw()
                .map_err(err)?;
            for (k, s) in series.iter().enumerate() {
                let color = COLORS[k % COLORS.len()];
                let band: Vec<(f64, f64)> =
                    s.x.iter()
                        .zip(&s.y[p])
                        .map(|(x, (m, sd))| (*x, clip(m + sd)))
                        .chain(
                            s.x.iter()
                                .zip(&s.y[p])
                                .rev()
                                .map(|(x, (m, sd))| (*x, clip(m - sd))),
                        )
                        .filter(|q| q.1.is_finite())
                        .collect();
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        band,
                        color.mix(0.15).filled(),
                    )))
                    .map_err(err)?;
                let line: Vec<(f64, f64)> =
                    s.x.iter()
                        .zip(&s.y[p])
                        .map(|(x, (m, _))| (*x, *m))
                        .filter(|q| q.1.is_finite())
                        .collect();
                let drawn = chart
                    .draw_series(LineSeries::new(line, color.stroke_width(2)).point_size(2))
                    .map_err(err)?;
                if p == 0 {
                    drawn.label(s.name.clone()).legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 15, y)], color.stroke_width(2))
                    });
                }
            }
            if let Some(t) = panel.target {
                chart
                    .draw_series(DashedLineSeries::new(
                        [(0.0, t), (1.0, t)],
                        6,
                        4,
                        RED.stroke_width(1),
                    ))
                    .map_err(err)?;
            }
            if p == 0 {
                legend(&mut chart, SeriesLabelPosition::UpperRight, 0.85)?;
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
    fn every_arm_and_panel_is_drawn() {
        let panels: Vec<LearningPanel> = ["error (rad/s)", "flagged", "coverage", "labels"]
            .iter()
            .map(|d| LearningPanel {
                y_desc: d.to_string(),
                target: None,
                share: false,
            })
            .collect();
        let series = vec![
            LearningSeries {
                name: "arm one".into(),
                x: vec![0.05, 0.15],
                y: vec![vec![(1.0, 0.1), (0.5, 0.1)]; 4],
            },
            LearningSeries {
                name: "arm two".into(),
                x: vec![0.05, 0.15],
                y: vec![vec![(1.0, f64::NAN), (0.9, 0.0)]; 4],
            },
        ];
        let svg = learning_svg("t", &panels, &series).expect("drawn");
        for s in [
            "arm one",
            "arm two",
            "error (rad/s)",
            "coverage",
            "fraction of the session",
        ] {
            assert!(svg.contains(s), "{s}");
        }
    }
}
