//! Intermittent feedback's tests: IQT's update by hand, its guarantee and
//! ACQR's on labels drawn at random (i.i.d., sawtooth and switching scores),
//! every method's unlabelled and weighted steps resumed bit for bit, bad input.

use super::*;
use crate::{AnyCalibrator, CalibratorState, MethodKind};

/// A deterministic generator (splitmix64) for the tests' draws.
struct Draws(u64);

impl Draws {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn additive(lr: f64, lr_window: usize) -> IqtValidParams {
    IqtParams::new()
        .score(ScoreFunction::Additive)
        .lr(lr)
        .lr_window(lr_window)
        .check()
        .unwrap()
}

const LO: [f64; 2] = [-1.0, -1.0];
const MID: [f64; 2] = [0.0, 0.0];
const HI: [f64; 2] = [1.0, 1.0];

fn predict(c: &mut impl Calibrator) {
    c.interval(QuantilePrediction::new(&LO, &MID, &HI)).unwrap();
}

#[test]
fn each_dimension_tracks_its_own_quantile_and_a_label_weighs_one_over_p() {
    let mut c = IqtCalibrator::new(additive(0.5, 0), 2).unwrap();
    predict(&mut c);
    // Dimension 0 missed (score 1 > q 0), dimension 1 covered (score -0.5).
    let step = c.observe_labelled(&[2.0, 0.5], 0.25).unwrap();
    assert!(step.err);
    let a = 0.1 / 2.0;
    assert_eq!(
        c.quantiles(),
        &[0.5 * ((1.0 - a) * 4.0), 0.5 * ((0.0 - a) * 4.0)]
    );
    // An unlabelled step moves nothing.
    predict(&mut c);
    let before = c.quantiles().to_vec();
    c.skip().unwrap();
    assert_eq!(c.quantiles(), &before[..]);
    assert_eq!(c.steps(), 1, "t counts labelled steps");
    // A label asked with certainty is `observe`, bit for bit.
    let mut d = c.clone();
    predict(&mut c);
    predict(&mut d);
    assert_eq!(
        format!("{:?}", c.observe_labelled(&[0.3, -3.0], 1.0).unwrap()),
        format!("{:?}", d.observe(&[0.3, -3.0]).unwrap())
    );
    assert_eq!(c.state(), d.state());
}

/// `runs` runs of `steps` steps, each label asked with a probability in
/// `[p_min, 1]` chosen before the truth from the past only (1 after a
/// labelled miss, `p_min` after a labelled cover, a draw otherwise), the
/// truth of dimension `d` from `truth(t, d, draws)`. Per run: the weighted
/// tracking sum of the module docs, and the miscoverage of every step.
fn run(
    runs: u64,
    steps: u64,
    p_min: f64,
    truth: impl Fn(u64, usize, &mut Draws) -> f64,
) -> Vec<([f64; 2], [f64; 2])> {
    let params = additive(0.05, 0);
    let a = params.alpha() / 2.0;
    (0..runs)
        .map(|seed| {
            let mut draws = Draws(seed.wrapping_mul(0x2545_f491_4f6c_dd1d) + 1);
            let mut c = IqtCalibrator::new(params, 2).unwrap();
            let (mut weighted, mut misses) = ([0.0; 2], [0.0; 2]);
            let mut p = 1.0;
            for t in 0..steps {
                predict(&mut c);
                let y = [truth(t, 0, &mut draws), truth(t, 1, &mut draws)];
                let q = c.quantiles().to_vec();
                let scores: Vec<f64> = (0..2).map(|d| (LO[d] - y[d]).max(y[d] - HI[d])).collect();
                let err: Vec<bool> = (0..2).map(|d| scores[d] > q[d]).collect();
                for d in 0..2 {
                    misses[d] += f64::from(u8::from(err[d]));
                }
                if draws.next() < p {
                    c.observe_labelled(&y, p).unwrap();
                    for d in 0..2 {
                        weighted[d] += (f64::from(u8::from(err[d])) - a) / p;
                    }
                    p = if err[0] || err[1] { 1.0 } else { p_min };
                } else {
                    c.skip().unwrap();
                    p = p_min + (1.0 - p_min) * draws.next();
                }
            }
            let n = steps as f64;
            (weighted.map(|w| w / n), misses.map(|m| m / n))
        })
        .collect()
}

/// Checks the deterministic bound on every run and the bound on the
/// expected miscoverage over all steps, averaged over the runs (each run is
/// independent: the unit of the test), with four standard errors for the
/// average's own spread.
fn check_guarantee(results: &[([f64; 2], [f64; 2])], steps: u64, range: f64, p_min: f64) {
    let params = additive(0.05, 0);
    let a = params.alpha() / 2.0;
    let bound = params.tracking_bound(steps, range, p_min).unwrap();
    for (weighted, _) in results {
        for w in weighted {
            assert!(w.abs() <= bound, "|{w}| > {bound}");
        }
    }
    let n = results.len() as f64;
    for d in 0..2 {
        let m: Vec<f64> = results.iter().map(|r| r.1[d]).collect();
        let mean = m.iter().sum::<f64>() / n;
        let sd = (m.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let slack = bound + 4.0 * sd / n.sqrt();
        assert!(
            (mean - a).abs() <= slack,
            "dimension {d}: miscoverage {mean} over all steps, target {a}, allowed {slack}"
        );
    }
}

#[test]
fn labelled_at_random_iqt_keeps_the_miscoverage_of_every_step_within_its_bound() {
    let (steps, p_min) = (3000, 0.2);
    // i.i.d. truths uniform in [-3, 3]: scores in [-1, 2].
    let iid = run(200, steps, p_min, |_, _, draws| 6.0 * draws.next() - 3.0);
    check_guarantee(&iid, steps, 3.0, p_min);
    // A sawtooth that no quantile fits: scores sweep [-1, 2] again and again,
    // each dimension at its own pace.
    let saw = run(200, steps, p_min, |t, d, _| {
        let period = [37.0, 101.0][d];
        let phase = (t as f64 % period) / period;
        1.0 + 3.0 * phase - 2.0 * f64::from(u8::from(phase > 0.5))
    });
    check_guarantee(&saw, steps, 3.0, p_min);
}

/// Asking only where the interval is wide (`U_t > beta`: here `q > q_flag`;
/// `p_t = 1` there and 0 elsewhere) is outside the guarantee: there is no
/// bound for `p_min = 0`, and it never sees the misses of the narrow
/// intervals it does not ask about, so its miscoverage over every step stays
/// far above the target on the i.i.d. scores the random policy covers.
#[test]
fn asking_only_on_flagged_steps_is_outside_the_guarantee() {
    let (steps, q_flag) = (3000u64, 1.0);
    let params = additive(0.05, 0);
    let a = params.alpha() / 2.0;
    assert_eq!(params.tracking_bound(steps, 3.0, 0.0), None);
    let bound = params.tracking_bound(steps, 3.0, 0.2).unwrap();
    let mut misses = Vec::new();
    for seed in 0..50u64 {
        let mut draws = Draws(seed.wrapping_mul(0x2545_f491_4f6c_dd1d) + 1);
        let mut c = IqtCalibrator::new(params, 2).unwrap();
        let mut missed = 0u64;
        for _ in 0..steps {
            predict(&mut c);
            let y = [6.0 * draws.next() - 3.0, 6.0 * draws.next() - 3.0];
            let q = c.quantiles().to_vec();
            let err = (0..2).any(|d| (LO[d] - y[d]).max(y[d] - HI[d]) > q[d]);
            missed += u64::from(err);
            if q.iter().any(|q| *q > q_flag) {
                c.observe_labelled(&y, 1.0).unwrap();
            } else {
                c.skip().unwrap();
            }
        }
        misses.push(missed as f64 / steps as f64);
    }
    let mean = misses.iter().sum::<f64>() / misses.len() as f64;
    // The joint target is alpha = 2a; the random policy stays within a +
    // bound per joint. Asking only on flags misses far more.
    assert!(
        mean > 2.0 * (a + bound) + 0.2,
        "flagged-only miscoverage {mean} vs target {}",
        2.0 * a
    );
}

#[test]
fn a_session_with_unlabelled_steps_resumes_bit_for_bit() {
    let params = IqtParams::new().lr_window(5).check().unwrap();
    let mut a = AnyCalibrator::Iqt(IqtCalibrator::new(params, 2).unwrap());
    let mut draws = Draws(7);
    let step = |c: &mut AnyCalibrator, k: u64| {
        let m = [0.1 * (k as f64).sin(), -0.0];
        c.interval(QuantilePrediction::new(
            &[m[0] - 0.2, -0.3],
            &m,
            &[m[0] + 0.1, 0.2],
        ))
        .unwrap();
        m
    };
    for k in 0..40 {
        let m = step(&mut a, k);
        match k % 3 {
            0 => a.skip().unwrap(),
            1 => {
                a.observe_labelled(&[m[0] + 0.3, -0.0], 0.4).unwrap();
            }
            _ => {
                a.observe(&[m[0] - 0.05 * draws.next(), 0.1]).unwrap();
            }
        }
    }
    step(&mut a, 40);
    // Saved with a prediction pending, through JSON.
    let json = serde_json::to_string(&a.state()).unwrap();
    let saved: CalibratorState = serde_json::from_str(&json).unwrap();
    let mut b = AnyCalibrator::resume(saved, &a.spec(), 2).unwrap();
    for k in 41..60 {
        for c in [&mut a, &mut b] {
            c.skip().unwrap();
            let m = step(c, k);
            c.observe_labelled(&[m[0] * 2.0, 0.01], 0.7).unwrap();
            step(c, k);
        }
    }
    assert_eq!(
        serde_json::to_string(&a.state()).unwrap(),
        serde_json::to_string(&b.state()).unwrap()
    );
}

#[test]
fn bad_label_probabilities_and_steps_without_labels_are_typed_errors_that_change_nothing() {
    let mut c = IqtCalibrator::new(additive(0.1, 3), 2).unwrap();
    assert!(matches!(c.skip(), Err(Error::NoPendingPrediction)));
    predict(&mut c);
    let before = c.state();
    for p in [0.0, -0.5, 1.5, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            c.observe_labelled(&[0.0, 0.0], p),
            Err(Error::InvalidLabelProb { .. })
        ));
        assert_eq!(c.state(), before);
    }
    assert!(c.observe_labelled(&[f64::NAN, 0.0], 0.5).is_err());
    assert_eq!(c.state(), before);
    // The published loop needs every label: it takes only p = 1, and no skip.
    let mut paper = MethodKind::AcqrPaper
        .spec()
        .check()
        .unwrap()
        .build(2)
        .unwrap();
    paper
        .interval(QuantilePrediction::new(&LO, &MID, &HI))
        .unwrap();
    let kept = paper.state();
    assert!(matches!(
        paper.observe_labelled(&[0.0, 0.0], 0.5),
        Err(Error::NoIntermittent {
            method: "acqr-paper"
        })
    ));
    assert!(matches!(paper.skip(), Err(Error::NoIntermittent { .. })));
    assert_eq!(paper.state(), kept);
    assert!(paper.observe_labelled(&[0.0, 0.0], 1.0).is_ok());
    // Parameters are checked like every method's.
    for bad in [
        IqtParams::new().lr(0.0).check(),
        IqtParams::new().lr(f64::NAN).check(),
        IqtParams::new().scale(-1.0).check(),
        IqtParams::new().q_init(f64::INFINITY).check(),
        IqtParams::new().alpha(1.0).check(),
    ] {
        assert!(bad.is_err());
    }
}

/// Every method but the published loops takes a step without a label and a
/// weighted one; with `p = 1` each is `observe`, bit for bit, and a state
/// saved between unlabelled steps resumes bit for bit.
#[test]
fn every_method_takes_unlabelled_and_weighted_steps_and_resumes_with_them() {
    for kind in MethodKind::ALL {
        if kind.props().published {
            continue;
        }
        let spec = kind.spec().check().unwrap();
        let mut a = spec.build(2).unwrap();
        let mut b = spec.build(2).unwrap();
        let mut draws = Draws(11);
        for k in 0..60u64 {
            let m = [0.05 * (k as f64 * 0.7).sin(), 0.0];
            let y = [
                m[0] + 0.2 * (draws.next() - 0.5),
                0.3 * (draws.next() - 0.5),
            ];
            for c in [&mut a, &mut b] {
                c.interval(QuantilePrediction::new(
                    &[m[0] - 0.1, -0.1],
                    &m,
                    &[m[0] + 0.1, 0.1],
                ))
                .unwrap();
            }
            let (sa, sb) = (a.observe_labelled(&y, 1.0).unwrap(), b.observe(&y).unwrap());
            assert_eq!(format!("{sa:?}"), format!("{sb:?}"), "{kind:?}");
        }
        assert_eq!(a.state(), b.state(), "{kind:?}: p = 1 is observe");
        let mut c = spec.build(2).unwrap();
        for k in 0..80u64 {
            let m = [0.05 * (k as f64 * 0.3).cos(), 0.0];
            c.interval(QuantilePrediction::new(
                &[m[0] - 0.1, -0.1],
                &m,
                &[m[0] + 0.1, 0.1],
            ))
            .unwrap();
            if k % 3 == 0 {
                c.skip().unwrap();
            } else {
                let y = [m[0] + 0.4 * (draws.next() - 0.5), 0.1];
                c.observe_labelled(&y, 0.25 + 0.5 * draws.next()).unwrap();
            }
        }
        let json = serde_json::to_string(&c.state()).unwrap();
        let back = AnyCalibrator::resume(serde_json::from_str(&json).unwrap(), &spec, 2).unwrap();
        assert_eq!(
            serde_json::to_string(&back.state()).unwrap(),
            json,
            "{kind:?}: resumed bit for bit"
        );
    }
}

/// ACQR with intermittent labels: its ACI update weighted by `1 / p_t`
/// keeps `alpha_t` in `[-gamma alpha / p_min, 1 + gamma (1 - alpha) / p_min]`
/// (below 0 the interval is unbounded and covers, above 1 it is empty and
/// misses), so `|(1/T) sum_t (O_t / p_t)(err_t - alpha)| <=
/// (max(alpha_1, 1 - alpha_1) + gamma / p_min) / (gamma T)` on every
/// sequence, and the miscoverage over all steps in expectation.
#[test]
fn labelled_at_random_acqr_keeps_the_weighted_aci_bound() {
    let (steps, p_min, gamma) = (3000u64, 0.2, 0.02);
    let params = crate::AcqrParams::new().gamma(gamma).check().unwrap();
    let alpha = params.alpha();
    let bound = (alpha.max(1.0 - alpha) + gamma / p_min) / (gamma * steps as f64);
    let mut rates = Vec::new();
    for seed in 0..100u64 {
        let mut draws = Draws(seed.wrapping_mul(0x9e37_79b9) + 3);
        let mut c = crate::AcqrCalibrator::new(params, 1).unwrap();
        let (mut weighted, mut misses, mut p) = (0.0, 0.0, 1.0);
        for t in 0..steps {
            // Alternately calm and wild truths: no fixed quantile fits.
            let wild = (t / 250) % 2 == 1;
            let y = [(if wild { 8.0 } else { 2.0 }) * (draws.next() - 0.5)];
            let err = !c
                .interval(QuantilePrediction::new(&[-1.0], &[0.0], &[1.0]))
                .unwrap()
                .contains(&y);
            misses += f64::from(u8::from(err));
            if draws.next() < p {
                let step = c.observe_labelled(&y, p).unwrap();
                assert_eq!(step.err, err);
                weighted += (f64::from(u8::from(err)) - alpha) / p;
                p = if err { 1.0 } else { p_min };
            } else {
                c.skip().unwrap();
                p = p_min + (1.0 - p_min) * draws.next();
            }
        }
        let n = steps as f64;
        assert!(
            (weighted / n).abs() <= bound,
            "seed {seed}: {} > {bound}",
            weighted / n
        );
        rates.push(misses / n);
    }
    let n = rates.len() as f64;
    let mean = rates.iter().sum::<f64>() / n;
    let sd = (rates.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    assert!(
        (mean - alpha).abs() <= bound + 4.0 * sd / n.sqrt(),
        "miscoverage {mean} over all steps, target {alpha}"
    );
}
