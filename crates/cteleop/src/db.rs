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
    /// Bring a store (an SQLite file or a PostgreSQL database) to the current
    /// schema: an older one migrated in one transaction, an empty one created,
    /// a newer or foreign one refused and left as it was.
    Migrate(MigrateArgs),
    /// Write the label mode's saves a PostgreSQL store keeps into a folder, as
    /// a server's --labels folder holds them (what `cteleop reproduce --labels`
    /// reads); never over an existing file.
    ExportLabels(ExportLabelsArgs),
}

#[derive(Debug, Args)]
struct ExportLabelsArgs {
    #[command(flatten)]
    store: crate::store_arg::StoreArg,
    /// The folder to write into (created if needed).
    #[arg(long, value_name = "DIR")]
    to: PathBuf,
}

#[derive(Debug, Args)]
struct CopyArgs {
    /// The SQLite file (`cteleop serve --db`), of the current schema.
    #[arg(long, value_name = "FILE")]
    from: PathBuf,
    /// The database: `postgres://user@host:port/dbname` (default: $CTELEOP_DB).
    #[arg(long, value_name = "URL")]
    to: Option<String>,
    /// File whose first line is the PostgreSQL password (else the URL's,
    /// $PGPASSWORD, or ~/.pgpass).
    #[arg(long, value_name = "FILE")]
    db_password_file: Option<PathBuf>,
    /// The server's labels folder (`cteleop serve --labels`): its label saves
    /// and their costs are copied too, in the same transaction.
    #[arg(long, value_name = "DIR")]
    labels: Option<PathBuf>,
}

#[derive(Debug, Args)]
struct MigrateArgs {
    #[command(flatten)]
    store: crate::store_arg::StoreArg,
}

pub(crate) fn run(args: DbArgs) -> anyhow::Result<()> {
    match args.command {
        DbCommand::Copy(a) => copy(a),
        DbCommand::Migrate(a) => migrate(a),
        DbCommand::ExportLabels(a) => export_labels(a),
    }
}

fn export_labels(a: ExportLabelsArgs) -> anyhow::Result<()> {
    use anyhow::Context;
    let db = a
        .store
        .resolve(None)?
        .context("--db: name the postgres:// store the labels are in")?;
    let mut store = teleop_store::Store::connect(&db, teleop_store::Durability::Normal)?;
    let n = store
        .export_labels(&a.to)
        .with_context(|| format!("exporting the labels of {db} to {}", a.to.display()))?;
    println!("wrote {n} label saves from {db} to {}", a.to.display());
    Ok(())
}

fn migrate(a: MigrateArgs) -> anyhow::Result<()> {
    use anyhow::Context;
    let db = a
        .store
        .resolve(None)?
        .context("--db: name the store to migrate (a file or postgres://...)")?;
    let m = teleop_store::migrate(&db).with_context(|| format!("migrating {db}"))?;
    match m.from {
        None => println!("{db}: created the {} schema, version {}", m.engine, m.to),
        Some(v) if v == m.to => println!("{db}: already at schema version {v}"),
        Some(v) => println!("{db}: migrated from schema version {v} to {}", m.to),
    }
    Ok(())
}

fn copy(a: CopyArgs) -> anyhow::Result<()> {
    use anyhow::Context;
    let store = crate::store_arg::StoreArg {
        db: a.to,
        db_password_file: a.db_password_file,
    };
    let db = store
        .resolve(None)?
        .context("--to: no database URL given (nor CTELEOP_DB)")?;
    if !db.is_postgres() {
        anyhow::bail!("--to {db}: a copy goes into a postgres:// database");
    }
    let mut target = teleop_store::Store::connect(&db, teleop_store::Durability::Normal)?;
    copy_into(&a.from, a.labels.as_deref(), &mut target)
}

#[cfg(feature = "postgres")]
fn copy_into(
    from: &std::path::Path,
    labels: Option<&std::path::Path>,
    target: &mut teleop_store::Store,
) -> anyhow::Result<()> {
    use anyhow::Context;
    let r = teleop_store::copy_to_postgres(from, labels, target)
        .with_context(|| format!("copying {} to {}", from.display(), target.target()))?;
    println!(
        "copied {} sessions ({} steps, {} queries, {} snapshots, {} adapted versions) and {} label saves from {} to {}",
        r.sessions,
        r.steps,
        r.queries,
        r.snapshots,
        r.adapted_versions,
        r.labels,
        from.display(),
        target.target()
    );
    Ok(())
}

#[cfg(not(feature = "postgres"))]
fn copy_into(
    _: &std::path::Path,
    _: Option<&std::path::Path>,
    _: &mut teleop_store::Store,
) -> anyhow::Result<()> {
    anyhow::bail!("this cteleop was built without PostgreSQL: build it with --features postgres")
}
