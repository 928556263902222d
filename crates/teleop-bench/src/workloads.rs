//! The timed workloads, each returning JSON [`Record`]s.

use std::hint::black_box;
use std::path::Path;

use anyhow::{Context, Result};
use conformal::{AcqrCalibrator, AcqrParams, Calibrator, QuantilePrediction, UncertaintyMonitor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;
use teleop_data::Transitions;
use teleop_model::{
    AdamConfig, ControllerConfig, ControllerScratch, Mlp, NetworkKind, Objective,
    QuantileController, Trainer, TrainingData,
};

use crate::control::{control_session, scores_held};
use crate::timing::{Record, time_per_iter};

/// The authors' 7-DoF goal-reaching controller and its calibration file (Alice), relative
/// to the paper-data root.
const PAPER_MODEL: &str = "models/7dof_goal_latent_prefs_acqr/epoch_final.safetensors";
const PAPER_ROWS: &str = "goal7dof/latent_prefs/calib_alice.csv";

/// Inputs cycled through by the benchmarks.
const CYCLE: usize = 1024;

/// One `(state, input, intended action)` row of a workload.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Robot state (7 joint angles).
    pub state: Vec<f64>,
    /// Joystick input (2 axes).
    pub input: Vec<f64>,
    /// Intended action (7 joint velocities).
    pub action: Vec<f64>,
}

/// A 7-DoF controller and rows to feed it.
#[derive(Debug, Clone)]
pub struct Workload {
    /// The controller (S = 7, L = 2, A = 7).
    pub controller: QuantileController,
    /// Rows, cycled through in order.
    pub rows: Vec<Row>,
    /// Where the controller and rows come from.
    pub source: String,
}

impl Workload {
    /// The authors' goal-reaching controller and its first recorded rows, from the
    /// paper-data folder `root`.
    pub fn paper(root: &Path) -> Result<Self> {
        let controller = QuantileController::load(root.join(PAPER_MODEL))?;
        let data = Transitions::read_csv(root.join(PAPER_ROWS))?;
        let (s, l, a) = (7, 2, 7);
        let rows = (0..data.len().min(CYCLE))
            .map(|i| Row {
                state: data.state(i)[..s].to_vec(),
                input: data.input(i)[..l].to_vec(),
                action: data.action(i)[..a].to_vec(),
            })
            .collect();
        Ok(Self {
            controller,
            rows,
            source: format!("{PAPER_MODEL} on {PAPER_ROWS}"),
        })
    }

    /// A randomly initialised 7-DoF controller (seeded) and synthetic rows of the same
    /// shapes.
    pub fn synthetic(seed: u64) -> Result<Self> {
        let controller = QuantileController::init(ControllerConfig::PAPER_7DOF, seed)?;
        let rows = (0..CYCLE)
            .map(|k| Row {
                state: (0..7)
                    .map(|i| ((k * 7 + i) as f64 * 0.731).sin() * 1.5)
                    .collect(),
                input: (0..2)
                    .map(|i| ((k * 2 + i) as f64 * 1.37).cos() * 0.3)
                    .collect(),
                action: (0..7)
                    .map(|i| ((k * 5 + i) as f64 * 0.377).sin() * 0.01)
                    .collect(),
            })
            .collect();
        Ok(Self {
            controller,
            rows,
            source: format!("random init (seed {seed}), synthetic inputs"),
        })
    }

    /// [`Self::paper`] when `root` is given, else [`Self::synthetic`].
    pub fn load(root: Option<&Path>) -> Result<Self> {
        match root {
            Some(r) => Self::paper(r),
            None => Self::synthetic(1),
        }
    }
}

/// `n` held-out scores in `[0, 4)`, the same sequence as `bench/reference.py`.
pub fn synthetic_scores(n: usize) -> Vec<f64> {
    (0..n).map(|i| ((i * 7919) % 1000) as f64 / 250.0).collect()
}

/// 1000 truths (all dimensions equal) in `[-0.02, 0.02)`, the same sequence as
/// `bench/reference.py`: scores of the fixed prediction `mean 0 +/- 0.01` land in `[0, 2]`.
pub fn synthetic_truths() -> Vec<f64> {
    (0..1000u64)
        .map(|k| ((k * 2_654_435_761) % 1000) as f64 * 4e-5 - 0.02)
        .collect()
}

fn iters_for(target_ns: f64, est_ns: f64) -> u64 {
    (target_ns / est_ns).clamp(1.0, 1e7) as u64
}

/// One calibration step (interval, monitor verdict, score, quantile update, alpha update)
/// with `n` scores held by a window of `n` after a warm start, for each `n`.
pub fn calibration_step(ns: &[usize], reps: usize) -> Result<Vec<Record>> {
    let (lower, mean, upper) = ([-0.01; 7], [0.0; 7], [0.01; 7]);
    let truths = synthetic_truths();
    let monitor = UncertaintyMonitor::new(0.05)?;
    let mut records = Vec::new();
    for &n in ns {
        let params = AcqrParams::new().window(n).check()?;
        let mut cal = AcqrCalibrator::new(params, 7)?;
        cal.warm_start(&synthetic_scores(n))?;
        let mut k = 0usize;
        let timing = time_per_iter(reps, iters_for(2e7, 300.0), || {
            k = (k + 1) % truths.len();
            let interval = cal.interval(QuantilePrediction::new(&lower, &mean, &upper))?;
            black_box(monitor.check(interval));
            black_box(cal.observe(&[truths[k]; 7])?);
            Ok(())
        })?;
        records.push(Record::time(
            "calibration_step",
            &format!("n={n}"),
            &timing,
            json!({"scores_held": cal.scores().len(), "calibrator": "AcqrCalibrator, window n"}),
        ));
    }
    Ok(records)
}

/// Single-input forward pass of the workload's controller.
pub fn forward(w: &Workload, reps: usize) -> Result<Vec<Record>> {
    let mut scratch = ControllerScratch::default();
    let mut out = teleop_model::QuantileOutput::<f32>::new(7);
    let mut k = 0usize;
    let timing = time_per_iter(reps, iters_for(2e7, 1000.0), || {
        k = (k + 1) % w.rows.len();
        let r = &w.rows[k];
        w.controller.forward_into(
            black_box(&r.state),
            black_box(&r.input),
            &mut scratch,
            &mut out,
        )?;
        black_box(&out);
        Ok(())
    })?;
    Ok(vec![Record::time(
        "forward",
        "single_input_7dof",
        &timing,
        json!({"model": w.source, "threads": 1, "api": "QuantileController::forward_into"}),
    )])
}

/// The whole decision per control step (forward + calibrate + monitor, then the update)
/// with `n` scores held, for each `n`.
pub fn decision(w: &Workload, ns: &[usize], reps: usize) -> Result<Vec<Record>> {
    let mut records = Vec::new();
    for &n in ns {
        let mut session = control_session(w.controller.clone(), n, 0.05, &synthetic_scores(n))?;
        let mut k = 0usize;
        let timing = time_per_iter(reps, iters_for(2e7, 1500.0), || {
            k = (k + 1) % w.rows.len();
            let r = &w.rows[k];
            black_box(session.decide(&r.state, &r.input)?.flagged);
            black_box(session.feedback(&r.action)?);
            Ok(())
        })?;
        records.push(Record::time(
            "decision",
            &format!("n={n}"),
            &timing,
            json!({"model": w.source, "scores_held": scores_held(&session),
                   "api": "teleop_session::Session (persistent-acqr, window n)"}),
        ));
    }
    Ok(records)
}

/// 4064 random training rows of the 7-DoF shapes (seeded), as in the model crate's bench.
fn training_data() -> Result<TrainingData> {
    let rows = 4064;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let x: Vec<f32> = (0..rows * 9)
        .map(|_| rng.random::<f32>() * 2.0 - 1.0)
        .collect();
    let y: Vec<f32> = (0..rows * 7)
        .map(|_| rng.random::<f32>() * 0.02 - 0.01)
        .collect();
    Ok(TrainingData::from_f32(&x, &y, 9, 7)?)
}

/// Adam training throughput (samples per second) of the 7-DoF quantile controller
/// (MSE + pinball loss) at each batch size, on `threads` threads.
pub fn training(batches: &[usize], threads: usize, reps: usize) -> Result<Vec<Record>> {
    let data = training_data()?;
    let config = ControllerConfig::PAPER_7DOF;
    let mut records = Vec::new();
    for &batch in batches {
        let mlp = Mlp::init(
            &config,
            NetworkKind::Quantile,
            &mut ChaCha8Rng::seed_from_u64(1),
        );
        let mut trainer = Trainer::try_new(
            mlp,
            Objective::Quantile { alpha: 0.1 },
            threads,
            AdamConfig::default(),
        )?;
        // Consecutive batches of the data, as an epoch would visit them.
        let sets: Vec<Vec<usize>> = (0..(data.rows() / batch).max(1))
            .map(|b| (b * batch..(b + 1) * batch).collect())
            .collect();
        let mut k = 0usize;
        let est_ns = 700.0 * batch as f64;
        let timing = time_per_iter(reps, iters_for(3e8, est_ns), || {
            k = (k + 1) % sets.len();
            black_box(trainer.step(&data, &sets[k], 1e-3)?);
            Ok(())
        })
        .with_context(|| format!("training at batch {batch}"))?;
        let per_second: Vec<f64> = timing
            .samples_ns
            .iter()
            .map(|ns| batch as f64 / (ns * 1e-9))
            .collect();
        records.push(Record {
            group: "training".into(),
            case: format!("batch={batch}"),
            implementation: format!("rust_{threads}t"),
            metric: "samples_per_second".into(),
            unit: "samples/s".into(),
            samples: per_second,
            notes: json!({"threads": threads, "steps_per_rep": timing.iters,
                          "ms_per_step_median": timing.median_ns() * 1e-6}),
        });
    }
    Ok(records)
}
