//! Checks shared by the calibrators' unit tests.

use crate::any::{AnyCalibrator, CalibratorState};
use crate::calibrator::Calibrator;
use crate::interval::QuantilePrediction;

/// One step's `(lower, mean, upper, truth)`.
pub(crate) type Sample = (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>);

/// Runs `steps` steps of `sample` through `a`, resetting at every multiple of
/// `reset_every` (a new trajectory); at step `save_at`, between interval and
/// observe, saves `a` as JSON and restores it as `b`. From then on both must
/// report the same steps to the bit, and end in the same state.
pub(crate) fn assert_resumes_bit_for_bit(
    mut a: AnyCalibrator,
    steps: u32,
    save_at: u32,
    reset_every: Option<u32>,
    sample: impl Fn(u32) -> Sample,
) {
    let mut b: Option<AnyCalibrator> = None;
    for t in 0..steps {
        if reset_every.is_some_and(|r| t > 0 && t % r == 0) {
            a.reset();
            if let Some(b) = b.as_mut() {
                b.reset();
            }
        }
        let (lo, m, hi, y) = sample(t);
        let p = QuantilePrediction::new(&lo, &m, &hi);
        if t == save_at {
            a.interval(p).unwrap();
            let json = serde_json::to_string(&a.state()).unwrap();
            let state: CalibratorState = serde_json::from_str(&json).unwrap();
            assert_eq!(
                state,
                a.state(),
                "{}: the JSON round trip is exact",
                a.name()
            );
            b = Some(AnyCalibrator::from_state(state).unwrap());
            let (sa, sb) = (
                a.observe(&y).unwrap(),
                b.as_mut().unwrap().observe(&y).unwrap(),
            );
            assert_eq!(format!("{sa:?}"), format!("{sb:?}"), "{}", a.name());
            continue;
        }
        let sa = a.step(p, &y).unwrap();
        if let Some(b) = b.as_mut() {
            let sb = b.step(p, &y).unwrap();
            assert_eq!(
                format!("{sa:?}"),
                format!("{sb:?}"),
                "{} step {t}",
                a.name()
            );
        }
    }
    let b = b.expect("the save step was reached");
    assert_eq!(
        serde_json::to_string(&a.state()).unwrap(),
        serde_json::to_string(&b.state()).unwrap()
    );
}
