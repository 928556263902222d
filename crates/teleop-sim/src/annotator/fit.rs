//! Maximum-likelihood fit of an [`AnnotatorModel`] to [`Annotations`], by
//! expectation-maximisation, with the nested models compared by BIC.
//!
//! The likelihood is conditional on each trajectory's first label and on H*:
//! a product over steps t >= 1 of
//! `hold 1{u_t = u_{t-1}} + (1 - hold) c [(1 - lapse) N(u_t; m_t, sigma^2) + lapse N(u_t; m_t, tau^2)]`
//! with m_t = rho . u_{t-1} + A x_t + b. For gridded labels (a click grid of
//! step `quantum` was found) c = quantum^2, so every term is the probability
//! of the observed click cell and a repeat's point mass is comparable with
//! a click's density; for continuous labels c = 1 and there is no hold term.
//! The grid itself (step, origin) and the start are read off the labels, not
//! fitted by the likelihood, and are not counted as its parameters.
//!
//! EM alternates responsibilities (hold, click, lapse) with weighted least
//! squares of each axis on (x_0, x_1, 1, u_{t-1}) and the weighted variances
//! (an ECM: the weights use the current variances). sigma is floored at
//! max(quantum / sqrt 12, 1e-6) (no label is known more finely than its
//! click cell, or than the files' printed precision) and tau at sigma.

use nalgebra::{DMatrix, DVector};

use super::labels::{AlignedStep, Annotations};
use super::model::{AnnotatorModel, Terms};
use crate::error::{Error, Result};

/// The most EM iterations per fit.
const MAX_ITERATIONS: usize = 2000;
/// Relative change of the log-likelihood at which EM stops.
const TOLERANCE: f64 = 1e-10;
/// The smallest noise standard deviation for continuous labels.
const MIN_STD: f64 = 1e-6;

/// Summary of one axis's residuals u_t - m_t over the non-repeated steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResidualSummary {
    /// Mean residual.
    pub mean: f64,
    /// Standard deviation.
    pub std: f64,
    /// Median absolute residual.
    pub median_abs: f64,
    /// Largest absolute residual.
    pub max_abs: f64,
    /// Excess-free kurtosis (3 for Gaussian residuals).
    pub kurtosis: f64,
}

/// One nested model of [`Terms::LADDER`], fitted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LadderRow {
    /// The free terms.
    pub terms: Terms,
    /// Maximised log-likelihood.
    pub log_likelihood: f64,
    /// Free parameters.
    pub parameters: usize,
    /// Akaike's criterion, 2 k - 2 log L.
    pub aic: f64,
    /// The Bayesian criterion, k ln n - 2 log L (the one that chooses).
    pub bic: f64,
}

/// A fitted annotator: the model chosen by AIC and how well it fits.
#[derive(Debug, Clone, PartialEq)]
pub struct AnnotatorFit {
    /// The parameters.
    pub model: AnnotatorModel,
    /// The free terms of the chosen model.
    pub terms: Terms,
    /// Maximised conditional log-likelihood (log click-cell probabilities for
    /// gridded labels, log densities for continuous ones).
    pub log_likelihood: f64,
    /// Free parameters.
    pub parameters: usize,
    /// Steps scored (each with a previous step).
    pub steps: usize,
    /// Akaike's criterion.
    pub aic: f64,
    /// The Bayesian criterion, k ln n - 2 log L.
    pub bic: f64,
    /// Share of steps whose label repeats the previous one exactly.
    pub repeats: f64,
    /// Residuals per label axis over the steps that are not exact repeats.
    pub residuals: [ResidualSummary; 2],
    /// Every nested model, for the comparison.
    pub ladder: Vec<LadderRow>,
}

/// Fits every model of [`Terms::LADDER`] (the hold terms only to gridded
/// labels) and keeps the one of lowest BIC (consistent: it picks the true
/// terms as the steps grow, where AIC keeps spurious ones; on the authors'
/// annotators both choose the full model).
pub fn fit(data: &Annotations) -> Result<AnnotatorFit> {
    let grid = click_grid(data);
    let mut ladder = Vec::new();
    let mut best: Option<(AnnotatorModel, LadderRow)> = None;
    for terms in Terms::LADDER {
        if terms.hold && grid.0 == 0.0 {
            continue;
        }
        let (model, ll) = fit_terms(data, terms, grid)?;
        let k = terms.parameters();
        let row = LadderRow {
            terms,
            log_likelihood: ll,
            parameters: k,
            aic: 2.0 * k as f64 - 2.0 * ll,
            bic: k as f64 * (data.steps.len() as f64).ln() - 2.0 * ll,
        };
        ladder.push(row);
        if best.as_ref().is_none_or(|(_, b)| row.bic < b.bic) {
            best = Some((model, row));
        }
    }
    let Some((model, row)) = best else {
        return Err(Error::SingularFit { axis: 0 });
    };
    let n = data.steps.len();
    let repeats =
        data.steps.iter().filter(|s| s.label == s.previous).count() as f64 / n.max(1) as f64;
    Ok(AnnotatorFit {
        model,
        terms: row.terms,
        log_likelihood: row.log_likelihood,
        parameters: row.parameters,
        steps: n,
        aic: row.aic,
        bic: row.bic,
        repeats,
        residuals: [0, 1].map(|j| residuals(data, &model, j)),
        ladder,
    })
}

/// Fits the model with the given free terms (the click grid read off the
/// labels); returns it and its maximised log-likelihood.
pub fn fit_terms(
    data: &Annotations,
    terms: Terms,
    grid: (f64, f64),
) -> Result<(AnnotatorModel, f64)> {
    let (quantum, grid_origin) = grid;
    let hold_allowed = terms.hold && quantum > 0.0;
    let floor = (quantum / 12f64.sqrt()).max(MIN_STD);
    let cell = cell_area(quantum);
    let n = data.steps.len();
    let starts: Vec<[f64; 2]> = data.starts.clone();
    let start = if starts.is_empty() {
        [0.0; 2]
    } else {
        let k = starts.len() as f64;
        [0, 1].map(|j| starts.iter().map(|s| s[j]).sum::<f64>() / k)
    };
    let reference_step = data
        .steps
        .iter()
        .map(|s| s.reference[0].hypot(s.reference[1]))
        .sum::<f64>()
        / n.max(1) as f64;
    let mut m = AnnotatorModel {
        quantum,
        grid_origin,
        start,
        reference_step,
        ..AnnotatorModel::IDENTITY
    };
    // Start: ordinary least squares, every step a click.
    let ones = vec![1.0; n];
    let zeros = vec![0.0; n];
    for j in 0..2 {
        solve_axis(data, &mut m, j, terms.persistence, &ones, &zeros, floor)?;
    }
    if hold_allowed {
        let repeats = data.steps.iter().filter(|s| s.label == s.previous).count();
        m.hold = (0.9 * repeats as f64 / n as f64).max(0.01);
    }
    if terms.lapse {
        m.lapse = 0.1;
        m.lapse_std = [5.0 * m.noise_std[0], 5.0 * m.noise_std[1]];
    }
    let mut previous_ll = f64::NEG_INFINITY;
    let mut g_click = vec![0.0; n];
    let mut g_lapse = vec![0.0; n];
    let mut ll = f64::NEG_INFINITY;
    for _ in 0..MAX_ITERATIONS {
        // E step.
        ll = 0.0;
        let mut g_hold_sum = 0.0;
        for (t, s) in data.steps.iter().enumerate() {
            let [p_hold, p_click, p_lapse] = components(&m, s, cell, hold_allowed, terms.lapse);
            let total = p_hold + p_click + p_lapse;
            let total = if total > 0.0 {
                total
            } else {
                f64::MIN_POSITIVE
            };
            ll += total.ln();
            g_hold_sum += p_hold / total;
            g_click[t] = p_click / total;
            g_lapse[t] = p_lapse / total;
        }
        if (ll - previous_ll).abs() <= TOLERANCE * (1.0 + ll.abs()) {
            break;
        }
        previous_ll = ll;
        // M step.
        if hold_allowed {
            m.hold = (g_hold_sum / n as f64).clamp(1e-6, 1.0 - 1e-6);
        }
        if terms.lapse {
            let clicks: f64 = g_click.iter().sum::<f64>() + g_lapse.iter().sum::<f64>();
            m.lapse = (g_lapse.iter().sum::<f64>() / clicks.max(1e-12)).clamp(1e-6, 0.5);
        }
        for j in 0..2 {
            solve_axis(
                data,
                &mut m,
                j,
                terms.persistence,
                &g_click,
                &g_lapse,
                floor,
            )?;
        }
    }
    Ok((m, ll))
}

/// Weighted least squares of axis `j` (weights `click / sigma^2 + lapse /
/// tau^2`), then the weighted variances of the two components.
fn solve_axis(
    data: &Annotations,
    m: &mut AnnotatorModel,
    j: usize,
    persistence: bool,
    click: &[f64],
    lapse: &[f64],
    floor: f64,
) -> Result<()> {
    let k = if persistence { 4 } else { 3 };
    let (sc, sl) = (
        m.noise_std[j].max(floor).powi(-2),
        m.lapse_std[j].max(floor).powi(-2),
    );
    let mut xtx = DMatrix::<f64>::zeros(k, k);
    let mut xty = DVector::<f64>::zeros(k);
    for (t, s) in data.steps.iter().enumerate() {
        let w = click[t] * sc + lapse[t] * sl;
        if w <= 0.0 {
            continue;
        }
        let z = [s.reference[0], s.reference[1], 1.0, s.previous[j]];
        for a in 0..k {
            xty[a] += w * z[a] * s.label[j];
            for b in 0..k {
                xtx[(a, b)] += w * z[a] * z[b];
            }
        }
    }
    // Scale-free rank check: a column that never varies (H* constant) leaves
    // the system singular.
    let beta = xtx
        .clone()
        .cholesky()
        .map(|c| c.solve(&xty))
        .ok_or(Error::SingularFit { axis: j })?;
    if beta.iter().any(|v| !v.is_finite()) {
        return Err(Error::SingularFit { axis: j });
    }
    m.gain[j] = [beta[0], beta[1]];
    m.offset[j] = beta[2];
    m.persistence[j] = if persistence { beta[3] } else { 0.0 };
    let (mut wc, mut rc, mut wl, mut rl) = (0.0, 0.0, 0.0, 0.0);
    for (t, s) in data.steps.iter().enumerate() {
        let r = s.label[j] - m.mean(s.previous, s.reference)[j];
        wc += click[t];
        rc += click[t] * r * r;
        wl += lapse[t];
        rl += lapse[t] * r * r;
    }
    m.noise_std[j] = if wc > 0.0 { (rc / wc).sqrt() } else { 0.0 }.max(floor);
    if wl > 0.0 {
        m.lapse_std[j] = (rl / wl).sqrt().max(m.noise_std[j]);
    }
    Ok(())
}

/// Density of two independent normals with standard deviations `std`.
/// The area of one click cell on a grid of step `quantum` (1 for
/// continuous labels): a click's likelihood is its cell's probability.
fn cell_area(quantum: f64) -> f64 {
    if quantum > 0.0 {
        quantum * quantum
    } else {
        1.0
    }
}

/// The likelihood of step `s` under each of the model's parts (hold,
/// narrow click, lapse), `cell` the click cell's area: the E step's terms,
/// shared with [`step_residuals`] so that a step is classed as it is fitted.
fn components(
    m: &AnnotatorModel,
    s: &AlignedStep,
    cell: f64,
    hold_allowed: bool,
    lapse_allowed: bool,
) -> [f64; 3] {
    let mean = m.mean(s.previous, s.reference);
    let r = [s.label[0] - mean[0], s.label[1] - mean[1]];
    let repeat = s.label == s.previous;
    let p_hold = if hold_allowed && repeat { m.hold } else { 0.0 };
    let click = (1.0 - m.hold) * cell;
    let p_click = click * (1.0 - m.lapse) * normal2(r, m.noise_std);
    let p_lapse = if lapse_allowed {
        click * m.lapse * normal2(r, m.lapse_std)
    } else {
        0.0
    };
    [p_hold, p_click, p_lapse]
}

/// Which part of a fitted model most likely produced a step's label (the
/// largest posterior responsibility, as EM weighs it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepKind {
    /// The label repeats the previous one exactly and the hold explains it.
    Hold,
    /// An ordinary click: narrow noise (sigma) around the model's mean.
    Click,
    /// A lapse: the wide noise (tau) explains the label better.
    Lapse,
}

/// One annotated step's residual under a fitted model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepResidual {
    /// The label minus the model's one-step mean `rho u_prev + A H* + b`, per
    /// axis, input (stick) units.
    pub residual: [f64; 2],
    /// Which part of the model most likely produced the label.
    pub kind: StepKind,
}

/// Every step's residual under `m`, in the order of `data.steps`: what a
/// residual plot shows (the summaries of [`AnnotatorFit::residuals`] leave
/// out the steps the hold explains; here they are kept and marked, so a
/// reader can see whether the holds and lapses are where the model says).
pub fn step_residuals(data: &Annotations, m: &AnnotatorModel) -> Vec<StepResidual> {
    let cell = cell_area(m.quantum);
    data.steps
        .iter()
        .map(|s| {
            let mean = m.mean(s.previous, s.reference);
            let p = components(m, s, cell, m.hold > 0.0, m.lapse > 0.0);
            let kind = if p[0] >= p[1] && p[0] >= p[2] && p[0] > 0.0 {
                StepKind::Hold
            } else if p[2] > p[1] {
                StepKind::Lapse
            } else {
                StepKind::Click
            };
            StepResidual {
                residual: [s.label[0] - mean[0], s.label[1] - mean[1]],
                kind,
            }
        })
        .collect()
}

fn normal2(r: [f64; 2], std: [f64; 2]) -> f64 {
    let mut p = 1.0;
    for j in 0..2 {
        let z = r[j] / std[j];
        p *= (-0.5 * z * z).exp() / (std[j] * (2.0 * std::f64::consts::PI).sqrt());
    }
    p
}

/// The joystick's click grid, read off the labels: `(quantum, origin)`, or
/// `(0, 0)` for continuous labels.
///
/// The candidate step is the most common gap (to 1e-5) between consecutive
/// distinct label values of an axis, among gaps of at least 1e-4 (the
/// authors' people: 0.0006; the heuristic H1's gaps never recur). The labels
/// are gridded when at least 80 % of those gaps are within 10 % of a
/// multiple of it; the step is then the mean of the gaps within 10 % of it,
/// and the origin the circular mean of the labels' positions in a cell.
pub fn click_grid(data: &Annotations) -> (f64, f64) {
    let mut gaps = Vec::new();
    let mut values: Vec<f64> = Vec::new();
    for j in 0..2 {
        let mut v: Vec<f64> = data.labels().map(|u| u[j]).collect();
        v.sort_by(f64::total_cmp);
        v.dedup();
        gaps.extend(v.windows(2).map(|w| w[1] - w[0]).filter(|g| *g >= 1e-4));
        values.extend(v);
    }
    if gaps.len() < 5 {
        return (0.0, 0.0);
    }
    let mut bins: Vec<(i64, usize)> = Vec::new();
    for g in &gaps {
        let b = (g * 1e5).round() as i64;
        match bins.iter_mut().find(|(k, _)| *k == b) {
            Some((_, c)) => *c += 1,
            None => bins.push((b, 1)),
        }
    }
    bins.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let candidate = bins[0].0 as f64 * 1e-5;
    let near = |g: f64, q: f64| {
        let k = (g / q).round();
        k >= 1.0 && (g - k * q).abs() <= 0.1 * q
    };
    let on_grid = gaps.iter().filter(|g| near(**g, candidate)).count();
    if (on_grid as f64) < 0.8 * gaps.len() as f64 {
        return (0.0, 0.0);
    }
    let close: Vec<f64> = gaps
        .iter()
        .copied()
        .filter(|g| (g - candidate).abs() <= 0.1 * candidate)
        .collect();
    let quantum = close.iter().sum::<f64>() / close.len() as f64;
    let (mut s, mut c) = (0.0, 0.0);
    for v in &values {
        let phase = 2.0 * std::f64::consts::PI * (v / quantum);
        s += phase.sin();
        c += phase.cos();
    }
    let origin = s.atan2(c) / (2.0 * std::f64::consts::PI) * quantum;
    (quantum, origin)
}

fn residuals(data: &Annotations, m: &AnnotatorModel, j: usize) -> ResidualSummary {
    let mut r: Vec<f64> = data
        .steps
        .iter()
        .filter(|s| !(m.hold > 0.0 && s.label == s.previous))
        .map(|s| s.label[j] - m.mean(s.previous, s.reference)[j])
        .collect();
    let n = r.len().max(1) as f64;
    let mean = r.iter().sum::<f64>() / n;
    let var = r.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    let m4 = r.iter().map(|x| (x - mean).powi(4)).sum::<f64>() / n;
    let mut abs: Vec<f64> = r.iter_mut().map(|x| x.abs()).collect();
    abs.sort_by(f64::total_cmp);
    let median_abs = if abs.is_empty() {
        0.0
    } else if abs.len() % 2 == 1 {
        abs[abs.len() / 2]
    } else {
        0.5 * (abs[abs.len() / 2 - 1] + abs[abs.len() / 2])
    };
    ResidualSummary {
        mean,
        std: var.sqrt(),
        median_abs,
        max_abs: abs.last().copied().unwrap_or(0.0),
        kurtosis: if var > 0.0 { m4 / (var * var) } else { 0.0 },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::annotator::bootstrap::Bootstrap;
    use crate::annotator::model::{N_PARAMETERS, PARAMETER_NAMES};
    use crate::annotator::testing::{hstar_trajectories, simulate};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// A person shaped like the authors' H4 (drifting, sticky, clicking on
    /// their grid), with every term switched on.
    fn known() -> AnnotatorModel {
        AnnotatorModel {
            gain: [[0.04, 0.01], [-0.005, 0.035]],
            offset: [0.001, -0.0008],
            persistence: [0.9, 0.8],
            noise_std: [0.004, 0.003],
            hold: 0.2,
            lapse: 0.15,
            lapse_std: [0.03, 0.02],
            quantum: 0.000595,
            grid_origin: 0.0003,
            start: [-0.18, 0.0],
            reference_step: 0.0,
        }
    }

    #[test]
    fn step_residuals_mark_the_holds_as_repeats_and_the_lapses_as_wide() {
        let m = known();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let passes: Vec<Vec<[f64; 2]>> = (0..4).flat_map(|_| hstar_trajectories()).collect();
        let data = simulate(&m, &passes, &mut rng);
        let r = step_residuals(&data, &m);
        assert_eq!(r.len(), data.steps.len());
        for (s, x) in data.steps.iter().zip(&r) {
            let mean = m.mean(s.previous, s.reference);
            assert_eq!(x.residual, [s.label[0] - mean[0], s.label[1] - mean[1]]);
            if x.kind == StepKind::Hold {
                assert_eq!(s.label, s.previous);
            }
        }
        let share = |k| r.iter().filter(|x| x.kind == k).count() as f64 / r.len() as f64;
        // The person holds on 20 % of steps; a click landing on its previous
        // cell is rare on this fine grid.
        assert!(
            (0.12..0.28).contains(&share(StepKind::Hold)),
            "{}",
            share(StepKind::Hold)
        );
        assert!(share(StepKind::Lapse) > 0.0);
        // A lapse's residual is wider than every ordinary click's median.
        let size = |x: &StepResidual| {
            (x.residual[0] / m.noise_std[0]).hypot(x.residual[1] / m.noise_std[1])
        };
        let mut clicks: Vec<f64> = r
            .iter()
            .filter(|x| x.kind == StepKind::Click)
            .map(size)
            .collect();
        clicks.sort_by(f64::total_cmp);
        let median = clicks[clicks.len() / 2];
        assert!(
            r.iter()
                .filter(|x| x.kind == StepKind::Lapse)
                .all(|x| size(x) > median)
        );
    }

    #[test]
    fn the_fit_recovers_known_parameters_within_their_bootstrap_intervals() {
        // Eight passes of a known person over the authors' two H* trajectories.
        // Fourteen 99 % intervals all cover the truth on about 87 % of data
        // sets; this seed's is one of them (the next test checks the
        // estimator's bias over twenty).
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let trajectories: Vec<Vec<[f64; 2]>> =
            hstar_trajectories().into_iter().cycle().take(16).collect();
        let truth = known();
        let data = simulate(&truth, &trajectories, &mut rng);
        let fitted = fit(&data).unwrap();
        assert_eq!(fitted.terms, Terms::FULL, "{:?}", fitted.ladder);
        let (q, _) = click_grid(&data);
        assert!((q - truth.quantum).abs() < 0.02 * truth.quantum, "grid {q}");
        let boot = Bootstrap::run(&data, &fitted, 100, 7).unwrap();
        assert_eq!(boot.replicates.len(), 100);
        let intervals = boot.intervals(0.99);
        let want = truth.to_vector();
        for i in 0..14 {
            let (lo, hi) = intervals[i];
            assert!(
                lo <= want[i] && want[i] <= hi,
                "{}: true {} outside [{lo}, {hi}] (fit {})",
                PARAMETER_NAMES[i],
                want[i],
                fitted.model.to_vector()[i]
            );
        }
        // The intervals are informative, not the whole line.
        assert!(
            intervals[10].1 - intervals[10].0 < 1.0,
            "{:?}",
            intervals[10]
        );
        assert!(intervals[6].1 - intervals[6].0 < 0.2, "{:?}", intervals[6]);
    }

    #[test]
    fn the_fit_is_unbiased_over_data_sets() {
        let truth = known();
        let trajectories: Vec<Vec<[f64; 2]>> =
            hstar_trajectories().into_iter().cycle().take(16).collect();
        let mut mean = [0.0; N_PARAMETERS];
        for seed in 0..20 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let v = fit(&simulate(&truth, &trajectories, &mut rng))
                .unwrap()
                .model
                .to_vector();
            for i in 0..N_PARAMETERS {
                mean[i] += v[i] / 20.0;
            }
        }
        // Gains, offsets and starts in input units; persistence, logs and
        // logits unitless.
        let tolerance = |i: usize| if (6..14).contains(&i) { 0.05 } else { 0.002 };
        for (i, (m, t)) in mean.iter().zip(truth.to_vector()).enumerate() {
            assert!(
                (m - t).abs() < tolerance(i),
                "{}: mean fit {m}, truth {t}",
                PARAMETER_NAMES[i]
            );
        }
    }

    #[test]
    fn every_added_term_is_supported_on_data_that_has_it_and_not_otherwise() {
        // A memoryless, continuous, Gaussian person: the linear model wins.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let plain = AnnotatorModel {
            gain: [[0.8, -0.3], [0.3, 0.8]],
            noise_std: [0.01, 0.01],
            ..AnnotatorModel::IDENTITY
        };
        let trajectories: Vec<Vec<[f64; 2]>> =
            hstar_trajectories().into_iter().cycle().take(8).collect();
        let data = simulate(&plain, &trajectories, &mut rng);
        let f = fit(&data).unwrap();
        assert_eq!(click_grid(&data), (0.0, 0.0));
        assert_eq!(f.terms, Terms::LADDER[0], "{:?}", f.ladder);
        assert_eq!(f.ladder.len(), 2, "no hold term without a click grid");
        assert!(
            (f.model.gain[0][0] - 0.8).abs() < 0.05,
            "{:?}",
            f.model.gain
        );
        assert!(
            (f.model.gain[1][0] - 0.3).abs() < 0.05,
            "{:?}",
            f.model.gain
        );
    }

    #[test]
    fn constant_reference_inputs_are_a_typed_error_not_a_panic() {
        let steps: Vec<([f64; 2], [f64; 2])> = (0..10).map(|_| ([0.0, 0.0], [0.1, 0.1])).collect();
        let data = Annotations::from_trajectories(&[steps]);
        assert!(matches!(fit(&data), Err(Error::SingularFit { .. })));
    }
}
