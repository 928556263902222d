//! `teleop-bench`: the Rust side of `bench/compare.sh`. Prints one JSON document on stdout.
//!
//! ```text
//! teleop-bench [all|calib|forward|decision|train|replay|memory|onnx|adapt]... [--quick] [--reps N]
//!              [--paper-data DIR] [--threads N]
//! ```
//!
//! `all` (the default) runs every benchmark but `memory`, which runs alone so that its
//! peak resident memory is its own, and `onnx`, which needs the `onnx` feature.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use serde_json::json;
use teleop_bench::{
    Record, Workload, calibration_step, decision, forward, memory, replay_all, training,
};
use teleop_experiments::locate_paper_data;

/// Checked command-line settings.
struct Settings {
    what: Vec<String>,
    quick: bool,
    reps: usize,
    threads: usize,
    paper_data: Option<PathBuf>,
}

const KINDS: [&str; 9] = [
    "all", "calib", "forward", "decision", "train", "replay", "memory", "onnx", "adapt",
];

fn parse(args: impl Iterator<Item = String>) -> Result<Settings> {
    let mut s = Settings {
        what: Vec::new(),
        quick: false,
        reps: 7,
        threads: 2,
        paper_data: None,
    };
    let mut args = args.peekable();
    while let Some(a) = args.next() {
        let mut value = |name: &str| args.next().with_context(|| format!("{name} needs a value"));
        match a.as_str() {
            "--quick" => s.quick = true,
            "--reps" => s.reps = value("--reps")?.parse().context("--reps: not a count")?,
            "--threads" => {
                s.threads = value("--threads")?
                    .parse()
                    .context("--threads: not a count")?
            }
            "--paper-data" => s.paper_data = Some(PathBuf::from(value("--paper-data")?)),
            "-h" | "--help" => bail!(
                "usage: teleop-bench [{}]... [--quick] [--reps N] [--threads N] [--paper-data DIR]",
                KINDS.join("|")
            ),
            k if KINDS.contains(&k) => s.what.push(k.to_string()),
            other => bail!("unknown argument `{other}` (try --help)"),
        }
    }
    if s.reps == 0 || s.threads == 0 {
        bail!("--reps and --threads must be at least 1");
    }
    if s.what.is_empty() {
        s.what.push("all".into());
    }
    if s.paper_data.is_none() {
        s.paper_data = locate_paper_data(None)?.map(|p| p.dir);
    }
    Ok(s)
}

fn run(s: &Settings) -> Result<serde_json::Value> {
    let wants = |k: &str| {
        s.what
            .iter()
            .any(|w| w == k || (w == "all" && k != "memory" && k != "onnx"))
    };
    let ns: &[usize] = if s.quick {
        &[1_000, 10_000]
    } else {
        &[1_000, 10_000, 100_000, 1_000_000]
    };
    let mut records: Vec<Record> = Vec::new();
    let mut extra = serde_json::Map::new();
    let workload = Workload::load(s.paper_data.as_deref())?;
    if wants("calib") {
        records.extend(calibration_step(ns, s.reps)?);
    }
    if wants("forward") {
        records.extend(forward(&workload, s.reps)?);
    }
    if wants("decision") {
        records.extend(decision(&workload, &[1_000, 1_000_000], s.reps)?);
    }
    if wants("train") {
        records.extend(training(&[4064, 256], s.threads, s.reps)?);
        if s.threads != 1 {
            // One thread as well: far less sensitive to other processes on a shared machine.
            records.extend(training(&[4064, 256], 1, s.reps)?);
        }
    }
    if wants("replay") {
        match &s.paper_data {
            None => {
                extra.insert("replay".into(), json!("skipped: no paper data"));
            }
            Some(root) => {
                let reps = if s.quick { 1 } else { s.reps.min(5) };
                let mut runs = Vec::new();
                for _ in 0..reps {
                    runs.push(replay_all(root)?);
                }
                records.push(Record {
                    group: "replay".into(),
                    case: "all_published_runs".into(),
                    implementation: "rust".into(),
                    metric: "wall_time".into(),
                    unit: "s".into(),
                    samples: runs.iter().map(|r| r.total_s).collect(),
                    notes: json!({"mode": "--paper-exact, in process", "phases": runs}),
                });
            }
        }
    }
    if wants("adapt") {
        let (answers, seconds): (&[usize], f64) = if s.quick {
            (&[20, 2000], 3.0)
        } else {
            (&[20, 200, 2000], 10.0)
        };
        let (rounds, beside) = teleop_bench::adaptation(&workload, answers, s.reps, seconds)?;
        records.extend(rounds);
        extra.insert("adaptation_control_steps".into(), json!(beside));
    }
    if wants("onnx") {
        #[cfg(feature = "onnx")]
        records.extend(teleop_bench::onnx(s.reps)?);
        #[cfg(not(feature = "onnx"))]
        bail!("the onnx benchmarks need `--features onnx`");
    }
    if wants("memory") {
        let (window, steps) = if s.quick {
            (100_000, 1_000_000)
        } else {
            (1_000_000, 10_000_000)
        };
        let checkpoints: Vec<u64> = [1, 2, 5, 10, 20, 30, 40, 50, 60, 70, 80, 90, 100]
            .iter()
            .map(|p| steps * p / 100)
            .collect();
        let rows = memory(window, steps, &checkpoints)?;
        extra.insert(
            "memory".into(),
            json!({"window": window, "steps": steps, "rows": rows}),
        );
    }
    Ok(json!({
        "implementation": "rust",
        "quick": s.quick,
        "reps": s.reps,
        "paper_data": s.paper_data.as_ref().map(|p| p.display().to_string()),
        "workload": workload.source,
        "records": records,
        "extra": extra,
    }))
}

fn main() -> ExitCode {
    let result = parse(std::env::args().skip(1)).and_then(|s| run(&s));
    match result {
        Ok(v) => match serde_json::to_string_pretty(&v) {
            Ok(text) => {
                println!("{text}");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("teleop-bench: {e:#}");
                ExitCode::FAILURE
            }
        },
        Err(e) => {
            eprintln!("teleop-bench: {e:#}");
            ExitCode::FAILURE
        }
    }
}
