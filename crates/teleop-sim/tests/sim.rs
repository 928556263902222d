//! Integration tests: kinematics against the authors' recordings, and every
//! generator's guarantees (goal reached, limits kept, determinism).

#![allow(clippy::unwrap_used)]
use std::path::PathBuf;

use teleop_sim::{
    Context, Env, Gen3, GenerateSpec, HOME, Joints, Scheme, Who, generate, joints_from_slice,
};

/// The authors' data (`teleop-testkit`: skipped with a notice where absent, failed under CI).
fn paper_data() -> Option<PathBuf> {
    teleop_testkit::paper_data("the kinematics check against the authors' recordings")
}

/// Header and rows of a CSV file, split on commas (the recordings have no
/// quoting; the cup files carry extra trailing fields, so no strict reader).
fn read_rows(path: &std::path::Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .filter(|l| !l.is_empty())
        .map(|l| l.split(',').map(|x| x.parse::<f64>().unwrap()).collect())
        .collect();
    (header, rows)
}

fn col(header: &[String], name: &str) -> usize {
    header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"))
}

#[test]
fn forward_kinematics_reproduces_recorded_inputs() {
    let Some(dir) = paper_data() else { return };
    let arm = Gen3::new();
    let mut files = 0;
    let mut rows_checked = 0;
    let mut worst: f64 = 0.0;
    for (task, next_first) in [("goal7dof", "next_s0"), ("cup7dof", "next_s6")] {
        for ctx in ["latent_prefs", "control_prec"] {
            let Ok(entries) = std::fs::read_dir(dir.join(task).join(ctx)) else {
                continue;
            };
            let mut paths: Vec<PathBuf> = entries.map(|e| e.unwrap().path()).collect();
            paths.sort();
            for path in paths
                .into_iter()
                .filter(|p| p.extension().is_some_and(|e| e == "csv"))
            {
                let (h, rows) = read_rows(&path);
                let (s0, n0, u0, a0) = (
                    col(&h, "s0"),
                    col(&h, next_first),
                    col(&h, "u0"),
                    col(&h, "a0"),
                );
                for r in &rows {
                    let q = joints_from_slice(&r[s0..s0 + 7]).unwrap();
                    let next = joints_from_slice(&r[n0..n0 + 7]).unwrap();
                    let d = (arm.position(&next) - arm.position(&q)) * 10.0;
                    for k in 0..3 {
                        let e = (d[k] - r[u0 + k]).abs();
                        worst = worst.max(e);
                        assert!(e < 1e-9, "{}: u{k} off by {e}", path.display());
                    }
                    let a = teleop_sim::joint_action(&q, &next);
                    for k in 0..7 {
                        assert!((a[k] - r[a0 + k]).abs() < 1e-12, "{}: a{k}", path.display());
                    }
                    rows_checked += 1;
                }
                files += 1;
            }
        }
    }
    eprintln!("FK check: {files} files, {rows_checked} rows, worst |u error| {worst:e}");
    assert_eq!(files, 7);
}

fn all_specs() -> Vec<GenerateSpec> {
    let mut v = Vec::new();
    for env in [Env::GridWorld, Env::Goal, Env::Cup] {
        for context in [Context::LatentPreferences, Context::ControlPrecision] {
            for who in [Who::Train, Who::Alice, Who::Bob] {
                v.push(GenerateSpec::new(env, context, who, 42));
            }
        }
    }
    v
}

#[test]
fn arm_demos_reach_their_goal_within_limits_with_small_steps() {
    let arm = Gen3::new();
    for spec in all_specs().into_iter().filter(|s| s.env != Env::GridWorld) {
        let data = generate(&spec).unwrap();
        let c = spec.counts();
        assert_eq!(data.trajectories.len(), c.first + c.second);
        let mut lens = Vec::new();
        for t in &data.trajectories {
            let first: Joints = joints_from_slice(&t.steps()[0].state[..7]).unwrap();
            assert!(first.iter().zip(HOME).all(|(a, b)| (a - b).abs() < 1e-12));
            let n0 = if spec.env == Env::Cup { 6 } else { 0 };
            for s in t.steps() {
                let q = joints_from_slice(&s.state[..7]).unwrap();
                let next = joints_from_slice(&s.next_state[n0..n0 + 7]).unwrap();
                assert!(arm.within_limits(&q) && arm.within_limits(&next));
                assert!(s.action.iter().all(|a| a.abs() <= 0.01 + 1e-12));
                let u = (arm.position(&next) - arm.position(&q)) * 10.0;
                assert!((0..3).all(|k| (u[k] - s.input[k]).abs() < 1e-15));
            }
            let last = t.steps().last().unwrap();
            let q = joints_from_slice(&last.next_state[n0..n0 + 7]).unwrap();
            let p = arm.position(&q);
            let target = match (spec.env, t.group()) {
                (Env::Goal, "blue") => teleop_sim::goal::Goal::Blue.target(),
                (Env::Goal, _) => teleop_sim::goal::Goal::Red.target(),
                (_, "handle") => teleop_sim::cup::Grasp::Handle.target(),
                _ => teleop_sim::cup::Grasp::Lip.target(),
            };
            assert!(
                (p - target).norm() < 0.04,
                "{spec:?} ends {} m from its goal",
                (p - target).norm()
            );
            lens.push(t.len());
        }
        eprintln!(
            "{} {} {}: lengths {lens:?}",
            spec.env.name(),
            spec.context.name(),
            spec.who.name()
        );
    }
}

#[test]
fn gridworld_demos_end_at_the_goal() {
    // Training demonstrations stop on entering the goal; the calibration users
    // take one more step on it, as in the authors' calib files.
    for spec in all_specs().into_iter().filter(|s| s.env == Env::GridWorld) {
        let data = generate(&spec).unwrap();
        for t in &data.trajectories {
            let steps = t.steps();
            let entering = &steps[steps.len() - 1 - usize::from(spec.who != Who::Train)];
            assert_eq!(entering.next_state, vec![23.0, 12.0]);
            if spec.who != Who::Train {
                assert_eq!(steps.last().unwrap().state, vec![23.0, 12.0]);
            }
            assert!(steps.iter().all(|s| s.input == vec![1.0]));
        }
    }
}

#[test]
fn same_seed_gives_same_bytes_and_other_seed_differs() {
    for spec in [
        GenerateSpec::new(Env::Goal, Context::LatentPreferences, Who::Bob, 7),
        GenerateSpec::new(Env::GridWorld, Context::ControlPrecision, Who::Train, 7),
        GenerateSpec {
            scheme: Scheme::parse("h4").unwrap(),
            ..GenerateSpec::new(Env::Cup, Context::ControlPrecision, Who::Alice, 7)
        },
    ] {
        let a = generate(&spec).unwrap().to_csv_bytes().unwrap();
        let b = generate(&spec).unwrap().to_csv_bytes().unwrap();
        assert_eq!(a, b);
        let c = generate(&GenerateSpec { seed: 8, ..spec })
            .unwrap()
            .to_csv_bytes()
            .unwrap();
        assert_ne!(a, c);
    }
}

#[test]
fn written_files_load_through_the_shared_reader() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("goal.csv");
    let spec = GenerateSpec {
        scheme: Scheme::H1,
        ..GenerateSpec::new(Env::Goal, Context::ControlPrecision, Who::Alice, 1)
    };
    let data = generate(&spec).unwrap();
    data.write_csv(&path).unwrap();
    let t = teleop_data::Transitions::read_csv(&path).unwrap();
    assert_eq!(t.len(), data.len());
    assert_eq!(t.trajectories().len(), 6);
    assert_eq!(t.dims().input, 2);
    assert_eq!(t.id_columns(), &["group".to_string(), "traj".to_string()]);
}
