//! The controller learning its user (issue 32, item 5): how long one adaptation round
//! of the 7-DoF controller takes at the default settings, and what the rounds running on
//! their own thread do to the control steps beside them.

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use conformal::MethodKind;
use serde::Serialize;
use serde_json::json;
use teleop_model::{TrainingData, fine_tune};
use teleop_session::{AdaptSettings, Session, SessionSettings};

use crate::timing::{Record, median};
use crate::workloads::{Row, Workload};

/// `state ++ input` and the action of `rows`, in order.
fn rows_of(rows: &[Row]) -> Result<TrainingData> {
    let (mut x, mut y) = (Vec::new(), Vec::new());
    for r in rows {
        x.extend_from_slice(&r.state);
        x.extend_from_slice(&r.input);
        y.extend_from_slice(&r.action);
    }
    let width = rows.first().map_or(0, |r| r.state.len() + r.input.len());
    let action = rows.first().map_or(0, |r| r.action.len());
    Ok(TrainingData::from_f64(&x, &y, width, action)?)
}

/// `n` rows cycled from the workload, starting at `from`.
fn cycled(w: &Workload, from: usize, n: usize) -> Vec<Row> {
    (0..n)
        .map(|i| w.rows[(from + i) % w.rows.len()].clone())
        .collect()
}

/// Percentiles of one loop's per-step times, in microseconds.
#[derive(Debug, Clone, Serialize)]
pub struct StepTimes {
    /// Median.
    pub p50_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// Slowest step.
    pub max_us: f64,
}

impl StepTimes {
    fn of(mut us: Vec<f64>) -> Self {
        us.sort_by(f64::total_cmp);
        let at = |q: f64| us[((q * (us.len() - 1) as f64).round() as usize).min(us.len() - 1)];
        Self {
            p50_us: at(0.5),
            p99_us: at(0.99),
            max_us: us.last().copied().unwrap_or(f64::NAN),
        }
    }
}

/// What [`adaptation`] measured beside the records: the two control loops.
#[derive(Debug, Clone, Serialize)]
pub struct ControlBeside {
    /// Steps of each loop, at `hz`.
    pub steps: usize,
    /// The loops' rate.
    pub hz: f64,
    /// decide + feedback of the session that does not adapt.
    pub plain: StepTimes,
    /// The same of the session whose rounds run on their own thread meanwhile.
    pub adapting: StepTimes,
    /// `adapting.p99_us - plain.p99_us`: what the rounds add to a step at p99.
    pub p99_delay_us: f64,
    /// Adapted versions that took over during the loop, and rounds refused.
    pub versions: usize,
    /// See [`ControlBeside::versions`].
    pub refused: usize,
}

/// Times one round at `answers` answers (and as many replay rows, the default share
/// 0.5), `reps` times after one warm-up, and two control loops side by side: each step
/// of the session without adaptation is followed by the same step of the one whose
/// rounds run on their own thread (every 20 answers, every step answered), paced at
/// 1 kHz, so both see the same machine.
pub fn adaptation(
    w: &Workload,
    answers: &[usize],
    reps: usize,
    seconds: f64,
) -> Result<(Vec<Record>, ControlBeside)> {
    let settings = AdaptSettings::default();
    let alpha = conformal::DEFAULT_ALPHA;
    let population = rows_of(&cycled(w, 0, 20_000))?;
    let mut records = Vec::new();
    for &n in answers {
        let user = rows_of(&cycled(w, 7919, n))?;
        let mut samples = Vec::with_capacity(reps);
        for rep in 0..=reps {
            let options = settings.train_options(alpha, rep as u32 + 1)?;
            let t = Instant::now();
            let round = fine_tune(&w.controller, &user, Some(&population), 0.5, &options);
            let s = t.elapsed().as_secs_f64();
            // A refused round took as long; the time is what is measured here.
            if let Err(e) = &round
                && !matches!(e, teleop_model::Error::Diverged { .. })
            {
                return Err(anyhow::anyhow!("an adaptation round failed: {e}"));
            }
            if rep > 0 {
                samples.push(s);
            }
        }
        records.push(Record {
            group: "adaptation".into(),
            case: format!("round_answers={n}"),
            implementation: "rust".into(),
            metric: "wall_time".into(),
            unit: "s".into(),
            samples,
            notes: json!({
                "controller": w.source,
                "user_rows": n.min(settings.window),
                "replay_rows": n.min(settings.window),
                "epochs": settings.epochs,
                "batch_size": settings.batch_size,
                "threads": 1,
                "target_s": 1.0,
            }),
        });
    }
    let beside = control_beside(w, &population, seconds)?;
    Ok((records, beside))
}

fn control_beside(w: &Workload, population: &TrainingData, seconds: f64) -> Result<ControlBeside> {
    let hz = 1000.0;
    let steps = (seconds * hz).round().max(100.0) as usize;
    let make = |adapt: Option<AdaptSettings>| {
        SessionSettings::new()
            .method(MethodKind::Acqr.spec())
            .beta(0.05)
            .adapt(adapt)
            .check()
            .context("session settings")
    };
    let mut plain = Session::new(w.controller.clone(), make(None)?)?;
    let mut adapting = Session::new(w.controller.clone(), make(Some(AdaptSettings::default()))?)?;
    adapting.set_replay_population(Arc::new(population.clone()))?;
    let (mut a_us, mut b_us) = (Vec::with_capacity(steps), Vec::with_capacity(steps));
    let period = Duration::from_secs_f64(1.0 / hz);
    let start = Instant::now();
    for i in 0..steps {
        let r = &w.rows[i % w.rows.len()];
        for (session, out) in [(&mut plain, &mut a_us), (&mut adapting, &mut b_us)] {
            let t = Instant::now();
            session.decide(&r.state, &r.input)?;
            session.feedback(&r.action)?;
            out.push(t.elapsed().as_secs_f64() * 1e6);
        }
        let next = start + period * (i as u32 + 1);
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    let (p, a) = (StepTimes::of(a_us), StepTimes::of(b_us));
    let adaptation = adapting.adaptation().context("the adapting session")?;
    Ok(ControlBeside {
        steps,
        hz,
        p99_delay_us: a.p99_us - p.p99_us,
        plain: p,
        adapting: a,
        versions: adaptation.versions().len(),
        refused: adaptation.refused().len(),
    })
}

/// Median seconds of a round record.
pub fn round_median(r: &Record) -> f64 {
    median(&r.samples)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_run_times_rounds_and_both_loops() {
        let w = Workload::synthetic(3).expect("synthetic workload");
        let (records, beside) = adaptation(&w, &[20], 1, 0.2).expect("measured");
        assert_eq!(records.len(), 1);
        assert!(round_median(&records[0]) > 0.0);
        assert_eq!(beside.steps, 200);
        assert!(beside.plain.p50_us > 0.0 && beside.adapting.p99_us >= beside.adapting.p50_us);
        // 200 answers, a round every 20: each took over or was refused, but the last may run on.
        assert!(beside.versions + beside.refused >= 1, "{beside:?}");
    }
}
