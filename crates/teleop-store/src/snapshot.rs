//! Calibrator snapshots: made (serialised and checked) apart from their
//! commit, and spaced by their size.
//!
//! A method that keeps every score (acqr, the default, and dtaci with no
//! window; the published loops) has a state that grows with the session: at
//! 300 000 steps its JSON is 5.5 MB and serialising and parsing it back
//! takes about 80 ms. Made inside the commit, under the lock every session's
//! commits share, that stalled every other session (issue 27). So a
//! [`Snapshot`] is made first, under its own session's lock only, and the
//! commit writes its finished bytes. And the next snapshot waits at least
//! [`SNAPSHOT_BYTES_PER_STEP`] bytes' worth of steps ([`interval`]), so that
//! a snapshot's cost, spread over the steps before the next one, stays
//! bounded however long the session grows, while a resume re-applies at most
//! that many logged steps.

use conformal::CalibratorState;

use crate::model::Session;

/// After a snapshot of `L` bytes, the next waits at least `L /` this many
/// steps (and at least the store's `snapshot_every`): serialising and
/// checking a snapshot costs about 15 ns a byte, so spread this way a
/// snapshot costs each step about 1 µs, whatever the state's size.
pub const SNAPSHOT_BYTES_PER_STEP: u64 = 64;

/// Steps from a snapshot of `bytes` bytes to the next.
pub(crate) fn interval(every: u64, bytes: u64) -> u64 {
    every.max(bytes / SNAPSHOT_BYTES_PER_STEP).max(1)
}

/// A session's calibrator state, serialised and checked ahead of the commit
/// that stores it ([`crate::Store::commit_step_with`]).
#[derive(Debug, Clone)]
pub struct Snapshot {
    steps: u64,
    /// `None` when the state does not parse back to itself: the step log
    /// alone stays authoritative.
    json: Option<String>,
}

impl Snapshot {
    /// The calibrator state of `session` after its steps so far. Only a state
    /// whose JSON parses back and serialises to the same text is kept: that
    /// is bit for bit (`float_roundtrip` prints every finite value uniquely,
    /// `-0.0` included), which `CalibratorState`'s `==` is not (`-0.0 ==
    /// 0.0`); a non-finite value (written `null`) does not parse back.
    pub fn of(session: &Session) -> Self {
        let state = session.calibrator().state();
        let json = serde_json::to_string(&state).ok().filter(|json| {
            serde_json::from_str::<CalibratorState>(json)
                .ok()
                .and_then(|back| serde_json::to_string(&back).ok())
                .is_some_and(|again| again == *json)
        });
        Self {
            steps: session.steps(),
            json,
        }
    }

    /// The steps the state is after.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The JSON, when the state round-trips.
    pub fn json(&self) -> Option<&str> {
        self.json.as_deref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_interval_grows_with_the_snapshot_and_never_falls_below_the_setting() {
        assert_eq!(interval(1000, 0), 1000);
        assert_eq!(interval(1000, 64_000), 1000);
        // The 300 000-step acqr state: one snapshot per ~86 000 steps.
        assert_eq!(interval(1000, 5_500_000), 85_937);
        assert_eq!(interval(0, 0), 1);
    }
}
