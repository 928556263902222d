//! NumPy archives: arrays `state` (T x S), `input` (T x L), `action` (T x A)
//! and optionally `episode` (T), float32 or float64 (the episode integer).

use std::path::Path;

use npyz::npz::NpzArchive;
use npyz::{DType, Order};
use teleop_data::{Transitions, TransitionsBuilder};

use crate::error::{Error, Result};
use crate::mapping::NpzMapping;

/// Archives larger than this are refused.
const MAX_NPZ_BYTES: u64 = 8 << 30;

/// One array: its shape and its values as f64, row-major.
struct Array {
    shape: Vec<usize>,
    values: Vec<f64>,
}

fn bad(path: &Path, name: &str, reason: String) -> Error {
    Error::Bad {
        path: path.to_path_buf(),
        kind: "array",
        name: name.to_owned(),
        reason,
    }
}

fn read_array(
    archive: &mut NpzArchive<std::io::BufReader<std::fs::File>>,
    path: &Path,
    name: &str,
    integer: bool,
) -> Result<Option<Array>> {
    let corrupt = |e: std::io::Error| Error::Corrupt {
        path: path.to_path_buf(),
        format: "an NPZ archive",
        source: std::io::Error::new(e.kind(), format!("array {name:?}: {e}")).into(),
    };
    let Some(file) = archive.by_name(name).map_err(corrupt)? else {
        return Ok(None);
    };
    let shape: Vec<usize> = file.shape().iter().map(|d| *d as usize).collect();
    let fortran = file.order() == Order::Fortran;
    let DType::Plain(ty) = file.dtype() else {
        return Err(bad(path, name, "a structured or nested dtype".into()));
    };
    let code = ty.to_string();
    let mut values: Vec<f64> = match (code.trim_start_matches(['<', '>', '|', '=']), integer) {
        ("f8", _) => file.into_vec::<f64>().map_err(corrupt)?,
        ("f4", _) => file
            .into_vec::<f32>()
            .map_err(corrupt)?
            .into_iter()
            .map(f64::from)
            .collect(),
        ("i8", true) => to_f64(file.into_vec::<i64>().map_err(corrupt)?),
        ("i4", true) => to_f64(file.into_vec::<i32>().map_err(corrupt)?),
        ("u8", true) => to_f64(file.into_vec::<u64>().map_err(corrupt)?),
        ("u4", true) => to_f64(file.into_vec::<u32>().map_err(corrupt)?),
        (other, true) => {
            return Err(bad(
                path,
                name,
                format!("dtype {other}: an integer array (int32, int64, uint32, uint64)"),
            ));
        }
        (other, false) => {
            return Err(bad(
                path,
                name,
                format!("dtype {other}: float32 or float64"),
            ));
        }
    };
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        let c = shape.get(1).copied().unwrap_or(1).max(1);
        let at = if fortran && shape.len() == 2 {
            (i % shape[0], i / shape[0])
        } else {
            (i / c, i % c)
        };
        return Err(bad(
            path,
            name,
            format!("row {}, column {}: {} is not finite", at.0, at.1, values[i]),
        ));
    }
    if fortran && shape.len() == 2 {
        let (r, c) = (shape[0], shape[1]);
        let mut t = vec![0.0; values.len()];
        for i in 0..r {
            for j in 0..c {
                t[i * c + j] = values[j * r + i];
            }
        }
        values = t;
    }
    Ok(Some(Array { shape, values }))
}

fn to_f64<T: Into<i128> + Copy>(v: Vec<T>) -> Vec<f64> {
    v.into_iter().map(|x| x.into() as f64).collect()
}

/// Reads an archive into transitions (ids: `episode`; `t`: the row's index in its
/// episode).
pub fn read_npz(path: &Path, mapping: &NpzMapping) -> Result<Transitions> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if meta.len() > MAX_NPZ_BYTES {
        return Err(Error::UnknownFormat {
            path: path.to_path_buf(),
            reason: format!(
                "{} bytes: larger than the {MAX_NPZ_BYTES}-byte cap",
                meta.len()
            ),
        });
    }
    let mut archive = NpzArchive::open(path).map_err(|e| Error::Corrupt {
        path: path.to_path_buf(),
        format: "an NPZ archive",
        source: e.into(),
    })?;
    let names: Vec<String> = archive.array_names().map(str::to_owned).collect();
    let mut need = |name: &str, integer: bool| -> Result<Option<Array>> {
        read_array(&mut archive, path, name, integer)
    };
    let missing = |name: &str| Error::Missing {
        path: path.to_path_buf(),
        kind: "array",
        name: name.to_owned(),
        available: names.join(", "),
    };
    let state = need(&mapping.state, false)?.ok_or_else(|| missing(&mapping.state))?;
    let input = need(&mapping.input, false)?.ok_or_else(|| missing(&mapping.input))?;
    let action = need(&mapping.action, false)?.ok_or_else(|| missing(&mapping.action))?;
    // The default name may be absent (one episode); a name given must be there.
    let default_episode = NpzMapping::default().episode;
    let episode = match &mapping.episode {
        Some(e) => match need(e, true)? {
            Some(a) => Some(a),
            None if Some(e) == default_episode.as_ref() => None,
            None => return Err(missing(e)),
        },
        None => None,
    };
    let rows = state.shape.first().copied().unwrap_or(0);
    let mut widths = [0usize; 3];
    for (k, (name, a)) in [
        (&mapping.state, &state),
        (&mapping.input, &input),
        (&mapping.action, &action),
    ]
    .into_iter()
    .enumerate()
    {
        match a.shape.as_slice() {
            [r, c] if *r == rows && *c > 0 => widths[k] = *c,
            other => {
                return Err(bad(
                    path,
                    name,
                    format!("shape {other:?}: expected ({rows}, width), one row per step"),
                ));
            }
        }
    }
    if let (Some(e), Some(name)) = (&episode, &mapping.episode)
        && e.shape != [rows]
    {
        return Err(bad(
            path,
            name,
            format!("shape {:?}: expected ({rows},)", e.shape),
        ));
    }
    if rows == 0 {
        return Err(bad(path, &mapping.state, "no rows".into()));
    }
    let [s, l, a] = widths;
    let mut b = TransitionsBuilder::new(&["episode"], s, l, a, 0);
    let mut t = 0u64;
    for i in 0..rows {
        let ep = episode.as_ref().map_or(0.0, |e| e.values[i]);
        if i > 0 && episode.as_ref().is_some_and(|e| e.values[i - 1] != ep) {
            t = 0;
        }
        let id = format!("{ep}");
        b.push(
            &[&id],
            t,
            &state.values[i * s..(i + 1) * s],
            &input.values[i * l..(i + 1) * l],
            &action.values[i * a..(i + 1) * a],
            &[],
        )?;
        t += 1;
    }
    Ok(b.build())
}
