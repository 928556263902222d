//! The paper's figures, claim by claim (issue 34, item 7).
//!
//! Each qualitative claim the paper makes about one of its figures (the
//! captions of figs. 1 and 3-11, and the Takeaway 3 text that reads fig. 5)
//! is judged on the replay of the authors' published runs and human labels
//! (stage 4 and the authors' half of stage 3 of [`crate::reproduce`]) by a
//! rule stated beside it. [`judge`] returns one [`FigureClaim`] per claim:
//! the paper's words, the data, the rule, the numbers and a [`Verdict`].
//! Nothing here knows what the paper's figures looked like: every verdict is
//! computed from the traces.
//!
//! Positions inside a trajectory are fractions of its length: step `i` of a
//! trajectory of `n` steps lies in its tenth `floor(10 i / n)` (0 to 9), and
//! a claim's numbers pool those tenths over the user's trajectories (each
//! step counts once). "The start" is the first tenth, "the end" the last,
//! "the middle" the eight between.

use crate::findings::vs;
use std::f64::consts::FRAC_1_SQRT_2;
use std::ops::Range;

use conformal::MethodKind;
use serde::Serialize;
use teleop_sim::gridworld::{BRANCH, TUNNEL_ENTRANCE};

use crate::keys::{Context, Env, Goal, SchemeKey, Who, setting_label};
use crate::paper_data::PublishedMethod;
use crate::replay::TraceRow;
use crate::reproduce::joystick::JoystickMapSummary;
use crate::results::{SchemeResult, Verdict};

/// A share that counts as "only", "mostly" or "become covered": 90 %, the
/// paper's own target coverage `1 - alpha`.
pub const MOSTLY: f64 = 0.9;

/// "Throughout": each tenth flags at least this fraction of the run's
/// overall flagged fraction.
pub const THROUGHOUT: f64 = 0.5;

/// One claim of the paper about one of its figures, judged.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FigureClaim {
    /// `fig4-alice`: the figure and what of it.
    pub id: &'static str,
    /// `Fig. 4 (center)`: where the paper makes the claim.
    pub figure: &'static str,
    /// The paper's words, from its LaTeX source (macros written out).
    pub quote: &'static str,
    /// What it is judged on: the run, the controller, the threshold.
    pub data: String,
    /// The rule that decides the verdict.
    pub rule: String,
    /// Holds, does not hold, or cannot be judged here.
    pub verdict: Verdict,
    /// The numbers behind the verdict, or why it cannot be judged.
    pub detail: String,
}

/// One of the authors' published runs as replayed (stage 4): the trace a
/// figure of the paper was drawn from.
#[derive(Debug, Clone)]
pub(crate) struct ReplayedRun {
    pub env: Env,
    pub context: Context,
    pub user: Who,
    pub method: PublishedMethod,
    /// The run's (the paper's) beta.
    pub beta: f64,
    /// The model folder under the data root.
    pub model_dir: String,
    /// The replay, step for step (ACQR and QR in the published arithmetic).
    pub trace: Vec<TraceRow>,
    /// Each step's GridWorld cell (x, y), row for row with `trace`; empty
    /// for the 7-DoF runs.
    pub cells: Vec<(f64, f64)>,
    /// The joystick map (fig. 1) drawn from this run's controller, if any.
    pub joystick: Option<JoystickMapSummary>,
}

/// What a rule found: a verdict with its numbers, or why there is none.
enum Outcome {
    Judged { holds: bool, numbers: String },
    Open(String),
}

/// Shorthand for a judged outcome.
fn judged(holds: bool, numbers: String) -> Outcome {
    Outcome::Judged { holds, numbers }
}

fn claim(
    id: &'static str,
    figure: &'static str,
    quote: &'static str,
    data: String,
    rule: String,
    outcome: Outcome,
) -> FigureClaim {
    let (verdict, detail) = match outcome {
        Outcome::Judged {
            holds: true,
            numbers,
        } => (Verdict::Holds, numbers),
        Outcome::Judged {
            holds: false,
            numbers,
        } => (Verdict::DoesNotHold, numbers),
        Outcome::Open(why) => (Verdict::CannotBeJudged, why),
    };
    FigureClaim {
        id,
        figure,
        quote,
        data,
        rule,
        verdict,
        detail,
    }
}

/// Every figure claim, judged on the authors' replayed `runs` and their
/// human-label `schemes` rows (the other sources' rows are ignored). Without
/// the authors' data both are empty and so is the answer.
pub(crate) fn judge(runs: &[ReplayedRun], schemes: &[SchemeResult]) -> Vec<FigureClaim> {
    let authors: Vec<&SchemeResult> = schemes
        .iter()
        .filter(|s| s.source == crate::keys::DataSource::Authors && !s.fitted)
        .collect();
    if runs.is_empty() && authors.is_empty() {
        return Vec::new();
    }
    let mut out = fig1(runs);
    out.extend(fig3(runs));
    out.extend(fig4(runs));
    out.extend(fig6(runs));
    out.extend(fig7_and_10(runs));
    out.push(fig8(runs));
    out.extend(fig9(runs));
    out.extend(takeaway3(&authors));
    out
}

// ---------------------------------------------------------------- helpers

fn find(
    runs: &[ReplayedRun],
    env: Env,
    context: Context,
    user: Who,
    method: PublishedMethod,
) -> Option<&ReplayedRun> {
    runs.iter()
        .find(|r| r.env == env && r.context == context && r.user == user && r.method == method)
}

/// `the authors' cup/latent_prefs ACQR run, Alice (3 trajectories, 812
/// steps; beta 0.15)`, or the run named alone when it was not replayed.
fn describe(
    run: Option<&ReplayedRun>,
    env: Env,
    context: Context,
    user: Who,
    method: &str,
) -> String {
    let name = format!(
        "the authors' {} {method} run, {user}",
        setting_label(env, context)
    );
    match run {
        Some(r) => format!(
            "{name} ({} trajectories, {} steps; beta {:?})",
            trajectories(&r.trace).len(),
            r.trace.len(),
            r.beta
        ),
        None => format!("{name} (not replayed)"),
    }
}

fn not_replayed() -> Outcome {
    Outcome::Open("the run was not replayed (the authors' data is incomplete)".into())
}

/// The trajectories of a trace, as row ranges: a new one starts where the
/// key changes or `t` does not increase (the replay's own split).
fn trajectories(trace: &[TraceRow]) -> Vec<Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..trace.len() {
        if trace[i].trajectory != trace[i - 1].trajectory || trace[i].t <= trace[i - 1].t {
            out.push(start..i);
            start = i;
        }
    }
    if !trace.is_empty() {
        out.push(start..trace.len());
    }
    out
}

/// The tenth (0-9) of its trajectory that step `i` of `n` lies in.
fn tenth(i: usize, n: usize) -> usize {
    (10 * i / n.max(1)).min(9)
}

/// A value pooled per tenth of trajectory position.
#[derive(Debug, Default)]
struct Tenths {
    sum: [f64; 10],
    n: [usize; 10],
}

impl Tenths {
    /// `value` of every step of `trace` that has one (finite), by tenth.
    fn of(trace: &[TraceRow], value: impl Fn(&[TraceRow], usize) -> Option<f64>) -> Self {
        let mut t = Tenths::default();
        for r in trajectories(trace) {
            let rows = &trace[r];
            for i in 0..rows.len() {
                if let Some(v) = value(rows, i).filter(|v| v.is_finite()) {
                    let d = tenth(i, rows.len());
                    t.sum[d] += v;
                    t.n[d] += 1;
                }
            }
        }
        t
    }

    /// The mean over tenths `from..=to`, if any step is there.
    fn mean(&self, from: usize, to: usize) -> Option<f64> {
        let n: usize = self.n[from..=to].iter().sum();
        (n > 0).then(|| self.sum[from..=to].iter().sum::<f64>() / n as f64)
    }

    /// Every tenth's mean, or `None` if one has no step.
    fn means(&self) -> Option<[f64; 10]> {
        let mut out = [0.0; 10];
        for (d, m) in out.iter_mut().enumerate() {
            *m = self.mean(d, d)?;
        }
        Some(out)
    }
}

fn uncertainty(rows: &[TraceRow], i: usize) -> Option<f64> {
    Some(rows[i].uncertainty)
}

fn flagged(rows: &[TraceRow], i: usize) -> Option<f64> {
    Some(f64::from(u8::from(rows[i].flagged)))
}

/// The change of `x` over step `i`, `x_{i+1} - x_{i-1}` (both neighbours in
/// the trajectory, both finite).
fn centred(rows: &[TraceRow], i: usize, x: fn(&TraceRow) -> f64) -> Option<f64> {
    let (a, b) = (x(rows.get(i.checked_sub(1)?)?), x(rows.get(i + 1)?));
    (a.is_finite() && b.is_finite()).then_some(b - a)
}

/// The change of `x` after step `i`, `x_{i+1} - x_i`.
fn forward(rows: &[TraceRow], i: usize, x: fn(&TraceRow) -> f64) -> Option<f64> {
    let (a, b) = (x(&rows[i]), x(rows.get(i + 1)?));
    (a.is_finite() && b.is_finite()).then_some(b - a)
}

fn alpha(r: &TraceRow) -> f64 {
    r.alpha
}

fn lambda(r: &TraceRow) -> f64 {
    r.lambda
}

fn mean(v: impl IntoIterator<Item = f64>) -> Option<f64> {
    let (s, n) = v
        .into_iter()
        .filter(|x| x.is_finite())
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| s / n as f64)
}

fn pct(x: f64) -> String {
    format!("{:.1} %", 100.0 * x)
}

/// Ten values as `a / b / ... / j` at 4 decimals (no relation printed).
fn list(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:.4}"))
        .collect::<Vec<_>>()
        .join(" / ")
}

/// The flagged steps' spans, `steps 3-5, 9` (0-based), or `none`.
fn spans(flags: &[bool]) -> String {
    let mut out = Vec::new();
    let mut i = 0;
    while i < flags.len() {
        if flags[i] {
            let s = i;
            while i + 1 < flags.len() && flags[i + 1] {
                i += 1;
            }
            out.push(if s == i {
                s.to_string()
            } else {
                format!("{s}-{i}")
            });
        }
        i += 1;
    }
    if out.is_empty() {
        "none".into()
    } else {
        format!("steps {}", out.join(", "))
    }
}

// ---------------------------------------------------------------- fig. 1

const FIG1_QUOTE: &str = "(left, top) If the human pushes up or to the left on the joystick, the robot has low \
     uncertainty, because it knows with high probability the person wants to go forward towards the object. (left, \
     bottom) If the human pushes backwards on the joystick, the robot predicts a large pivot backwards, but is \
     rightfully uncertain this is what the human intended.";

/// The mean U over the grid inputs within 45 degrees of each joystick
/// direction (origin excluded): up (+u1), left (-u0), right (+u0), back (-u1).
fn sector_means(axis: &[f64], u: &[f64]) -> Option<[f64; 4]> {
    let n = axis.len();
    if n == 0 || u.len() != n * n {
        return None;
    }
    let dirs = [(0.0, 1.0), (-1.0, 0.0), (1.0, 0.0), (0.0, -1.0)];
    let mut out = [0.0; 4];
    for (k, (dx, dy)) in dirs.into_iter().enumerate() {
        out[k] = mean((0..n * n).filter_map(|c| {
            let (x, y) = (axis[c % n], axis[c / n]);
            let r = x.hypot(y);
            (r > 0.0 && x * dx + y * dy >= r * FRAC_1_SQRT_2 - 1e-12).then_some(u[c])
        }))?;
    }
    Some(out)
}

/// Fig. 1: on the joystick map of the authors' controller (goal reaching and
/// cup grasping under latent preferences, the figures' "Figure 1
/// counterpart"), up and left are less uncertain than backwards.
fn fig1(runs: &[ReplayedRun]) -> Vec<FigureClaim> {
    [(Env::Cup, "fig1-cup"), (Env::Goal, "fig1-goal")]
        .into_iter()
        .map(|(env, id)| {
            let run = find(
                runs,
                env,
                Context::LatentPreferences,
                Who::Alice,
                PublishedMethod::Acqr,
            );
            let map = run.and_then(|r| r.joystick.as_ref());
            let data = match (run, map) {
                (Some(r), Some(m)) => format!(
                    "the authors' {} controller (models/{}, the ACQR run's weights) at the start state of Alice's first \
                     trajectory, its intervals expanded by lambda {:.3} (the median lambda_t of ACQR on Alice's data): \
                     the numbers behind our \"Figure 1 counterpart\" map, {} x {} joystick inputs",
                    setting_label(env, Context::LatentPreferences),
                    r.model_dir,
                    m.lambda,
                    m.axis.len(),
                    m.axis.len()
                ),
                _ => format!(
                    "the authors' {} controller",
                    setting_label(env, Context::LatentPreferences)
                ),
            };
            let outcome = match map {
                None => Outcome::Open("no joystick map was drawn for this run".into()),
                Some(m) => match sector_means(&m.axis, &m.u) {
                    None => Outcome::Open("the map's grid is empty or malformed".into()),
                    Some([up, left, right, back]) => judged(
                        up < back && left < back,
                        format!(
                            "mean U: {}; {}; right {right:.4}; grid median {} (U from {:.4} at ({:.2}, {:.2}) to {:.4} at ({:.2}, {:.2}))",
                            vs("up", up, "backward", back),
                            vs("left", left, "backward", back),
                            crate::order_stats::median(&m.u).map_or("-".into(), |x| format!("{x:.4}")),
                            m.u_range.0,
                            m.least_uncertain_input.0,
                            m.least_uncertain_input.1,
                            m.u_range.1,
                            m.most_uncertain_input.0,
                            m.most_uncertain_input.1,
                        ),
                    ),
                },
            };
            claim(
                id,
                "Fig. 1 (left)",
                FIG1_QUOTE,
                data,
                "Reading the joystick as the map draws it (u0 across, u1 up): up = +u1, left = -u0, backward = -u1; each \
                 direction's sector is the grid inputs within 45 degrees of it (the origin excluded). Holds if the mean U \
                 over the up sector and over the left sector are each below the mean U over the backward sector."
                    .into(),
                outcome,
            )
        })
        .collect()
}

// ---------------------------------------------------------------- fig. 3

/// Fig. 3 (cup grasping, latent preferences, Alice, ACQR): U highest at the
/// start and end; alpha_t up then down; lambda_t rising at flagged steps.
fn fig3(runs: &[ReplayedRun]) -> Vec<FigureClaim> {
    let (env, context, user) = (Env::Cup, Context::LatentPreferences, Who::Alice);
    let run = find(runs, env, context, user, PublishedMethod::Acqr);
    let data = describe(run, env, context, user, "ACQR");
    let start_end = match run {
        None => not_replayed(),
        Some(r) => {
            let t = Tenths::of(&r.trace, uncertainty);
            match (t.mean(0, 0), t.mean(1, 8), t.mean(9, 9), t.means()) {
                (Some(first), Some(middle), Some(last), Some(all)) => judged(
                    first > middle && last > middle,
                    format!(
                        "mean U_t: {}; {}; per tenth {}",
                        vs("first tenth", first, "middle", middle),
                        vs("last tenth", last, "middle", middle),
                        list(&all)
                    ),
                ),
                _ => Outcome::Open("a trajectory too short to have ten tenths".into()),
            }
        }
    };
    let alpha_claim = match run {
        None => not_replayed(),
        Some(r) => {
            let mut rows = Vec::new();
            let mut all = true;
            for (k, range) in trajectories(&r.trace).into_iter().enumerate() {
                let a: Vec<f64> = r.trace[range].iter().map(alpha).collect();
                let Some((peak, max)) = a
                    .iter()
                    .copied()
                    .enumerate()
                    .filter(|(_, x)| x.is_finite())
                    .max_by(|x, y| x.1.total_cmp(&y.1))
                else {
                    continue;
                };
                let (first, last) = (a[0], a[a.len() - 1]);
                let ok = peak > 0 && last < max;
                all &= ok;
                rows.push(format!(
                    "trajectory {k}: alpha_t {first:.4} at step 0, peak {max:.4} at step {peak} ({} of its {} steps), {}",
                    pct(peak as f64 / a.len() as f64),
                    a.len(),
                    vs("at its end", last, "peak", max)
                ));
            }
            if rows.is_empty() {
                Outcome::Open("no finite alpha_t".into())
            } else {
                judged(all, rows.join("; "))
            }
        }
    };
    let lambda_claim = match run {
        None => not_replayed(),
        Some(r) => {
            let (mut at_flag, mut elsewhere) = (Vec::new(), Vec::new());
            for range in trajectories(&r.trace) {
                let rows = &r.trace[range];
                for i in 0..rows.len() {
                    if let Some(d) = centred(rows, i, lambda) {
                        if rows[i].flagged {
                            at_flag.push(d)
                        } else {
                            elsewhere.push(d)
                        }
                    }
                }
            }
            match (
                mean(at_flag.iter().copied()),
                mean(elsewhere.iter().copied()),
            ) {
                (Some(f), Some(u)) => judged(
                    f > u,
                    format!(
                        "mean change of lambda_t over a step: {} ({} flagged, {} unflagged steps)",
                        vs("flagged", f, "unflagged", u),
                        at_flag.len(),
                        elsewhere.len()
                    ),
                ),
                (None, _) => Outcome::Open("no flagged step with both neighbours".into()),
                (_, None) => Outcome::Open("no unflagged step with both neighbours".into()),
            }
        }
    };
    vec![
        claim(
            "fig3-start-end",
            "Fig. 3 (right) and Takeaway 1",
            "Using ACQR, we see that uncertainty is highest at the start and end of the interaction when the human has to \
             give the final inputs to orient the robot arm to face downward to achieve their desired cup grasp (shown in \
             right, Figure 3). [Caption:] For grasps on the lip, there is higher uncertainty at the start of the \
             trajectory and at the grasp location, due to the variance in lip grasp demonstrations in the training \
             dataset.",
            data.clone(),
            "Pooled over Alice's trajectories, each step at its position as a fraction of its own trajectory: holds if \
             the mean U_t over the first 10 % of each trajectory's steps and the mean over the last 10 % each exceed the \
             mean over the middle 80 %."
                .into(),
            start_end,
        ),
        claim(
            "fig3-alpha",
            "Fig. 3 (right)",
            "While alpha_t increases initially, it decreases later as the robot orients itself towards the cup and as it \
             approaches the cup, and uncertainty in the desired high-dimensional action increases.",
            data.clone(),
            "Per trajectory: alpha_t's peak comes after step 0 (it increased first) and its last value is below the \
             peak (it decreased later). Holds if every trajectory of Alice's does."
                .into(),
            alpha_claim,
        ),
        claim(
            "fig3-lambda",
            "Fig. 3 (right)",
            "Correspondingly, lambda_t increases at the points of uncertainty.",
            data,
            "The change of lambda_t over step t, lambda_{t+1} - lambda_{t-1} (both neighbours in the trajectory), \
             pooled over Alice's trajectories: holds if its mean over the flagged steps (U_t > beta) exceeds its mean \
             over the unflagged ones."
                .into(),
            lambda_claim,
        ),
    ]
}

// ---------------------------------------------------------------- fig. 4

/// Fig. 4 (goal reaching, latent preferences): Alice's flags at the start,
/// Bob's throughout, and ACQR's state lower/higher for Alice throughout.
fn fig4(runs: &[ReplayedRun]) -> Vec<FigureClaim> {
    let (env, context) = (Env::Goal, Context::LatentPreferences);
    let alice = find(runs, env, context, Who::Alice, PublishedMethod::Acqr);
    let bob = find(runs, env, context, Who::Bob, PublishedMethod::Acqr);
    let flags_by_tenth = |r: &ReplayedRun| {
        let mut n = [0usize; 10];
        for range in trajectories(&r.trace) {
            let rows = &r.trace[range];
            for (i, row) in rows.iter().enumerate() {
                if row.flagged {
                    n[tenth(i, rows.len())] += 1;
                }
            }
        }
        n
    };
    let start = match alice {
        None => not_replayed(),
        Some(r) => {
            let n = flags_by_tenth(r);
            let total: usize = n.iter().sum();
            if total == 0 {
                Outcome::Open("Alice's run flags no step at this beta".into())
            } else {
                let share: Vec<f64> = n.iter().map(|&k| k as f64 / total as f64).collect();
                judged(
                    share[0] >= MOSTLY,
                    format!(
                        "{total} of {} steps flagged ({}); share of the flagged steps per tenth of their trajectory, first \
                         to last: {}; {}",
                        r.trace.len(),
                        pct(total as f64 / r.trace.len().max(1) as f64),
                        share
                            .iter()
                            .map(|&s| pct(s))
                            .collect::<Vec<_>>()
                            .join(" / "),
                        vs("in the first tenth", share[0], "", MOSTLY)
                    ),
                )
            }
        }
    };
    let throughout = match bob {
        None => not_replayed(),
        Some(r) => {
            let f = Tenths::of(&r.trace, flagged);
            let overall = f.mean(0, 9).unwrap_or(0.0);
            match f.means() {
                None => Outcome::Open("a trajectory too short to have ten tenths".into()),
                Some(_) if overall == 0.0 => {
                    Outcome::Open("Bob's run flags no step at this beta".into())
                }
                Some(per) => {
                    let low: Vec<String> = per
                        .iter()
                        .enumerate()
                        .filter(|(_, x)| **x < THROUGHOUT * overall)
                        .map(|(d, x)| {
                            format!("tenth {}: {}", d + 1, vs("", *x, "", THROUGHOUT * overall))
                        })
                        .collect();
                    judged(
                        low.is_empty(),
                        format!(
                            "flagged overall {}; flagged fraction per tenth, first to last: {}; {}",
                            pct(overall),
                            list(&per),
                            if low.is_empty() {
                                "every tenth at or above half the overall fraction".to_string()
                            } else {
                                format!("below half the overall fraction: {}", low.join(", "))
                            }
                        ),
                    )
                }
            }
        }
    };
    let state = match (alice, bob) {
        (Some(a), Some(b)) => {
            let of = |r: &ReplayedRun, x: fn(&TraceRow) -> f64| {
                Tenths::of(&r.trace, move |rows, i| Some(x(&rows[i])))
            };
            let (la, lb, aa, ab) = (of(a, lambda), of(b, lambda), of(a, alpha), of(b, alpha));
            match (la.means(), lb.means(), aa.means(), ab.means()) {
                (Some(la_t), Some(lb_t), Some(aa_t), Some(ab_t)) => {
                    let lam_ok = (0..10).filter(|&d| la_t[d] < lb_t[d]).count();
                    let alp_ok = (0..10).filter(|&d| aa_t[d] > ab_t[d]).count();
                    let overall = |t: &Tenths| t.mean(0, 9).unwrap_or(f64::NAN);
                    let mut failing: Vec<String> = Vec::new();
                    for d in 0..10 {
                        if la_t[d] >= lb_t[d] {
                            failing.push(format!(
                                "tenth {} lambda_t {}",
                                d + 1,
                                vs("Alice", la_t[d], "Bob", lb_t[d])
                            ));
                        }
                        if aa_t[d] <= ab_t[d] {
                            failing.push(format!(
                                "tenth {} alpha_t {}",
                                d + 1,
                                vs("Alice", aa_t[d], "Bob", ab_t[d])
                            ));
                        }
                    }
                    judged(
                        lam_ok == 10 && alp_ok == 10,
                        format!(
                            "mean lambda_t {}, Alice lower in {lam_ok} of 10 tenths; mean alpha_t {}, Alice higher in {alp_ok} \
                             of 10 tenths{}",
                            vs("Alice", overall(&la), "Bob", overall(&lb)),
                            vs("Alice", overall(&aa), "Bob", overall(&ab)),
                            if failing.is_empty() {
                                String::new()
                            } else {
                                format!("; not so in: {}", failing.join(", "))
                            }
                        ),
                    )
                }
                _ => Outcome::Open("a trajectory too short to have ten tenths".into()),
            }
        }
        _ => not_replayed(),
    };
    vec![
        claim(
            "fig4-alice",
            "Fig. 4 (center) and Takeaway 2",
            "(center) Alice's demonstration contains high uncertainty only at the beginning of the task. [Takeaway 2:] \
             ACQR run on demonstrations in D_calib^A contain fewer instances of high uncertainty, only flagging the \
             start states as uncertain",
            describe(alice, env, context, Who::Alice, "ACQR"),
            format!(
                "\"The beginning\" is the first 10 % of each trajectory's steps; holds if at least {} of Alice's flagged \
                 steps (U_t > beta, pooled over her trajectories) lie there.",
                pct(MOSTLY)
            ),
            start,
        ),
        claim(
            "fig4-bob",
            "Fig. 4 (right)",
            "(right) Bob's indirect path flags high uncertainty throughout.",
            describe(bob, env, context, Who::Bob, "ACQR"),
            format!(
                "Pooled over Bob's trajectories by tenth of trajectory position: holds if every tenth's flagged fraction \
                 is at least {} of the run's overall flagged fraction.",
                pct(THROUGHOUT)
            ),
            throughout,
        ),
        claim(
            "fig4-lambda-alpha",
            "Fig. 4",
            "ACQR maintains lower lambda_t and higher alpha_t throughout D_calib^A demonstration than throughout \
             D_calib^B.",
            format!(
                "{} against {}",
                describe(alice, env, context, Who::Alice, "ACQR"),
                describe(bob, env, context, Who::Bob, "ACQR")
            ),
            "Each user's mean lambda_t and mean alpha_t per tenth of trajectory position (pooled over the user's \
             trajectories): holds if in every one of the ten tenths Alice's mean lambda_t is below Bob's and her mean \
             alpha_t above his."
                .into(),
            state,
        ),
    ]
}

// ---------------------------------------------------------------- fig. 6

/// Whether a GridWorld cell is inside the low-control-precision map's
/// tunnel: the row y = 12 east of its entrance (7, 12), the last open-region
/// cell (`teleop_sim::gridworld`, read off the authors' recordings).
fn in_tunnel((x, y): (f64, f64)) -> bool {
    y == f64::from(TUNNEL_ENTRANCE.1) && x > f64::from(TUNNEL_ENTRANCE.0)
}

/// Fig. 6 (GridWorld, low control precision, Alice): flags on the approach,
/// low U in the tunnel, alpha_t down then up.
fn fig6(runs: &[ReplayedRun]) -> Vec<FigureClaim> {
    let (env, context, user) = (Env::GridWorld, Context::ControlPrecision, Who::Alice);
    let run = find(runs, env, context, user, PublishedMethod::Acqr)
        .filter(|r| r.cells.len() == r.trace.len());
    let data = describe(run, env, context, user, "ACQR");
    let region = |r: &ReplayedRun, inside: bool| -> Vec<usize> {
        (0..r.trace.len())
            .filter(|&i| in_tunnel(r.cells[i]) == inside)
            .collect()
    };
    let approach_claim = match run {
        None => not_replayed(),
        Some(r) => {
            let (out, tun) = (region(r, false), region(r, true));
            let flags = |v: &[usize]| v.iter().filter(|&&i| r.trace[i].flagged).count();
            let (fo, ft) = (flags(&out), flags(&tun));
            if fo + ft == 0 {
                Outcome::Open("no step flagged at this beta".into())
            } else {
                let share = fo as f64 / (fo + ft) as f64;
                judged(
                    share >= MOSTLY,
                    format!(
                        "{} flagged steps: {fo} on the approach ({} of its {} steps), {ft} in the tunnel ({} of its {}); \
                         {}",
                        fo + ft,
                        pct(fo as f64 / out.len().max(1) as f64),
                        out.len(),
                        pct(ft as f64 / tun.len().max(1) as f64),
                        tun.len(),
                        vs("share on the approach", share, "", MOSTLY)
                    ),
                )
            }
        }
    };
    let tunnel_claim = match run {
        None => not_replayed(),
        Some(r) => {
            let u = |v: Vec<usize>| mean(v.into_iter().map(|i| r.trace[i].uncertainty));
            match (u(region(r, true)), u(region(r, false))) {
                (Some(t), Some(a)) => judged(
                    t < r.beta && t < a,
                    format!(
                        "mean U_t: {}; {}",
                        vs("in the tunnel", t, "beta", r.beta),
                        vs("in the tunnel", t, "on the approach", a)
                    ),
                ),
                _ => Outcome::Open("no step in the tunnel, or none on the approach".into()),
            }
        }
    };
    let alpha_claim = match run {
        None => not_replayed(),
        Some(r) => {
            let (mut out, mut tun) = (Vec::new(), Vec::new());
            for range in trajectories(&r.trace) {
                let rows = &r.trace[range.clone()];
                for (i, row) in range.clone().enumerate() {
                    if let Some(d) = forward(rows, i, alpha) {
                        if in_tunnel(r.cells[row]) {
                            tun.push(d)
                        } else {
                            out.push(d)
                        }
                    }
                }
            }
            match (mean(out.iter().copied()), mean(tun.iter().copied())) {
                (Some(a), Some(t)) => judged(
                    a < 0.0 && t > 0.0,
                    format!(
                        "mean change of alpha_t per step: {} on the approach ({} steps), {} in the tunnel ({} steps)",
                        vs("", a, "", 0.0),
                        out.len(),
                        vs("", t, "", 0.0),
                        tun.len()
                    ),
                ),
                _ => Outcome::Open("no step in the tunnel, or none on the approach".into()),
            }
        }
    };
    let tunnel_rule = "The tunnel is the row y = 12 east of its entrance cell (7, 12) (the map of teleop-sim's GridWorld, \
                       read off the authors' recordings: the open region x 0-7, y 5-19, then a one-cell tunnel to the \
                       goal (23, 12)); the approach is every step outside it.";
    vec![
        claim(
            "fig6-approach",
            "Fig. 6",
            "The areas of highest uncertainty (beta = 1.0) occur as the heldout demonstration approaches the tunnel.",
            data.clone(),
            format!(
                "{tunnel_rule} Holds if at least {} of the flagged steps (U_t > beta, pooled over Alice's trajectories) \
                 are approach steps.",
                pct(MOSTLY)
            ),
            approach_claim,
        ),
        claim(
            "fig6-tunnel",
            "Fig. 6 and Takeaway 4",
            "Inside the tunnel, uncertainty is low. [Takeaway 4:] Once inside the tunnel, uncertainty is low",
            data.clone(),
            format!(
                "{tunnel_rule} Holds if the mean U_t over the tunnel steps is below beta and below the mean over the \
                 approach steps."
            ),
            tunnel_claim,
        ),
        claim(
            "fig6-alpha",
            "Fig. 6",
            "alpha_t decreases throughout the approach to the tunnel, and increases once inside the tunnel.",
            data,
            format!(
                "{tunnel_rule} The change of alpha_t after step t, alpha_{{t+1}} - alpha_t, counted in step t's region: \
                 holds if its mean is negative over the approach steps and positive over the tunnel steps."
            ),
            alpha_claim,
        ),
    ]
}

// ---------------------------------------------------------------- figs. 7 and 10

/// Figs. 7 and 10 (cup grasping and goal reaching, low control precision,
/// Alice): flags on the way, the lowest U at the end where the object is.
fn fig7_and_10(runs: &[ReplayedRun]) -> Vec<FigureClaim> {
    let mut out = Vec::new();
    for env in [Env::Cup, Env::Goal] {
        let (context, user) = (Context::ControlPrecision, Who::Alice);
        let run = find(runs, env, context, user, PublishedMethod::Acqr);
        let data = describe(run, env, context, user, "ACQR");
        let way = match run {
            None => not_replayed(),
            Some(r) => {
                let f = Tenths::of(&r.trace, flagged);
                let overall = f.mean(0, 9).unwrap_or(0.0);
                match (f.means(), f.mean(0, 8), f.mean(9, 9)) {
                    (Some(per), Some(before), Some(end)) => {
                        if overall == 0.0 {
                            Outcome::Open("no step flagged at this beta".into())
                        } else if env == Env::Cup {
                            judged(
                                before > end,
                                format!(
                                    "flagged fraction: {}; per tenth {}",
                                    vs("on the way", before, "at the grasp", end),
                                    list(&per)
                                ),
                            )
                        } else {
                            let low: Vec<String> = per[..9]
                                .iter()
                                .enumerate()
                                .filter(|(_, x)| **x < THROUGHOUT * overall)
                                .map(|(d, x)| {
                                    format!(
                                        "tenth {}: {}",
                                        d + 1,
                                        vs("", *x, "", THROUGHOUT * overall)
                                    )
                                })
                                .collect();
                            judged(
                                low.is_empty(),
                                format!(
                                    "flagged overall {}; per tenth {}; {}",
                                    pct(overall),
                                    list(&per),
                                    if low.is_empty() {
                                        "each of the first nine tenths at or above half the overall fraction".to_string()
                                    } else {
                                        format!(
                                            "below half the overall fraction: {}",
                                            low.join(", ")
                                        )
                                    }
                                ),
                            )
                        }
                    }
                    _ => Outcome::Open("a trajectory too short to have ten tenths".into()),
                }
            }
        };
        let end = match run {
            None => not_replayed(),
            Some(r) => match Tenths::of(&r.trace, uncertainty).means() {
                None => Outcome::Open("a trajectory too short to have ten tenths".into()),
                Some(per) => {
                    let (lowest, min) = per
                        .iter()
                        .copied()
                        .enumerate()
                        .min_by(|a, b| a.1.total_cmp(&b.1))
                        .unwrap_or((0, f64::NAN));
                    judged(
                        lowest == 9,
                        format!(
                            "mean U_t per tenth, first to last: {}; the lowest is tenth {} ({min:.4}){}",
                            list(&per),
                            lowest + 1,
                            if lowest == 9 {
                                String::new()
                            } else {
                                format!("; {}", vs("last tenth", per[9], "lowest", min))
                            }
                        ),
                    )
                }
            },
        };
        let end_rule = "The trajectories end at the object, so \"at the grasp location\" / \"near the object\" is read as \
                        the last 10 % of each trajectory's steps: holds if, pooled over Alice's trajectories, the mean \
                        U_t over that last tenth is the lowest of the ten tenths' means.";
        if env == Env::Cup {
            out.push(claim(
                "fig7-path",
                "Fig. 7 (right)",
                "ACQR flags high uncertainty in the path towards the cup",
                data.clone(),
                "Pooled over Alice's trajectories by tenth of trajectory position: holds if the flagged fraction on the way \
                 (the first 90 % of the steps) exceeds that at the grasp (the last 10 %)."
                    .into(),
                way,
            ));
            out.push(claim(
                "fig7-grasp",
                "Fig. 7 (right)",
                "but has the lowest uncertainty at the grasp location (right), where high precision is required.",
                data,
                end_rule.into(),
                end,
            ));
        } else {
            out.push(claim(
                "fig10-free-space",
                "Fig. 10 (right) and its text",
                "ACQR flags high uncertainty throughout the trajectory's movement in free space [text: ACQR flags high \
                 uncertainty (beta=0.05) throughout the trajectory]",
                data.clone(),
                format!(
                    "Free space is the first 90 % of each trajectory's steps (the last 10 % is near the object): holds if \
                     each of those nine tenths, pooled over Alice's trajectories, has a flagged fraction at least {} of \
                     the run's overall flagged fraction.",
                    pct(THROUGHOUT)
                ),
                way,
            ));
            out.push(claim(
                "fig10-object",
                "Fig. 10 (right) and its text",
                "but has the lowest uncertainty near the object (right), where high precision is exhibited in the \
                 training data. [Text:] but has the lowest uncertainty at the end near the object",
                data,
                end_rule.into(),
                end,
            ));
        }
    }
    out
}

// ---------------------------------------------------------------- fig. 8

/// Fig. 8 (cup grasping): where QR's interval misses, ACQR's is wider and
/// covers.
fn fig8(runs: &[ReplayedRun]) -> FigureClaim {
    let (env, context, user) = (Env::Cup, Context::LatentPreferences, Who::Alice);
    let acqr = find(runs, env, context, user, PublishedMethod::Acqr);
    let qr = find(runs, env, context, user, PublishedMethod::Qr);
    let outcome = match (acqr, qr) {
        (Some(a), Some(q)) => {
            let aligned = a.trace.len() == q.trace.len()
                && a.trace
                    .iter()
                    .zip(&q.trace)
                    .all(|(x, y)| x.trajectory == y.trajectory && x.t == y.t);
            let missed: Vec<usize> = (0..q.trace.len()).filter(|&i| q.trace[i].err).collect();
            if !aligned {
                Outcome::Open("the ACQR and QR replays are not step for step the same data".into())
            } else if missed.is_empty() {
                Outcome::Open("QR's interval misses no step".into())
            } else {
                let covered = missed.iter().filter(|&&i| !a.trace[i].err).count();
                let share = covered as f64 / missed.len() as f64;
                let u = |t: &[TraceRow]| mean(missed.iter().map(|&i| t[i].uncertainty));
                match (u(&a.trace), u(&q.trace)) {
                    (Some(ua), Some(uq)) => judged(
                        share >= MOSTLY && ua > uq,
                        format!(
                            "QR misses {} of {} steps; ACQR covers {covered} of them, {}; mean U_t there {}",
                            missed.len(),
                            q.trace.len(),
                            vs("a share", share, "", MOSTLY),
                            vs("ACQR", ua, "QR", uq)
                        ),
                    ),
                    _ => Outcome::Open("no finite U_t at the steps QR misses".into()),
                }
            }
        }
        _ => not_replayed(),
    };
    claim(
        "fig8-covered",
        "Fig. 8",
        "While the uncalibrated interval (pink) mispredicts the true value of the joint angle (black), calibration \
         (orange) expands the size of the intervals such that the mispredicted values become covered.",
        format!(
            "{} beside its QR run (the paper names neither user nor context: Fig. 3's run is used, every joint)",
            describe(acqr, env, context, user, "ACQR")
        ),
        format!(
            "At the steps where QR's interval misses the intended action (any joint): holds if ACQR's mean U_t there is \
             above QR's (it expanded) and ACQR covers at least {} of them.",
            pct(MOSTLY)
        ),
        outcome,
    )
}

// ---------------------------------------------------------------- fig. 9

/// Fig. 9 (GridWorld, latent preferences, Alice): flags at the branching
/// cell, alpha_t down there and up after, lambda_t up there.
fn fig9(runs: &[ReplayedRun]) -> Vec<FigureClaim> {
    let (env, context, user) = (Env::GridWorld, Context::LatentPreferences, Who::Alice);
    let run = find(runs, env, context, user, PublishedMethod::Acqr)
        .filter(|r| r.cells.len() == r.trace.len());
    let data = describe(run, env, context, user, "ACQR");
    let branch = (f64::from(BRANCH.0), f64::from(BRANCH.1));
    // Per trajectory: its rows and the index of its (first) step at the branch.
    let per_traj = |r: &ReplayedRun| -> Vec<(Range<usize>, Option<usize>)> {
        trajectories(&r.trace)
            .into_iter()
            .map(|range| {
                let b = range.clone().position(|i| r.cells[i] == branch);
                (range, b)
            })
            .collect()
    };
    let flags_claim = match run {
        None => not_replayed(),
        Some(r) => {
            let trajs = per_traj(r);
            let flagged_steps = r.trace.iter().filter(|x| x.flagged).count();
            let at_branch = (0..r.trace.len())
                .filter(|&i| r.trace[i].flagged && r.cells[i] == branch)
                .count();
            let with_branch = trajs.iter().filter(|t| t.1.is_some()).count();
            let branch_flagged = trajs
                .iter()
                .filter(|(range, b)| b.is_some_and(|b| r.trace[range.start + b].flagged))
                .count();
            if flagged_steps == 0 {
                Outcome::Open("no step flagged at this beta".into())
            } else if with_branch == 0 {
                Outcome::Open("no trajectory passes the branching cell".into())
            } else {
                let share = at_branch as f64 / flagged_steps as f64;
                let traj_share = branch_flagged as f64 / with_branch as f64;
                judged(
                    share >= MOSTLY && traj_share >= MOSTLY,
                    format!(
                        "{flagged_steps} flagged steps, {at_branch} at the branching cell: {}; the branching step is \
                         flagged in {branch_flagged} of {with_branch} trajectories: {}",
                        vs("share", share, "", MOSTLY),
                        vs("share", traj_share, "", MOSTLY)
                    ),
                )
            }
        }
    };
    let alpha_claim = match run {
        None => not_replayed(),
        Some(r) => {
            let (mut at, mut after) = (Vec::new(), Vec::new());
            for (range, b) in per_traj(r) {
                let Some(b) = b else { continue };
                let rows = &r.trace[range];
                at.extend(centred(rows, b, alpha));
                after.extend((b + 1..rows.len()).filter_map(|i| forward(rows, i, alpha)));
            }
            match (mean(at.iter().copied()), mean(after.iter().copied())) {
                (Some(a), Some(f)) => judged(
                    a < 0.0 && f > 0.0,
                    format!(
                        "mean change of alpha_t over the branching step {} ({} trajectories); mean change per step after \
                         it {} ({} steps)",
                        vs("", a, "", 0.0),
                        at.len(),
                        vs("", f, "", 0.0),
                        after.len()
                    ),
                ),
                _ => Outcome::Open(
                    "no branching step with both neighbours and steps after it".into(),
                ),
            }
        }
    };
    let lambda_claim = match run {
        None => not_replayed(),
        Some(r) => {
            let at: Vec<f64> = per_traj(r)
                .into_iter()
                .filter_map(|(range, b)| centred(&r.trace[range], b?, lambda))
                .collect();
            match mean(at.iter().copied()) {
                Some(a) => judged(
                    a > 0.0,
                    format!(
                        "mean change of lambda_t over the branching step {} ({} trajectories)",
                        vs("", a, "", 0.0),
                        at.len()
                    ),
                ),
                None => Outcome::Open("no branching step with both neighbours".into()),
            }
        }
    };
    let branch_rule = format!(
        "The critical state is the branching cell ({}, {}), where the hallway ends and the two preferences split \
         (teleop-sim's GridWorld, read off the authors' recordings); each trajectory passes it once.",
        BRANCH.0, BRANCH.1
    );
    vec![
        claim(
            "fig9-branch",
            "Fig. 9",
            "For D_calib^A, ACQR flags uncertainty above a threshold of 1.5 at the critical state where the two \
             preferences branch, indicated by the orange dot.",
            data.clone(),
            format!(
                "{branch_rule} Holds if at least {0} of the flagged steps (U_t > beta) are at the branching cell and the \
                 branching step is flagged in at least {0} of Alice's trajectories.",
                pct(MOSTLY)
            ),
            flags_claim,
        ),
        claim(
            "fig9-alpha",
            "Fig. 9",
            "alpha_t decreases at the point of uncertainty, and increases for the rest of the trajectory, as the model \
             continuously predicts the human actions correctly.",
            data.clone(),
            format!(
                "{branch_rule} Holds if the mean of alpha_{{t+1}} - alpha_{{t-1}} at the branching step t is negative \
                 and the mean of alpha_{{t+1}} - alpha_t over the steps after it is positive (pooled over Alice's \
                 trajectories)."
            ),
            alpha_claim,
        ),
        claim(
            "fig9-lambda",
            "Fig. 9",
            "lambda_t increases at the point of uncertainty, as alpha_t decreases",
            data,
            format!(
                "{branch_rule} Holds if the mean of lambda_{{t+1}} - lambda_{{t-1}} at the branching step t is \
                 positive. (The caption goes on \"but rises as the model gains confidence\", which contradicts itself \
                 and is not judged.)"
            ),
            lambda_claim,
        ),
    ]
}

// ---------------------------------------------------------------- Takeaway 3, figs. 5 and 11

fn scheme_row<'a>(
    rows: &[&'a SchemeResult],
    scheme: SchemeKey,
    goal: Goal,
    method: MethodKind,
) -> Option<&'a SchemeResult> {
    rows.iter()
        .copied()
        .find(|r| r.scheme == scheme && r.goal == goal && r.method == method)
}

/// The monitor's flags of a scheme's run, step by step: U_t > beta.
fn scheme_flags(r: &SchemeResult) -> Vec<bool> {
    r.uncertainty.iter().map(|u| *u > r.beta).collect()
}

/// How the paper names a scheme on a goal (H0 is the red goal's H*).
fn paper_name(s: SchemeKey, goal: Goal) -> &'static str {
    match (s, goal) {
        (SchemeKey::HStar, Goal::Blue) => "H*",
        (SchemeKey::HStar, Goal::Red) => "H0",
        (SchemeKey::H1, _) => "H1",
        (SchemeKey::H2, _) => "H2",
        (SchemeKey::H3, _) => "H3",
        (SchemeKey::H4, _) => "H4",
    }
}

fn schemes_data(goal: Goal, methods: &str) -> String {
    format!(
        "the authors' human-label trajectory to the {} goal (H*/H0 heuristic, H1 heuristic, H2-H4 people) with their \
         goal-reaching latent-preference controller, {methods} in the published arithmetic, beta {}",
        goal.label(),
        crate::compare::human_beta(goal)
    )
}

fn takeaway3(rows: &[&SchemeResult]) -> Vec<FigureClaim> {
    let acqr = |s| scheme_row(rows, s, Goal::Blue, MethodKind::AcqrPaper);
    let none = || Outcome::Open("the scheme's run was not replayed".into());
    let h1 = acqr(SchemeKey::H1).map(scheme_flags);
    let h1_count = match &h1 {
        None => none(),
        Some(f) => {
            let k = f.iter().filter(|x| **x).count();
            judged(
                k == 12,
                format!("{k} of {} steps flagged ({})", f.len(), spans(f)),
            )
        }
    };
    let h1_middle = match &h1 {
        None => none(),
        Some(f) if !f.contains(&true) => Outcome::Open("H1's run flags no step".into()),
        Some(f) => {
            let n = f.len();
            let edge: Vec<bool> = (0..n)
                .map(|i| f[i] && !(1..=8).contains(&tenth(i, n)))
                .collect();
            let first: Vec<usize> = (0..n).filter(|&i| tenth(i, n) == 0).collect();
            let last: Vec<usize> = (0..n).filter(|&i| tenth(i, n) == 9).collect();
            judged(
                !edge.contains(&true),
                format!(
                    "flagged: {} of the {n}; the first tenth is steps 0-{}, the last {}-{}; flagged there: {}",
                    spans(f),
                    first.last().copied().unwrap_or(0),
                    last.first().copied().unwrap_or(0),
                    last.last().copied().unwrap_or(0),
                    spans(&edge)
                ),
            )
        }
    };
    let h4 = match acqr(SchemeKey::H4).map(scheme_flags) {
        None => none(),
        Some(f) => match f.iter().position(|x| *x) {
            None => Outcome::Open("H4's run flags no step".into()),
            Some(first) => {
                let gaps: Vec<bool> = (0..f.len()).map(|i| i > first && !f[i]).collect();
                let k = f.iter().filter(|x| **x).count();
                judged(
                    first <= 1 && !gaps.contains(&true),
                    format!(
                        "{k} of {} steps flagged ({}); the first flagged is step {first}; unflagged after it: {}",
                        f.len(),
                        pct(k as f64 / f.len().max(1) as f64),
                        spans(&gaps)
                    ),
                )
            }
        },
    };
    let similar = {
        let all: Option<Vec<Vec<bool>>> = SchemeKey::ALL
            .iter()
            .map(|&s| acqr(s).map(scheme_flags))
            .collect();
        match all {
            None => none(),
            Some(f) if f.iter().any(|x| x.is_empty()) => {
                Outcome::Open("a scheme's trajectory has no step".into())
            }
            Some(f) => {
                // Over the steps both have (H1's recording is one row longer).
                let agree = |a: usize, b: usize| {
                    let n = f[a].len().min(f[b].len());
                    f[a].iter().zip(&f[b]).filter(|(x, y)| x == y).count() as f64 / n as f64
                };
                let pair = agree(2, 3);
                let mut ok = true;
                let mut parts = Vec::new();
                for (who, i) in [("H2", 2), ("H3", 3)] {
                    for (other, j) in [("H*", 0), ("H1", 1), ("H4", 4)] {
                        let x = agree(i, j);
                        ok &= pair > x;
                        parts.push(vs("H2-H3", pair, &format!("{who}-{other}"), x));
                    }
                }
                judged(
                    ok,
                    format!(
                        "share of steps on which two schemes' flags agree: {}; H2 flags {}, H3 {}",
                        parts.join(", "),
                        spans(&f[2]),
                        spans(&f[3])
                    ),
                )
            }
        }
    };
    let mut out = vec![
        claim(
            "t3-h1-count",
            "Takeaway 3 (Fig. 5, middle)",
            "Because of the similarity in input sequence, ACQR's uncertainty intervals are not as large for H_1 and thus \
             the monitor only activates briefly along the middle of the trajectory (for 12 timesteps).",
            schemes_data(Goal::Blue, "ACQR"),
            "Holds if H1's run flags exactly 12 steps (U_t > beta).".into(),
            h1_count,
        ),
        claim(
            "t3-h1-middle",
            "Takeaway 3 (Fig. 5, middle)",
            "the monitor only activates briefly along the middle of the trajectory",
            schemes_data(Goal::Blue, "ACQR"),
            "Holds if H1's run flags at least one step and none in the first or last 10 % of the trajectory's steps."
                .into(),
            h1_middle,
        ),
        claim(
            "t3-h4",
            "Takeaway 3 (Fig. 5, middle)",
            "On the other extreme, for our most OOD user, H_4, our monitor activates directly after the first input and \
             continues to flag each consecutive input as uncertain.",
            schemes_data(Goal::Blue, "ACQR"),
            "Holds if H4's first flagged step is step 0 or 1 (directly after the first input) and every step after it \
             is flagged."
                .into(),
            h4,
        ),
        claim(
            "t3-h2-h3",
            "Takeaway 3 (Fig. 5, middle)",
            "Finally, for users H_2 and H_3 whose input schemes are extremely similar in pattern but still quite OOD, our \
             uncertainty monitor shows a similar detection pattern, indicating that our monitor's behavior is \
             consistent.",
            schemes_data(Goal::Blue, "ACQR"),
            "The agreement of two schemes' flags is the share of the steps on which both flag or both do not, step i \
             against step i over the steps both recordings have (H1's has 35 rows from a slightly different start \
             state, the others 34). Holds if H2's and H3's agreement exceeds each one's agreement with H*, H1 and H4."
                .into(),
            similar,
        ),
    ];
    let qr = |s, goal| scheme_row(rows, s, goal, MethodKind::QrPaper);
    // QR on H* (68 %) and H1-H4 (< 10 %) to the blue goal.
    let qr_blue = {
        let all: Option<Vec<f64>> = SchemeKey::ALL
            .iter()
            .map(|&s| qr(s, Goal::Blue).map(|r| r.coverage))
            .collect();
        match all {
            None => none(),
            Some(c) => {
                let hstar = (100.0 * c[0]).round();
                let mut parts = vec![format!("H* {:.1} % (rounds to {hstar:.0} %)", 100.0 * c[0])];
                parts.extend(
                    SchemeKey::ALL[1..]
                        .iter()
                        .zip(&c[1..])
                        .map(|(s, x)| vs(paper_name(*s, Goal::Blue), *x, "", 0.10)),
                );
                judged(
                    hstar == 68.0 && c[1..].iter().all(|x| *x < 0.10),
                    format!("QR coverage: {}", parts.join(", ")),
                )
            }
        }
    };
    out.push(claim(
        "t3-qr",
        "Takeaway 3 (Fig. 5, right)",
        "In Figure 5 (right), we see that the base model without calibration, QR, achieves 68% percent coverage on the \
         in-distribution user H^*, but achieves poor coverage (<10%) on out-of-distribution input schemes (H_1-H_4).",
        schemes_data(Goal::Blue, "QR"),
        "Holds if QR's coverage on H* rounds to 68 % and is below 10 % on each of H1-H4 (the latter is also \
         finding T3a)."
            .into(),
        qr_blue,
    ));
    for goal in Goal::ALL {
        let cov = {
            let all: Option<Vec<(f64, f64)>> = SchemeKey::ALL
                .iter()
                .map(|&s| {
                    Some((
                        scheme_row(rows, s, goal, MethodKind::AcqrPaper)?.coverage,
                        qr(s, goal)?.coverage,
                    ))
                })
                .collect();
            match all {
                None => none(),
                Some(c) => {
                    let ok = c.iter().all(|(a, q)| *a < 0.9 && a > q);
                    let parts: Vec<String> = SchemeKey::ALL
                        .iter()
                        .zip(&c)
                        .map(|(s, (a, q))| {
                            format!(
                                "{}: {}, {}",
                                paper_name(*s, goal),
                                vs("ACQR", *a, "", 0.9),
                                vs("ACQR", *a, "QR", *q)
                            )
                        })
                        .collect();
                    judged(ok, parts.join("; "))
                }
            }
        };
        let flags = {
            let all: Option<Vec<f64>> = SchemeKey::ALL
                .iter()
                .map(|&s| {
                    scheme_row(rows, s, goal, MethodKind::AcqrPaper).map(|r| r.fraction_flagged)
                })
                .collect();
            match all {
                None => none(),
                Some(f) => {
                    let base = paper_name(SchemeKey::HStar, goal);
                    let parts: Vec<String> = SchemeKey::ALL[1..]
                        .iter()
                        .zip(&f[1..])
                        .map(|(s, x)| vs(paper_name(*s, goal), *x, base, f[0]))
                        .collect();
                    judged(
                        f[1..].iter().all(|x| *x > f[0]),
                        format!("fraction of steps flagged: {}", parts.join(", ")),
                    )
                }
            }
        };
        let (cov_id, flags_id, figure_cov, figure_flags) = match goal {
            Goal::Blue => (
                "fig5-coverage",
                "fig5-flags",
                "Fig. 5 (right) and Takeaway 3",
                "Fig. 5 (middle)",
            ),
            Goal::Red => (
                "fig11-coverage",
                "fig11-flags",
                "Fig. 11 (left)",
                "Fig. 11 (right)",
            ),
        };
        let (cov_quote, flags_quote) = match goal {
            Goal::Blue => (
                "(Right) Calibration using ACQR increases coverage over QR on the calibration data from all in- and \
                 out-of-distribution users, increasing coverage towards, but not yet at, the desired level of 90%. \
                 [Takeaway 3:] Note that because ACQR gives a coverage guarantee asymptotic in time, the coverage \
                 achieved by ACQR nears but does not reach the desired level given the limited trajectory length.",
                "(Middle) Our uncertainty monitoring mechanism, at the threshold beta_goal,human=0.2, flags high \
                 uncertainty for out-of-distribution input schemes H_1-H_4.",
            ),
            Goal::Red => (
                "Calibration using ACQR increases coverage on the calibration data of all users, increasing coverage \
                 towards, but not yet at, the desired level of 90%.",
                "(Right) Our uncertainty monitoring mechanism, at the threshold beta=0.4, flags high uncertainty for \
                 these out-of-distribution input schemes.",
            ),
        };
        let base = paper_name(SchemeKey::HStar, goal);
        out.push(claim(
            cov_id,
            figure_cov,
            cov_quote,
            schemes_data(goal, "ACQR and QR"),
            format!(
                "On each of {base}, H1-H4: holds if ACQR's coverage is below 0.9 (not yet at the target) and above QR's \
                 (increased). \"Nears\" is not quantified by the paper and is not judged: the numbers show the distance."
            ),
            cov,
        ));
        out.push(claim(
            flags_id,
            figure_flags,
            flags_quote,
            schemes_data(goal, "ACQR"),
            format!(
                "\"High uncertainty for the out-of-distribution schemes\" against the in-distribution {base}: holds if \
                 each of H1-H4 has a larger fraction of steps flagged than {base} (finding T3c judges the full ordering)."
            ),
            flags,
        ));
        if goal == Goal::Red {
            let qr_red = {
                let all: Option<Vec<f64>> = SchemeKey::ALL
                    .iter()
                    .map(|&s| qr(s, goal).map(|r| r.coverage))
                    .collect();
                match all {
                    None => none(),
                    Some(c) => judged(
                        c.iter().all(|x| *x < 0.40),
                        format!(
                            "QR coverage: {}",
                            SchemeKey::ALL
                                .iter()
                                .zip(&c)
                                .map(|(s, x)| vs(paper_name(*s, goal), *x, "", 0.40))
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    ),
                }
            };
            out.push(claim(
                "fig11-qr",
                "Fig. 11 (left)",
                "The base model without calibration, QR, achieves less than 40% percent coverage on both in-distribution \
                 and out-of-distribution input schemes (H_0-H_4).",
                schemes_data(goal, "QR"),
                "Holds if QR's coverage is below 0.40 on each of H0-H4 (also finding T3a).".into(),
                qr_red,
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A step of trajectory `traj` with uncertainty `u`, flagged above 1.
    fn row(traj: &str, t: u64, u: f64) -> TraceRow {
        TraceRow {
            trajectory: traj.into(),
            t,
            err: false,
            alpha: 0.1,
            lambda: 1.0,
            uncertainty: u,
            flagged: u > 1.0,
            labelled: true,
            label_prob: 1.0,
            lower: vec![0.0],
            mean: vec![0.0],
            upper: vec![u],
            truth: vec![0.0],
        }
    }

    fn run(env: Env, context: Context, trace: Vec<TraceRow>) -> ReplayedRun {
        ReplayedRun {
            env,
            context,
            user: Who::Alice,
            method: PublishedMethod::Acqr,
            beta: 1.0,
            model_dir: "m".into(),
            trace,
            cells: Vec::new(),
            joystick: None,
        }
    }

    /// Two trajectories of `n` steps whose U at step i is `u(i, n)`.
    fn trace(n: u64, u: impl Fn(u64, u64) -> f64) -> Vec<TraceRow> {
        ["0", "1"]
            .iter()
            .flat_map(|k| (0..n).map(|t| row(k, t, u(t, n))).collect::<Vec<_>>())
            .collect()
    }

    fn by_id<'a>(c: &'a [FigureClaim], id: &str) -> &'a FigureClaim {
        c.iter()
            .find(|x| x.id == id)
            .unwrap_or_else(|| panic!("{id}"))
    }

    #[test]
    fn trajectories_split_where_the_key_changes_or_t_restarts() {
        let t = vec![
            row("a", 0, 0.0),
            row("a", 1, 0.0),
            row("a", 0, 0.0),
            row("b", 1, 0.0),
        ];
        assert_eq!(trajectories(&t), vec![0..2, 2..3, 3..4]);
        assert_eq!(
            (tenth(0, 35), tenth(3, 35), tenth(4, 35), tenth(34, 35)),
            (0, 0, 1, 9)
        );
    }

    #[test]
    fn a_printed_relation_is_true_as_read_back() {
        assert_eq!(vs("a", 0.5, "b", 0.25), "a 0.500 > b 0.250");
        // `-0.000 < 0.000` would read as equal.
        assert_eq!(vs("", -1e-5, "", 0.0), "-0.00001 < 0.00000");
        assert_eq!(vs("x", 1.0, "y", 1.0), "x 1.000 = y 1.000");
        assert_eq!(spans(&[false, true, true, false, true]), "steps 1-2, 4");
        assert_eq!(spans(&[false]), "none");
    }

    #[test]
    fn fig3_start_and_end_holds_when_u_is_highest_there_and_not_otherwise() {
        let cup = |u: fn(u64, u64) -> f64| {
            let runs = [run(Env::Cup, Context::LatentPreferences, trace(40, u))];
            by_id(&fig3(&runs), "fig3-start-end").verdict
        };
        assert_eq!(
            cup(|t, n| if t < 4 || t >= n - 4 { 2.0 } else { 1.0 }),
            Verdict::Holds
        );
        assert_eq!(
            cup(|t, n| if t < 4 {
                2.0
            } else if t >= n - 4 {
                0.5
            } else {
                1.0
            }),
            Verdict::DoesNotHold
        );
        // Five steps have no second tenth: nothing to judge.
        let short = [run(
            Env::Cup,
            Context::LatentPreferences,
            trace(5, |_, _| 1.0),
        )];
        let c = fig3(&short);
        assert_eq!(by_id(&c, "fig3-start-end").verdict, Verdict::CannotBeJudged);
        // No run at all: every claim of the figure says so.
        for c in fig3(&[]) {
            assert_eq!(c.verdict, Verdict::CannotBeJudged);
            assert!(c.detail.contains("not replayed"), "{}", c.detail);
        }
    }

    /// A GridWorld low-precision trajectory: 7 steps down the open region
    /// at x = 7 to the entrance (7, 12), then 7 in the tunnel; U `approach`
    /// outside it and `tunnel` inside; alpha falling outside, rising inside.
    fn tunnel_run(approach: f64, tunnel: f64) -> ReplayedRun {
        let mut cells = Vec::new();
        let mut rows = Vec::new();
        for k in ["0", "1"] {
            for t in 0..14u64 {
                let x = t as f64;
                let cell = if t <= 6 {
                    (7.0, 18.0 - x)
                } else {
                    (x + 1.0, 12.0)
                };
                let inside = in_tunnel(cell);
                let mut r = row(k, t, if inside { tunnel } else { approach });
                r.alpha = if inside {
                    0.04 + 0.01 * (x - 6.0)
                } else {
                    0.1 - 0.01 * x
                };
                cells.push(cell);
                rows.push(r);
            }
        }
        let mut r = run(Env::GridWorld, Context::ControlPrecision, rows);
        r.cells = cells;
        r
    }

    #[test]
    fn fig6_judges_the_approach_and_the_tunnel_by_cell() {
        let c = fig6(&[tunnel_run(2.0, 0.2)]);
        for id in ["fig6-approach", "fig6-tunnel", "fig6-alpha"] {
            assert_eq!(
                by_id(&c, id).verdict,
                Verdict::Holds,
                "{id}: {:?}",
                by_id(&c, id)
            );
        }
        let c = fig6(&[tunnel_run(0.2, 2.0)]);
        assert_eq!(by_id(&c, "fig6-approach").verdict, Verdict::DoesNotHold);
        assert_eq!(by_id(&c, "fig6-tunnel").verdict, Verdict::DoesNotHold);
        // Nothing flagged: no area of highest uncertainty to place.
        let c = fig6(&[tunnel_run(0.5, 0.2)]);
        assert_eq!(by_id(&c, "fig6-approach").verdict, Verdict::CannotBeJudged);
        assert_eq!(by_id(&c, "fig6-tunnel").verdict, Verdict::Holds);
    }

    #[test]
    fn fig9_holds_only_when_the_flags_are_at_the_branching_cell() {
        let grid = |flag_at: (f64, f64)| {
            let cells: Vec<(f64, f64)> = (0..10).map(|x| (f64::from(x), 12.0)).collect();
            let rows: Vec<TraceRow> = cells
                .iter()
                .enumerate()
                .map(|(t, c)| row("0", t as u64, if *c == flag_at { 2.0 } else { 0.1 }))
                .collect();
            let mut r = run(Env::GridWorld, Context::LatentPreferences, rows);
            r.cells = cells;
            by_id(&fig9(&[r]), "fig9-branch").verdict
        };
        assert_eq!(grid((6.0, 12.0)), Verdict::Holds);
        assert_eq!(grid((3.0, 12.0)), Verdict::DoesNotHold);
        assert_eq!(grid((30.0, 30.0)), Verdict::CannotBeJudged);
    }

    #[test]
    fn fig1_compares_the_joystick_sectors() {
        let map = |sign: f64| {
            let axis: Vec<f64> = (-2..=2).map(f64::from).collect();
            // U = 1 + sign (u0 - u1): low up and left for sign 1.
            let u = (0..25)
                .map(|c| 1.0 + sign * (axis[c % 5] - axis[c / 5]))
                .collect();
            let mut r = run(Env::Cup, Context::LatentPreferences, Vec::new());
            r.joystick = Some(JoystickMapSummary {
                label: "m".into(),
                lambda: 1.0,
                u_range: (0.0, 1.0),
                most_uncertain_input: (0.0, 0.0),
                least_uncertain_input: (0.0, 0.0),
                axis,
                u,
            });
            by_id(&fig1(&[r]), "fig1-cup").verdict
        };
        assert_eq!(map(1.0), Verdict::Holds);
        assert_eq!(map(-1.0), Verdict::DoesNotHold);
        let no_map = [run(Env::Cup, Context::LatentPreferences, Vec::new())];
        assert_eq!(
            by_id(&fig1(&no_map), "fig1-cup").verdict,
            Verdict::CannotBeJudged
        );
    }

    fn scheme(s: SchemeKey, flags: &[bool]) -> SchemeResult {
        SchemeResult {
            source: crate::keys::DataSource::Authors,
            scheme: s,
            fitted: false,
            goal: Goal::Blue,
            method: MethodKind::AcqrPaper,
            n_steps: flags.len() as u64,
            coverage: 0.8,
            fraction_flagged: flags.iter().filter(|x| **x).count() as f64 / flags.len() as f64,
            fraction_unbounded: 0.0,
            beta: 0.2,
            derived_beta: None,
            fraction_flagged_at_derived_beta: None,
            uncertainty: flags.iter().map(|f| if *f { 1.0 } else { 0.0 }).collect(),
        }
    }

    #[test]
    fn h4_holds_when_flagging_from_the_second_step_on_without_a_gap() {
        let h4 = |flags: &[bool]| {
            let rows = [scheme(SchemeKey::H4, flags)];
            let refs: Vec<&SchemeResult> = rows.iter().collect();
            by_id(&takeaway3(&refs), "t3-h4").verdict
        };
        assert_eq!(h4(&[false, true, true, true]), Verdict::Holds);
        assert_eq!(h4(&[false, true, false, true]), Verdict::DoesNotHold);
        assert_eq!(h4(&[false, false, true, true]), Verdict::DoesNotHold);
        assert_eq!(h4(&[false, false, false]), Verdict::CannotBeJudged);
    }

    #[test]
    fn h2_and_h3_are_similar_when_they_agree_with_each_other_most() {
        let f = |s: &str| s.chars().map(|c| c == '1').collect::<Vec<bool>>();
        let judge_with = |h3: &str| {
            let rows: Vec<SchemeResult> = [
                (SchemeKey::HStar, "0000000000"),
                (SchemeKey::H1, "0000110000"),
                (SchemeKey::H2, "0011111100"),
                (SchemeKey::H3, h3),
                (SchemeKey::H4, "0111111111"),
            ]
            .iter()
            .map(|(s, x)| scheme(*s, &f(x)))
            .collect();
            let refs: Vec<&SchemeResult> = rows.iter().collect();
            by_id(&takeaway3(&refs), "t3-h2-h3").verdict
        };
        assert_eq!(judge_with("0011111110"), Verdict::Holds);
        assert_eq!(judge_with("0000000000"), Verdict::DoesNotHold);
    }

    #[test]
    fn nothing_replayed_gives_no_claims() {
        assert!(judge(&[], &[]).is_empty());
        let some = judge(&[tunnel_run(2.0, 0.2)], &[]);
        assert!(some.len() > 20);
        assert!(
            some.iter()
                .all(|c| !c.quote.is_empty() && !c.rule.is_empty())
        );
        assert_eq!(by_id(&some, "fig6-tunnel").verdict, Verdict::Holds);
        assert_eq!(by_id(&some, "t3-h4").verdict, Verdict::CannotBeJudged);
    }
}
