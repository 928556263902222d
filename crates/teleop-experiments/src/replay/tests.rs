#![allow(clippy::unwrap_used)]
use super::*;
use teleop_data::Transitions;
use teleop_model::AnyPredictor;
use teleop_model::{CombineMode, Engine, GaussianEnsemble, PredictorKind, QuantileController};
use teleop_session::SessionSettings;
use teleop_sim::{Context, Env, GenerateSpec, Who, generate};

fn gridworld_alice() -> Transitions {
    let spec = GenerateSpec::new(Env::GridWorld, Context::LatentPreferences, Who::Alice, 0);
    generate(&spec).unwrap().to_transitions().unwrap()
}

fn net(seed: u64) -> AnyPredictor {
    AnyPredictor::from(
        QuantileController::init(teleop_model::ControllerConfig::GRIDWORLD, seed).unwrap(),
    )
}

fn opts(method: &str, beta: f64) -> ReplayOptions {
    ReplayOptions::new(
        SessionSettings::new()
            .method(method.parse().unwrap())
            .beta(beta)
            .check()
            .unwrap(),
    )
}

#[test]
fn pooling_counts_every_model_trajectory_pair_once() {
    let data = gridworld_alice();
    let opts = opts("acqr-paper", 1.5);
    let (a, b) = (net(1), net(2));
    let ra = replay(&a, &data, &opts).unwrap().report;
    let rb = replay(&b, &data, &opts).unwrap().report;
    let pooled = replay_pooled(&[a, b], &data, &opts).unwrap();
    let (p, sa, sb) = (&pooled.report.summary, &ra.summary, &rb.summary);
    assert_eq!(p.n_steps, sa.n_steps + sb.n_steps);
    assert_eq!(p.n_trajectories, sa.n_trajectories + sb.n_trajectories);
    // Equal lengths: the pooled coverage is the mean of the two.
    assert!((p.coverage - (sa.coverage + sb.coverage) / 2.0).abs() < 1e-12);
    assert_eq!(p.n_flagged, sa.n_flagged + sb.n_flagged);
    assert!(pooled.trace[0].trajectory.starts_with("net0/"));
    assert!(pooled.trace.last().unwrap().trajectory.starts_with("net1/"));
}

#[test]
fn pooled_models_each_get_their_own_beta_and_test() {
    let data = gridworld_alice();
    let o = opts("acqr-paper", 1.5);
    let (a, b) = (net(1), net(2));
    // Each model alone at its own beta ...
    let sa = replay(&a, &data, &opts("acqr-paper", 0.5))
        .unwrap()
        .report
        .summary;
    let sb = replay(&b, &data, &opts("acqr-paper", 3.0))
        .unwrap()
        .report
        .summary;
    // ... is what the pooled replay does for it.
    let pooled = replay_pooled_at(&[a.clone(), b.clone()], &data, &o, &[0.5, 3.0]).unwrap();
    assert_eq!(pooled.report.summary.n_flagged, sa.n_flagged + sb.n_flagged);
    assert_eq!(pooled.per_model[0].n_flagged, sa.n_flagged);
    assert_eq!(pooled.per_model[1].n_flagged, sb.n_flagged);
    let own = replay(&net(1), &data, &opts("acqr-paper", 0.5)).unwrap();
    assert_eq!(
        pooled.per_model_tests[0], own.per_model_tests[0],
        "each model's own test"
    );
    // 18 identical trajectories of 42 steps: 42 samples.
    assert_eq!(own.per_model_tests[0].distinct_steps, 42);
    assert_eq!(
        pooled.report.beta, 0.5,
        "the median (lower middle) of the betas"
    );
    // The pooled summary carries no test: its (model, step) pairs are replicates.
    assert!(pooled.report.summary.ttest.is_none() && pooled.report.summary.welch_ttest.is_none());
    assert!(replay_pooled_at(&[a, b], &data, &o, &[1.0]).is_err());
}

#[test]
fn pooling_needs_a_model_and_equal_dimensions() {
    let data = gridworld_alice();
    let opts = opts("acqr", 0.05);
    assert!(replay_pooled(&[], &data, &opts).is_err());
    let seven = AnyPredictor::from(
        QuantileController::init(teleop_model::ControllerConfig::PAPER_7DOF, 1).unwrap(),
    );
    let err = replay_pooled(&[net(1), seven], &data, &opts).unwrap_err();
    assert!(err.to_string().contains("dimensions"), "{err}");
}

#[test]
fn the_ensembles_own_interval_is_replayed_exactly() {
    let data = gridworld_alice();
    let ens = GaussianEnsemble::init(
        teleop_model::ControllerConfig::GRIDWORLD,
        3,
        9,
        teleop_model::VarianceHead::Softplus,
    )
    .unwrap();
    let out = replay(
        &AnyPredictor::Ensemble(ens.clone()),
        &data,
        &opts("qr", 1.0),
    )
    .unwrap();
    assert_eq!(out.report.predictor.kind, PredictorKind::Ensemble);
    assert_eq!(out.report.predictor.engine, Engine::Ensemble);
    for (r, i) in out.trace.iter().zip(0..) {
        let p = ens
            .predict(data.state(i), data.input(i), CombineMode::default())
            .unwrap();
        assert_eq!(r.lower, p.output.lower, "row {i}");
        assert_eq!(r.upper, p.output.upper, "row {i}");
    }
}

#[test]
fn only_persistent_methods_resume_and_only_some_take_warm_starts() {
    let data = gridworld_alice();
    let model = net(3);
    let mut o = opts("acqr", 1.0);
    o.warm_start = vec![1.0; 10];
    assert!(
        replay(&model, &data, &o).is_err(),
        "acqr takes no warm start"
    );
    let mut p = opts("persistent-pid", 1.0);
    p.warm_start = vec![1.0; 10];
    let first = replay(&model, &data, &p).unwrap();
    let mut resumed = opts("persistent-pid", 1.0);
    resumed.resume = Some(first.state.clone());
    assert!(replay(&model, &data, &resumed).is_ok());
    let mut wrong = opts("acqr", 1.0);
    wrong.resume = Some(first.state);
    assert!(replay(&model, &data, &wrong).is_err());
}

#[test]
fn a_replay_that_adapts_learns_the_same_versions_every_time_and_says_so() {
    let data = gridworld_alice();
    let adapt = teleop_session::AdaptSettings {
        every: 10,
        epochs: 5,
        replay_share: 0.0,
        wait: true,
        ..Default::default()
    };
    let settings = |adapt: Option<teleop_session::AdaptSettings>| {
        SessionSettings::new()
            .method("acqr".parse().unwrap())
            .beta(1.5)
            .adapt(adapt)
            .check()
            .unwrap()
    };
    let o = ReplayOptions::new(settings(Some(adapt.clone())));
    let first = replay(&net(1), &data, &o).unwrap();
    let again = replay(&net(1), &data, &o).unwrap();
    let summary = first.report.adaptation.clone().expect("it adapted");
    // Every step answered: a round every 10, each taken over or refused.
    let rounds = first.report.summary.n_steps / 10;
    assert!(summary.version >= 1, "{summary:?}");
    assert_eq!(
        (summary.took_over_at.len() + summary.refused.len()) as u64,
        rounds,
        "{summary:?}"
    );
    assert_eq!(first.report, again.report);
    let (a, b) = (&first.trace, &again.trace);
    assert!(
        a.iter()
            .zip(b)
            .all(|(x, y)| x.mean == y.mean && x.lower == y.lower)
    );
    // Without adaptation the means differ from some step on, and the report says nothing.
    let plain = replay(&net(1), &data, &ReplayOptions::new(settings(None))).unwrap();
    assert!(plain.report.adaptation.is_none());
    assert!(plain.trace.iter().zip(a).any(|(x, y)| x.mean != y.mean));
    // A replay share with no population is refused with the session's typed error.
    let wants_population = ReplayOptions::new(settings(Some(teleop_session::AdaptSettings {
        replay_share: 0.5,
        ..adapt
    })));
    let err = replay(&net(1), &data, &wants_population).unwrap_err();
    assert!(format!("{err:#}").contains("population"), "{err:#}");
}
