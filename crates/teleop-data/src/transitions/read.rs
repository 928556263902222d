//! The reader: a transitions CSV (the authors' files, our simulators' output, a user's
//! own) parsed and checked cell by cell into a [`Transitions`] table.

use std::fs::File;
use std::io::Read;
use std::path::Path;

use super::table::{Dims, ID_COLUMNS, Transitions};
use crate::error::{Error, Result};

#[derive(Debug, Clone, Copy)]
enum Column {
    Id(usize),
    T,
    State(usize),
    Input(usize),
    Action(usize),
    NextState(usize),
}

fn numbered(name: &str, prefix: &str) -> Option<usize> {
    let rest = name.strip_prefix(prefix)?;
    if rest.is_empty() || !rest.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    rest.parse().ok()
}

fn classify(name: &str, id_columns: &mut Vec<String>) -> Option<Column> {
    if let Some(pos) = ID_COLUMNS.iter().position(|c| *c == name) {
        let _ = pos;
        id_columns.push(name.to_string());
        return Some(Column::Id(id_columns.len() - 1));
    }
    if name == "t" {
        return Some(Column::T);
    }
    // `next_s` must be tried before `s`.
    if let Some(i) = numbered(name, "next_s") {
        return Some(Column::NextState(i));
    }
    if let Some(i) = numbered(name, "s") {
        return Some(Column::State(i));
    }
    if let Some(i) = numbered(name, "u") {
        return Some(Column::Input(i));
    }
    if let Some(i) = numbered(name, "a") {
        return Some(Column::Action(i));
    }
    None
}

/// Checks that a numbered family is exactly `0..n` and returns `n`.
fn family_width(path: &Path, prefix: &str, indices: &mut [usize], required: bool) -> Result<usize> {
    indices.sort_unstable();
    for (want, got) in indices.iter().enumerate() {
        if *got != want {
            return Err(Error::MissingColumn {
                path: path.to_path_buf(),
                column: format!("{prefix}{want}"),
            });
        }
    }
    if required && indices.is_empty() {
        return Err(Error::MissingColumn {
            path: path.to_path_buf(),
            column: format!("{prefix}0"),
        });
    }
    Ok(indices.len())
}

impl Transitions {
    /// Reads a transitions CSV file.
    ///
    /// Every cell must parse as a finite number (id cells are kept as text);
    /// errors name the file, the 1-based data row and the column.
    pub fn read_csv(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let file = File::open(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_reader(path, file)
    }

    /// Reads a transitions CSV from any reader; `source` names it in errors.
    pub fn from_reader(source: impl AsRef<Path>, reader: impl Read) -> Result<Self> {
        Self::from_reader_limited(source, reader, usize::MAX)
    }

    /// [`Transitions::from_reader`] that stops with [`Error::TooManyRows`] at
    /// data row `max_rows + 1`, while parsing: memory stays bounded by
    /// `max_rows` whatever the input holds.
    pub fn from_reader_limited(
        source: impl AsRef<Path>,
        reader: impl Read,
        max_rows: usize,
    ) -> Result<Self> {
        let path = source.as_ref().to_path_buf();
        let mut csv = csv::ReaderBuilder::new()
            .has_headers(true)
            .flexible(true)
            .from_reader(reader);
        let headers = csv
            .headers()
            .map_err(|source| Error::Csv {
                path: path.clone(),
                row: 0,
                source,
            })?
            .clone();
        if headers.is_empty() || (headers.len() == 1 && headers[0].is_empty()) {
            return Err(Error::Empty { path });
        }
        let mut id_columns = Vec::new();
        let mut columns = Vec::with_capacity(headers.len());
        let mut seen = std::collections::HashSet::new();
        let (mut s, mut u, mut a, mut ns) = (vec![], vec![], vec![], vec![]);
        for name in headers.iter() {
            let name = name.trim();
            if !seen.insert(name.to_string()) {
                return Err(Error::DuplicateColumn {
                    path,
                    column: name.to_string(),
                });
            }
            let col = classify(name, &mut id_columns).ok_or_else(|| Error::UnknownColumn {
                path: path.clone(),
                column: name.to_string(),
                id_columns: ID_COLUMNS,
            })?;
            match col {
                Column::State(i) => s.push(i),
                Column::Input(i) => u.push(i),
                Column::Action(i) => a.push(i),
                Column::NextState(i) => ns.push(i),
                Column::Id(_) | Column::T => {}
            }
            columns.push(col);
        }
        let mut header_names: Vec<String> = headers.iter().map(|h| h.trim().to_string()).collect();
        let mut record = csv::StringRecord::new();
        let has_first = csv.read_record(&mut record).map_err(|source| Error::Csv {
            path: path.clone(),
            row: 1,
            source,
        })?;
        if !has_first {
            return Err(Error::Empty { path });
        }
        // Rows longer than the header: the authors' cup-grasping files
        // declare next_s0..next_s12 but store 19 next-state values. When the
        // header ends in a numbered family, the extra cells continue it.
        let extra = record.len().saturating_sub(columns.len());
        if record.len() < columns.len() {
            return Err(Error::RowLength {
                path,
                row: 1,
                got: record.len(),
                expected: columns.len(),
            });
        }
        if extra > 0 {
            let (prefix, family, last) = match columns.last() {
                Some(Column::State(i)) => ("s", &mut s, *i),
                Some(Column::Input(i)) => ("u", &mut u, *i),
                Some(Column::Action(i)) => ("a", &mut a, *i),
                Some(Column::NextState(i)) => ("next_s", &mut ns, *i),
                _ => {
                    return Err(Error::RowLength {
                        path,
                        row: 1,
                        got: record.len(),
                        expected: columns.len(),
                    });
                }
            };
            for k in 1..=extra {
                let i = last + k;
                family.push(i);
                header_names.push(format!("{prefix}{i}"));
                columns.push(match prefix {
                    "s" => Column::State(i),
                    "u" => Column::Input(i),
                    "a" => Column::Action(i),
                    _ => Column::NextState(i),
                });
            }
        }
        let dims = Dims {
            state: family_width(&path, "s", &mut s, true)?,
            input: family_width(&path, "u", &mut u, true)?,
            action: family_width(&path, "a", &mut a, true)?,
            next_state: family_width(&path, "next_s", &mut ns, false)?,
        };
        let has_t = columns.iter().any(|c| matches!(c, Column::T));
        let mut table = Transitions::empty(id_columns, dims);
        table.source = path.clone();
        table.extended_columns = extra;
        let mut row = 0usize;
        let mut first = true;
        let mut state = vec![0.0; dims.state];
        let mut input = vec![0.0; dims.input];
        let mut action = vec![0.0; dims.action];
        let mut next = vec![0.0; dims.next_state];
        let mut ids = vec![String::new(); table.id_columns.len()];
        loop {
            if !first {
                match csv.read_record(&mut record) {
                    Ok(true) => {}
                    Ok(false) => break,
                    Err(source) => {
                        return Err(Error::Csv {
                            path,
                            row: row + 1,
                            source,
                        });
                    }
                }
            }
            first = false;
            row += 1;
            if row > max_rows {
                return Err(Error::TooManyRows {
                    path,
                    max: max_rows,
                });
            }
            if record.len() != columns.len() {
                return Err(Error::RowLength {
                    path,
                    row,
                    got: record.len(),
                    expected: columns.len(),
                });
            }
            let mut t = (row - 1) as u64;
            for (col, (cell, name)) in columns.iter().zip(record.iter().zip(header_names.iter())) {
                let cell = cell.trim();
                let bad = |reason| Error::BadValue {
                    path: path.clone(),
                    row,
                    column: name.to_string(),
                    value: cell.to_string(),
                    reason,
                };
                let number = || -> Result<f64> {
                    let v: f64 = cell.parse().map_err(|_| bad("not a number"))?;
                    if v.is_finite() {
                        Ok(v)
                    } else {
                        Err(bad("not finite"))
                    }
                };
                match *col {
                    Column::Id(i) => {
                        if cell.is_empty() {
                            return Err(bad("empty id"));
                        }
                        ids[i].clear();
                        ids[i].push_str(cell);
                    }
                    Column::T => {
                        t = cell
                            .parse()
                            .map_err(|_| bad("not a non-negative integer step"))?;
                    }
                    Column::State(i) => state[i] = number()?,
                    Column::Input(i) => input[i] = number()?,
                    Column::Action(i) => action[i] = number()?,
                    Column::NextState(i) => next[i] = number()?,
                }
            }
            if !has_t {
                t = u64::MAX; // marks "no step column"; fixed below
            }
            table.push_unchecked(&ids, t, &state, &input, &action, &next);
        }
        if !has_t {
            // Without a step column the file is one trajectory per id tuple.
            let ranges = table.trajectories();
            for r in ranges {
                for (k, i) in r.enumerate() {
                    table.t[i] = k as u64;
                }
            }
        }
        Ok(table)
    }
}

#[cfg(test)]
mod tests {
    use super::super::fixtures::{GRID, read};
    use super::*;

    #[test]
    fn reads_authors_gridworld_layout() {
        let t = read(GRID).unwrap();
        assert_eq!(t.len(), 3);
        assert_eq!(
            t.dims(),
            Dims {
                state: 2,
                input: 1,
                action: 2,
                next_state: 0
            }
        );
        assert_eq!(t.state(1), &[1.0, 12.0]);
        assert_eq!(t.action(2), &[0.0, 1.0]);
        assert_eq!(t.id(2, "traj"), Some("13"));
        assert_eq!(t.trajectories(), vec![0..2, 2..3]);
    }

    #[test]
    fn nan_cell_names_row_and_column() {
        let err = read("t,s0,u0,a0\n0,1,1,1\n1,NaN,1,1\n").unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("row 2") && msg.contains("`s0`"), "{msg}");
        let err = read("t,s0,u0,a0\n0,1,inf,1\n").unwrap_err();
        assert!(err.to_string().contains("not finite"));
        let err = read("t,s0,u0,a0\n0,1,x,1\n").unwrap_err();
        assert!(err.to_string().contains("not a number"));
    }

    #[test]
    fn empty_and_truncated_files_are_errors() {
        assert!(matches!(read(""), Err(Error::Empty { .. })));
        assert!(matches!(read("t,s0,u0,a0\n"), Err(Error::Empty { .. })));
        let err = read("t,s0,u0,a0\n0,1,1,1\n1,2\n").unwrap_err();
        assert!(
            matches!(
                err,
                Error::RowLength {
                    row: 2,
                    got: 2,
                    expected: 4,
                    ..
                }
            ),
            "{err}"
        );
        let err = read("t,s0,u0,a0\n0,1,1\n").unwrap_err();
        assert!(matches!(err, Error::RowLength { row: 1, .. }), "{err}");
    }

    #[test]
    fn unknown_missing_and_duplicate_columns_are_errors() {
        assert!(matches!(
            read("t,s0,u0,a0,speed\n0,1,1,1,1\n"),
            Err(Error::UnknownColumn { column, .. }) if column == "speed"
        ));
        assert!(matches!(
            read("t,s0,s2,u0,a0\n0,1,1,1,1\n"),
            Err(Error::MissingColumn { column, .. }) if column == "s1"
        ));
        assert!(matches!(
            read("t,s0,a0\n0,1,1\n"),
            Err(Error::MissingColumn { column, .. }) if column == "u0"
        ));
        assert!(matches!(
            read("t,s0,s0,u0,a0\n0,1,1,1,1\n"),
            Err(Error::DuplicateColumn { .. })
        ));
    }

    #[test]
    fn rows_longer_than_the_header_extend_its_last_family() {
        // The authors' cup files: 2 declared next-state columns, 3 stored.
        let t = read("t,s0,u0,a0,next_s0,next_s1\n0,1,1,1,7,8,9\n1,2,1,1,7,8,9\n").unwrap();
        assert_eq!(t.dims().next_state, 3);
        assert_eq!(t.next_state(1), &[7.0, 8.0, 9.0]);
        assert_eq!(t.extended_columns(), 1);
        // Inconsistent lengths stay errors.
        let err = read("t,s0,u0,a0,next_s0\n0,1,1,1,7,8\n1,2,1,1,7\n").unwrap_err();
        assert!(matches!(err, Error::RowLength { row: 2, .. }), "{err}");
        // A header that does not end in a numbered family cannot be extended.
        let err = read("s0,u0,a0,t\n1,1,1,0,5\n").unwrap_err();
        assert!(matches!(err, Error::RowLength { row: 1, .. }), "{err}");
    }

    #[test]
    fn the_row_limit_stops_while_parsing() {
        let text = "t,s0,u0,a0\n0,1.0,2.0,3.0\n1,1.0,2.0,3.0\n2,1.0,2.0,3.0\n";
        let t = Transitions::from_reader_limited("x.csv", text.as_bytes(), 3).unwrap();
        assert_eq!(t.len(), 3);
        assert!(matches!(
            Transitions::from_reader_limited("x.csv", text.as_bytes(), 2),
            Err(Error::TooManyRows { max: 2, .. })
        ));
        // A long stream stops at the limit, not at its end.
        let long = format!("t,s0,u0,a0\n{}", "0,1.0,2.0,3.0\n".repeat(100_000));
        assert!(matches!(
            Transitions::from_reader_limited("x.csv", long.as_bytes(), 10),
            Err(Error::TooManyRows { max: 10, .. })
        ));
    }
}
