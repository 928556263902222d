//! Conformance with the authors' published numbers: `--paper-exact` replays of
//! every published run reproduce the coverage exactly and the mean interval
//! size and t statistic to 4 significant digits.
//!
//! GridWorld runs use the copies in `tests/fixtures/paper-data` and run
//! everywhere; 7-DoF runs read `../shared/paper-data` and are skipped, with a
//! notice, where it is absent.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers

use std::path::{Path, PathBuf};

use conformal::MethodKind;
use teleop_experiments::{Env, PublishedRun, WeightFormat, published_runs, read_published, replay};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/paper-data")
}

fn close4(ours: f64, published: f64) -> bool {
    // Same to 4 significant digits: relative difference below half a unit
    // in the 4th digit.
    (ours - published).abs() <= 5e-5 * published.abs()
}

fn check_run(run: &PublishedRun, root: &Path) {
    check_run_as(run, root, WeightFormat::Safetensors);
}

fn check_run_as(run: &PublishedRun, root: &Path, format: WeightFormat) {
    check_run_with(run, root, &run.load_model_as(root, format).unwrap());
}

fn check_run_with(run: &PublishedRun, root: &Path, model: &teleop_model::AnyPredictor) {
    let published = read_published(&root.join(&run.results)).unwrap();
    let data = run.load_data(root).unwrap();
    let opts = run.options(run.method.paper_method()).unwrap();
    let r = replay(model, &data, &opts).unwrap().report.summary;
    let label = run.label();
    assert_eq!(r.coverage, published.coverage, "{label}: coverage");
    assert!(
        close4(r.mean_interval_size, published.mean_interval_size),
        "{label}: mean interval size {} vs published {}",
        r.mean_interval_size,
        published.mean_interval_size
    );
    assert!(
        close4(r.std_interval_size, published.std_interval_size),
        "{label}: std interval size {} vs published {}",
        r.std_interval_size,
        published.std_interval_size
    );
    if let (Some(t), Some(df)) = (published.t_statistic, published.t_df) {
        let ours = r.ttest.unwrap_or_else(|| panic!("{label}: no t-test"));
        assert!(
            close4(ours.statistic, t),
            "{label}: t {} vs published {t}",
            ours.statistic
        );
        assert_eq!(ours.df, df, "{label}: degrees of freedom");
    }
    if let Some(e) = published.mean_error_uncertain {
        assert!(
            close4(r.mean_prediction_error_at_uncertain_states, e),
            "{label}: error at flagged steps"
        );
    }
    if let Some(e) = published.mean_error_certain {
        assert!(
            close4(r.mean_prediction_error_at_certain_states, e),
            "{label}: error at unflagged steps"
        );
    }
}

#[test]
fn gridworld_runs_reproduce_the_published_numbers() {
    let root = fixtures();
    let runs: Vec<_> = published_runs()
        .into_iter()
        .filter(|r| r.env == Env::GridWorld)
        .collect();
    assert_eq!(runs.len(), 9);
    for run in &runs {
        check_run(run, &root);
    }
}

#[test]
fn seven_dof_runs_reproduce_the_published_numbers() {
    let Some(root) = teleop_testkit::paper_data("the 7-DoF conformance runs") else {
        return;
    };
    let runs: Vec<_> = published_runs()
        .into_iter()
        .filter(|r| r.env != Env::GridWorld)
        .collect();
    assert_eq!(runs.len(), 18);
    for run in &runs {
        check_run(run, &root);
    }
}

#[test]
fn default_replay_uses_the_exact_calibrator() {
    // The exact Gibbs-Candes calibrator on the same data: unbounded for the
    // first 9 steps of every trajectory, and within its ACI bound.
    let root = fixtures();
    let run = published_runs()
        .into_iter()
        .find(|r| r.label() == "gridworld/latent_prefs/acqr/alice")
        .unwrap();
    let data = run.load_data(&root).unwrap();
    let opts = run.options(MethodKind::Acqr).unwrap();
    let r = replay(&run.load_model(&root).unwrap(), &data, &opts)
        .unwrap()
        .report
        .summary;
    assert_eq!(r.n_unbounded, 9 * r.n_trajectories);
    assert!(r.miscoverage_gap <= r.aci_bound.unwrap());
}

#[test]
fn the_authors_pytorch_checkpoints_equal_their_safetensors_and_reproduce_every_run() {
    let Some(root) = teleop_testkit::paper_data("the authors' .pt checkpoints") else {
        return;
    };
    let runs = published_runs();
    let mut files = 0;
    for run in &runs {
        let pt = run.model_files_as(&root, WeightFormat::PyTorch);
        let st = run.model_files_as(&root, WeightFormat::Safetensors);
        for (p, s) in pt.iter().zip(&st) {
            let (a, b) = (
                teleop_model::io::load_mlp(p).unwrap(),
                teleop_model::io::load_mlp(s).unwrap(),
            );
            assert_eq!(a.mlp, b.mlp, "{} differs from {}", p.display(), s.display());
            files += 1;
        }
        check_run_as(run, &root, WeightFormat::PyTorch);
    }
    assert_eq!(runs.len(), 27);
    assert_eq!(files, 9 * 2 + 9 * 5, "every checkpoint of every run");
}

#[test]
fn a_truncated_or_foreign_checkpoint_is_a_typed_error() {
    let Some(root) = teleop_testkit::paper_data("the authors' .pt checkpoints") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let good =
        std::fs::read(root.join("models/7dof_goal_latent_prefs_acqr/epoch_final.pt")).unwrap();
    let cases: [(&str, Vec<u8>); 3] = [
        ("truncated.pt", good[..good.len() / 2].to_vec()),
        ("empty.pt", Vec::new()),
        ("text.pt", b"not a checkpoint".to_vec()),
    ];
    for (name, bytes) in cases {
        let p = dir.path().join(name);
        std::fs::write(&p, bytes).unwrap();
        let err = teleop_model::QuantileController::load(&p).unwrap_err();
        assert!(
            matches!(
                err,
                teleop_model::Error::Checkpoint { .. } | teleop_model::Error::MissingTensor { .. }
            ),
            "{name}: {err:?}"
        );
        assert!(err.to_string().contains(name), "{err}");
    }
}

/// The authors' goal-reaching ACQR network exported by `torch.onnx.export`
/// (`tests/fixtures/onnx/goal_acqr.onnx`) goes through the fast path into our
/// own network and reproduces the published goal-reaching ACQR runs exactly.
#[cfg(feature = "onnx")]
#[test]
fn the_exported_onnx_network_reproduces_the_published_goal_reaching_runs() {
    let Some(root) = teleop_testkit::paper_data("the goal-reaching data") else {
        return;
    };
    let onnx =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/onnx/goal_acqr.onnx");
    let model = teleop_model::AnyPredictor::load(&onnx).unwrap();
    assert_eq!(model.info().engine, teleop_model::Engine::OnnxFastPath);
    let runs: Vec<_> = published_runs()
        .into_iter()
        .filter(|r| {
            r.model_files_as(&root, WeightFormat::Safetensors)
                == [root.join("models/7dof_goal_latent_prefs_acqr/epoch_final.safetensors")]
        })
        .collect();
    assert!(!runs.is_empty(), "the runs of that network");
    for run in &runs {
        check_run_with(run, &root, &model);
    }
}
