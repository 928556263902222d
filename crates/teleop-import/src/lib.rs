//! # teleop-import
//!
//! Reads robot recordings in the formats robot learning uses today into the
//! transitions table (`teleop_data::Transitions`) that training, replay and
//! the server take: LeRobot datasets (v2.1 and v3.0; feature `lerobot`, the
//! parquet reader), ROS 2 bags (MCAP or SQLite storage, `sensor_msgs/msg/Joy`
//! and `sensor_msgs/msg/JointState`) and NumPy archives. A mapping per format
//! says which feature, topic or array is the state, the input, the intended
//! action and the episode; the defaults fit each format's conventions.
//!
//! ```no_run
//! use std::path::Path;
//! use teleop_import::{Format, Mappings, read_recording};
//!
//! let bag = read_recording(Path::new("my_bag"), None, &Mappings::default())?;
//! assert_eq!(bag.format, Format::Rosbag2);
//! println!("{} control steps", bag.transitions.len());
//! # Ok::<(), teleop_import::Error>(())
//! ```

mod error;
#[cfg(feature = "lerobot")]
mod lerobot;
mod mapping;
mod npz;
mod rosbag;

use std::path::Path;

pub use error::{Error, Result};
#[cfg(feature = "lerobot")]
pub use lerobot::read_lerobot;
pub use mapping::{ActionSource, BagMapping, LeRobotMapping, NpzMapping};
pub use npz::read_npz;
pub use rosbag::read_bag;
use teleop_data::Transitions;

/// A recording format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Our transitions CSV.
    Csv,
    /// A LeRobot dataset folder (`meta/info.json`, parquet under `data/`).
    LeRobot,
    /// A ROS 2 bag: a folder of `.mcap` or `.db3` files, or one of them.
    Rosbag2,
    /// A NumPy `.npz` archive.
    Npz,
}

impl Format {
    /// The name `--from` takes.
    pub fn name(self) -> &'static str {
        match self {
            Format::Csv => "csv",
            Format::LeRobot => "lerobot",
            Format::Rosbag2 => "rosbag2",
            Format::Npz => "npz",
        }
    }

    /// The format of `path`, by its shape: a folder with `meta/info.json` is a
    /// LeRobot dataset, a folder holding `.mcap` or `.db3` files (or such a
    /// file) a ROS 2 bag, `.npz` a NumPy archive, anything else a CSV.
    pub fn detect(path: &Path) -> Format {
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        if path.is_dir() {
            if path.join("meta").join("info.json").is_file() {
                return Format::LeRobot;
            }
            return Format::Rosbag2;
        }
        match ext {
            "mcap" | "db3" => Format::Rosbag2,
            "npz" => Format::Npz,
            _ => Format::Csv,
        }
    }
}

impl std::str::FromStr for Format {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "csv" => Ok(Format::Csv),
            "lerobot" => Ok(Format::LeRobot),
            "rosbag2" => Ok(Format::Rosbag2),
            "npz" => Ok(Format::Npz),
            _ => Err(Error::InvalidOption {
                name: "--from",
                value: s.to_owned(),
                reason: "lerobot, rosbag2, npz or csv".into(),
            }),
        }
    }
}

/// The mappings of every format (only the one of the file's format is used).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mappings {
    /// LeRobot features.
    pub lerobot: LeRobotMapping,
    /// Bag topics.
    pub bag: BagMapping,
    /// NPZ arrays.
    pub npz: NpzMapping,
}

/// What a recording gave.
#[derive(Debug, Clone)]
pub struct Imported {
    /// Its format.
    pub format: Format,
    /// The control steps.
    pub transitions: Transitions,
    /// What was left out and why (video features, say).
    pub notices: Vec<String>,
}

/// Reads `path` as `format` (detected from the path when `None`).
pub fn read_recording(
    path: &Path,
    format: Option<Format>,
    mappings: &Mappings,
) -> Result<Imported> {
    let format = format.unwrap_or_else(|| Format::detect(path));
    // Only the LeRobot reader has notices so far.
    #[cfg_attr(not(feature = "lerobot"), allow(unused_mut))]
    let mut notices = Vec::new();
    let transitions = match format {
        Format::Csv => Transitions::read_csv(path)?,
        Format::Npz => read_npz(path, &mappings.npz)?,
        Format::Rosbag2 => read_bag(path, &mappings.bag)?,
        #[cfg(feature = "lerobot")]
        Format::LeRobot => read_lerobot(path, &mappings.lerobot, &mut notices)?,
        #[cfg(not(feature = "lerobot"))]
        Format::LeRobot => {
            return Err(Error::UnknownFormat {
                path: path.to_path_buf(),
                reason: "a LeRobot dataset: this build reads none, build with `--features lerobot`"
                    .into(),
            });
        }
    };
    Ok(Imported {
        format,
        transitions,
        notices,
    })
}
