//! `cteleop import`, and the recording options every `--data` takes.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use teleop_data::Transitions;
use teleop_import::{
    BagMapping, FORMATS, Format, LeRobotMapping, Mappings, NpzMapping, read_recording,
};

/// How to read a recording: its format and which feature, topic or array is
/// the state, the input, the intended action and the episode.
#[derive(Debug, Clone, Args)]
pub(crate) struct RecordingArgs {
    /// Format of the recording (default: from the path).
    #[arg(long = "from", help = from_help())]
    from: Option<String>,
    /// LeRobot: the state feature.
    #[arg(long, default_value_t = LeRobotMapping::default().state)]
    state_feature: String,
    /// LeRobot: the low-dimensional input feature.
    #[arg(long, default_value_t = LeRobotMapping::default().input)]
    input_feature: String,
    /// LeRobot: the intended action feature.
    #[arg(long, default_value_t = LeRobotMapping::default().action)]
    action_feature: String,
    /// LeRobot: the episode column.
    #[arg(long, default_value_t = LeRobotMapping::default().episode)]
    episode_feature: String,
    /// LeRobot: the intended action is the action feature as recorded (feature), or the
    /// next frame's state minus this one (next-state), for position-target actions.
    #[arg(long, default_value = LeRobotMapping::default().action_source.name())]
    action_from: String,
    /// ROS 2 bag: the sensor_msgs/msg/Joy topic (the input is its axes).
    #[arg(long, default_value_t = BagMapping::default().joy_topic)]
    bag_joy_topic: String,
    /// ROS 2 bag: the sensor_msgs/msg/JointState topic (the state is its positions).
    #[arg(long, default_value_t = BagMapping::default().joint_states_topic)]
    bag_joint_states_topic: String,
    /// ROS 2 bag: the Joy axes that make the input.
    #[arg(long, value_delimiter = ',', default_values_t = BagMapping::default().axes)]
    bag_axes: Vec<usize>,
    /// ROS 2 bag: the joints of the state, in order (default: the first JointState's).
    #[arg(long, value_delimiter = ',')]
    bag_joints: Vec<String>,
    /// ROS 2 bag: control ticks per second (the recording's control rate).
    #[arg(long, default_value_t = BagMapping::default().rate_hz, allow_negative_numbers = true)]
    bag_rate: f64,
    /// ROS 2 bag: a silence longer than this (seconds) in the joint states ends an episode.
    #[arg(long, default_value_t = BagMapping::default().gap_s, allow_negative_numbers = true)]
    bag_gap: f64,
    /// NPZ: the (T, S) state array.
    #[arg(long, default_value_t = NpzMapping::default().state)]
    state_array: String,
    /// NPZ: the (T, L) input array.
    #[arg(long, default_value_t = NpzMapping::default().input)]
    input_array: String,
    /// NPZ: the (T, A) intended action array.
    #[arg(long, default_value_t = NpzMapping::default().action)]
    action_array: String,
    /// NPZ: the (T,) integer episode array (the default may be absent: one episode).
    #[arg(long, default_value_t = NpzMapping::default().episode.unwrap_or_default())]
    episode_array: String,
}

/// `--from`'s help: every row of teleop-import's format table.
fn from_help() -> String {
    let rows: Vec<String> = FORMATS
        .iter()
        .map(|f| format!("  {}: {}", f.name, f.what))
        .collect();
    format!(
        "Format of the recording (default: from the path, in this order), one of:\n{}",
        rows.join("\n")
    )
}

impl RecordingArgs {
    fn mappings(&self) -> Result<Mappings> {
        Ok(Mappings {
            lerobot: LeRobotMapping {
                state: self.state_feature.clone(),
                input: self.input_feature.clone(),
                action: self.action_feature.clone(),
                episode: self.episode_feature.clone(),
                action_source: self.action_from.parse()?,
            },
            bag: BagMapping {
                joy_topic: self.bag_joy_topic.clone(),
                joint_states_topic: self.bag_joint_states_topic.clone(),
                axes: self.bag_axes.clone(),
                joints: (!self.bag_joints.is_empty()).then(|| self.bag_joints.clone()),
                rate_hz: self.bag_rate,
                gap_s: self.bag_gap,
            },
            npz: NpzMapping {
                state: self.state_array.clone(),
                input: self.input_array.clone(),
                action: self.action_array.clone(),
                episode: Some(self.episode_array.clone()),
            },
        })
    }

    /// The transitions of the recording at `path` (what it left out goes to stderr).
    pub(crate) fn read(&self, path: &Path) -> Result<(Format, Transitions)> {
        let format = self.from.as_deref().map(str::parse::<Format>).transpose()?;
        // The error names the file (and the feature, topic or array).
        let imported =
            read_recording(path, format, &self.mappings()?).context("reading a recording")?;
        for n in &imported.notices {
            eprintln!("note: {n}");
        }
        Ok((imported.format, imported.transitions))
    }
}

/// Convert a LeRobot dataset, a ROS 2 bag or a NumPy archive into a transitions CSV.
#[derive(Debug, Args)]
pub(crate) struct ImportArgs {
    /// The recording: a LeRobot dataset folder, a ROS 2 bag (folder, .mcap or .db3) or an .npz.
    src: PathBuf,
    /// The transitions CSV to write (atomically).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    recording: RecordingArgs,
}

pub(crate) fn run(args: ImportArgs) -> Result<()> {
    let (format, data) = args.recording.read(&args.src)?;
    data.write_csv(&args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let d = data.dims();
    println!(
        "wrote {} ({} {} rows in {} episodes: state {}, input {}, action {})",
        args.out.display(),
        data.len(),
        format.name(),
        data.trajectories().len(),
        d.state,
        d.input,
        d.action
    );
    Ok(())
}
