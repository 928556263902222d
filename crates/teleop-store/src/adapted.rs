//! An adapting session's versions of its controller, kept beside its steps
//! (issue 32, item 2): what each engine writes with a step ([`EncodedVersion`],
//! [`RefusedRound`]s) and how a resume gives them back to the session
//! ([`restore`]).
//!
//! A version is written in the transaction of the step it first decided
//! (`took_over_at`), a refused round in that of the step it was refused at:
//! both are in the log exactly when that step is. On resume the session's
//! answered steps are rebuilt from the logged steps with a label (their
//! state, input and intended action, cast to `f32` as the session cast
//! them), and the last version from its weights, a safetensors file's bytes
//! ([`teleop_model::io::to_safetensors_bytes`]; the earlier versions' stay
//! in the store only, as a live session gives them up), so the resumed session
//! decides with the same weights and trains its next round on the same
//! rows with the same seed as the session that was never stopped.

use std::sync::Arc;

use teleop_model::{QuantileController, io::to_safetensors_bytes};
use teleop_session::{AdaptedVersion, RefusedRound, StoredAdaptation};

use crate::error::{Error, Result};
use crate::log::unblob;
use crate::model::Session;

/// An adapted version as both engines bind it: its weights as bytes.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct EncodedVersion {
    pub version: i64,
    pub answers: i64,
    pub started_at: i64,
    pub took_over_at: i64,
    pub loss_before: f64,
    pub loss_after: f64,
    pub user_rows: i64,
    pub replay_rows: i64,
    pub weights: Vec<u8>,
}

impl EncodedVersion {
    /// The version as both engines bind it: a version is written with the
    /// step it took over at, while the session still holds its weights.
    pub(crate) fn of(v: &AdaptedVersion) -> Result<Self> {
        let Some(model) = &v.model else {
            return Err(teleop_session::Error::AdaptedVersion {
                version: v.version,
                reason: "its weights were given up before the step it took over at was written"
                    .into(),
            }
            .into());
        };
        Ok(Self {
            version: i64::from(v.version),
            answers: v.answers as i64,
            started_at: v.started_at as i64,
            took_over_at: v.took_over_at as i64,
            loss_before: v.loss_before,
            loss_after: v.loss_after,
            user_rows: v.user_rows as i64,
            replay_rows: v.replay_rows as i64,
            weights: to_safetensors_bytes(model.mlp(), model.metadata()),
        })
    }

    /// The version again (session `id`, for errors), its weights loaded when
    /// `weights` (the last version's: it decides; an earlier one's are only
    /// kept in the store, as the session gives them up).
    pub(crate) fn decode(self, id: i64, weights: bool) -> Result<AdaptedVersion> {
        let bad = |reason| Error::CorruptLog {
            id,
            step: self.took_over_at.max(0) as u64,
            reason,
        };
        let model = if weights {
            let model = QuantileController::from_bytes(
                &self.weights,
                format!("adapted-version-{}.safetensors", self.version),
            )
            .map_err(|_| bad("an adapted version's weights do not load"))?;
            Some(Arc::new(model))
        } else {
            None
        };
        let count =
            |v: i64| u64::try_from(v).map_err(|_| bad("an adapted version's count is negative"));
        Ok(AdaptedVersion {
            version: u32::try_from(self.version)
                .map_err(|_| bad("an adapted version's number is out of range"))?,
            answers: count(self.answers)?,
            started_at: count(self.started_at)?,
            took_over_at: count(self.took_over_at)?,
            loss_before: self.loss_before,
            loss_after: self.loss_after,
            user_rows: count(self.user_rows)? as usize,
            replay_rows: count(self.replay_rows)? as usize,
            model,
        })
    }
}

/// What an engine writes of a session's adaptation with step `n`.
#[derive(Debug, Clone, Default)]
pub(crate) struct AdaptWrite {
    pub versions: Vec<EncodedVersion>,
    pub refused: Vec<RefusedRound>,
}

impl AdaptWrite {
    /// The versions that took over at step `n` and the rounds refused at it.
    pub(crate) fn of(session: &Session, n: u64) -> Result<Self> {
        let Some(a) = session.adaptation() else {
            return Ok(Self::default());
        };
        let (versions, refused) = a.at_step(n);
        Ok(Self {
            versions: versions
                .iter()
                .map(EncodedVersion::of)
                .collect::<Result<_>>()?,
            refused: refused.to_vec(),
        })
    }
}

/// A refused round's row read back (session `id`, for errors).
pub(crate) fn refused_of(
    id: i64,
    round: i64,
    answers: i64,
    at: i64,
    reason: String,
) -> Result<RefusedRound> {
    let bad = || Error::CorruptLog {
        id,
        step: at.max(0) as u64,
        reason: "a refused round's numbers are out of range",
    };
    Ok(RefusedRound {
        round: u32::try_from(round).map_err(|_| bad())?,
        answers: u64::try_from(answers).map_err(|_| bad())?,
        at: u64::try_from(at).map_err(|_| bad())?,
        reason,
    })
}

/// An answered step as an engine reads it back: `(n, state, input, truth)`,
/// the vectors as blobs.
pub(crate) type AnsweredStep = (u64, Vec<u8>, Vec<u8>, Vec<u8>);

/// What an engine read of a session's adaptation ([`crate::Store::resume`]).
#[derive(Debug, Clone, Default)]
pub(crate) struct AdaptRead {
    /// Steps with a label, in all.
    pub answers: u64,
    /// The last `window` of them, newest first: `(n, state, input, truth)`.
    pub recent: Vec<AnsweredStep>,
    pub versions: Vec<EncodedVersion>,
    pub refused: Vec<RefusedRound>,
}

impl AdaptRead {
    /// Gives session `id`'s adaptation back what was read: the answers as
    /// the session kept them (`f32`), the versions with their weights, the
    /// refused rounds, after the session's steps. Nothing to do for a
    /// session that does not adapt.
    pub(crate) fn restore(self, id: i64, session: &mut Session) -> Result<()> {
        let dims = session.dims();
        let steps = session.steps();
        let Some(a) = session.adaptation_mut() else {
            return Ok(());
        };
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for (n, s, u, t) in self.recent.iter().rev() {
            let (s, u, t) = (
                unblob(s, dims.state, id, *n)?,
                unblob(u, dims.input, id, *n)?,
                unblob(t, dims.action, id, *n)?,
            );
            x.extend(s.iter().chain(&u).map(|&v| v as f32));
            y.extend(t.iter().map(|&v| v as f32));
        }
        let last = self.versions.len().saturating_sub(1);
        let versions = self
            .versions
            .into_iter()
            .enumerate()
            .map(|(k, v)| v.decode(id, k == last))
            .collect::<Result<_>>()?;
        a.restore(
            StoredAdaptation {
                answers: self.answers,
                x,
                y,
                versions,
                refused: self.refused,
            },
            steps,
        )?;
        Ok(())
    }
}
