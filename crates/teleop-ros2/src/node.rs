//! The ROS 2 node (feature `ros2`): the [`Bridge`] on DDS topics, through
//! `ros2-client` over RustDDS (no ROS installation needed).
//!
//! Every topic is reliable, volatile, keep-last 10 (ROS 2's default
//! profile). Each control period the node takes every message that arrived,
//! ticks the bridge, and publishes the command and the status; diagnostics
//! go out once a second and whenever the reason changes. On SIGINT or
//! SIGTERM (or after `run_for`) it publishes zero velocity and exits.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use ros2_client::dds::{Context, ContextOptions, Node, Publisher, Subscription};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions, QosProfile};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::bridge::{Bridge, Reason};
use crate::config::FeedbackSource;
use crate::error::{Error, Result};
use crate::messages::{DiagnosticArray, Float64MultiArray, JointState, Joy, RosType};
use crate::status::{diagnostics, status_message};

/// ROS 2's default profile: reliable, volatile, keep-last 10. A reliable
/// publish waits at most 5 ms for room in the send window (then that message
/// is dropped and counted as an error), so a slow reader cannot stall the
/// control loop.
const QOS: QosProfile = QosProfile::publisher_default()
    .reliability_reliable(WhenFull::Wait(Duration::from_millis(5)))
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: 10 });

/// How the node runs.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeSettings {
    /// DDS domain (ROS_DOMAIN_ID), 0 to 232.
    pub domain: u16,
    /// The user's name, reported as the diagnostics' hardware id.
    pub user: String,
    /// Stop after this long (for tests and scripted runs); `None`: until a signal.
    pub run_for: Option<Duration>,
}

fn dds(e: impl std::error::Error + Send + Sync + 'static) -> Error {
    Error::Dds {
        source: Box::new(e),
    }
}

/// `/a/b/c` as ros2-client's namespace `/a/b` and base name `c`.
fn ros_name(topic: &str) -> Result<Name> {
    let (ns, base) = topic.rsplit_once('/').unwrap_or(("", topic));
    Name::new(if ns.is_empty() { "/" } else { ns }, base).map_err(|e| Error::InvalidParameter {
        name: "topic",
        value: topic.to_owned(),
        reason: e.to_string(),
    })
}

/// The DDS topic of the ROS topic `name` carrying `T`.
fn topic<T: RosType>(node: &mut Node, name: &str) -> Result<ros2_client::dds::rustdds::Topic> {
    node.create_topic(
        &ros_name(name)?,
        MessageTypeName::new(T::PACKAGE, T::NAME),
        &QOS,
    )
    .map_err(dds)
}

fn subscribe<T: RosType + DeserializeOwned + 'static>(
    node: &mut Node,
    name: &str,
) -> Result<Subscription<T>> {
    let t = topic::<T>(node, name)?;
    node.create_subscription(&t, Some(QOS)).map_err(dds)
}

fn advertise<T: RosType + Serialize>(node: &mut Node, name: &str) -> Result<Publisher<T>> {
    let t = topic::<T>(node, name)?;
    node.create_publisher(&t, Some(QOS)).map_err(dds)
}

/// Every message waiting on `sub`, in order.
fn drain<T: DeserializeOwned + 'static>(sub: &Subscription<T>, topic: &str, mut f: impl FnMut(T)) {
    loop {
        match sub.take() {
            Ok(Some((msg, _))) => f(msg),
            Ok(None) => return,
            Err(e) => {
                eprintln!("cteleop ros2: {topic}: a message could not be read: {e}");
                return;
            }
        }
    }
}

/// Runs `bridge` as a ROS 2 node until SIGINT, SIGTERM or `run_for`; the
/// last command it sends is zero velocity.
pub fn run(mut bridge: Bridge, settings: &NodeSettings) -> Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop)).map_err(dds)?;
    }
    if settings.domain > 232 {
        return Err(Error::InvalidParameter {
            name: "--domain",
            value: settings.domain.to_string(),
            reason: "a ROS 2 domain id is 0 to 232".into(),
        });
    }
    let context =
        Context::with_options(ContextOptions::new().domain_id(settings.domain)).map_err(dds)?;
    let mut node = context
        .new_node(
            NodeName::new("/", "cteleop_bridge").map_err(dds)?,
            NodeOptions::new()
                .enable_rosout(false)
                .start_parameter_services(false),
        )
        .map_err(dds)?;
    let topics = bridge.config().topics.clone();
    let joy: Subscription<Joy> = subscribe(&mut node, &topics.joy)?;
    let states: Subscription<JointState> = subscribe(&mut node, &topics.joint_states)?;
    let correction: Option<Subscription<Float64MultiArray>> = match bridge.config().feedback {
        FeedbackSource::Correction => Some(subscribe(&mut node, &topics.correction)?),
        FeedbackSource::Executed => None,
    };
    let command: Publisher<Float64MultiArray> = advertise(&mut node, &topics.command)?;
    let status: Publisher<Float64MultiArray> = advertise(&mut node, &topics.status)?;
    let diag: Publisher<DiagnosticArray> = advertise(&mut node, &topics.diagnostics)?;
    let joints = bridge.config().joints.join(",");
    println!(
        "cteleop ros2: domain {}, {} and {} in, velocities for [{joints}] on {} at {} Hz, status on {}, diagnostics on {}",
        settings.domain,
        topics.joy,
        topics.joint_states,
        topics.command,
        bridge.config().rate_hz,
        topics.status,
        topics.diagnostics
    );

    let start = Instant::now();
    let period = Duration::from_secs_f64(1.0 / bridge.config().rate_hz);
    let mut next = start + period;
    let mut last_reason: Option<Reason> = None;
    let mut last_diag = start;
    let publish_failed = |what: &str, e: &dyn std::fmt::Display| {
        eprintln!("cteleop ros2: publishing the {what} failed: {e}");
    };
    while !stop.load(Ordering::Relaxed) && settings.run_for.is_none_or(|d| start.elapsed() < d) {
        let now = start.elapsed().as_secs_f64();
        drain(&joy, &topics.joy, |m| {
            if let Err(e) = bridge.on_joy(now, &m) {
                eprintln!("cteleop ros2: refused: {e}");
            }
        });
        drain(&states, &topics.joint_states, |m| {
            if let Err(e) = bridge.on_joint_state(now, &m) {
                eprintln!("cteleop ros2: refused: {e}");
            }
        });
        if let Some(c) = &correction {
            drain(c, &topics.correction, |m| {
                if let Err(e) = bridge.on_correction(now, &m) {
                    eprintln!("cteleop ros2: refused: {e}");
                }
            });
        }
        let tick = bridge.tick(now);
        if let Err(e) = command.publish(Float64MultiArray::vector("velocity", tick.command.clone()))
        {
            publish_failed("command", &e);
        }
        if let Err(e) = status.publish(status_message(&bridge, &tick)) {
            publish_failed("status", &e);
        }
        let changed = last_reason.as_ref() != Some(&tick.reason);
        if changed {
            eprintln!("cteleop ros2: t = {now:.2} s: {}", tick.reason.text());
        }
        if changed || last_diag.elapsed() >= Duration::from_secs(1) {
            if let Err(e) = diag.publish(diagnostics(&bridge, &tick, now, &settings.user)) {
                publish_failed("diagnostics", &e);
            }
            last_diag = Instant::now();
        }
        last_reason = Some(tick.reason);
        let after = Instant::now();
        if next > after {
            std::thread::sleep(next - after);
            next += period;
        } else {
            // Overran the period: start the next one now rather than catch up.
            next = after + period;
        }
    }
    // Stopped: zero velocity, sent a few times over 50 ms so that a reliable
    // reader that missed one still gets it.
    for _ in 0..5 {
        if let Err(e) = command.publish(Float64MultiArray::vector("velocity", bridge.zero())) {
            publish_failed("zero command", &e);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let c = bridge.counts();
    println!(
        "cteleop ros2: stopped after {} ticks ({} driven, {} flagged, {} stops to ask, {} confirmed, {} stale stops, {} errors); {} steps calibrated, {} of them asked; this run labelled {} and ended {} with no label",
        c.ticks,
        c.driven,
        c.flagged,
        c.queries,
        c.confirmed,
        c.stale,
        c.errors,
        bridge.live().session().steps(),
        bridge.live().session().asked(),
        c.labelled,
        c.skipped
    );
    drop((joy, states, correction, command, status, diag));
    drop(node);
    drop(context);
    Ok(())
}
