//! The files a client may make the server open: only inside the folders the
//! operator named, after resolving symlinks; regular files only (no FIFO,
//! device or folder); sizes capped before reading; read once.
//!
//! Errors name the path the client gave and what is wrong with it, never the
//! file's contents and never where a path resolved to outside the folders.

use std::fs::{File, OpenOptions};
use std::io::Read;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::file_problem::FileProblem;

/// Folders files of one kind may be opened from.
#[derive(Debug, Clone)]
pub struct Folders {
    /// What the files are, for errors (`model`, `data`).
    kind: &'static str,
    roots: Vec<PathBuf>,
}

impl Folders {
    /// The folders `roots`, of files of this `kind` (`model`, `data`).
    pub fn new(kind: &'static str, roots: &[PathBuf]) -> Self {
        Self {
            kind,
            roots: roots.to_vec(),
        }
    }

    /// The error refusing the file the client named `given`.
    pub fn refuse(&self, given: &str, problem: FileProblem) -> Error {
        Error::File {
            kind: self.kind,
            given: given.to_owned(),
            problem,
        }
    }

    /// The folders that exist, resolved (they are resolved on every call, so
    /// a folder created after start is seen).
    fn canonical_roots(&self) -> Vec<PathBuf> {
        self.roots
            .iter()
            .filter_map(|r| std::fs::canonicalize(r).ok())
            .collect()
    }

    /// The file `given` names, resolved, if it lies inside one of the folders:
    /// an absolute path as it is, a relative one under each folder in turn.
    pub fn resolve(&self, given: &str) -> Result<PathBuf> {
        let roots = self.canonical_roots();
        let path = Path::new(given);
        let candidates: Vec<PathBuf> = if path.is_absolute() {
            vec![path.to_path_buf()]
        } else {
            self.roots.iter().map(|r| r.join(path)).collect()
        };
        let mut outside = false;
        for c in candidates {
            let Ok(real) = std::fs::canonicalize(&c) else {
                continue;
            };
            if roots.iter().any(|r| real.starts_with(r)) {
                return Ok(real);
            }
            outside = true;
        }
        Err(self.refuse(
            given,
            if outside {
                FileProblem::OutsideFolders
            } else {
                FileProblem::NotFound
            },
        ))
    }

    /// Opens the resolved file `real` (named `given` by the client): a
    /// regular file of at most `limit` bytes. Opened without blocking (a FIFO
    /// swapped in after resolving does not hang the server) and checked on
    /// the open descriptor; the reader stops at `limit + 1` bytes whatever
    /// happens to the file meanwhile.
    pub fn open(&self, real: &Path, given: &str, limit: u64) -> Result<std::io::Take<File>> {
        let mut options = OpenOptions::new();
        options.read(true);
        #[cfg(unix)]
        {
            use std::os::unix::fs::OpenOptionsExt;
            options.custom_flags(libc::O_NONBLOCK);
        }
        let file = options
            .open(real)
            .map_err(|_| self.refuse(given, FileProblem::Unreadable))?;
        let meta = file
            .metadata()
            .map_err(|_| self.refuse(given, FileProblem::Unreadable))?;
        if !meta.is_file() {
            return Err(self.refuse(given, FileProblem::NotRegular));
        }
        if meta.len() > limit {
            return Err(self.refuse(given, FileProblem::TooLarge { limit }));
        }
        Ok(file.take(limit.saturating_add(1)))
    }

    /// [`Folders::resolve`], [`Folders::open`] and the whole file, read once.
    pub fn read(&self, given: &str, limit: u64) -> Result<(PathBuf, Vec<u8>)> {
        let real = self.resolve(given)?;
        let mut reader = self.open(&real, given, limit)?;
        let mut bytes = Vec::new();
        reader
            .read_to_end(&mut bytes)
            .map_err(|_| self.refuse(given, FileProblem::Unreadable))?;
        if bytes.len() as u64 > limit {
            return Err(self.refuse(given, FileProblem::TooLarge { limit }));
        }
        Ok((real, bytes))
    }

    /// Files under the folders (at most `depth` levels down) whose name ends
    /// in `.ext`, resolved inside the folders, sorted; with the path relative
    /// to their folder for display.
    pub fn list(&self, ext: &str, depth: usize) -> Vec<(PathBuf, String)> {
        let roots = self.canonical_roots();
        let mut out = Vec::new();
        for root in &self.roots {
            let mut files = Vec::new();
            find_files(root, ext, depth, &mut files);
            for f in files {
                let Ok(real) = std::fs::canonicalize(&f) else {
                    continue;
                };
                if roots.iter().any(|r| real.starts_with(r)) {
                    let shown = f
                        .strip_prefix(root)
                        .unwrap_or(&f)
                        .to_string_lossy()
                        .into_owned();
                    out.push((real, shown));
                }
            }
        }
        out
    }
}

/// Files under `dir` (at most `depth` levels down) whose name ends in `ext`,
/// sorted.
fn find_files(dir: &Path, ext: &str, depth: usize, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut paths: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    paths.sort();
    for p in paths {
        if p.is_dir() {
            if depth > 0 {
                find_files(&p, ext, depth - 1, out);
            }
        } else if p.extension().is_some_and(|e| e == ext) {
            out.push(p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem(e: Error) -> FileProblem {
        match e {
            Error::File { problem, .. } => problem,
            other => panic!("{other}"),
        }
    }

    #[test]
    fn only_regular_files_inside_the_folders_open() {
        let dir = tempfile::tempdir().unwrap();
        let inside = dir.path().join("models");
        std::fs::create_dir(&inside).unwrap();
        std::fs::write(inside.join("ok.bin"), b"12345").unwrap();
        let secret = dir.path().join("secret.txt");
        std::fs::write(&secret, b"do not show").unwrap();
        #[cfg(unix)]
        std::os::unix::fs::symlink(&secret, inside.join("link.bin")).unwrap();
        let f = Folders::new("model", std::slice::from_ref(&inside));
        let (_, bytes) = f.read("ok.bin", 100).unwrap();
        assert_eq!(bytes, b"12345");
        let abs = inside.join("ok.bin");
        assert!(
            f.read(abs.to_str().unwrap(), 100).is_ok(),
            "an absolute path inside"
        );
        assert_eq!(
            problem(f.read("ok.bin", 4).unwrap_err()),
            FileProblem::TooLarge { limit: 4 }
        );
        assert_eq!(
            problem(f.read("missing.bin", 100).unwrap_err()),
            FileProblem::NotFound
        );
        assert_eq!(
            problem(f.read(secret.to_str().unwrap(), 100).unwrap_err()),
            FileProblem::OutsideFolders
        );
        assert_eq!(
            problem(f.read("../secret.txt", 100).unwrap_err()),
            FileProblem::OutsideFolders
        );
        #[cfg(unix)]
        {
            let e = f.read("link.bin", 100).unwrap_err();
            let text = e.to_string();
            assert!(
                text.contains("link.bin") && !text.contains("do not show"),
                "{text}"
            );
            assert!(
                !text.contains("secret.txt"),
                "the resolved path stays hidden: {text}"
            );
            assert_eq!(problem(e), FileProblem::OutsideFolders);
            assert_eq!(
                problem(f.read("/dev/zero", 100).unwrap_err()),
                FileProblem::OutsideFolders
            );
        }
        std::fs::create_dir(inside.join("sub.bin")).unwrap();
        assert_eq!(
            problem(f.read("sub.bin", 100).unwrap_err()),
            FileProblem::NotRegular
        );
        let listed: Vec<String> = f.list("bin", 2).into_iter().map(|(_, s)| s).collect();
        assert_eq!(listed, ["ok.bin"], "the symlink outside is not listed");
    }

    #[cfg(unix)]
    #[test]
    fn a_fifo_is_refused_without_blocking() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("x.bin");
        // mkfifo(3), not the program: a child process would hold a copy of
        // every descriptor other tests have open (a database's flock among
        // them) until it execs.
        rustix::fs::mkfifoat(rustix::fs::CWD, &fifo, rustix::fs::Mode::RUSR).unwrap();
        let f = Folders::new("model", &[dir.path().to_path_buf()]);
        let started = std::time::Instant::now();
        assert_eq!(
            problem(f.read("x.bin", 100).unwrap_err()),
            FileProblem::NotRegular
        );
        assert!(started.elapsed() < std::time::Duration::from_secs(2));
    }
}
