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

/// What the tools know of one format: a row of [`FORMATS`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FormatInfo {
    /// The format.
    pub format: Format,
    /// The name `--from` takes.
    pub name: &'static str,
    /// What it is, for help texts.
    pub what: &'static str,
    /// The extensions of a single file of this format (a folder format's
    /// files, for one that also reads a lone file).
    pub extensions: &'static [&'static str],
    /// Whether a folder can be a recording of this format, and the file in
    /// it that says so (`None`: any folder that no other row claims).
    pub folder: Option<Option<&'static str>>,
}

/// Every format, in the order a path is tried: the one table the command
/// line (`--from`), the server's recording list and the Python package read.
/// A new format is a row here, its reader's file and its arm in
/// [`read_recording`].
pub const FORMATS: [FormatInfo; 4] = [
    FormatInfo {
        format: Format::LeRobot,
        name: "lerobot",
        what: "a LeRobot dataset folder (meta/info.json, parquet under data/)",
        extensions: &[],
        folder: Some(Some("meta/info.json")),
    },
    FormatInfo {
        format: Format::Rosbag2,
        name: "rosbag2",
        what: "a ROS 2 bag: a folder of .mcap or .db3 files, or one of them",
        extensions: &["mcap", "db3"],
        folder: Some(None),
    },
    FormatInfo {
        format: Format::Npz,
        name: "npz",
        what: "a NumPy .npz archive",
        extensions: &["npz"],
        folder: None,
    },
    FormatInfo {
        format: Format::Csv,
        name: "csv",
        what: "our transitions CSV (any other file)",
        extensions: &["csv"],
        folder: None,
    },
];

/// The extensions of every format that a single file can be, in table order
/// (what the server lists as recordings).
pub fn file_extensions() -> impl Iterator<Item = &'static str> {
    FORMATS.iter().flat_map(|f| f.extensions.iter().copied())
}

/// The formats' names, for help texts and errors: "lerobot, rosbag2, npz or csv".
pub fn format_names() -> String {
    let names: Vec<&str> = FORMATS.iter().map(|f| f.name).collect();
    match names.split_last() {
        Some((last, rest)) if !rest.is_empty() => format!("{} or {last}", rest.join(", ")),
        _ => names.join(""),
    }
}

impl Format {
    /// Its row of [`FORMATS`].
    pub fn info(self) -> &'static FormatInfo {
        FORMATS
            .iter()
            .find(|f| f.format == self)
            .unwrap_or(&FORMATS[FORMATS.len() - 1])
    }

    /// The name `--from` takes.
    pub fn name(self) -> &'static str {
        self.info().name
    }

    /// The format of `path`, by its shape ([`FORMATS`] in order): a folder is
    /// the first folder format whose marker file it holds (a LeRobot
    /// dataset's `meta/info.json`), else the folder format without one (a
    /// ROS 2 bag); a file is the format of its extension, else a CSV.
    pub fn detect(path: &Path) -> Format {
        if path.is_dir() {
            let marked = FORMATS
                .iter()
                .find(|f| matches!(f.folder, Some(Some(marker)) if path.join(marker).is_file()));
            let any = FORMATS.iter().find(|f| f.folder == Some(None));
            return marked.or(any).map_or(Format::Csv, |f| f.format);
        }
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        FORMATS
            .iter()
            .find(|f| f.extensions.iter().any(|e| e.eq_ignore_ascii_case(ext)))
            .map_or(Format::Csv, |f| f.format)
    }
}

impl std::str::FromStr for Format {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        FORMATS
            .iter()
            .find(|f| f.name == s)
            .map(|f| f.format)
            .ok_or_else(|| Error::InvalidOption {
                name: "--from",
                value: s.to_owned(),
                reason: format_names(),
            })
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn every_format_has_one_row_whose_name_parses_back() {
        for f in [Format::Csv, Format::LeRobot, Format::Rosbag2, Format::Npz] {
            assert_eq!(FORMATS.iter().filter(|r| r.format == f).count(), 1, "{f:?}");
            assert_eq!(f.name().parse::<Format>().unwrap(), f);
        }
        let err = "parquet".parse::<Format>().unwrap_err().to_string();
        assert!(err.contains("lerobot, rosbag2, npz or csv"), "{err}");
        assert_eq!(
            file_extensions().collect::<Vec<_>>(),
            ["mcap", "db3", "npz", "csv"]
        );
    }

    #[test]
    fn a_path_is_detected_by_the_table() {
        let dir = tempfile::tempdir().unwrap();
        let lerobot = dir.path().join("ds");
        std::fs::create_dir_all(lerobot.join("meta")).unwrap();
        std::fs::write(lerobot.join("meta/info.json"), "{}").unwrap();
        let bag = dir.path().join("bag");
        std::fs::create_dir(&bag).unwrap();
        for (path, format) in [
            (lerobot, Format::LeRobot),
            (bag, Format::Rosbag2),
            (dir.path().join("run.MCAP"), Format::Rosbag2),
            (dir.path().join("run.db3"), Format::Rosbag2),
            (dir.path().join("run.npz"), Format::Npz),
            (dir.path().join("run.csv"), Format::Csv),
            (dir.path().join("run.txt"), Format::Csv),
        ] {
            assert_eq!(Format::detect(&path), format, "{}", path.display());
        }
    }
}
