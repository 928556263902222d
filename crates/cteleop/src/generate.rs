//! `cteleop generate`.

use std::path::PathBuf;

use anyhow::{Context as _, Result, bail};
use clap::Args;
use teleop_experiments::locate_paper_data;
use teleop_sim::annotator::FittedPeople;
use teleop_sim::{Context, Counts, Env, GenerateSpec, Scheme, Who, generate, plot_svg};

/// Arguments of `cteleop generate`.
#[derive(Debug, Args)]
pub(crate) struct GenerateArgs {
    /// Environment: gridworld, goal or cup.
    #[arg(long)]
    env: String,
    /// Uncertainty context: latent_prefs or control_prec (latent-prefs and control-precision also work).
    #[arg(long, default_value = "latent_prefs")]
    context: String,
    /// Whose data: train, alice or bob.
    #[arg(long, default_value = "train")]
    who: String,
    /// Input scheme: hstar, h1, a simulated person h2, h3, h4, or a person fitted to the
    /// authors' annotators, fitted:h1 to fitted:h4 or a new one, fitted:new (7-DoF only).
    #[arg(long, default_value = "hstar")]
    scheme: String,
    /// The authors' `human_annotations/` folder, which the fitted:* schemes are fitted to
    /// (default: `human_annotations/` in $CTELEOP_PAPER_DATA, else in ../shared/paper-data).
    #[arg(long, value_name = "DIR")]
    annotations: Option<PathBuf>,
    /// Seed of every random choice; the same seed gives the same bytes.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Trajectories of the first preference (default: the paper's count).
    #[arg(long)]
    first: Option<usize>,
    /// Trajectories of the second preference (default: the paper's count).
    #[arg(long)]
    second: Option<usize>,
    /// Output transitions CSV.
    #[arg(long)]
    out: PathBuf,
    /// Also draw a few demos per preference to this SVG file.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Demos per preference in the picture.
    #[arg(long, default_value_t = 5)]
    plot_per_group: usize,
}

pub(crate) fn run(args: GenerateArgs) -> Result<()> {
    let mut spec = GenerateSpec::new(
        Env::parse(&args.env)?,
        Context::parse(&args.context)?,
        Who::parse(&args.who)?,
        args.seed,
    );
    spec.scheme = if args.scheme.to_ascii_lowercase().starts_with("fitted:") {
        let dir = match &args.annotations {
            Some(dir) => dir.clone(),
            None => locate_paper_data(None)?
                .map(|p| p.dir.join("human_annotations"))
                .with_context(|| {
                    format!(
                        "--scheme {}: the authors' data was not found: give --annotations DIR",
                        args.scheme
                    )
                })?,
        };
        let people = FittedPeople::from_dir(&dir)
            .with_context(|| format!("fitting the annotators in {}", dir.display()))?;
        Scheme::parse_with(&args.scheme, Some(&people), args.seed)?
    } else {
        Scheme::parse(&args.scheme)?
    };
    if args.first.is_some() || args.second.is_some() {
        let paper = spec.counts();
        spec.counts = Some(Counts {
            first: args.first.unwrap_or(paper.first),
            second: args.second.unwrap_or(paper.second),
        });
    }
    let counts = spec.counts();
    if counts.first + counts.second == 0 {
        bail!("--first and --second are both 0: nothing to generate");
    }
    let data = generate(&spec)?;
    data.write_csv(&args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let rows: usize = data.trajectories.iter().map(|t| t.len()).sum();
    println!(
        "wrote {} ({} trajectories, {rows} rows; env {}, {}, {}, scheme {}, seed {})",
        args.out.display(),
        data.trajectories.len(),
        spec.env.name(),
        spec.context.name(),
        spec.who.name(),
        spec.scheme.name(),
        spec.seed
    );
    if let Some(path) = &args.plot {
        plot_svg(spec.env, spec.context, &data, args.plot_per_group, path)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
