//! Resuming a session from its log, whatever engine holds it: the snapshot
//! (if any) is loaded, then every logged step after it is re-applied, each
//! one checked to report the `err`, `alpha`, `lambda` and `U` that were
//! logged, bit for bit ([`replay_log`]). Either the calibrator is the one that
//! acknowledged the last step, or resuming fails with [`Error::CorruptLog`].

use conformal::{AnyCalibrator, CalibratorState};
use teleop_session::{Replayed, StepRecord, ValidSessionSettings, replay_step};

use crate::error::{Error, Result};

/// A logged real as an engine reads it back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Logged {
    /// `NULL`: the value was a NaN.
    Null,
    /// A real.
    Real(f64),
    /// An integer: a file of schema 3 or older stored an integral REAL as an
    /// integer; the migration kept that only for its zeros, whose sign SQLite
    /// had dropped, so either zero matches one (`crate::schema`).
    Integer(i64),
    /// Anything else (a text, a blob): no real matches it.
    Other,
}

impl Logged {
    /// Whether this is `x`, bit for bit.
    pub(crate) fn is(self, x: f64) -> bool {
        match self {
            Logged::Null => x.is_nan(),
            Logged::Real(r) => same(r, x),
            Logged::Integer(0) => x == 0.0,
            Logged::Integer(i) => same(i as f64, x),
            Logged::Other => false,
        }
    }
}

/// A real to log: `None` (NULL) for a NaN.
pub(crate) fn real(x: f64) -> Option<f64> {
    (!x.is_nan()).then_some(x)
}

fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

/// The little-endian bytes of a vector, as every engine stores it.
pub(crate) fn blob(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// A stored vector of `dim` values (step `step` of session `id`, for errors).
pub(crate) fn unblob(b: &[u8], dim: usize, id: i64, step: u64) -> Result<Vec<f64>> {
    if b.len() != dim * 8 {
        return Err(Error::CorruptLog {
            id,
            step,
            reason: "a vector has the wrong length",
        });
    }
    Ok(b.chunks_exact(8)
        .map(|c| {
            let mut a = [0u8; 8];
            a.copy_from_slice(c);
            f64::from_le_bytes(a)
        })
        .collect())
}

/// Session `id` of `user` as a transitions table (id columns `user` and
/// `session`, `t`, `s*`, `u*`, the intended actions `a*`), from its logged
/// steps `(n, state, input, truth)` in order: every engine's export. A step
/// with no label (`truth` `None`) has no intended action to export.
pub(crate) fn transitions_of(
    id: i64,
    user: &str,
    dim: usize,
    steps: impl IntoIterator<Item = Result<(u64, Vec<u8>, Vec<u8>, Option<Vec<u8>>)>>,
) -> Result<teleop_data::Transitions> {
    use teleop_data::TransitionsBuilder;
    let mut builder: Option<TransitionsBuilder> = None;
    let sid = id.to_string();
    for step in steps {
        let (n, s, u, a) = step?;
        let Some(a) = a else { continue };
        let (sd, ud) = (s.len() / 8, u.len() / 8);
        let (s, u, a) = (
            unblob(&s, sd, id, n)?,
            unblob(&u, ud, id, n)?,
            unblob(&a, dim, id, n)?,
        );
        let b = builder
            .get_or_insert_with(|| TransitionsBuilder::new(&["user", "session"], sd, ud, dim, 0));
        b.push(&[user, &sid], n, &s, &u, &a, &[])?;
    }
    Ok(builder
        .unwrap_or_else(|| TransitionsBuilder::new(&["user", "session"], 0, 0, dim, 0))
        .build())
}

/// One logged step, as an engine reads it back.
#[derive(Debug, Clone)]
pub(crate) struct LoggedStep {
    /// Its step number.
    pub n: u64,
    /// The prediction's bounds and mean, and the intended action (bytes;
    /// `None` for a step with no label).
    pub lower: Vec<u8>,
    pub mean: Vec<u8>,
    pub upper: Vec<u8>,
    pub truth: Option<Vec<u8>>,
    /// What the calibrator reported: miss, `alpha_t`, `lambda_t` (`None`,
    /// NULL, with no label), `U`.
    pub err: Option<bool>,
    pub alpha: Logged,
    pub lambda: Logged,
    pub uncertainty: Logged,
    /// `p_t` of the step (a REAL, or the INTEGER 1 an old file's migration
    /// may hold) and whether it was asked.
    pub label_prob: Logged,
    pub asked: bool,
}

impl LoggedStep {
    /// `p_t` as logged (NaN when it is no number).
    pub(crate) fn label_prob_value(&self) -> f64 {
        match self.label_prob {
            Logged::Real(p) => p,
            Logged::Integer(i) => i as f64,
            Logged::Null | Logged::Other => f64::NAN,
        }
    }

    /// `p_t` as logged, if it is one (a real in [0, 1]).
    fn label_prob(&self, id: i64) -> Result<f64> {
        let p = self.label_prob_value();
        if (0.0..=1.0).contains(&p) {
            Ok(p)
        } else {
            Err(Error::CorruptLog {
                id,
                step: self.n,
                reason: "a step's label_prob is not a probability",
            })
        }
    }
}

/// A step record as both engines bind it: the vectors as blobs, the reals
/// NULL for a NaN, and for a step with no label `truth`, `err`, `alpha` and
/// `lambda` NULL. The one place a step becomes column values.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct EncodedStep {
    pub n: i64,
    pub state: Vec<u8>,
    pub input: Vec<u8>,
    pub lower: Vec<u8>,
    pub mean: Vec<u8>,
    pub upper: Vec<u8>,
    pub truth: Option<Vec<u8>>,
    pub err: Option<bool>,
    pub alpha: Option<f64>,
    pub lambda: Option<f64>,
    pub uncertainty: Option<f64>,
    pub flagged: bool,
    pub source: Option<&'static str>,
    pub label_prob: f64,
    pub asked: bool,
}

impl EncodedStep {
    /// The record of a step the session just ended.
    pub(crate) fn of(rec: &StepRecord<'_>, source: Option<&'static str>) -> Self {
        Self {
            n: rec.n as i64,
            state: blob(rec.state),
            input: blob(rec.input),
            lower: blob(rec.pred_lower),
            mean: blob(rec.pred_mean),
            upper: blob(rec.pred_upper),
            truth: rec.truth.map(blob),
            err: rec.step.map(|s| s.err),
            alpha: rec.step.and_then(|s| real(s.alpha)),
            lambda: rec.step.and_then(|s| real(s.lambda)),
            uncertainty: real(rec.uncertainty),
            flagged: rec.flagged,
            source,
            label_prob: rec.label_prob,
            asked: rec.asked,
        }
    }
}

/// The calibrator to replay session `id`'s log onto: its snapshot's, taken
/// after `n` steps, or a fresh one at step 0. Returns the step to replay from.
pub(crate) fn start_calibrator(
    id: i64,
    settings: &ValidSessionSettings,
    dim: usize,
    snapshot: Option<(u64, String)>,
) -> Result<(u64, AnyCalibrator)> {
    match snapshot {
        Some((n, json)) => {
            let state: CalibratorState = serde_json::from_str(&json)?;
            let c = AnyCalibrator::resume(state, settings.method(), dim).map_err(|_| {
                Error::CorruptLog {
                    id,
                    step: n,
                    reason: "the snapshot is for another method or dimension",
                }
            })?;
            Ok((n, c))
        }
        None => Ok((0, settings.method().build(dim)?)),
    }
}

/// Re-applies session `id`'s logged steps from step `n` on (in order) to
/// `calibrator`, checking each against what was logged. Returns the number of
/// steps the session has then.
pub(crate) fn replay_log(
    id: i64,
    dim: usize,
    n: u64,
    calibrator: &mut AnyCalibrator,
    steps: impl IntoIterator<Item = Result<LoggedStep>>,
) -> Result<u64> {
    replay_log_with(id, dim, n, calibrator, steps, |_, _| Ok(()))
}

/// [`replay_log`], handing each checked step and what re-applying it reported
/// to `each` (a copy writes the reported values: exact, where an old file's
/// logged zero lost its sign).
pub(crate) fn replay_log_with(
    id: i64,
    dim: usize,
    mut n: u64,
    calibrator: &mut AnyCalibrator,
    steps: impl IntoIterator<Item = Result<LoggedStep>>,
    mut each: impl FnMut(&LoggedStep, &Replayed) -> Result<()>,
) -> Result<u64> {
    for logged in steps {
        let r = logged?;
        if r.n != n {
            return Err(Error::CorruptLog {
                id,
                step: n,
                reason: "a step is missing",
            });
        }
        if r.truth.is_some() && !r.asked {
            return Err(Error::CorruptLog {
                id,
                step: n,
                reason: "a step that was not asked has a label",
            });
        }
        let v = |b: &[u8]| unblob(b, dim, id, n);
        let (lo, mean, hi) = (v(&r.lower)?, v(&r.mean)?, v(&r.upper)?);
        let truth = r.truth.as_deref().map(v).transpose()?;
        let p = r.label_prob(id)?;
        let replayed = replay_step(
            calibrator,
            &lo,
            &mean,
            &hi,
            truth.as_deref().map(|t| (t, p)),
        )?;
        let reproduced = match replayed.step {
            Some(step) => {
                r.err == Some(step.err)
                    && r.alpha.is(step.alpha)
                    && r.lambda.is(step.lambda)
                    && r.uncertainty.is(step.uncertainty)
            }
            None => {
                r.err.is_none()
                    && r.alpha == Logged::Null
                    && r.lambda == Logged::Null
                    && r.uncertainty.is(replayed.uncertainty)
            }
        };
        if !reproduced {
            return Err(Error::CorruptLog {
                id,
                step: n,
                reason: "re-applying the step does not reproduce the logged values",
            });
        }
        each(&r, &replayed)?;
        n += 1;
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logged_reals_compare_bit_for_bit_and_legacy_zeros_match_either_sign() {
        assert!(Logged::Real(-0.0).is(-0.0) && !Logged::Real(-0.0).is(0.0));
        assert!(Logged::Null.is(f64::NAN) && !Logged::Null.is(0.0));
        assert!(Logged::Integer(0).is(-0.0) && Logged::Integer(0).is(0.0));
        assert!(Logged::Integer(3).is(3.0) && !Logged::Integer(3).is(3.5));
        assert!(!Logged::Other.is(f64::NAN));
        assert_eq!(real(f64::NAN), None);
        assert_eq!(
            unblob(&blob(&[1.5, -0.0]), 2, 1, 0).unwrap()[1].to_bits(),
            (-0.0f64).to_bits()
        );
        assert!(matches!(
            unblob(&[0; 7], 1, 1, 0),
            Err(Error::CorruptLog { .. })
        ));
    }
}
