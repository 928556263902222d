//! LeRobot datasets, codebase v2.1 and v3.0: `meta/info.json` (the features,
//! their dtypes and shapes, fps) and the parquet files under `data/` (v2.1:
//! one file per episode; v3.0: several episodes per file). Only the mapped
//! features are read; video and image features are left out with a notice.

use std::path::{Path, PathBuf};

use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Float64Type, Int32Type, Int64Type};
use arrow_array::{Array, ArrayRef};
use parquet::arrow::ProjectionMask;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde::Deserialize;
use teleop_data::{Transitions, TransitionsBuilder};
use teleop_sim::wrap_angle;

use crate::error::{Error, Result};
use crate::mapping::{ActionSource, LeRobotMapping};

/// `meta/info.json` files larger than this are refused.
const MAX_INFO_BYTES: u64 = 16 << 20;

#[derive(Debug, Deserialize)]
struct Info {
    codebase_version: String,
    features: std::collections::BTreeMap<String, Feature>,
}

#[derive(Debug, Deserialize)]
struct Feature {
    dtype: String,
    #[serde(default)]
    shape: Vec<usize>,
}

fn bad(path: &Path, name: &str, reason: String) -> Error {
    Error::Bad {
        path: path.to_path_buf(),
        kind: "feature",
        name: name.to_owned(),
        reason,
    }
}

/// Every parquet file under `dir`, in path order.
fn parquet_files(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            parquet_files(&p, out)?;
        } else if p.extension().is_some_and(|e| e == "parquet") {
            out.push(p);
        }
    }
    Ok(())
}

/// A column of float vectors `width` wide (fixed-size or variable lists of
/// float32 or float64), row-major as f64.
fn floats(file: &Path, name: &str, col: &ArrayRef, width: usize, out: &mut Vec<f64>) -> Result<()> {
    // The child values, where this column's rows start in them, and each row's length.
    let (values, offset, lengths): (&ArrayRef, usize, Vec<usize>) =
        if let Some(l) = col.as_fixed_size_list_opt() {
            let n = l.value_length() as usize;
            (l.values(), l.offset() * n, vec![n; l.len()])
        } else if let Some(l) = col.as_list_opt::<i32>() {
            let o = l.offsets();
            (
                l.values(),
                o[0] as usize,
                o.windows(2).map(|w| (w[1] - w[0]) as usize).collect(),
            )
        } else if let Some(l) = col.as_list_opt::<i64>() {
            let o = l.offsets();
            (
                l.values(),
                o[0] as usize,
                o.windows(2).map(|w| (w[1] - w[0]) as usize).collect(),
            )
        } else {
            return Err(bad(
                file,
                name,
                format!("column type {}: a list of floats", col.data_type()),
            ));
        };
    if let Some(r) = lengths.iter().position(|n| *n != width) {
        return Err(bad(
            file,
            name,
            format!("row {r} has {} values; info.json says {width}", lengths[r]),
        ));
    }
    let values = values.slice(offset, lengths.len() * width);
    if col.null_count() > 0 || values.null_count() > 0 {
        return Err(bad(file, name, "null values".into()));
    }
    let start = out.len();
    if let Some(v) = values.as_primitive_opt::<Float32Type>() {
        out.extend(v.values().iter().map(|x| f64::from(*x)));
    } else if let Some(v) = values.as_primitive_opt::<Float64Type>() {
        out.extend_from_slice(v.values());
    } else {
        return Err(bad(
            file,
            name,
            format!("element type {}: float32 or float64", values.data_type()),
        ));
    }
    if let Some(i) = out[start..].iter().position(|x| !x.is_finite()) {
        return Err(bad(
            file,
            name,
            format!(
                "row {}, value {}: {} is not finite",
                i / width,
                i % width,
                out[start + i]
            ),
        ));
    }
    Ok(())
}

/// An integer column (int64 or int32).
fn integers(file: &Path, name: &str, col: &ArrayRef, out: &mut Vec<i64>) -> Result<()> {
    if col.null_count() > 0 {
        return Err(bad(file, name, "null values".into()));
    }
    if let Some(v) = col.as_primitive_opt::<Int64Type>() {
        out.extend_from_slice(v.values());
    } else if let Some(v) = col.as_primitive_opt::<Int32Type>() {
        out.extend(v.values().iter().map(|x| i64::from(*x)));
    } else {
        return Err(bad(
            file,
            name,
            format!("column type {}: int64 or int32", col.data_type()),
        ));
    }
    Ok(())
}

/// One batch's columns, row-major.
#[derive(Default)]
struct Batch {
    state: Vec<f64>,
    input: Vec<f64>,
    action: Vec<f64>,
    episode: Vec<i64>,
    frame: Vec<i64>,
}

impl Batch {
    fn clear(&mut self) {
        self.state.clear();
        self.input.clear();
        self.action.clear();
        self.episode.clear();
        self.frame.clear();
    }
}

/// A row waiting for the next one of its episode.
struct Row {
    id: String,
    episode: i64,
    t: u64,
    state: Vec<f64>,
    input: Vec<f64>,
}

/// Reads a LeRobot dataset folder into transitions (ids: `episode`, the
/// episode index; `t`: the frame index).
pub fn read_lerobot(
    root: &Path,
    mapping: &LeRobotMapping,
    notices: &mut Vec<String>,
) -> Result<Transitions> {
    let info_path = root.join("meta").join("info.json");
    let meta = std::fs::metadata(&info_path).map_err(|e| Error::io(&info_path, e))?;
    if meta.len() > MAX_INFO_BYTES {
        return Err(Error::UnknownFormat {
            path: info_path,
            reason: format!(
                "{} bytes: larger than the {MAX_INFO_BYTES}-byte cap",
                meta.len()
            ),
        });
    }
    let text = std::fs::read_to_string(&info_path).map_err(|e| Error::io(&info_path, e))?;
    let info: Info = serde_json::from_str(&text).map_err(|e| Error::Corrupt {
        path: info_path.clone(),
        format: "LeRobot's meta/info.json",
        source: e.into(),
    })?;
    if !matches!(info.codebase_version.as_str(), "v2.0" | "v2.1" | "v3.0") {
        return Err(Error::UnknownFormat {
            path: info_path,
            reason: format!(
                "codebase_version {}: this reader knows v2.0, v2.1 and v3.0",
                info.codebase_version
            ),
        });
    }
    let skipped: Vec<&str> = info
        .features
        .iter()
        .filter(|(_, f)| matches!(f.dtype.as_str(), "video" | "image"))
        .map(|(n, _)| n.as_str())
        .collect();
    if !skipped.is_empty() {
        notices.push(format!(
            "{}: left out video and image features: {}",
            root.display(),
            skipped.join(", ")
        ));
    }
    let available = || info.features.keys().cloned().collect::<Vec<_>>().join(", ");
    let width = |name: &str| -> Result<usize> {
        let f = info.features.get(name).ok_or_else(|| Error::Missing {
            path: info_path.clone(),
            kind: "feature",
            name: name.to_owned(),
            available: available(),
        })?;
        match (f.dtype.as_str(), f.shape.as_slice()) {
            ("float32" | "float64", [n]) if *n > 0 => Ok(*n),
            (d, s) => Err(bad(
                &info_path,
                name,
                format!("dtype {d}, shape {s:?}: a float vector"),
            )),
        }
    };
    let s = width(&mapping.state)?;
    let l = width(&mapping.input)?;
    let a = match mapping.action_source {
        ActionSource::Feature => width(&mapping.action)?,
        ActionSource::NextState => s,
    };
    let mut files = Vec::new();
    parquet_files(&root.join("data"), &mut files)?;
    if files.is_empty() {
        return Err(Error::UnknownFormat {
            path: root.join("data"),
            reason: "no parquet files".into(),
        });
    }
    let mut wanted = vec![
        mapping.state.clone(),
        mapping.input.clone(),
        mapping.episode.clone(),
        "frame_index".to_owned(),
    ];
    if mapping.action_source == ActionSource::Feature {
        wanted.push(mapping.action.clone());
    }
    let mut b = TransitionsBuilder::new(&["episode"], s, l, a, 0);
    // Rows go into the table batch by batch: a batch's columns, then its rows. With
    // `NextState` a row waits for the next one (its action is their difference).
    let mut batch_rows = Batch::default();
    let mut waiting: Option<Row> = None;
    let mut id = String::new();
    let mut last_ep = None;
    for file in &files {
        let corrupt = |e: parquet::errors::ParquetError| Error::Corrupt {
            path: file.clone(),
            format: "parquet",
            source: e.into(),
        };
        // Read whole: parquet reads a `File` by cloning its handle for every column
        // chunk (a dup, a seek and a close each), measured at about a tenth of the
        // import of a 1-million-frame dataset.
        let bytes = bytes::Bytes::from(std::fs::read(file).map_err(|e| Error::io(file, e))?);
        let builder = ParquetRecordBatchReaderBuilder::try_new(bytes).map_err(corrupt)?;
        b.reserve(usize::try_from(builder.metadata().file_metadata().num_rows()).unwrap_or(0));
        let fields = builder.schema().fields().clone();
        let mut roots = Vec::new();
        for w in &wanted {
            let i = fields
                .iter()
                .position(|f| f.name() == w)
                .ok_or_else(|| Error::Missing {
                    path: file.clone(),
                    kind: "feature",
                    name: w.clone(),
                    available: fields
                        .iter()
                        .map(|f| f.name().as_str())
                        .collect::<Vec<_>>()
                        .join(", "),
                })?;
            roots.push(i);
        }
        let mask = ProjectionMask::roots(builder.parquet_schema(), roots);
        let reader = builder
            .with_projection(mask)
            .with_batch_size(1 << 16)
            .build()
            .map_err(corrupt)?;
        for batch in reader {
            let batch = batch.map_err(|e| Error::Corrupt {
                path: file.clone(),
                format: "parquet",
                source: e.into(),
            })?;
            let col = |name: &str| {
                batch
                    .column_by_name(name)
                    .cloned()
                    .ok_or_else(|| Error::Missing {
                        path: file.clone(),
                        kind: "feature",
                        name: name.to_owned(),
                        available: String::new(),
                    })
            };
            let r = &mut batch_rows;
            r.clear();
            floats(file, &mapping.state, &col(&mapping.state)?, s, &mut r.state)?;
            floats(file, &mapping.input, &col(&mapping.input)?, l, &mut r.input)?;
            if mapping.action_source == ActionSource::Feature {
                floats(
                    file,
                    &mapping.action,
                    &col(&mapping.action)?,
                    a,
                    &mut r.action,
                )?;
            }
            integers(
                file,
                &mapping.episode,
                &col(&mapping.episode)?,
                &mut r.episode,
            )?;
            integers(file, "frame_index", &col("frame_index")?, &mut r.frame)?;
            for i in 0..r.episode.len() {
                let (e, f) = (r.episode[i], r.frame[i]);
                let t = u64::try_from(f)
                    .map_err(|_| bad(file, "frame_index", format!("{f} is negative")))?;
                if last_ep != Some(e) {
                    id = e.to_string();
                    last_ep = Some(e);
                }
                let state = &r.state[i * s..(i + 1) * s];
                let input = &r.input[i * l..(i + 1) * l];
                match mapping.action_source {
                    ActionSource::Feature => {
                        b.push(
                            &[id.as_str()],
                            t,
                            state,
                            input,
                            &r.action[i * a..(i + 1) * a],
                            &[],
                        )?;
                    }
                    ActionSource::NextState => {
                        if let Some(w) = waiting.take()
                            && w.episode == e
                        {
                            let action: Vec<f64> = state
                                .iter()
                                .zip(&w.state)
                                .map(|(n, c)| wrap_angle(n - c))
                                .collect();
                            b.push(&[w.id.as_str()], w.t, &w.state, &w.input, &action, &[])?;
                        }
                        waiting = Some(Row {
                            id: id.clone(),
                            episode: e,
                            t,
                            state: state.to_vec(),
                            input: input.to_vec(),
                        });
                    }
                }
            }
        }
    }
    Ok(b.build())
}
