//! The writer: a [`Transitions`] table as CSV (shortest round-trip numbers, so reading it
//! back gives the same bits), and [`write_atomic`], which never leaves half a file.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use super::table::Transitions;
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
        let mut out = csv::WriterBuilder::new().flexible(true).from_writer(w);
        let mut record: Vec<String> = self.id_columns.clone();
        record.push("t".into());
        record.extend((0..self.dims.state).map(|i| format!("s{i}")));
        record.extend((0..self.dims.input).map(|i| format!("u{i}")));
        record.extend((0..self.dims.action).map(|i| format!("a{i}")));
        record.extend((0..self.dims.next_state).map(|i| format!("next_s{i}")));
        out.write_record(&record)?;
        for i in 0..self.len() {
            record.clear();
            record.extend(self.ids(i).iter().cloned());
            record.push(self.t[i].to_string());
            // `{:?}` is Rust's shortest round-trip form and keeps a `.0`.
            record.extend(
                self.state(i)
                    .iter()
                    .chain(self.input(i))
                    .chain(self.action(i))
                    .chain(self.next_state(i))
                    .map(|v| format!("{v:?}")),
            );
            out.write_record(&record)?;
        }
        out.flush()
    }
}

/// Writes a file atomically: the content goes to a temporary sibling that is
/// flushed, synced and renamed over `path`, so readers never see half a file.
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
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    let result = (|| {
        let file = File::create(&tmp)?;
        let mut w = BufWriter::new(file);
        write(&mut w)?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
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
