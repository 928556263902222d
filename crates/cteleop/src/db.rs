//! `cteleop db`: the calibration store's own chores.

use std::path::PathBuf;

use clap::{Args, Subcommand};

#[derive(Debug, Args)]
pub(crate) struct DbArgs {
    #[command(subcommand)]
    command: DbCommand,
}

#[derive(Debug, Subcommand)]
enum DbCommand {
    /// Copy every session, step, query and snapshot of a SQLite file into a
    /// PostgreSQL database, in one transaction (the file is only read; a
    /// session the target already has refuses the whole copy).
    Copy(CopyArgs),
}

#[derive(Debug, Args)]
struct CopyArgs {
    /// The SQLite file (`cteleop serve --db`), of the current schema.
    #[arg(long, value_name = "FILE")]
    from: PathBuf,
    /// The database: `postgres://user[:password]@host:port/dbname` (default:
    /// $CTELEOP_DB; the password may instead come from PGPASSWORD).
    #[arg(long, value_name = "URL")]
    to: Option<String>,
}

pub(crate) fn run(args: DbArgs) -> anyhow::Result<()> {
    match args.command {
        DbCommand::Copy(a) => copy(a),
    }
}

#[cfg(feature = "postgres")]
fn copy(a: CopyArgs) -> anyhow::Result<()> {
    use anyhow::Context;
    let url = match a.to {
        Some(url) => url,
        None => std::env::var("CTELEOP_DB")
            .map_err(|_| anyhow::anyhow!("--to: no database URL given (nor CTELEOP_DB)"))?,
    };
    let mut target = teleop_store::PgStore::open(&url)?;
    let r = teleop_store::copy_to_postgres(&a.from, &mut target)
        .with_context(|| format!("copying {} to {}", a.from.display(), target.target()))?;
    println!(
        "copied {} sessions ({} steps, {} queries, {} snapshots) from {} to {}",
        r.sessions,
        r.steps,
        r.queries,
        r.snapshots,
        a.from.display(),
        target.target()
    );
    Ok(())
}

#[cfg(not(feature = "postgres"))]
fn copy(_: CopyArgs) -> anyhow::Result<()> {
    anyhow::bail!(
        "this cteleop was built without PostgreSQL: build it with \
         `cargo build --release --features postgres`"
    )
}
