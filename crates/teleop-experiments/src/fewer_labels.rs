//! Calibrating on a fraction of the labels (issue 30): every recorded run
//! replayed with a query policy that asks only some steps, at label budgets
//! from 5 to 100 %, with the methods that learn from a fraction of the labels
//! (ACQR, PID and IQT, each labelled step weighted by `1 / p_t`), over
//! [`LABEL_SEEDS`] label draws.
//!
//! The recording knows every intended action, so coverage is scored over
//! *every* step, asked or not; what the calibrator saw is only the asked
//! ones. The predictions do not depend on the calibration, so each run's
//! controller is evaluated once and every replay calibrates those
//! predictions ([`teleop_model::ClientPredictor`]).
//!
//! The policies' parameters are fixed before any run on the authors' data:
//! `budget`'s shape and gain ([`teleop_session::BUDGET_SHAPE`],
//! [`teleop_session::BUDGET_GAIN`]) were chosen so that its asked fraction
//! settles on the budget on synthetic `U_t` sequences (the policy's unit
//! test) and are checked on the simulators (the quick run's test);
//! `uncertainty:0.1,1` is the example. Nothing is tuned on H1-H4.

use anyhow::{Context as _, Result, bail};
use conformal::MethodKind;
use serde::Serialize;
use teleop_model::{ClientPredictor, Predictor, PredictorDims, QuantileController, QuantileOutput};
use teleop_session::{QueryPolicy, Session, SessionSettings};

use crate::compare::{CompareRun, read_data};
use crate::figures::{Figure, FigureGroup, TradeoffSeries, labels_tradeoff_svg};
use crate::keys::{DataSource, RunKey};

/// The label budgets: the fraction of steps a policy may ask.
pub const BUDGETS: [f64; 5] = [0.05, 0.10, 0.25, 0.50, 1.0];

/// Label draws per policy and run (the seeds 0 to 19).
pub const LABEL_SEEDS: u64 = 20;

/// The methods that calibrate on a fraction of the labels.
pub const METHODS: [MethodKind; 3] = [MethodKind::Acqr, MethodKind::Pid, MethodKind::Iqt];

/// The policy the targets judge: uncertainty-driven, at most 25 % labels.
pub const TARGET_POLICY: &str = "budget:25,100";

/// The fixed uncertainty policy shown beside the budgets.
pub const UNCERTAINTY_POLICY: &str = "uncertainty:0.1,1";

/// Every policy replayed, with the budget it is held to (`None`: whatever it
/// asks): `always`, `random:b` and `budget:100b,100` at each budget below
/// 100 %, [`UNCERTAINTY_POLICY`] and `flagged`.
pub fn policies() -> Vec<(QueryPolicy, Option<f64>)> {
    let mut out = vec![(QueryPolicy::Always, Some(1.0))];
    for &b in BUDGETS.iter().filter(|b| **b < 1.0) {
        out.push((QueryPolicy::Random { p: b }, Some(b)));
        out.push((
            QueryPolicy::Budget {
                labels: (b * 100.0).round() as u32,
                per_steps: 100,
            },
            Some(b),
        ));
    }
    let uncertainty = UNCERTAINTY_POLICY
        .parse()
        .unwrap_or(QueryPolicy::Uncertainty {
            p_min: 0.1,
            p_max: 1.0,
        });
    out.push((uncertainty, None));
    out.push((QueryPolicy::Flagged, None));
    out
}

/// Mean and standard deviation over seeds (label seeds here, simulated
/// people in `crate::results::FittedPeopleResults`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    /// Mean over seeds.
    pub mean: f64,
    /// Sample standard deviation over seeds (0 for one seed).
    pub sd: f64,
}

impl Spread {
    /// Of `values` (NaN ones left out; NaN when none is left).
    pub fn of(values: &[f64]) -> Self {
        let v: Vec<f64> = values.iter().copied().filter(|x| !x.is_nan()).collect();
        let n = v.len() as f64;
        if v.is_empty() {
            return Self {
                mean: f64::NAN,
                sd: f64::NAN,
            };
        }
        let mean = v.iter().sum::<f64>() / n;
        let sd = if v.len() > 1 {
            (v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0)).sqrt()
        } else {
            0.0
        };
        Self { mean, sd }
    }
}

/// What one replay of a run measured.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Measured {
    covered: u64,
    labels: u64,
    size_sum: f64,
    bounded: u64,
}

/// One method under one policy on one run, over the label seeds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FewerLabelsRow {
    /// Which run.
    #[serde(flatten)]
    pub key: RunKey,
    /// Whose data.
    pub source: DataSource,
    /// The method.
    pub method: MethodKind,
    /// The query policy, as written on the command line.
    pub policy: String,
    /// The budget the policy is held to (`None`: what it asks).
    pub budget: Option<f64>,
    /// Whether every step may be asked (`p_min > 0`): the coverage
    /// guarantee's condition. `flagged` is outside it.
    pub within_guarantee: bool,
    /// Steps of the run.
    pub n_steps: u64,
    /// Label draws.
    pub n_seeds: u64,
    /// Coverage over every step.
    pub coverage: Spread,
    /// Mean interval size over bounded steps.
    pub mean_interval_size: Spread,
    /// Fraction of the steps labelled.
    pub label_fraction: Spread,
    /// Of the steps the every-step run flags, the fraction this run flags
    /// (NaN when the every-step run flags none).
    pub flags_kept: Spread,
    /// Coverage of each seed (for pooling; not in results.json).
    #[serde(skip)]
    pub coverage_per_seed: Vec<f64>,
    /// Steps flagged by both this run and the every-step run, and by the
    /// every-step run, per seed (for pooling).
    #[serde(skip)]
    pub flags_per_seed: Vec<(u64, u64)>,
}

/// A run's predictions, once: per trajectory, each step's prediction and
/// intended action.
struct Predicted {
    dim: usize,
    trajectories: Vec<Vec<(QuantileOutput, Vec<f64>)>>,
}

fn predict(run: &CompareRun) -> Result<Predicted> {
    let [model_path] = run.models.as_slice() else {
        bail!("{}: needs exactly one quantile model", run.key);
    };
    let net = QuantileController::load(model_path)
        .with_context(|| format!("loading {}", model_path.display()))?;
    let data = read_data(&run.data, run.group.as_deref())?;
    let dims = net.dims();
    crate::replay::check_columns(&data, dims)?;
    let mut scratch = Default::default();
    let mut trajectories = Vec::new();
    for range in data.trajectories() {
        let mut steps = Vec::with_capacity(range.len());
        for i in range {
            let mut out = QuantileOutput::new(dims.action);
            net.predict_into(
                &data.state(i)[..dims.state],
                &data.input(i)[..dims.input],
                &mut scratch,
                &mut out,
            )?;
            steps.push((out, data.action(i)[..dims.action].to_vec()));
        }
        trajectories.push(steps);
    }
    Ok(Predicted {
        dim: dims.action,
        trajectories,
    })
}

/// Replays `p` with `method` under `policy` and `seed`; returns what it
/// measured and each step's flag.
fn replay_once(
    p: &Predicted,
    method: MethodKind,
    beta: f64,
    policy: QueryPolicy,
    seed: u64,
) -> Result<(Measured, Vec<bool>)> {
    let settings = SessionSettings::new()
        .method(method.spec())
        .beta(beta)
        .query(policy)
        .label_seed(seed)
        .check()?;
    let client = ClientPredictor::new(PredictorDims {
        state: 0,
        input: 0,
        action: p.dim,
    })?;
    let mut session = Session::new(client, settings)?;
    let mut m = Measured {
        covered: 0,
        labels: 0,
        size_sum: 0.0,
        bounded: 0,
    };
    let mut flags = Vec::new();
    for trajectory in &p.trajectories {
        session.start_trajectory();
        for (pred, truth) in trajectory {
            let d = session.decide_with(&[], &[], &pred.lower, &pred.mean, &pred.upper)?;
            m.covered += u64::from(d.covers(truth));
            let size = d.size();
            if size.is_finite() {
                m.size_sum += size;
                m.bounded += 1;
            }
            flags.push(d.flagged);
            if d.ask {
                session.feedback(truth)?;
                m.labels += 1;
            } else {
                session.skip()?;
            }
        }
    }
    Ok((m, flags))
}

/// Every policy and method on one run.
fn measure_run(run: &CompareRun, source: DataSource, seeds: u64) -> Result<Vec<FewerLabelsRow>> {
    let p = predict(run)?;
    let n_steps: u64 = p.trajectories.iter().map(|t| t.len() as u64).sum();
    if n_steps == 0 {
        bail!("{}: no steps", run.key);
    }
    let mut rows = Vec::new();
    for method in METHODS {
        let every = replay_once(&p, method, run.beta, QueryPolicy::Always, 0)?;
        let every_flag = &every.1;
        let every_flagged = every_flag.iter().filter(|f| **f).count() as u64;
        for (policy, budget) in policies() {
            // `always` and `flagged` draw nothing: one seed says it all.
            let draws = match policy {
                QueryPolicy::Always | QueryPolicy::Flagged => 1,
                _ => seeds,
            };
            let mut cov = Vec::new();
            let mut size = Vec::new();
            let mut labels = Vec::new();
            let mut kept = Vec::new();
            let mut flags_per_seed = Vec::new();
            for seed in 0..draws {
                // The every-step run above is `always`'s one draw.
                let (m, flags) = match policy {
                    QueryPolicy::Always => every.clone(),
                    _ => replay_once(&p, method, run.beta, policy, seed)
                        .with_context(|| format!("{}: {} under {policy}", run.key, method))?,
                };
                cov.push(m.covered as f64 / n_steps as f64);
                size.push(if m.bounded > 0 {
                    m.size_sum / m.bounded as f64
                } else {
                    f64::NAN
                });
                labels.push(m.labels as f64 / n_steps as f64);
                let both = flags
                    .iter()
                    .zip(every_flag)
                    .filter(|(a, b)| **a && **b)
                    .count() as u64;
                kept.push(if every_flagged > 0 {
                    both as f64 / every_flagged as f64
                } else {
                    f64::NAN
                });
                flags_per_seed.push((both, every_flagged));
            }
            rows.push(FewerLabelsRow {
                key: run.key,
                source,
                method,
                policy: policy.to_string(),
                budget,
                within_guarantee: policy.within_guarantee(),
                n_steps,
                n_seeds: draws,
                coverage: Spread::of(&cov),
                mean_interval_size: Spread::of(&size),
                label_fraction: Spread::of(&labels),
                flags_kept: Spread::of(&kept),
                coverage_per_seed: cov,
                flags_per_seed,
            });
        }
    }
    Ok(rows)
}

/// Every run of `runs` (of `source`), on two threads (the rows in the runs'
/// order whatever the threads' timing).
pub fn measure(runs: &[(CompareRun, DataSource)], seeds: u64) -> Result<Vec<FewerLabelsRow>> {
    let half = runs.len().div_ceil(2);
    let (a, b) = runs.split_at(half);
    let work = |part: &[(CompareRun, DataSource)]| -> Result<Vec<FewerLabelsRow>> {
        let mut rows = Vec::new();
        for (run, source) in part {
            rows.extend(measure_run(run, *source, seeds)?);
        }
        Ok(rows)
    };
    let (first, second) = std::thread::scope(|s| {
        let h = s.spawn(|| work(b));
        let first = work(a);
        (first, h.join())
    });
    let second = match second {
        Ok(r) => r,
        Err(_) => bail!("a fewer-labels worker panicked"),
    };
    let mut rows = first?;
    rows.extend(second?);
    Ok(rows)
}

/// Rows pooled over runs: coverage weighted by steps, per seed; the label
/// fraction likewise; flags kept over the pooled flags.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PooledLabels {
    /// Which runs (`authors' Alice/Bob runs`, `human labels H1-H4`, `simulators`).
    pub runs: &'static str,
    /// The method.
    pub method: MethodKind,
    /// The policy.
    pub policy: String,
    /// Its budget, if any.
    pub budget: Option<f64>,
    /// Whether it is within the guarantee.
    pub within_guarantee: bool,
    /// Runs pooled.
    pub n_runs: usize,
    /// Steps pooled.
    pub n_steps: u64,
    /// Pooled coverage over every step, over seeds.
    pub coverage: Spread,
    /// Pooled fraction of steps labelled, over seeds.
    pub label_fraction: Spread,
    /// Mean interval size (the runs' means weighted by steps), over seeds.
    pub mean_interval_size: f64,
    /// Of the every-step run's flags, the fraction kept, over seeds.
    pub flags_kept: Spread,
}

/// Pools the rows `keep` accepts of `method` under `policy`.
pub fn pool(
    rows: &[FewerLabelsRow],
    runs: &'static str,
    method: MethodKind,
    policy: &str,
    keep: impl Fn(&FewerLabelsRow) -> bool,
) -> Option<PooledLabels> {
    let rows: Vec<&FewerLabelsRow> = rows
        .iter()
        .filter(|r| r.method == method && r.policy == policy && keep(r))
        .collect();
    let first = rows.first()?;
    let seeds = rows.iter().map(|r| r.coverage_per_seed.len()).min()?;
    let n: u64 = rows.iter().map(|r| r.n_steps).sum();
    let nf = n as f64;
    let per_seed = |f: &dyn Fn(&FewerLabelsRow, usize) -> f64| -> Vec<f64> {
        (0..seeds)
            .map(|s| rows.iter().map(|r| f(r, s) * r.n_steps as f64).sum::<f64>() / nf)
            .collect()
    };
    let coverage = per_seed(&|r, s| r.coverage_per_seed[s]);
    // The label fraction per seed is not kept; its mean is exact, its spread
    // is the steps-weighted mean of the runs' spreads (an upper bound).
    let label_mean: f64 = rows
        .iter()
        .map(|r| r.label_fraction.mean * r.n_steps as f64)
        .sum::<f64>()
        / nf;
    let label_sd: f64 = rows
        .iter()
        .map(|r| r.label_fraction.sd * r.n_steps as f64)
        .sum::<f64>()
        / nf;
    let kept: Vec<f64> = (0..seeds)
        .map(|s| {
            let (both, all) = rows.iter().fold((0, 0), |(b, a), r| {
                let (rb, ra) = r.flags_per_seed[s];
                (b + rb, a + ra)
            });
            if all > 0 {
                both as f64 / all as f64
            } else {
                f64::NAN
            }
        })
        .collect();
    let sized: Vec<&&FewerLabelsRow> = rows
        .iter()
        .filter(|r| r.mean_interval_size.mean.is_finite())
        .collect();
    let sized_n: f64 = sized.iter().map(|r| r.n_steps as f64).sum();
    Some(PooledLabels {
        runs,
        method,
        policy: policy.to_string(),
        budget: first.budget,
        within_guarantee: first.within_guarantee,
        n_runs: rows.len(),
        n_steps: n,
        coverage: Spread::of(&coverage),
        label_fraction: Spread {
            mean: label_mean,
            sd: label_sd,
        },
        mean_interval_size: if sized_n > 0.0 {
            sized
                .iter()
                .map(|r| r.mean_interval_size.mean * r.n_steps as f64)
                .sum::<f64>()
                / sized_n
        } else {
            f64::NAN
        },
        flags_kept: Spread::of(&kept),
    })
}

/// The groups of runs the report pools.
pub const GROUPS: [&str; 3] = [
    "authors' Alice/Bob runs",
    "human labels H1-H4",
    "simulators",
];

/// Whether `r` belongs to group `g` of [`GROUPS`].
pub fn in_group(g: &str, r: &FewerLabelsRow) -> bool {
    match g {
        "authors' Alice/Bob runs" => r.source == DataSource::Authors && !r.key.is_human(),
        "human labels H1-H4" => r.key.scheme().is_some_and(|s| !s.in_distribution()),
        _ => r.source == DataSource::Simulated,
    }
}

/// The targets of issue 30 for one method, judged on the rows.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LabelTargets {
    /// The method.
    pub method: MethodKind,
    /// (a) pooled H1-H4 coverage, every step and under [`TARGET_POLICY`].
    pub human_coverage_every_step: f64,
    /// See `human_coverage_every_step`.
    pub human_coverage_budget: f64,
    /// (a) holds: within 0.02.
    pub a_holds: bool,
    /// `flagged`'s pooled H1-H4 coverage, which (a) is shown failing with.
    pub human_coverage_flagged: f64,
    /// The authors' Alice/Bob runs under the target policy whose mean
    /// coverage is outside [0.85, 0.95]: (run, coverage).
    pub runs_outside: Vec<(String, f64)>,
    /// (b) holds: none outside.
    pub b_holds: bool,
    /// (c) the fraction of the every-step run's flags still raised, pooled
    /// over every run of the authors' data.
    pub flags_kept: f64,
    /// (c) holds: at least 0.9.
    pub c_holds: bool,
    /// The label fraction the target policy used on the authors' data.
    pub label_fraction: f64,
}

/// (a)'s tolerance.
pub const COVERAGE_TOLERANCE: f64 = 0.02;
/// (b)'s band.
pub const COVERAGE_BAND: (f64, f64) = (0.85, 0.95);
/// (c)'s floor.
pub const FLAGS_KEPT: f64 = 0.9;

/// Judges the targets for every method with rows on the authors' data.
pub fn targets(rows: &[FewerLabelsRow]) -> Vec<LabelTargets> {
    let human = |r: &FewerLabelsRow| in_group(GROUPS[1], r);
    let authors = |r: &FewerLabelsRow| r.source == DataSource::Authors;
    METHODS
        .iter()
        .filter_map(|&m| {
            let every = pool(rows, GROUPS[1], m, "always", human)?;
            let budget = pool(rows, GROUPS[1], m, TARGET_POLICY, human)?;
            let flagged = pool(rows, GROUPS[1], m, "flagged", human)?;
            let all = pool(rows, "authors", m, TARGET_POLICY, authors)?;
            let runs_outside: Vec<(String, f64)> = rows
                .iter()
                .filter(|r| {
                    r.method == m
                        && r.policy == TARGET_POLICY
                        && in_group(GROUPS[0], r)
                        && !(COVERAGE_BAND.0..=COVERAGE_BAND.1).contains(&r.coverage.mean)
                })
                .map(|r| (r.key.to_string(), r.coverage.mean))
                .collect();
            let (h0, h1) = (every.coverage.mean, budget.coverage.mean);
            Some(LabelTargets {
                method: m,
                human_coverage_every_step: h0,
                human_coverage_budget: h1,
                a_holds: (h1 - h0).abs() <= COVERAGE_TOLERANCE,
                human_coverage_flagged: flagged.coverage.mean,
                b_holds: runs_outside.is_empty(),
                runs_outside,
                flags_kept: all.flags_kept.mean,
                c_holds: all.flags_kept.mean >= FLAGS_KEPT,
                label_fraction: all.label_fraction.mean,
            })
        })
        .collect()
}

/// What results.json keeps of the experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct FewerLabels {
    /// Label draws per policy.
    pub label_seeds: u64,
    /// Every run, method and policy.
    pub rows: Vec<FewerLabelsRow>,
    /// The same pooled per group of runs.
    pub pooled: Vec<PooledLabels>,
    /// The targets, per method.
    pub targets: Vec<LabelTargets>,
}

/// Runs the experiment over `runs` and pools and judges it.
pub fn fewer_labels(runs: &[(CompareRun, DataSource)], seeds: u64) -> Result<FewerLabels> {
    let rows = measure(runs, seeds)?;
    let mut pooled = Vec::new();
    for g in GROUPS {
        for m in METHODS {
            for (policy, _) in policies() {
                pooled.extend(pool(&rows, g, m, &policy.to_string(), |r| in_group(g, r)));
            }
        }
    }
    let targets = targets(&rows);
    Ok(FewerLabels {
        label_seeds: seeds,
        rows,
        pooled,
        targets,
    })
}

/// The pooled row of `group`, `method` and `policy`.
pub fn pooled_of<'a>(
    f: &'a FewerLabels,
    group: &str,
    method: MethodKind,
    policy: &str,
) -> Option<&'a PooledLabels> {
    f.pooled
        .iter()
        .find(|p| p.runs == group && p.method == method && p.policy == policy)
}

/// One figure per group of runs: coverage against labels used, a solid
/// curve per method for `budget` (uncertainty-driven), dashed for `random`,
/// crosses for `flagged` and `uncertainty:0.1,1`.
pub fn figures(f: &FewerLabels) -> Result<Vec<Figure>> {
    let mut out = Vec::new();
    for (g, group) in GROUPS.iter().enumerate() {
        let mut series = Vec::new();
        for (c, m) in METHODS.iter().enumerate() {
            let curve = |family: &str| -> Vec<(f64, f64)> {
                let mut pts: Vec<(f64, f64)> = policies()
                    .iter()
                    .map(|(q, _)| q.to_string())
                    .filter(|q| q.starts_with(family) || q == "always")
                    .filter_map(|q| pooled_of(f, group, *m, &q))
                    .map(|p| (p.label_fraction.mean, p.coverage.mean))
                    .collect();
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                pts
            };
            let budget = curve("budget");
            if budget.is_empty() {
                continue;
            }
            series.push(TradeoffSeries {
                name: format!("{m} budget"),
                points: budget,
                color: c,
                dashed: false,
                markers: false,
            });
            series.push(TradeoffSeries {
                name: format!("{m} random"),
                points: curve("random"),
                color: c,
                dashed: true,
                markers: false,
            });
            series.push(TradeoffSeries {
                name: format!("{m} flagged, uncertainty"),
                points: ["flagged", UNCERTAINTY_POLICY]
                    .iter()
                    .filter_map(|q| pooled_of(f, group, *m, q))
                    .map(|p| (p.label_fraction.mean, p.coverage.mean))
                    .collect(),
                color: c,
                dashed: false,
                markers: true,
            });
        }
        if series.is_empty() {
            continue;
        }
        out.push(Figure {
            group: FigureGroup::FewerLabels,
            name: format!("fewer_labels_{g}"),
            caption: format!(
                "Coverage over every step against the fraction of steps labelled, {group} pooled, mean over {} label seeds. What to look at: how far each curve stays near the 0.9 line as labels fall: solid is budget:B,100 (asks where U_t is large), dashed random:P, crosses flagged (outside the guarantee) and {UNCERTAINTY_POLICY}.",
                f.label_seeds
            ),
            svg: labels_tradeoff_svg(&format!("Fewer labels: {group}"), &series, 0.9)?,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_policies_cover_every_budget_and_parse_back() {
        let p = policies();
        assert_eq!(p.len(), 1 + 2 * 4 + 2);
        for (q, _) in &p {
            assert_eq!(q.to_string().parse::<QueryPolicy>().unwrap(), *q);
        }
        assert!(p.iter().any(|(q, _)| q.to_string() == TARGET_POLICY));
        assert!(!QueryPolicy::Flagged.within_guarantee());
    }

    #[test]
    fn spreads_leave_out_nan_and_have_the_sample_sd() {
        let s = Spread::of(&[1.0, 3.0, f64::NAN]);
        assert_eq!(s.mean, 2.0);
        assert!((s.sd - 2f64.sqrt()).abs() < 1e-12);
        assert!(Spread::of(&[f64::NAN]).mean.is_nan());
        assert_eq!(Spread::of(&[0.5]).sd, 0.0);
    }
}
