//! One full calibrator step (interval + observe) with n scores already held.
#![allow(clippy::expect_used, missing_docs)] // a benchmark: inputs are constants
use std::hint::black_box;

use conformal::{AcqrCalibrator, AcqrParams, Calibrator, QuantilePrediction};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};

fn step(c: &mut Criterion) {
    let mut group = c.benchmark_group("acqr_step");
    for n in [1_000usize, 10_000, 100_000, 1_000_000] {
        // A window of n keeps the store at exactly n scores while stepping.
        let params = AcqrParams::new().window(n).check().expect("valid params");
        let mut cal = AcqrCalibrator::new(params, 7).expect("calibrator");
        let warm: Vec<f64> = (0..n).map(|i| ((i * 7919) % 1000) as f64 / 250.0).collect();
        cal.warm_start(&warm).expect("finite scores");
        let lower = [-0.01; 7];
        let mean = [0.0; 7];
        let upper = [0.01; 7];
        let mut k = 0u64;
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                k = k.wrapping_add(1);
                let y = [((k * 2_654_435_761) % 1000) as f64 * 4e-5 - 0.02; 7];
                let interval = cal
                    .interval(QuantilePrediction::new(&lower, &mean, &upper))
                    .expect("valid prediction");
                black_box(interval.uncertainty());
                black_box(cal.observe(&y).expect("valid truth"))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, step);
criterion_main!(benches);
