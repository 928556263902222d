//! The writer: a [`Transitions`] table as CSV (shortest round-trip numbers, so reading it
//! back gives the same bits), row by row with [`TransitionsWriter`] (the one place the format
//! is written), and [`write_atomic`], which never leaves half a file.

use std::fmt::Write as _;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use super::table::{Dims, Transitions, check_row};
use crate::error::{Error, Result};

impl Transitions {
    /// Writes the table as CSV, atomically: a temporary file in the same
    /// folder is written, flushed and renamed over `path`.
    pub fn write_csv(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        write_atomic(path, |w| self.write_to(w)).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Writes the table as CSV to a writer. Id cells are quoted where they
    /// need it (a comma, quote or line break in a name), so every cell reads
    /// back as written.
    pub fn write_to(&self, w: &mut dyn Write) -> std::io::Result<()> {
        let columns: Vec<&str> = self.id_columns.iter().map(String::as_str).collect();
        let mut out = TransitionsWriter::new(w, &columns, self.dims)?;
        let mut ids: Vec<&str> = Vec::with_capacity(columns.len());
        for i in 0..self.len() {
            ids.clear();
            ids.extend(self.ids(i).iter().map(String::as_str));
            // Every row of a table was checked when it was read or built.
            out.write_row(
                &ids,
                self.t[i],
                [
                    self.state(i),
                    self.input(i),
                    self.action(i),
                    self.next_state(i),
                ],
            )?;
        }
        out.finish().map(drop)
    }
}

/// A transitions CSV written row by row, without holding the table: the format of
/// [`Transitions::write_to`] (which uses it), each row checked as [`super::TransitionsBuilder`]
/// checks it. For tables too large to hold twice, such as a stream of labels.
///
/// ```
/// use teleop_data::{Dims, Transitions, TransitionsWriter};
///
/// let dims = Dims { state: 1, input: 1, action: 1, next_state: 0 };
/// let mut w = TransitionsWriter::new(Vec::new(), &["traj"], dims)?;
/// w.push(&["0"], 0, &[0.5], &[1.0], &[-1.0], &[])?;
/// assert!(w.push(&["0"], 1, &[f64::NAN], &[1.0], &[-1.0], &[]).is_err());
/// let csv = w.finish()?;
/// assert_eq!(Transitions::from_reader("mem.csv", csv.as_slice())?.len(), 1);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug)]
pub struct TransitionsWriter<W: Write> {
    out: csv::Writer<W>,
    id_columns: usize,
    dims: Dims,
    rows: usize,
    cell: String,
}

impl<W: Write> TransitionsWriter<W> {
    /// Writes the header of a table with these id columns and widths to `w`.
    pub fn new(w: W, id_columns: &[&str], dims: Dims) -> std::io::Result<Self> {
        let mut out = csv::WriterBuilder::new().flexible(true).from_writer(w);
        let mut header: Vec<String> = id_columns.iter().map(|c| (*c).to_string()).collect();
        header.push("t".into());
        header.extend((0..dims.state).map(|i| format!("s{i}")));
        header.extend((0..dims.input).map(|i| format!("u{i}")));
        header.extend((0..dims.action).map(|i| format!("a{i}")));
        header.extend((0..dims.next_state).map(|i| format!("next_s{i}")));
        out.write_record(&header)?;
        Ok(Self {
            out,
            id_columns: id_columns.len(),
            dims,
            rows: 0,
            cell: String::new(),
        })
    }

    /// Appends one row: one id cell per id column, and every slice with its declared width
    /// and finite values ([`Error::DimensionMismatch`], [`Error::NonFinite`]; nothing is
    /// written then); [`Error::Write`] when the writer fails.
    pub fn push(
        &mut self,
        ids: &[&str],
        t: u64,
        state: &[f64],
        input: &[f64],
        action: &[f64],
        next_state: &[f64],
    ) -> Result<()> {
        let row = self.rows;
        let values = [state, input, action, next_state];
        check_row(row, self.id_columns, self.dims, ids.len(), values)?;
        self.write_row(ids, t, values)
            .map_err(|source| Error::Write { row, source })
    }

    fn write_row(&mut self, ids: &[&str], t: u64, values: [&[f64]; 4]) -> std::io::Result<()> {
        for id in ids {
            self.out.write_field(id)?;
        }
        self.cell.clear();
        let _ = write!(self.cell, "{t}");
        self.out.write_field(&self.cell)?;
        for v in values.into_iter().flatten() {
            self.cell.clear();
            // `{:?}` is Rust's shortest round-trip form and keeps a `.0`.
            let _ = write!(self.cell, "{v:?}");
            self.out.write_field(&self.cell)?;
        }
        self.out.write_record(None::<&[u8]>)?;
        self.rows += 1;
        Ok(())
    }

    /// Rows written so far.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// The writer underneath (what was written may still sit in the CSV layer's buffer).
    pub fn get_ref(&self) -> &W {
        self.out.get_ref()
    }

    /// Flushes everything written and gives the writer back.
    pub fn finish(self) -> std::io::Result<W> {
        self.out
            .into_inner()
            .map_err(|e| std::io::Error::other(e.into_error()))
    }
}

/// Writes a file atomically: the content goes to a temporary sibling with a name of its own
/// (unique per call, so concurrent writers of one path, in one process or several, never
/// share it) that is flushed, synced and renamed over `path`, so readers never see half a
/// file and a failed write leaves no temporary file behind.
pub fn write_atomic(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    // Hidden, and named after its target for whoever finds one left by a killed process.
    let tmp = tempfile::Builder::new()
        .prefix(&format!(".{name}."))
        .suffix(".tmp")
        .tempfile_in(&dir)?;
    let mut w = BufWriter::new(tmp);
    write(&mut w)?;
    let tmp = w.into_inner().map_err(|e| e.into_error())?;
    tmp.as_file().sync_all()?;
    // Dropped on every error above, the temporary file is removed.
    tmp.persist(path).map(drop).map_err(|e| e.error)
}

#[cfg(test)]
mod tests {
    use super::super::TransitionsBuilder;
    use super::super::fixtures::{GRID, read};
    use super::*;

    #[test]
    fn round_trips_bit_exactly() {
        let t = read(GRID).unwrap();
        let mut b = TransitionsBuilder::new(&["traj"], 1, 1, 1, 1);
        b.push(
            &["0"],
            0,
            &[0.1 + 0.2],
            &[1e-300],
            &[-0.0],
            &[std::f64::consts::PI],
        )
        .unwrap();
        for table in [t, b.build()] {
            let mut out = Vec::new();
            table.write_to(&mut out).unwrap();
            let back = read(std::str::from_utf8(&out).unwrap()).unwrap();
            assert_eq!(back.len(), table.len());
            for i in 0..table.len() {
                for (x, y) in back.state(i).iter().zip(table.state(i)) {
                    assert_eq!(x.to_bits(), y.to_bits());
                }
                assert_eq!(back.next_state(i), table.next_state(i));
                assert_eq!(back.ids(i), table.ids(i));
            }
        }
    }

    #[test]
    fn the_row_writer_checks_rows_and_writes_what_write_to_writes() {
        let t = read(GRID).unwrap();
        let mut whole = Vec::new();
        t.write_to(&mut whole).unwrap();
        let mut w = TransitionsWriter::new(Vec::new(), &["episode", "traj"], t.dims()).unwrap();
        for i in 0..t.len() {
            let ids: Vec<&str> = t.ids(i).iter().map(String::as_str).collect();
            w.push(&ids, t.t(i), t.state(i), t.input(i), t.action(i), &[])
                .unwrap();
        }
        assert!(matches!(
            w.push(&["1", "2"], 9, &[0.0], &[1.0], &[1.0, 0.0], &[]),
            Err(Error::DimensionMismatch {
                row: 3,
                what: "state",
                ..
            })
        ));
        assert!(matches!(
            w.push(&["1"], 9, &[0.0, 1.0], &[1.0], &[1.0, 0.0], &[]),
            Err(Error::DimensionMismatch { what: "ids", .. })
        ));
        assert!(matches!(
            w.push(
                &["1", "2"],
                9,
                &[0.0, 1.0],
                &[f64::INFINITY],
                &[1.0, 0.0],
                &[]
            ),
            Err(Error::NonFinite { what: "input", .. })
        ));
        assert_eq!(w.rows(), 3, "a refused row is not written");
        assert_eq!(w.finish().unwrap(), whole);
    }

    #[test]
    fn concurrent_atomic_writes_of_one_path_never_mix() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.txt");
        std::thread::scope(|s| {
            for k in 0..8u8 {
                let path = &path;
                s.spawn(move || {
                    for _ in 0..20 {
                        write_atomic(path, |w| {
                            for _ in 0..1000 {
                                w.write_all(&[b'a' + k; 64])?;
                            }
                            Ok(())
                        })
                        .unwrap();
                    }
                });
            }
        });
        let text = std::fs::read(&path).unwrap();
        assert_eq!(text.len(), 64_000);
        assert!(
            text.iter().all(|&b| b == text[0]),
            "one writer's content, whole"
        );
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn a_failed_atomic_write_leaves_the_old_file_and_no_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.txt");
        std::fs::write(&path, "old").unwrap();
        let failed = write_atomic(&path, |w| {
            w.write_all(b"new")?;
            Err(std::io::Error::other("stop"))
        });
        assert!(failed.is_err());
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn atomic_write_leaves_no_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.csv");
        read(GRID).unwrap().write_csv(&path).unwrap();
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1);
        assert_eq!(Transitions::read_csv(&path).unwrap().len(), 3);
    }

    #[test]
    fn names_with_commas_quotes_and_line_breaks_round_trip() {
        let hostile = ["evil,777,5\nforged", "say \"hi\"", "a\r\nb", "ünïcode ✓"];
        let mut b = TransitionsBuilder::new(&["user", "session"], 1, 1, 1, 0);
        for (k, name) in hostile.iter().enumerate() {
            b.push(&[name, "1"], k as u64, &[0.5], &[1.0], &[-1.0], &[])
                .unwrap();
        }
        let table = b.build();
        let mut out = Vec::new();
        table.write_to(&mut out).unwrap();
        let back = read(std::str::from_utf8(&out).unwrap()).unwrap();
        assert_eq!(
            back.len(),
            hostile.len(),
            "one row per step, whatever the names"
        );
        for (i, name) in hostile.iter().enumerate() {
            assert_eq!(back.ids(i), [name.to_string(), "1".to_string()]);
        }
    }
}
