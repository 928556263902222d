//! The table type: [`Transitions`], its widths ([`Dims`]) and the id columns that key a
//! trajectory ([`ID_COLUMNS`]); reading, writing and building live beside it.

use std::ops::Range;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// Column names that key a trajectory, in the order they are written.
///
/// The authors' files use `episode,traj` (GridWorld) and `group,traj` (7-DoF);
/// live sessions add `user` and `session`.
pub const ID_COLUMNS: &[&str] = &["user", "session", "episode", "group", "traj"];

/// Widths of the numbered column families of a table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Dims {
    /// Number of `s<i>` columns.
    pub state: usize,
    /// Number of `u<i>` columns.
    pub input: usize,
    /// Number of `a<i>` columns.
    pub action: usize,
    /// Number of `next_s<i>` columns (0 when absent).
    pub next_state: usize,
}

/// Checks one row of a table with `id_columns` id columns and widths `dims`: `ids` id
/// cells, and the state, input, action and next state with their declared widths and
/// finite values. `row` (0-based) names the row in the error. The builder and
/// the writer ([`super::TransitionsWriter`]) share it, so a row one takes the other takes.
pub(super) fn check_row(
    row: usize,
    id_columns: usize,
    dims: Dims,
    ids: usize,
    [state, input, action, next_state]: [&[f64]; 4],
) -> Result<()> {
    let check = |what: &'static str, v: &[f64], expected: usize| -> Result<()> {
        if v.len() != expected {
            return Err(Error::DimensionMismatch {
                row,
                what,
                expected,
                got: v.len(),
            });
        }
        if let Some((index, value)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
            return Err(Error::NonFinite {
                row,
                what,
                index,
                value: *value,
            });
        }
        Ok(())
    };
    if ids != id_columns {
        return Err(Error::DimensionMismatch {
            row,
            what: "ids",
            expected: id_columns,
            got: ids,
        });
    }
    check("state", state, dims.state)?;
    check("input", input, dims.input)?;
    check("action", action, dims.action)?;
    check("next_state", next_state, dims.next_state)
}

/// A table of transitions `(s_t, u_t, a_t, s_{t+1})` in the project's CSV schema.
///
/// Columns: optional id columns (see [`ID_COLUMNS`]), optional `t`, then
/// `s0..`, `u0..`, `a0..` and optional `next_s0..`. Rows are stored flat,
/// row-major, so `state(i)` is a slice. A trajectory is a run of consecutive
/// rows with the same ids whose `t` keeps increasing; see
/// [`Transitions::trajectories`].
#[derive(Debug, Clone, PartialEq)]
pub struct Transitions {
    pub(super) source: PathBuf,
    pub(super) id_columns: Vec<String>,
    pub(super) dims: Dims,
    pub(super) ids: Vec<String>,
    pub(super) t: Vec<u64>,
    pub(super) states: Vec<f64>,
    pub(super) inputs: Vec<f64>,
    pub(super) actions: Vec<f64>,
    pub(super) next_states: Vec<f64>,
    pub(super) extended_columns: usize,
}

impl Transitions {
    /// An empty in-memory table (source `<memory>`) with these id columns and widths.
    pub(super) fn empty(id_columns: Vec<String>, dims: Dims) -> Self {
        Self {
            source: PathBuf::from("<memory>"),
            id_columns,
            dims,
            ids: Vec::new(),
            t: Vec::new(),
            states: Vec::new(),
            inputs: Vec::new(),
            actions: Vec::new(),
            next_states: Vec::new(),
            extended_columns: 0,
        }
    }

    /// Appends one row whose widths the caller has checked.
    pub(super) fn push_unchecked<S: AsRef<str>>(
        &mut self,
        ids: &[S],
        t: u64,
        state: &[f64],
        input: &[f64],
        action: &[f64],
        next_state: &[f64],
    ) {
        self.ids.extend(ids.iter().map(|s| s.as_ref().to_owned()));
        self.t.push(t);
        self.states.extend_from_slice(state);
        self.inputs.extend_from_slice(input);
        self.actions.extend_from_slice(action);
        self.next_states.extend_from_slice(next_state);
    }

    /// Room for `rows` more rows.
    pub(super) fn reserve(&mut self, rows: usize) {
        let d = self.dims;
        self.ids.reserve(rows * self.id_columns.len());
        self.t.reserve(rows);
        self.states.reserve(rows * d.state);
        self.inputs.reserve(rows * d.input);
        self.actions.reserve(rows * d.action);
        self.next_states.reserve(rows * d.next_state);
    }

    /// Where the table came from (the file path, or `<memory>`).
    pub fn source(&self) -> &Path {
        &self.source
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// How many unnamed trailing cells per row the reader took as a
    /// continuation of the header's last numbered family (0 for a
    /// well-formed file; 6 for the authors' cup-grasping files).
    pub fn extended_columns(&self) -> usize {
        self.extended_columns
    }

    /// Whether the table has no rows.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Column widths.
    pub fn dims(&self) -> Dims {
        self.dims
    }

    /// Names of the id columns present.
    pub fn id_columns(&self) -> &[String] {
        &self.id_columns
    }

    /// Id values of row `i`, in the order of [`Transitions::id_columns`].
    pub fn ids(&self, i: usize) -> &[String] {
        let k = self.id_columns.len();
        &self.ids[i * k..(i + 1) * k]
    }

    /// Value of id column `column` at row `i`, if the column exists.
    pub fn id(&self, i: usize, column: &str) -> Option<&str> {
        let c = self.id_columns.iter().position(|n| n == column)?;
        Some(self.ids(i)[c].as_str())
    }

    /// Step index of row `i` within its trajectory.
    pub fn t(&self, i: usize) -> u64 {
        self.t[i]
    }

    /// State of row `i`.
    pub fn state(&self, i: usize) -> &[f64] {
        &self.states[i * self.dims.state..(i + 1) * self.dims.state]
    }

    /// Low-dimensional input of row `i`.
    pub fn input(&self, i: usize) -> &[f64] {
        &self.inputs[i * self.dims.input..(i + 1) * self.dims.input]
    }

    /// Intended action of row `i`.
    pub fn action(&self, i: usize) -> &[f64] {
        &self.actions[i * self.dims.action..(i + 1) * self.dims.action]
    }

    /// Next state of row `i` (empty when the table has none).
    pub fn next_state(&self, i: usize) -> &[f64] {
        &self.next_states[i * self.dims.next_state..(i + 1) * self.dims.next_state]
    }

    /// Row ranges of the trajectories, in file order.
    ///
    /// A new trajectory starts where the ids change or where `t` does not
    /// increase (files without ids, such as the authors' GridWorld training
    /// sets, restart `t` at 0 for each demonstration).
    pub fn trajectories(&self) -> Vec<Range<usize>> {
        let mut out = Vec::new();
        let mut start = 0;
        for i in 1..self.len() {
            let new_ids = self.ids(i) != self.ids(i - 1);
            let restart = self.t[i] != u64::MAX && self.t[i] <= self.t[i - 1];
            if new_ids || restart {
                out.push(start..i);
                start = i;
            }
        }
        if !self.is_empty() {
            out.push(start..self.len());
        }
        out
    }

    /// Whether the table holds at least `state` state, `input` input and
    /// `action` action columns (a model's widths); if not,
    /// [`Error::MissingColumn`] names the first one missing.
    pub fn check_widths(&self, state: usize, input: usize, action: usize) -> Result<()> {
        for (prefix, have, need) in [
            ("s", self.dims.state, state),
            ("u", self.dims.input, input),
            ("a", self.dims.action, action),
        ] {
            if have < need {
                return Err(Error::MissingColumn {
                    path: self.source.clone(),
                    column: format!("{prefix}{have}"),
                });
            }
        }
        Ok(())
    }

    /// Every row as a controller of `state`, `input` and `action` widths
    /// learns from it: `state ++ input` (the first `state` and `input`
    /// columns) and the first `action` columns of the intended action, each
    /// flattened row by row. A recording may hold more columns than its
    /// controller takes (a simulator's extra state columns, say); fewer is
    /// [`Error::MissingColumn`] naming the first one missing.
    pub fn rows_for(
        &self,
        state: usize,
        input: usize,
        action: usize,
    ) -> Result<(Vec<f64>, Vec<f64>)> {
        self.check_widths(state, input, action)?;
        let mut x = Vec::with_capacity(self.len() * (state + input));
        let mut y = Vec::with_capacity(self.len() * action);
        for i in 0..self.len() {
            x.extend_from_slice(&self.state(i)[..state]);
            x.extend_from_slice(&self.input(i)[..input]);
            y.extend_from_slice(&self.action(i)[..action]);
        }
        Ok((x, y))
    }

    /// Keeps only the rows whose id column `column` equals `value`.
    ///
    /// Values compare as text, or as integers when both parse as integers,
    /// so `--group 9` matches the authors' `009`.
    pub fn filter_id(&self, column: &str, value: &str) -> Result<Self> {
        let c = self
            .id_columns
            .iter()
            .position(|n| n == column)
            .ok_or_else(|| Error::MissingColumn {
                path: self.source.clone(),
                column: column.to_string(),
            })?;
        let want_int = value.trim().parse::<i64>().ok();
        let matches = |v: &str| {
            v == value || (want_int.is_some() && v.trim().parse::<i64>().ok() == want_int)
        };
        let mut out = Self::empty(self.id_columns.clone(), self.dims);
        out.source = self.source.clone();
        out.extended_columns = self.extended_columns;
        for i in 0..self.len() {
            if matches(&self.ids(i)[c]) {
                out.push_unchecked(
                    self.ids(i),
                    self.t[i],
                    self.state(i),
                    self.input(i),
                    self.action(i),
                    self.next_state(i),
                );
            }
        }
        if out.is_empty() {
            return Err(Error::NoMatchingRows {
                path: self.source.clone(),
                column: column.to_string(),
                value: value.to_string(),
            });
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::super::fixtures::read;
    use super::*;

    #[test]
    fn trajectories_split_on_t_restart_without_ids() {
        let t = read("t,s0,u0,a0\n0,1,1,1\n1,2,1,1\n0,1,1,1\n").unwrap();
        assert_eq!(t.trajectories(), vec![0..2, 2..3]);
    }

    #[test]
    fn rows_for_cuts_each_family_and_names_a_missing_column() {
        let t = read("t,s0,s1,u0,a0,a1\n0,1,2,3,4,5\n1,6,7,8,9,10\n").unwrap();
        let (x, y) = t.rows_for(1, 1, 2).unwrap();
        assert_eq!(x, [1.0, 3.0, 6.0, 8.0]);
        assert_eq!(y, [4.0, 5.0, 9.0, 10.0]);
        let (x, _) = t.rows_for(2, 1, 2).unwrap();
        assert_eq!(x, [1.0, 2.0, 3.0, 6.0, 7.0, 8.0]);
        match t.rows_for(2, 2, 2) {
            Err(Error::MissingColumn { column, .. }) => assert_eq!(column, "u1"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn filter_matches_zero_padded_groups() {
        let t = read("group,traj,t,s0,u0,a0\n009,1,0,1,1,1\n010,2,0,1,1,1\n").unwrap();
        let f = t.filter_id("group", "9").unwrap();
        assert_eq!(f.len(), 1);
        assert_eq!(f.id(0, "group"), Some("009"));
        assert!(matches!(
            t.filter_id("group", "11"),
            Err(Error::NoMatchingRows { .. })
        ));
    }
}
