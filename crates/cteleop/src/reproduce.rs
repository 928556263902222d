//! `cteleop reproduce`.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use teleop_experiments::{
    Progress, ReproduceOptions, describe_paper_data, locate_paper_data, reproduce, summary,
    write_report,
};

/// Arguments of `cteleop reproduce`.
#[derive(Debug, Args)]
pub(crate) struct ReproduceArgs {
    /// Smaller datasets and fewer epochs (same pipeline), for a first look in under a minute.
    #[arg(long)]
    quick: bool,
    /// Folder for report.html, report.md, results.json, figures/ and models/.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// Seed of every random choice; the same seed gives the same results.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The authors' data folder (default: $CTELEOP_PAPER_DATA, else ../shared/paper-data
    /// from the working directory when present).
    #[arg(long)]
    paper_data: Option<PathBuf>,
    /// Ignore the authors' data even when it is present.
    #[arg(long, conflicts_with = "paper_data")]
    no_paper_data: bool,
    /// The authors' `human_annotations/` folder the fitted people (fitted:h1..fitted:h4)
    /// are fitted to (default: the one in the authors' data; without either, no fitted people).
    #[arg(long, value_name = "DIR")]
    annotations: Option<PathBuf>,
    /// The web UI's labels folder (`cteleop serve --labels`): its per-query
    /// timings fill our column of the Labeling Cost table.
    #[arg(long, value_name = "DIR")]
    labels: Option<PathBuf>,
}

/// Progress bars on stderr (hidden when stderr is not a terminal).
struct Bars {
    bar: Option<ProgressBar>,
}

impl Progress for Bars {
    fn start(&mut self, label: &str, total: u64) {
        let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
        if let Ok(style) = ProgressStyle::with_template("{prefix:<44} [{bar:30}] {pos}/{len} {msg}")
        {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_prefix(label.to_string());
        self.bar = Some(bar);
    }
    fn advance(&mut self, n: u64, message: &str) {
        if let Some(b) = &self.bar {
            b.inc(n);
            b.set_message(message.to_string());
        }
    }
    fn finish(&mut self) {
        if let Some(b) = self.bar.take() {
            b.finish();
        }
    }
}

pub(crate) fn run(args: ReproduceArgs) -> Result<()> {
    let found = if args.no_paper_data {
        None
    } else {
        locate_paper_data(args.paper_data.as_deref())?
    };
    eprintln!("{}", describe_paper_data(found.as_ref()));
    let opts = ReproduceOptions {
        quick: args.quick,
        seed: args.seed,
        paper_data: found.map(|p| p.dir),
        annotations: args.annotations.clone(),
        labels: args.labels.clone(),
    };
    eprintln!(
        "reproducing the paper ({} run, seed {})",
        if opts.quick { "quick" } else { "full" },
        opts.seed,
    );
    let results = reproduce(&opts, &args.out, &mut Bars { bar: None })?;
    write_report(&results, &args.out)?;
    println!("{}", summary(&results));
    println!(
        "finished in {:.1} s; report: {}",
        results.seconds,
        args.out.join("report.html").display()
    );
    Ok(())
}
