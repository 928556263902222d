//! LeRobot datasets, codebase v2.1 and v3.0: `meta/info.json` (the features,
//! their dtypes and shapes, fps) and the parquet files under `data/` (v2.1:
//! one file per episode; v3.0: several episodes per file). Only the mapped
//! features are read; video and image features are left out with a notice.

use std::fs::File;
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
    #[serde(default)]
    fps: Option<f64>,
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
        reason: e.to_string(),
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
    let _ = info.fps;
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
    let (mut st, mut inp, mut act, mut ep, mut frame) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for file in &files {
        let corrupt = |e: parquet::errors::ParquetError| Error::Corrupt {
            path: file.clone(),
            format: "parquet",
            reason: e.to_string(),
        };
        let f = File::open(file).map_err(|e| Error::io(file, e))?;
        let builder = ParquetRecordBatchReaderBuilder::try_new(f).map_err(corrupt)?;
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
                reason: e.to_string(),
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
            floats(file, &mapping.state, &col(&mapping.state)?, s, &mut st)?;
            floats(file, &mapping.input, &col(&mapping.input)?, l, &mut inp)?;
            if mapping.action_source == ActionSource::Feature {
                floats(file, &mapping.action, &col(&mapping.action)?, a, &mut act)?;
            }
            integers(file, &mapping.episode, &col(&mapping.episode)?, &mut ep)?;
            integers(file, "frame_index", &col("frame_index")?, &mut frame)?;
        }
    }
    let rows = ep.len();
    let mut b = TransitionsBuilder::new(&["episode"], s, l, a, 0);
    let mut next_state = vec![0.0; s];
    for i in 0..rows {
        let state = &st[i * s..(i + 1) * s];
        let action: &[f64] = match mapping.action_source {
            ActionSource::Feature => &act[i * a..(i + 1) * a],
            ActionSource::NextState => {
                if i + 1 >= rows || ep[i + 1] != ep[i] {
                    continue;
                }
                for (k, n) in next_state.iter_mut().enumerate() {
                    *n = wrap_angle(st[(i + 1) * s + k] - state[k]);
                }
                &next_state
            }
        };
        let t = u64::try_from(frame[i]).map_err(|_| {
            bad(
                root,
                "frame_index",
                format!("row {i}: {} is negative", frame[i]),
            )
        })?;
        b.push(
            &[&ep[i].to_string()],
            t,
            state,
            &inp[i * l..(i + 1) * l],
            action,
            &[],
        )?;
    }
    Ok(b.build())
}
