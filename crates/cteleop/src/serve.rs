//! `cteleop serve`: the live step server.

use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use teleop_server::{Durability, ServeConfig, TOKEN_ENV, UiConfig};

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
    /// SQLite database holding every user's calibration.
    #[arg(long, default_value = "cteleop.db")]
    db: PathBuf,
    /// Allow a non-loopback address (also needs an access token).
    #[arg(long)]
    allow_remote: bool,
    /// Access token checked on every request (default: $CTELEOP_TOKEN).
    #[arg(long)]
    token: Option<String>,
    /// How hard each acknowledged feedback is pushed to disk.
    #[arg(long, value_enum, default_value = "normal")]
    durability: DurabilityArg,
    /// Sustained WebSocket messages per second per connection.
    #[arg(long, default_value_t = 5000.0)]
    max_rate: f64,
    /// Steps between calibrator snapshots in the database.
    #[arg(long, default_value_t = teleop_server::DEFAULT_SNAPSHOT_EVERY)]
    snapshot_every: u64,
    /// Folder of controllers listed in the web UI (repeatable; default out/models).
    #[arg(long = "models", value_name = "DIR")]
    models: Vec<PathBuf>,
    /// Folder of transitions CSVs the web UI's label mode can replay
    /// (repeatable; default out).
    #[arg(long = "data", value_name = "DIR")]
    data: Vec<PathBuf>,
    /// Folder the web UI's label mode writes labelled CSVs and costs to.
    #[arg(long, value_name = "DIR", default_value = "labels")]
    labels: PathBuf,
}

pub(crate) fn run(args: ServeArgs) -> Result<()> {
    let token = args
        .token
        .or_else(|| std::env::var(TOKEN_ENV).ok().filter(|t| !t.is_empty()));
    let config = ServeConfig {
        addr: args.addr,
        db: args.db.clone(),
        allow_remote: args.allow_remote,
        token,
        durability: match args.durability {
            DurabilityArg::Normal => Durability::Normal,
            DurabilityArg::Full => Durability::Full,
        },
        max_messages_per_second: args.max_rate,
        snapshot_every: args.snapshot_every,
        ..ServeConfig::default()
    }
    .check()?;
    let or_default = |dirs: Vec<PathBuf>, default: &str| {
        if dirs.is_empty() {
            vec![PathBuf::from(default)]
        } else {
            dirs
        }
    };
    let ui = UiConfig {
        models: or_default(args.models, "out/models"),
        data: or_default(args.data, "out"),
        labels: args.labels,
    };
    teleop_server::serve_blocking(config, Some(ui), |addr| {
        println!(
            "listening on http://{addr} (database {}; web UI at http://{addr}/)",
            args.db.display()
        );
        let _ = std::io::stdout().flush();
    })
    .context("serving")
}
