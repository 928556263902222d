//! `cteleop serve`: the live step server.

use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use teleop_server::{Durability, ServeConfig, TOKEN_ENV};

#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum DurabilityArg {
    /// WAL + synchronous=NORMAL: survives a killed server, not power loss.
    Normal,
    /// WAL + synchronous=FULL: an fsync per feedback, survives power loss.
    Full,
}

/// Arguments of `cteleop serve`.
#[derive(Debug, Args)]
pub(crate) struct ServeArgs {
    /// Address to listen on (port 0 picks a free port, printed at start).
    #[arg(long, default_value = "127.0.0.1:8787")]
    addr: SocketAddr,
    /// Every user's calibration (default cteleop.db: one server per SQLite
    /// file; any number on one PostgreSQL database).
    #[command(flatten)]
    store: crate::store_arg::StoreArg,
    /// Allow a non-loopback address (also needs an access token).
    #[arg(long)]
    allow_remote: bool,
    /// Access token checked on every request (default: $CTELEOP_TOKEN). Prefer
    /// --token-file: a command line is visible to every user of the machine.
    #[arg(long, conflicts_with = "token_file")]
    token: Option<String>,
    /// File whose first line is the access token.
    #[arg(long, value_name = "FILE")]
    token_file: Option<PathBuf>,
    /// Another host name (or name:port) requests may be addressed to, e.g. a
    /// TLS proxy's (repeatable). Loopback names with the bound port are always allowed.
    #[arg(long = "allow-host", value_name = "HOST")]
    allow_hosts: Vec<String>,
    /// How hard each acknowledged feedback is pushed to disk.
    #[arg(long, value_enum, default_value = "normal")]
    durability: DurabilityArg,
    /// Sustained WebSocket messages per second per connection.
    #[arg(long, default_value_t = 5000.0)]
    max_rate: f64,
    /// Steps between calibrator snapshots in the database, at least (a large
    /// calibrator state waits longer).
    #[arg(long, default_value_t = teleop_server::DEFAULT_SNAPSHOT_EVERY)]
    snapshot_every: u64,
    /// Cap on the database's WAL file, in bytes (at least 1 MiB): past half
    /// of it, a checkpoint empties the WAL while commits wait.
    #[arg(long, default_value_t = teleop_server::DEFAULT_MAX_WAL_BYTES)]
    max_wal_bytes: u64,
    /// Folder controllers may be opened from, by sessions and the web UI
    /// (repeatable; default out/models). Nothing outside these folders is opened.
    #[arg(long = "models", value_name = "DIR")]
    models: Vec<PathBuf>,
    /// Folder of transitions CSVs the web UI's label mode may replay
    /// (repeatable; default out).
    #[arg(long = "data", value_name = "DIR")]
    data: Vec<PathBuf>,
    /// Folder the web UI's label mode writes labelled CSVs and costs to.
    #[arg(long, value_name = "DIR", default_value = "labels")]
    labels: PathBuf,
    /// Bytes the files in the labels folder may take: a label save that would go over is
    /// refused and writes nothing (default 1 GiB).
    #[arg(long, value_name = "BYTES", default_value_t = teleop_server::DEFAULT_LABELS_QUOTA)]
    labels_quota: u64,
    /// Serve the HTTP/WebSocket API only, without the web UI.
    #[arg(long)]
    no_ui: bool,
    /// Largest controller file opened, in bytes.
    #[arg(long, default_value_t = 64 << 20)]
    max_model_bytes: u64,
    /// Largest transitions CSV read, in bytes.
    #[arg(long, default_value_t = 256 << 20)]
    max_data_bytes: u64,
    /// Most rows of a transitions CSV read.
    #[arg(long, default_value_t = 200_000)]
    max_data_rows: usize,
    /// Sessions kept in memory; the least recently used idle one is evicted
    /// beyond this (it reopens from the database bit for bit).
    #[arg(long, default_value_t = 256)]
    max_sessions: usize,
    /// Open HTTP connections (and, separately, WebSockets) at once.
    #[arg(long, default_value_t = 128)]
    max_connections: usize,
    /// Seconds a client has to send a request's headers (also ends idle
    /// keep-alive connections).
    #[arg(long, default_value_t = 10.0)]
    header_timeout: f64,
    /// Seconds a WebSocket may stay silent before it is closed.
    #[arg(long, default_value_t = 60.0)]
    idle_timeout: f64,
    /// Seconds a connection's writes may make no progress (a client that does
    /// not read what it is sent) before it is closed.
    #[arg(long, default_value_t = 10.0)]
    send_timeout: f64,
    /// Transitions CSV of the controllers' training population: a session
    /// that adapts (its open request's "adapt") replays a share of it in
    /// every round, so it does not forget what its user has not shown it
    /// yet. Each controller replays its first state, input and action
    /// columns (a simulator's population with an extra state column fits).
    #[arg(long, value_name = "FILE")]
    adapt_replay: Option<PathBuf>,
}

fn seconds(name: &str, s: f64) -> Result<Duration> {
    if !(s.is_finite() && s > 0.0 && s <= 86_400.0) {
        bail!("--{name} must be a number of seconds in (0, 86400], got {s}");
    }
    Ok(Duration::from_secs_f64(s))
}

fn token(args: &ServeArgs) -> Result<Option<String>> {
    if let Some(path) = &args.token_file {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading the token file {}", path.display()))?;
        let t = text.lines().next().unwrap_or("").trim().to_string();
        if t.is_empty() {
            bail!("{}: the token file is empty", path.display());
        }
        return Ok(Some(t));
    }
    Ok(args
        .token
        .clone()
        .or_else(|| std::env::var(TOKEN_ENV).ok().filter(|t| !t.is_empty())))
}

pub(crate) fn run(args: ServeArgs) -> Result<()> {
    let or_default = |dirs: &[PathBuf], default: &str| {
        if dirs.is_empty() {
            vec![PathBuf::from(default)]
        } else {
            dirs.to_vec()
        }
    };
    let db = args
        .store
        .resolve(Some("cteleop.db"))?
        .context("--db: no store")?;
    let shown = db.to_string();
    let adapt_replay = match &args.adapt_replay {
        Some(path) => {
            let t = teleop_data::Transitions::read_csv(path)
                .with_context(|| format!("--adapt-replay {}", path.display()))?;
            // Every value a controller would replay, checked before serving:
            // a session opened later can then be refused only for too few
            // columns.
            let d = t.dims();
            let all = teleop_model::PredictorDims {
                state: d.state,
                input: d.input,
                action: d.action,
            };
            teleop_store::replay_rows_for(&t, all)
                .with_context(|| format!("--adapt-replay {}", path.display()))?;
            Some(std::sync::Arc::new(t))
        }
        None => None,
    };
    let config = ServeConfig {
        adapt_replay,
        addr: args.addr,
        db,
        allow_remote: args.allow_remote,
        token: token(&args)?,
        allowed_hosts: args.allow_hosts.clone(),
        models: or_default(&args.models, "out/models"),
        data: or_default(&args.data, "out"),
        labels: args.labels.clone(),
        labels_quota: args.labels_quota,
        ui: !args.no_ui,
        durability: match args.durability {
            DurabilityArg::Normal => Durability::Normal,
            DurabilityArg::Full => Durability::Full,
        },
        max_model_bytes: args.max_model_bytes,
        max_data_bytes: args.max_data_bytes,
        max_data_rows: args.max_data_rows,
        max_sessions: args.max_sessions,
        max_connections: args.max_connections,
        header_timeout: seconds("header-timeout", args.header_timeout)?,
        idle_timeout: seconds("idle-timeout", args.idle_timeout)?,
        send_timeout: seconds("send-timeout", args.send_timeout)?,
        max_messages_per_second: args.max_rate,
        snapshot_every: args.snapshot_every,
        max_wal_bytes: args.max_wal_bytes,
        ..ServeConfig::default()
    }
    .check()?;
    let ui = config.config().ui;
    teleop_server::serve_blocking(config, |addr| {
        let page = if ui {
            format!("; web UI at http://{addr}/")
        } else {
            String::new()
        };
        println!("listening on http://{addr} (database {shown}{page})");
        let _ = std::io::stdout().flush();
    })
    .context("serving")
}
