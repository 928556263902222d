//! A throwaway PostgreSQL server for a test: its own cluster in a temporary
//! folder, on a free loopback port and a unix socket in that folder, stopped
//! and deleted on drop ([`Postgres`]).
//!
//! PostgreSQL refuses to run as root, and CI runs as root: the cluster is
//! then the `postgres` user's (`runuser`), in a folder handed to it. The
//! server's binaries are Debian's (`/usr/lib/postgresql/<version>/bin`, the
//! newest), or `$CTELEOP_PG_BIN`.
//!
//! ```no_run
//! let Some(pg) = teleop_testkit::postgres("my test") else { return };
//! pg.psql("postgres", "CREATE DATABASE calib").unwrap();
//! pg.restart_fast().unwrap(); // pg_ctl restart -m fast
//! assert_eq!(pg.psql("calib", "SELECT 1").unwrap(), "1");
//! ```

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// The environment variable naming the folder of PostgreSQL's server binaries
/// (`initdb`, `pg_ctl`, `psql`), when they are not Debian's.
pub const PG_BIN_ENV: &str = "CTELEOP_PG_BIN";

/// A running throwaway PostgreSQL server (superuser `postgres`, trusted on its
/// socket; over loopback every role needs its password).
#[derive(Debug)]
pub struct Postgres {
    bin: PathBuf,
    dir: PathBuf,
    port: u16,
    /// Whether this process is root, so that the server runs as `postgres`.
    as_postgres: bool,
}

/// The newest PostgreSQL's binaries: `$CTELEOP_PG_BIN`, else Debian's.
fn find_bin() -> Result<PathBuf, String> {
    if let Some(dir) = std::env::var_os(PG_BIN_ENV) {
        return Ok(PathBuf::from(dir));
    }
    let mut found: Vec<(u32, PathBuf)> = std::fs::read_dir("/usr/lib/postgresql")
        .map_err(|e| {
            format!("no PostgreSQL server in /usr/lib/postgresql ({e}); set {PG_BIN_ENV}")
        })?
        .filter_map(|e| {
            let e = e.ok()?;
            let version = e.file_name().to_str()?.parse().ok()?;
            let bin = e.path().join("bin");
            bin.join("initdb").is_file().then_some((version, bin))
        })
        .collect();
    found.sort();
    found
        .pop()
        .map(|(_, bin)| bin)
        .ok_or_else(|| format!("no initdb under /usr/lib/postgresql/*/bin; set {PG_BIN_ENV}"))
}

fn run(mut cmd: Command) -> Result<Output, String> {
    let shown = format!("{cmd:?}");
    let out = cmd.output().map_err(|e| format!("{shown}: {e}"))?;
    if out.status.success() {
        Ok(out)
    } else {
        Err(format!(
            "{shown}: {}\n{}{}",
            out.status,
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ))
    }
}

/// Runs `pg_ctl`, whose server keeps any pipe it inherits open: its output
/// goes nowhere (the server's log is `server.log`), and its failure is told
/// with that log's end.
fn run_pg_ctl(mut cmd: Command, log: &Path) -> Result<(), String> {
    let shown = format!("{cmd:?}");
    let status = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map_err(|e| format!("{shown}: {e}"))?;
    if status.success() {
        return Ok(());
    }
    let text = std::fs::read_to_string(log).unwrap_or_default();
    let tail: Vec<&str> = text.lines().rev().take(10).collect();
    Err(format!(
        "{shown}: {status}\n{}",
        tail.into_iter().rev().collect::<Vec<_>>().join("\n")
    ))
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
}

/// A free loopback port (bound, then released for the server to take).
fn free_port() -> Result<u16, String> {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .map_err(|e| format!("no free loopback port: {e}"))
}

impl Postgres {
    /// Creates a cluster in a new folder under `/tmp` (short: a unix socket's
    /// path must stay under 108 bytes) and starts its server; `Err` says what
    /// is missing or what failed.
    pub fn start() -> Result<Self, String> {
        Self::start_with(false)
    }

    /// [`Self::start`], with every commit flushed to disk as a production
    /// server does (`fsync` on; the tests' servers skip it), for measurements.
    pub fn start_durable() -> Result<Self, String> {
        Self::start_with(true)
    }

    fn start_with(durable: bool) -> Result<Self, String> {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let bin = find_bin()?;
        let dir = PathBuf::from(format!(
            "/tmp/ctpg.{}.{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let pg = Self {
            bin,
            dir,
            port: free_port()?,
            as_postgres: is_root(),
        };
        if pg.as_postgres {
            let mut chown = Command::new("chown");
            chown.arg("postgres:postgres").arg(&pg.dir);
            run(chown)?;
        }
        let data = pg.dir.join("data");
        let mut initdb = pg.server_command("initdb");
        initdb
            .arg("-D")
            .arg(&data)
            // The superuser on the socket without a password; every role over
            // TCP with its password (so that a wrong one is refused).
            .args([
                "-U",
                "postgres",
                "--auth-local=trust",
                "--auth-host=scram-sha-256",
            ])
            .args(["-E", "UTF8"])
            .args(["--locale=C.UTF-8", "--no-sync"]);
        run(initdb)?;
        let options = format!(
            "-k {} -p {} -c listen_addresses=127.0.0.1 -c fsync={}",
            pg.dir.display(),
            pg.port,
            if durable { "on" } else { "off" }
        );
        let mut start = pg.server_command("pg_ctl");
        start
            .arg("-D")
            .arg(&data)
            .arg("-l")
            .arg(pg.dir.join("server.log"))
            .args(["-w", "-t", "30", "-o", &options, "start"]);
        run_pg_ctl(start, &pg.dir.join("server.log"))?;
        Ok(pg)
    }

    /// `program` of the server's binaries, run as `postgres` when this is root
    /// (from `/`, which that user may read).
    fn server_command(&self, program: &str) -> Command {
        let path = self.bin.join(program);
        let mut cmd = if self.as_postgres {
            let mut c = Command::new("runuser");
            c.args(["-u", "postgres", "--"]).arg(path);
            c
        } else {
            Command::new(path)
        };
        cmd.current_dir("/");
        cmd
    }

    /// The loopback port it listens on.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// The folder of its unix socket (`.s.PGSQL.<port>`).
    pub fn socket_dir(&self) -> &Path {
        &self.dir
    }

    /// A `postgres://` URL of `user` (and `password`, if any) on loopback to `db`.
    pub fn url(&self, user: &str, password: Option<&str>, db: &str) -> String {
        let auth = match password {
            Some(p) => format!("{user}:{p}"),
            None => user.to_string(),
        };
        format!("postgres://{auth}@127.0.0.1:{}/{db}", self.port)
    }

    /// Runs `sql` as the superuser on `db` over the socket; its output,
    /// unaligned and trimmed (`psql -At`).
    pub fn psql(&self, db: &str, sql: &str) -> Result<String, String> {
        let mut psql = Command::new(self.bin.join("psql"));
        psql.arg("-h")
            .arg(&self.dir)
            .args(["-p", &self.port.to_string(), "-U", "postgres", "-d", db])
            .args(["-v", "ON_ERROR_STOP=1", "-At", "-c", sql]);
        let out = run(psql)?;
        Ok(String::from_utf8_lossy(&out.stdout).trim().to_string())
    }

    /// `pg_ctl restart -m fast`: every connection is cut, the server comes back
    /// on the same port. How long it took.
    pub fn restart_fast(&self) -> Result<Duration, String> {
        let t = Instant::now();
        let mut restart = self.server_command("pg_ctl");
        restart
            .arg("-D")
            .arg(self.dir.join("data"))
            .args(["-m", "fast", "-w", "-t", "30", "restart"]);
        run_pg_ctl(restart, &self.dir.join("server.log"))?;
        Ok(t.elapsed())
    }
}

impl Drop for Postgres {
    fn drop(&mut self) {
        let mut stop = self.server_command("pg_ctl");
        stop.arg("-D")
            .arg(self.dir.join("data"))
            .args(["-m", "immediate", "-w", "stop"]);
        let _ = run_pg_ctl(stop, &self.dir.join("server.log"));
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_throwaway_server_answers_survives_a_fast_restart_and_is_gone_after() {
        let Some(pg) = crate::postgres("the throwaway PostgreSQL harness") else {
            return;
        };
        assert_eq!(pg.psql("postgres", "SELECT 1 + 1").unwrap(), "2");
        pg.psql("postgres", "CREATE ROLE teleop LOGIN PASSWORD 'pw'")
            .unwrap();
        pg.psql("postgres", "CREATE DATABASE calib OWNER teleop")
            .unwrap();
        pg.psql(
            "calib",
            "CREATE TABLE t (x INTEGER); INSERT INTO t VALUES (7)",
        )
        .unwrap();
        let took = pg.restart_fast().unwrap();
        assert!(took < Duration::from_secs(30), "{took:?}");
        assert_eq!(pg.psql("calib", "SELECT x FROM t").unwrap(), "7");
        // A wrong statement is an error naming what the server said.
        let err = pg.psql("calib", "SELECT * FROM absent").unwrap_err();
        assert!(err.contains("absent"), "{err}");
        assert!(
            pg.url("teleop", Some("pw"), "calib")
                .ends_with(&format!(":{}/calib", pg.port()))
        );
        let dir = pg.socket_dir().to_path_buf();
        assert!(dir.join(format!(".s.PGSQL.{}", pg.port())).exists());
        drop(pg);
        assert!(!dir.exists(), "the cluster's folder is deleted");
    }
}
