//! What the bridge publishes besides the command: the calibrated status of
//! each tick (`Float64MultiArray`) and the session's health
//! (`DiagnosticArray`).
//!
//! The status is one flat vector, `A` the number of joints:
//!
//! | offset | length | value |
//! |---|---|---|
//! | 0 | A | calibrated lower bound per joint (rad per step; `-inf` when unbounded) |
//! | A | A | calibrated upper bound per joint (`+inf` when unbounded) |
//! | 2A | A | the controller's action (rad per step) |
//! | 3A | A | the command sent (rad/s) |
//! | 4A | 1 | U_t = ‖upper - lower‖₂ (paper eq. 11) |
//! | 4A+1 | 1 | beta |
//! | 4A+2 | 1 | alpha_t of the last calibrated step (NaN before one) |
//! | 4A+3 | 1 | lambda_t of the last calibrated step (NaN before one) |
//! | 4A+4 | 1 | flagged (U_t > beta): 1 or 0 |
//! | 4A+5 | 1 | the step index t |
//! | 4A+6 | 1 | the reason code ([`crate::Reason::code`]) |
//! | 4A+7 | 1 | ask: 1 if the query policy asks for this step's intended action (it is labelled), else 0 (it ends with no label) |
//! | 4A+8 | 1 | label_prob `p_t`: the probability with which the step was going to be asked |
//!
//! On a tick that did not decide (stopped before deciding, or idle) the
//! bounds, action, U_t, flagged, t, ask and label_prob are NaN. The layout's one dimension is
//! labelled with this table (`STATUS_LABEL`), so a reader can check it.

use crate::Reason;
use crate::bridge::{Bridge, Tick};
use crate::messages::{
    DiagnosticArray, DiagnosticStatus, Float64MultiArray, Header, KeyValue, Time,
};

/// The label of the status vector's one dimension: its layout.
pub const STATUS_LABEL: &str = "lower[A],upper[A],action[A],command[A],uncertainty,beta,alpha,lambda,flagged,t,reason,ask,label_prob";

/// The status message of `tick`.
pub fn status_message(bridge: &Bridge, tick: &Tick) -> Float64MultiArray {
    let a = bridge.config().joints.len();
    let session = bridge.live().session();
    let last = session.last_step().and_then(|r| r.step);
    let nan = vec![f64::NAN; a];
    let mut data = Vec::with_capacity(4 * a + 9);
    match &tick.decided {
        Some(d) => {
            data.extend_from_slice(&d.lower);
            data.extend_from_slice(&d.upper);
            data.extend_from_slice(&d.action);
        }
        None => {
            for _ in 0..3 {
                data.extend_from_slice(&nan);
            }
        }
    }
    data.extend_from_slice(&tick.command);
    let bit = |b: bool| f64::from(u8::from(b));
    let (u, flagged, t, ask, label_prob) =
        tick.decided
            .as_ref()
            .map_or((f64::NAN, f64::NAN, f64::NAN, f64::NAN, f64::NAN), |d| {
                (
                    d.uncertainty,
                    bit(d.flagged),
                    d.t as f64,
                    bit(d.ask),
                    d.label_prob,
                )
            });
    data.extend([
        u,
        session.settings().beta(),
        last.map_or(f64::NAN, |s| s.alpha),
        last.map_or(f64::NAN, |s| s.lambda),
        flagged,
        t,
        f64::from(tick.reason.code()),
        ask,
        label_prob,
    ]);
    Float64MultiArray::vector(STATUS_LABEL, data)
}

/// The diagnostics of the bridge after `tick` at `now` (one status, named
/// `cteleop: calibrated teleoperation`, hardware id the user).
pub fn diagnostics(bridge: &Bridge, tick: &Tick, now: f64, user: &str) -> DiagnosticArray {
    let level = match &tick.reason {
        Reason::Driving | Reason::Idle => DiagnosticStatus::OK,
        Reason::NoJoystick | Reason::NoJointStates => DiagnosticStatus::STALE,
        Reason::StaleJoystick
        | Reason::StaleJointStates
        | Reason::Flagged
        | Reason::AwaitingConfirm => DiagnosticStatus::WARN,
        Reason::Error(_) => DiagnosticStatus::ERROR,
    };
    let session = bridge.live().session();
    let c = bridge.counts();
    let (joy_age, state_age) = bridge.ages(now);
    let ms = |a: Option<f64>| a.map_or("never".to_owned(), |s| format!("{:.0}", s * 1e3));
    let kv = |k: &str, v: String| KeyValue {
        key: k.to_owned(),
        value: v,
    };
    DiagnosticArray {
        header: Header {
            stamp: Time::now(),
            frame_id: String::new(),
        },
        status: vec![DiagnosticStatus {
            level,
            name: "cteleop: calibrated teleoperation".into(),
            message: tick.reason.text(),
            hardware_id: user.to_owned(),
            values: vec![
                kv("method", session.settings().method().name().to_owned()),
                kv("beta", session.settings().beta().to_string()),
                kv("query policy", session.settings().query().to_string()),
                kv("steps calibrated", session.steps().to_string()),
                kv("steps asked", session.asked().to_string()),
                kv("steps labelled", c.labelled.to_string()),
                kv("steps without a label", c.skipped.to_string()),
                kv(
                    "session id",
                    bridge
                        .live()
                        .id()
                        .map_or("in memory".into(), |i| i.to_string()),
                ),
                kv("ticks", c.ticks.to_string()),
                kv("ticks driven", c.driven.to_string()),
                kv("flagged", c.flagged.to_string()),
                kv("stops to ask", c.queries.to_string()),
                kv("confirmed", c.confirmed.to_string()),
                kv("stale stops", c.stale.to_string()),
                kv("errors", c.errors.to_string()),
                kv("last error", bridge.last_error().unwrap_or("").to_owned()),
                kv("joystick age ms", ms(joy_age)),
                kv("joint states age ms", ms(state_age)),
            ]
            .into_iter()
            .chain(adaptation(session))
            .collect(),
        }],
    }
}

/// What an adapting session's controller has learnt (issue 32): the
/// version deciding, the answers kept, the rounds refused; nothing when it
/// does not adapt.
fn adaptation(session: &teleop_store::Session) -> Vec<KeyValue> {
    let Some(a) = session.adaptation() else {
        return Vec::new();
    };
    let kv = |k: &str, v: String| KeyValue {
        key: k.to_owned(),
        value: v,
    };
    vec![
        kv("controller version", a.version().to_string()),
        kv("answers kept", a.answers().to_string()),
        kv("adaptation rounds refused", a.refused().len().to_string()),
        kv("adaptation training", a.training().to_string()),
    ]
}
