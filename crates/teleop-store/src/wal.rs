//! WAL checkpoints off the commit path, and the WAL kept under a cap.
//!
//! Passive checkpoints never block the writer, but under a sustained stream
//! (a commit every millisecond) they never catch up with it either: SQLite
//! only rewinds the WAL when a write starts with every frame copied back, so
//! the file grew about 8 MiB/s at 1 kHz, without end (issue 27). So the
//! checkpoint thread watches the file: once it passes a quarter of the cap, a
//! TRUNCATE checkpoint copies the rest back and empties it. That checkpoint
//! holds the write lock while it runs (a commit waits through its busy
//! timeout meanwhile); as the passive checkpoints between have already
//! copied most frames, it is short. `journal_size_limit` also cuts the file
//! down whenever SQLite rewinds it by itself. Should the thread fall behind
//! (starved on a loaded machine), a commit that leaves the WAL past three
//! quarters of the cap empties it itself before it returns, waiting for the
//! checkpoint: at the cap, commits slow down rather than the file grow.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use rusqlite::Connection;

use crate::db_lock::DbLock;
use crate::error::{Error, Result};

/// Default cap on the WAL file, bytes.
pub const DEFAULT_MAX_WAL_BYTES: u64 = 64 << 20;

/// Smallest cap accepted: a commit with a large calibrator snapshot writes
/// megabytes at once.
pub const MIN_MAX_WAL_BYTES: u64 = 1 << 20;

/// How often the thread looks at the WAL's size: at 1 kHz the WAL grows
/// about 80 KiB in this time.
const TICK: Duration = Duration::from_millis(10);

/// The background WAL checkpoint thread of [`crate::Store::checkpointer`];
/// stops (after a last checkpoint) when dropped.
#[derive(Debug)]
pub struct Checkpointer {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Drop for Checkpointer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The size the checkpoint thread empties the WAL at: a quarter of the cap,
/// so that what is written between two looks, and the checkpoint's own
/// wait, stay well under the cap.
pub(crate) fn truncate_at(max_wal_bytes: u64) -> u64 {
    max_wal_bytes / 4
}

/// The size at which a commit empties the WAL itself, the checkpoint thread
/// having fallen behind: three quarters of the cap, so that one more commit
/// (a snapshot of a few hundred KiB at most under the smallest cap) fits.
pub(crate) fn backstop_at(max_wal_bytes: u64) -> u64 {
    max_wal_bytes / 4 * 3
}

/// The WAL file of `conn`'s database: SQLite names it after the database's
/// full path (symlinks resolved), which the connection knows.
pub(crate) fn wal_path(conn: &Connection, db: &Path) -> PathBuf {
    PathBuf::from(format!(
        "{}-wal",
        conn.path()
            .map_or_else(|| db.to_string_lossy().into_owned(), str::to_owned)
    ))
}

/// Starts the checkpoint thread on its own connection to `db`: passive
/// checkpoints every `every`, a TRUNCATE one whenever the WAL passes
/// [`truncate_at`]. The thread holds `lock` until its connection is closed
/// (see [`crate::db_lock`]).
pub(crate) fn start(
    db: &Path,
    lock: Option<Arc<DbLock>>,
    every: Duration,
    max_wal_bytes: u64,
) -> Result<Checkpointer> {
    let conn = Connection::open(db)?;
    // The TRUNCATE checkpoint waits this long for the writer's transaction
    // and for readers; a busy checkpoint is retried at the next tick.
    conn.busy_timeout(Duration::from_millis(100))?;
    let limit = i64::try_from(truncate_at(max_wal_bytes)).unwrap_or(i64::MAX);
    conn.pragma_update(None, "journal_size_limit", limit)?;
    let wal = wal_path(&conn, db);
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let thread = std::thread::Builder::new()
        .name("wal-checkpoint".into())
        .spawn(move || {
            let tick = TICK.min(every);
            let mut waited = Duration::ZERO;
            let threshold = truncate_at(max_wal_bytes);
            while !flag.load(Ordering::Relaxed) {
                std::thread::sleep(tick);
                waited += tick;
                let size = std::fs::metadata(&wal).map_or(0, |m| m.len());
                // Busy or failed checkpoints are retried at the next tick.
                if size >= threshold {
                    // The passive pass copies (and syncs) nearly every frame
                    // without blocking the writer; the TRUNCATE one, which
                    // blocks it, is then left only what came in meanwhile.
                    let _ = conn.query_row("PRAGMA wal_checkpoint(PASSIVE)", [], |_| Ok(()));
                    let _ = conn.query_row("PRAGMA wal_checkpoint(TRUNCATE)", [], |_| Ok(()));
                    waited = Duration::ZERO;
                } else if waited >= every {
                    waited = Duration::ZERO;
                    let _ = conn.query_row("PRAGMA wal_checkpoint(PASSIVE)", [], |_| Ok(()));
                }
            }
            let _ = conn.query_row("PRAGMA wal_checkpoint(PASSIVE)", [], |_| Ok(()));
            // The connection first, then the lock (POSIX locks, see db_lock).
            drop(conn);
            drop(lock);
        })
        .map_err(|source| Error::Io {
            path: db.to_path_buf(),
            source,
        })?;
    Ok(Checkpointer {
        stop,
        thread: Some(thread),
    })
}
