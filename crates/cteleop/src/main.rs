//! `cteleop`: train, calibrate and replay conformalized teleoperation controllers.
//!
//! The binary only parses arguments and wires the library crates together;
//! see `cteleop --help`.

mod adapt_args;
mod db;
mod fit_annotator;
mod generate;
mod import;
mod replay;
mod reproduce;
#[cfg(feature = "ros2")]
mod ros2;
mod serve;
mod store_arg;
mod train;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Conformalized teleoperation: calibrated, monitored learned controllers.
#[derive(Debug, Parser)]
#[command(name = "cteleop", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run every experiment of the paper and write a report (the main job).
    Reproduce(reproduce::ReproduceArgs),
    /// Run a controller over a transitions CSV and calibrate it online.
    Replay(replay::ReplayArgs),
    /// Train a quantile controller (or a Gaussian ensemble) on a transitions CSV.
    Train(train::TrainArgs),
    /// Write simulated demonstrations or target-user trajectories as a transitions CSV.
    Generate(generate::GenerateArgs),
    /// Fit a model of a person's joystick labels (the authors' human annotations) against H*.
    FitAnnotator(fit_annotator::FitAnnotatorArgs),
    /// Serve calibrated sessions over HTTP + WebSocket, persisted in SQLite.
    Serve(serve::ServeArgs),
    /// Convert a LeRobot dataset, a ROS 2 bag or a NumPy archive into a transitions CSV.
    Import(import::ImportArgs),
    /// The calibration store: copy a SQLite file into PostgreSQL.
    Db(db::DbArgs),
    /// Drive a robot arm through ROS 2: Joy and JointState in, calibrated joint velocities out.
    #[cfg(feature = "ros2")]
    Ros2(Box<ros2::Ros2Args>),
    /// Drive a robot arm through ROS 2 (this build has no ROS 2 client: see the error).
    #[cfg(not(feature = "ros2"))]
    #[command(hide = true, disable_help_flag = true)]
    Ros2 {
        /// Whatever was passed: refused as a whole.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Reproduce(args) => reproduce::run(args),
        Command::Replay(args) => replay::run(args),
        Command::Generate(args) => generate::run(args),
        Command::FitAnnotator(args) => fit_annotator::run(args),
        Command::Train(args) => train::run(args),
        Command::Serve(args) => serve::run(args),
        Command::Import(args) => import::run(args),
        Command::Db(args) => db::run(args),
        #[cfg(feature = "ros2")]
        Command::Ros2(args) => ros2::run(*args),
        #[cfg(not(feature = "ros2"))]
        Command::Ros2 { .. } => anyhow::bail!(
            "this cteleop was built without the ROS 2 bridge: build it with \
             `cargo build --release --features ros2` (docs/ros2.md)"
        ),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// The error and its causes on one line, leaving out a cause its effect
/// already spells out (an error that quotes its source's text).
fn one_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for link in e.chain() {
        let text = link.to_string();
        if line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line
}
