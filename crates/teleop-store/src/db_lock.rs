//! One writer per database file, whatever path names it: an exclusive
//! `flock` on the database file itself, not on a file beside the path (a
//! symlink or a hard link to the database used to start a second writer,
//! issue 27).
//!
//! POSIX releases every `fcntl` lock a process holds on a file when the
//! process closes *any* descriptor of that file, and SQLite's own locks are
//! `fcntl` locks. So the descriptor this lock is held on is opened before
//! any SQLite connection of the store and closed only after the last one
//! (the writer, the checkpointer, the readers the store hands out hold an
//! [`Arc`] of it); and a second [`DbLock::acquire`] of a file this process
//! already holds is refused from a process-wide table, without opening (and
//! then closing) another descriptor of it. On Linux `flock` and `fcntl`
//! locks do not interact, so SQLite's locking is otherwise untouched.

use std::collections::HashMap;
use std::fs::{File, OpenOptions, TryLockError};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::sync::{Arc, LazyLock, Mutex, Weak};

use crate::error::{Error, Result};

/// A file's identity: device and inode.
type FileId = (u64, u64);

/// The database files this process holds, by identity.
static HELD: LazyLock<Mutex<HashMap<FileId, Weak<DbLock>>>> =
    LazyLock::new(|| Mutex::new(HashMap::new()));

/// The exclusive lock of one database file, released when the last [`Arc`]
/// of it is dropped.
#[derive(Debug)]
pub(crate) struct DbLock {
    id: FileId,
    /// The locked descriptor (`None` only while dropping).
    file: Option<File>,
    /// The `<db>.lock` file the versions before schema 4 locked, also held
    /// when it exists, so that an older server on the same path is excluded.
    _legacy: Option<File>,
    /// Descriptors of this file opened by a refused [`DbLock::acquire`] that
    /// raced with this one: closing them would drop SQLite's locks, so they
    /// are closed with this lock.
    spare: Mutex<Vec<File>>,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn in_use(path: &Path) -> Error {
    Error::DatabaseInUse {
        path: path.to_path_buf(),
    }
}

/// The lock file of the versions before schema 4.
fn legacy_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".lock");
    path.with_file_name(name)
}

impl DbLock {
    /// Locks the database file at `path` (creating an empty file if there is
    /// none): [`Error::DatabaseInUse`] when this process or another holds it.
    pub(crate) fn acquire(path: &Path) -> Result<Arc<Self>> {
        // Held throughout, so that no other thread opens or closes a
        // descriptor of a held file meanwhile.
        let mut held = HELD.lock().map_err(|_| Error::Poisoned)?;
        held.retain(|_, w| w.strong_count() > 0);
        if let Ok(meta) = std::fs::metadata(path)
            && held.contains_key(&(meta.dev(), meta.ino()))
        {
            return Err(in_use(path));
        }
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(io(path))?;
        let meta = file.metadata().map_err(io(path))?;
        let id = (meta.dev(), meta.ino());
        if let Some(other) = held.get(&id).and_then(Weak::upgrade) {
            // The path was replaced by a held file since the check above.
            if let Ok(mut spare) = other.spare.lock() {
                spare.push(file);
            } else {
                std::mem::forget(file);
            }
            return Err(in_use(path));
        }
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => return Err(in_use(path)),
            Err(TryLockError::Error(e)) => return Err(io(path)(e)),
        }
        let legacy_file = legacy_path(path);
        let legacy = match OpenOptions::new().write(true).open(&legacy_file) {
            Ok(f) => match f.try_lock() {
                Ok(()) => Some(f),
                Err(TryLockError::WouldBlock) => return Err(in_use(path)),
                Err(TryLockError::Error(e)) => return Err(io(&legacy_file)(e)),
            },
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(e) => return Err(io(&legacy_file)(e)),
        };
        let lock = Arc::new(Self {
            id,
            file: Some(file),
            _legacy: legacy,
            spare: Mutex::new(Vec::new()),
        });
        held.insert(id, Arc::downgrade(&lock));
        Ok(lock)
    }
}

impl Drop for DbLock {
    fn drop(&mut self) {
        // Forgotten and closed under the table's lock, so that no acquire
        // sees the file free while its descriptor is still open.
        let held = HELD.lock();
        if let Ok(mut held) = held {
            if held.get(&self.id).is_some_and(|w| w.strong_count() == 0) {
                held.remove(&self.id);
            }
            drop(self.file.take());
            drop(held);
        } else {
            drop(self.file.take());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_is_locked_once_by_any_of_its_names() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("a.db");
        let first = DbLock::acquire(&db).unwrap();
        let sym = dir.path().join("sym.db");
        std::os::unix::fs::symlink(&db, &sym).unwrap();
        let hard = dir.path().join("hard.db");
        std::fs::hard_link(&db, &hard).unwrap();
        for name in [&db, &sym, &hard] {
            assert!(
                matches!(DbLock::acquire(name), Err(Error::DatabaseInUse { .. })),
                "{}",
                name.display()
            );
        }
        // Another file is free; the file is free again once released.
        let other = DbLock::acquire(&dir.path().join("b.db")).unwrap();
        drop(first);
        let again = DbLock::acquire(&hard).unwrap();
        drop((again, other));
    }
}
