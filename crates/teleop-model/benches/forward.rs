//! Single-input inference time of the 7-DoF quantile controller (S=7, L=2, H=30, A=7) and of
//! a five-member 7-DoF Gaussian ensemble.
#![allow(missing_docs)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use teleop_model::{
    CombineMode, ControllerConfig, ControllerScratch, EnsemblePrediction, EnsembleScratch,
    GaussianEnsemble, QuantileController, QuantileOutput, VarianceHead,
};

fn bench(c: &mut Criterion) {
    let config = ControllerConfig::PAPER_7DOF;
    let s = [0.1, -0.4, 0.3, 1.2, -0.2, 0.5, 0.0];
    let u = [0.2, -0.1];

    let net = QuantileController::init(config, 1).unwrap_or_else(|e| panic!("{e}"));
    let mut scratch = ControllerScratch::default();
    let mut out = QuantileOutput::<f32>::new(7);
    c.bench_function("forward_single_7dof", |b| {
        b.iter(|| {
            net.forward_into(black_box(&s), black_box(&u), &mut scratch, &mut out)
                .unwrap_or_else(|e| panic!("{e}"))
        })
    });

    let ensemble =
        GaussianEnsemble::init(config, 5, 1, VarianceHead::Raw).unwrap_or_else(|e| panic!("{e}"));
    let mut scratch = EnsembleScratch::default();
    let mut out = EnsemblePrediction::default();
    c.bench_function("ensemble_predict_7dof_5_members", |b| {
        b.iter(|| {
            ensemble
                .combine_into(
                    black_box(&s),
                    black_box(&u),
                    CombineMode::PaperExact,
                    &mut scratch,
                    &mut out,
                )
                .unwrap_or_else(|e| panic!("{e}"))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
