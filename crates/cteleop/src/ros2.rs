//! `cteleop ros2`: drive a robot through ROS 2 (feature `ros2`).

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Args;
use conformal::MethodKind;
use teleop_experiments::replay_settings;
use teleop_model::Predictor;
use teleop_ros2::node::{NodeSettings, run as run_node};
use teleop_ros2::{Bridge, BridgeParams, FeedbackSource, Topics, urdf_joints, urdf_limits};
use teleop_store::{Durability, LocalSession, ModelHandle, StoredSession};

/// Drive a robot arm through ROS 2: Joy and JointState in, calibrated joint velocities out.
#[derive(Debug, Args)]
pub(crate) struct Ros2Args {
    /// Controller file (.safetensors, a chain MLP with its sidecar, or .onnx with the
    /// onnx feature). Its state is the joint positions, its input the stick's 2 axes.
    #[arg(long)]
    model: PathBuf,
    /// Calibration method (one of the method table's names).
    #[arg(long, default_value = "persistent-pid", value_parser = crate::replay::parse_method,
        help = crate::replay::method_help(""))]
    method: MethodKind,
    /// Uncertainty threshold: steps with U > beta are flagged.
    #[arg(long, default_value_t = teleop_session::DEFAULT_BETA)]
    beta: f64,
    /// Target miscoverage alpha, in [0.001, 0.5].
    #[arg(long, default_value_t = conformal::DEFAULT_ALPHA)]
    alpha: f64,
    /// ACI step size gamma, in (0, 1].
    #[arg(long)]
    gamma: Option<f64>,
    /// When to ask for the intended action: always (every step, the paper),
    /// random:P, flagged (only U > beta; outside the coverage guarantee),
    /// uncertainty:PMIN,PMAX or budget:LABELS,STEPS. An asked step is
    /// calibrated on its --feedback; any other ends with no label.
    #[arg(long, default_value = "always", value_name = "POLICY")]
    query: teleop_session::QueryPolicy,
    /// Seed of the query policy's draws: the same seed asks the same steps
    /// (a stored session keeps its policy and seed).
    #[arg(long, default_value_t = 0, value_name = "N")]
    label_seed: u64,
    /// The store keeping the user's calibration, the one `cteleop serve` uses (an
    /// SQLite file, one writer at a time, or postgres://...). Without it (nor
    /// $CTELEOP_DB) the calibration lives in memory only.
    #[command(flatten)]
    store: crate::store_arg::StoreArg,
    /// The user whose calibration this is (with --db).
    #[arg(long, default_value = "")]
    user: String,
    /// Control steps per second. A command is the action (rad per step) times this.
    #[arg(long, default_value_t = 10.0)]
    rate: f64,
    /// Joint names in the controller's action order (default: the URDF's movable
    /// joints with --urdf, else the authors' Gen3 names gen3_joint_1..7).
    #[arg(long, value_delimiter = ',')]
    joints: Vec<String>,
    /// Robot description giving the joints' velocity limits (and their names).
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// Velocity limit, rad/s: one for every joint, or one per joint (overrides --urdf).
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    velocity_limit: Vec<f64>,
    /// The two Joy axes that make the input.
    #[arg(long, value_delimiter = ',', num_args = 2, default_values_t = [0usize, 1])]
    axes: Vec<usize>,
    /// Multiplier of each axis (negative flips it): full stick gives this input.
    #[arg(long, value_delimiter = ',', num_args = 2, default_values_t = [0.03, 0.03], allow_negative_numbers = true)]
    axis_scale: Vec<f64>,
    /// Radial deadzone of the stick, 0 to 1: inside it the arm holds still.
    #[arg(long, default_value_t = 0.1)]
    deadzone: f64,
    /// Stop on a flagged step (U > beta) until the person presses --confirm-button.
    #[arg(long)]
    stop_on_flag: bool,
    /// The Joy button that confirms and continues after a stop on a flag.
    #[arg(long, default_value_t = 0)]
    confirm_button: usize,
    /// Stop the arm when no Joy arrived for this long.
    #[arg(long, default_value_t = 100)]
    joy_timeout_ms: u64,
    /// Stop the arm when no JointState arrived for this long.
    #[arg(long, default_value_t = 100)]
    state_timeout_ms: u64,
    /// Where the intended action comes from: executed (the motion measured from
    /// JointState) or correction (a Float64MultiArray on --correction-topic).
    #[arg(long, default_value = "executed")]
    feedback: String,
    /// sensor_msgs/msg/Joy topic.
    #[arg(long, default_value = "/joy")]
    joy_topic: String,
    /// sensor_msgs/msg/JointState topic.
    #[arg(long, default_value = "/joint_states")]
    joint_states_topic: String,
    /// Joint velocity commands (ros2_control's forward velocity controller).
    #[arg(long, default_value = "/velocity_controller/commands")]
    command_topic: String,
    /// Status: interval, U, beta, alpha, lambda, flag, ask, p_t (Float64MultiArray).
    #[arg(long, default_value = "/cteleop/status")]
    status_topic: String,
    /// diagnostic_msgs/msg/DiagnosticArray topic.
    #[arg(long, default_value = "/diagnostics")]
    diagnostics_topic: String,
    /// Corrections topic (with --feedback correction).
    #[arg(long, default_value = "/cteleop/correction")]
    correction_topic: String,
    /// DDS domain: the ROS_DOMAIN_ID of the robot's ROS 2 system, 0 to 232.
    #[arg(long, default_value_t = 0)]
    domain: u16,
    /// Stop after this many seconds (default: run until SIGINT or SIGTERM).
    #[arg(long, allow_negative_numbers = true)]
    run_for: Option<f64>,
    #[command(flatten)]
    adapt: crate::adapt_args::AdaptArgs,
}

/// The adaptation the arguments ask for, and the controller with its replay
/// population: checked before the robot is touched.
fn adaptation(
    args: &Ros2Args,
    model: ModelHandle,
) -> Result<(Option<teleop_session::AdaptSettings>, ModelHandle)> {
    let Some(adapt) = args.adapt.read(false)? else {
        return Ok((None, model));
    };
    let model = match adapt.population(model.predictor().dims())? {
        Some(rows) => model
            .with_replay_population(rows)
            .context("--adapt-replay")?,
        None => model,
    };
    Ok((Some(adapt.settings), model))
}

pub(crate) fn run(args: Ros2Args) -> Result<()> {
    let settings = replay_settings(args.method, false, args.alpha, args.gamma, None, args.beta)?
        .with_query(args.query, args.label_seed)
        .context("--query")?;
    let model = ModelHandle::load(&args.model)
        .with_context(|| format!("opening the controller {}", args.model.display()))?;
    let dims = model.predictor().dims();
    let (adapt, model) = adaptation(&args, model)?;
    let settings = settings
        .with_adapt(adapt)?
        .for_kind(model.predictor().kind())?;
    let defaults = BridgeParams::default();
    let urdf = match &args.urdf {
        Some(path) => Some((path, urdf_joints(path)?)),
        None => None,
    };
    let joints = match (&urdf, args.joints.is_empty()) {
        (_, false) => args.joints.clone(),
        (Some((path, j)), true) if j.len() != dims.action => bail!(
            "{}: {} movable joints ({}), the controller {}: name its joints with --joints",
            path.display(),
            j.len(),
            j.iter()
                .map(|(n, _)| n.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            dims.action
        ),
        (Some((_, j)), true) => j.iter().map(|(n, _)| n.clone()).collect(),
        (None, true) => defaults.joints.clone(),
    };
    let velocity_limits = match (args.velocity_limit.as_slice(), &urdf) {
        ([one], _) => vec![*one; joints.len()],
        ([], Some((path, j))) => urdf_limits(path, j, &joints)?,
        ([], None) if args.joints.is_empty() => defaults.velocity_limits.clone(),
        ([], None) => {
            bail!("--joints names your own joints: give their --urdf or --velocity-limit")
        }
        (many, _) => many.to_vec(),
    };
    let (&[a0, a1], &[s0, s1]) = (args.axes.as_slice(), args.axis_scale.as_slice()) else {
        bail!("--axes and --axis-scale take two values each");
    };
    let params = BridgeParams {
        rate_hz: args.rate,
        joints,
        velocity_limits,
        axes: [a0, a1],
        axis_scale: [s0, s1],
        deadzone: args.deadzone,
        confirm_button: args.confirm_button,
        joy_timeout: Duration::from_millis(args.joy_timeout_ms),
        state_timeout: Duration::from_millis(args.state_timeout_ms),
        stop_on_flag: args.stop_on_flag,
        feedback: args.feedback.parse::<FeedbackSource>()?,
        topics: Topics {
            joy: args.joy_topic,
            joint_states: args.joint_states_topic,
            command: args.command_topic,
            status: args.status_topic,
            diagnostics: args.diagnostics_topic,
            correction: args.correction_topic,
        },
    };
    let config = params.check(dims.action, dims.input)?;
    let run_for = match args.run_for {
        Some(s) if s.is_finite() && s > 0.0 => Some(Duration::from_secs_f64(s)),
        Some(s) => bail!("--run-for {s}: a positive number of seconds"),
        None => None,
    };
    let live = match args.store.resolve(None)? {
        Some(_) if args.user.is_empty() => bail!("--db: name the --user whose calibration it is"),
        Some(db) => LocalSession::Stored(
            StoredSession::open(&db, Durability::Normal, &args.user, model, settings)
                .with_context(|| format!("opening {}'s session in {db}", args.user))?,
        ),
        None => LocalSession::Memory(model.new_session(settings)?),
    };
    let bridge = Bridge::new(config, live)?;
    run_node(
        bridge,
        &NodeSettings {
            domain: args.domain,
            user: args.user,
            run_for,
        },
    )?;
    Ok(())
}
