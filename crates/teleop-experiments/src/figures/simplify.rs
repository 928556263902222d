//! No more points than pixels: what a figure draws is reduced to what its
//! plotting area can show, so a report of long runs stays small (issue 33).
//!
//! - A line over more steps than its area has pixel columns keeps, per
//!   column, the first, lowest, highest and last point: the drawn envelope is
//!   the same at that resolution.
//! - A band (one interval per step) becomes one rectangle per column, the
//!   union of its steps' intervals.
//! - Equal neighbours (a flag timeline's steps) become one run.
//! - Marks that land on the same pixel are drawn once.

use std::collections::HashSet;

/// Runs of equal values: `(start, end, value)` with `end` exclusive.
pub(crate) fn runs<T: PartialEq + Copy>(
    values: impl IntoIterator<Item = T>,
) -> Vec<(usize, usize, T)> {
    let mut out: Vec<(usize, usize, T)> = Vec::new();
    for (i, v) in values.into_iter().enumerate() {
        match out.last_mut() {
            Some(last) if last.2 == v && last.1 == i => last.1 = i + 1,
            _ => out.push((i, i + 1, v)),
        }
    }
    out
}

/// The pixel column of `x` on an area `columns` wide spanning `x0..x1`.
fn column(x: f64, x0: f64, x1: f64, columns: usize) -> usize {
    let f = if x1 > x0 { (x - x0) / (x1 - x0) } else { 0.0 };
    ((f * columns as f64).floor().max(0.0) as usize).min(columns.saturating_sub(1))
}

/// `points` (in order of x) reduced to at most four per pixel column: the
/// first, lowest, highest and last, in their order. Unchanged when there are
/// no more points than twice the columns.
pub(crate) fn decimate(points: &[(f64, f64)], x0: f64, x1: f64, columns: usize) -> Vec<(f64, f64)> {
    if columns == 0 || points.len() <= 2 * columns {
        return points.to_vec();
    }
    let mut out = Vec::with_capacity(4 * columns);
    let mut start = 0;
    while start < points.len() {
        let c = column(points[start].0, x0, x1, columns);
        let mut end = start + 1;
        while end < points.len() && column(points[end].0, x0, x1, columns) == c {
            end += 1;
        }
        let run = &points[start..end];
        let by_y = |a: &&(f64, f64), b: &&(f64, f64)| a.1.total_cmp(&b.1);
        let lo = run
            .iter()
            .enumerate()
            .min_by(|a, b| by_y(&a.1, &b.1))
            .map(|x| x.0);
        let hi = run
            .iter()
            .enumerate()
            .max_by(|a, b| by_y(&a.1, &b.1))
            .map(|x| x.0);
        let mut keep: Vec<usize> = [Some(0), lo, hi, Some(run.len() - 1)]
            .into_iter()
            .flatten()
            .collect();
        keep.sort_unstable();
        keep.dedup();
        out.extend(keep.into_iter().map(|k| run[k]));
        start = end;
    }
    out
}

/// Per-step intervals `(step, lower, upper)` (step `i` spans `i..i + 1`)
/// as rectangles `(x_start, x_end, lower, upper)`: one per step when they
/// fit, else one per pixel column holding the union of its steps.
pub(crate) fn band(
    steps: &[(usize, f64, f64)],
    n: f64,
    columns: usize,
) -> Vec<(f64, f64, f64, f64)> {
    if columns == 0 || steps.len() <= columns {
        return steps
            .iter()
            .map(|&(i, lo, hi)| (i as f64, i as f64 + 1.0, lo, hi))
            .collect();
    }
    let mut out: Vec<(usize, f64, f64, f64, f64)> = Vec::new();
    for &(i, lo, hi) in steps {
        let c = column(i as f64, 0.0, n, columns);
        match out.last_mut() {
            Some(last) if last.0 == c && last.2 >= i as f64 => {
                last.2 = i as f64 + 1.0;
                last.3 = last.3.min(lo);
                last.4 = last.4.max(hi);
            }
            _ => out.push((c, i as f64, i as f64 + 1.0, lo, hi)),
        }
    }
    out.into_iter()
        .map(|(_, a, b, lo, hi)| (a, b, lo, hi))
        .collect()
}

/// The items whose pixel (as `pixel` maps them) no earlier item took.
pub(crate) fn one_per_pixel<T: Copy>(items: &[T], pixel: impl Fn(T) -> (i32, i32)) -> Vec<T> {
    let mut seen = HashSet::new();
    items
        .iter()
        .copied()
        .filter(|&p| seen.insert(pixel(p)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_join_equal_neighbours() {
        assert_eq!(
            runs([false, true, true, false, true]),
            [(0, 1, false), (1, 3, true), (3, 4, false), (4, 5, true)]
        );
        assert!(runs(Vec::<bool>::new()).is_empty());
    }

    #[test]
    fn decimation_keeps_each_columns_extremes_in_order() {
        // 10 000 steps of a sawtooth on 100 columns.
        let pts: Vec<(f64, f64)> = (0..10_000)
            .map(|i| (f64::from(i), f64::from(i % 37)))
            .collect();
        let d = decimate(&pts, 0.0, 10_000.0, 100);
        assert!(d.len() <= 400, "{}", d.len());
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0), "in order of x");
        // Every column still reaches the sawtooth's bottom and top.
        for c in 0..100 {
            let col: Vec<f64> = d
                .iter()
                .filter(|p| (p.0 / 100.0).floor() as usize == c)
                .map(|p| p.1)
                .collect();
            assert!(
                col.contains(&0.0) && col.contains(&36.0),
                "column {c}: {col:?}"
            );
        }
        assert_eq!(d.first(), pts.first());
        assert_eq!(d.last(), pts.last());
        // Short lines are drawn as they are.
        assert_eq!(decimate(&pts[..150], 0.0, 150.0, 100), pts[..150].to_vec());
    }

    #[test]
    fn a_band_becomes_one_union_per_column() {
        let steps: Vec<(usize, f64, f64)> = (0..1000)
            .map(|i| (i, -(i as f64 % 7.0), i as f64 % 5.0))
            .collect();
        let b = band(&steps, 1000.0, 50);
        assert_eq!(b.len(), 50);
        assert_eq!(b[0], (0.0, 20.0, -6.0, 4.0));
        // A gap (an unbounded step) is kept.
        let gappy = [(0, 0.0, 1.0), (1, 0.0, 1.0), (5, 0.0, 2.0)];
        assert_eq!(band(&gappy, 6.0, 2).len(), 2);
        assert_eq!(band(&gappy, 6.0, 10).len(), 3, "fits: one per step");
    }

    #[test]
    fn marks_on_one_pixel_are_drawn_once() {
        let pts = [(0.1, 0.1), (0.2, 0.2), (3.0, 3.0)];
        let kept = one_per_pixel(&pts, |(x, y): (f64, f64)| (x as i32, y as i32));
        assert_eq!(kept, [(0.1, 0.1), (3.0, 3.0)]);
    }
}
