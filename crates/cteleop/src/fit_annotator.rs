//! `cteleop fit-annotator`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, Result, bail};
use clap::Args;
use teleop_sim::annotator::{
    Annotations, AnnotatorFit, Bootstrap, PARAMETER_NAMES, fit, natural_scale,
};

/// Arguments of `cteleop fit-annotator`.
#[derive(Debug, Args)]
pub(crate) struct FitAnnotatorArgs {
    /// An annotator's label file (`human_annotations/h3_blue.csv`); repeat for the same
    /// person's other trajectories (`--labels h3_blue.csv --labels h3_red.csv`).
    #[arg(long, required = true)]
    labels: Vec<PathBuf>,
    /// The in-distribution input H* of the same steps, one per --labels in order
    /// (default: the `hstar_<goal>.csv` beside each label file).
    #[arg(long)]
    reference: Vec<PathBuf>,
    /// Bootstrap resamples (of steps, with replacement) for the intervals.
    #[arg(long, default_value_t = 200)]
    bootstrap: usize,
    /// Seed of the bootstrap; the same seed gives the same intervals.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub(crate) fn run(args: FitAnnotatorArgs) -> Result<()> {
    let references = references(&args.labels, &args.reference)?;
    let mut data = Annotations::default();
    for (labels, reference) in args.labels.iter().zip(&references) {
        data.extend(
            Annotations::read(labels, reference)
                .with_context(|| format!("reading the annotations {}", labels.display()))?,
        );
    }
    let fitted = fit(&data).context("fitting the annotator model")?;
    let boot = Bootstrap::run(&data, &fitted, args.bootstrap, args.seed)
        .context("bootstrapping the fit")?;
    print!("{}", describe(&args.labels, &data, &fitted, &boot));
    Ok(())
}

/// The reference of each label file: given in order, or `hstar_<rest>` beside it.
fn references(labels: &[PathBuf], given: &[PathBuf]) -> Result<Vec<PathBuf>> {
    if !given.is_empty() {
        if given.len() != labels.len() {
            bail!(
                "{} --reference files for {} --labels files: give one per label file, or none",
                given.len(),
                labels.len()
            );
        }
        return Ok(given.to_vec());
    }
    labels.iter().map(|l| default_reference(l)).collect()
}

fn default_reference(labels: &Path) -> Result<PathBuf> {
    let name = labels
        .file_name()
        .and_then(|n| n.to_str())
        .with_context(|| format!("{}: not a file name", labels.display()))?;
    let Some((_, rest)) = name.split_once('_') else {
        bail!(
            "{}: cannot name its reference (expected `<who>_<goal>.csv`, as in human_annotations/): \
             give --reference",
            labels.display()
        );
    };
    Ok(labels.with_file_name(format!("hstar_{rest}")))
}

fn describe(files: &[PathBuf], data: &Annotations, f: &AnnotatorFit, boot: &Bootstrap) -> String {
    let mut s = String::new();
    let names: Vec<String> = files.iter().map(|p| p.display().to_string()).collect();
    let m = &f.model;
    let _ = writeln!(
        s,
        "annotator fit: {} ({} steps scored, {} trajectories; {} label rows without a reference step)",
        names.join(", "),
        f.steps,
        data.starts.len(),
        data.unmatched
    );
    if m.quantum > 0.0 {
        let _ = writeln!(
            s,
            "click grid: step {:.6}, origin {:.6} (read off the labels)",
            m.quantum, m.grid_origin
        );
    } else {
        let _ = writeln!(s, "click grid: none (continuous labels; no hold term)");
    }
    let _ = writeln!(
        s,
        "reference step: mean |H*| {:.4} per step (a simulated person clicks once the arm has moved this far)",
        m.reference_step
    );
    let _ = writeln!(
        s,
        "\nnested models (maximum likelihood by EM; lowest BIC chosen):"
    );
    let _ = writeln!(
        s,
        "  {:<14} {:>12} {:>4} {:>12}",
        "model", "log L", "k", "AIC"
    );
    for row in &f.ladder {
        let mark = if row.terms == f.terms {
            "  <- chosen"
        } else {
            ""
        };
        let _ = writeln!(
            s,
            "  {:<14} {:>12.2} {:>4} {:>12.2} {:>12.2}{mark}",
            row.terms.name(),
            row.log_likelihood,
            row.parameters,
            row.aic,
            row.bic
        );
    }
    let intervals = boot.intervals(0.95);
    let _ = writeln!(
        s,
        "\nparameters ({} model; 95% percentile intervals from {} of {} bootstrap resamples of steps, seed {}):",
        f.terms.name(),
        boot.replicates.len(),
        boot.resamples,
        boot.seed
    );
    let point = m.to_vector();
    for (i, name) in PARAMETER_NAMES.iter().enumerate() {
        let fixed = match i {
            6 | 7 => !f.terms.persistence,
            10 => !f.terms.hold || m.quantum == 0.0,
            11..=13 => !f.terms.lapse,
            _ => false,
        };
        let value = natural_scale(i, point[i]);
        if fixed {
            let _ = writeln!(s, "  {name:<16} fixed (term not in the chosen model)");
        } else if i >= 14 {
            let _ = writeln!(s, "  {name:<16} {value:>10.5}  (mean first label)");
        } else {
            let (lo, hi) = intervals[i];
            let _ = writeln!(
                s,
                "  {name:<16} {value:>10.5}  [{:.5}, {:.5}]",
                natural_scale(i, lo),
                natural_scale(i, hi)
            );
        }
    }
    let _ = writeln!(
        s,
        "\ngoodness: log L {:.2}, k {}, AIC {:.2}, BIC {:.2}; exact repeats of the previous label {:.1}% of steps (model: hold {:.1}%)",
        f.log_likelihood,
        f.parameters,
        f.aic,
        f.bic,
        100.0 * f.repeats,
        100.0 * m.hold
    );
    let _ = writeln!(
        s,
        "residuals u - (rho u_prev + A H* + b), steps that are not exact repeats:"
    );
    for (j, r) in f.residuals.iter().enumerate() {
        let _ = writeln!(
            s,
            "  u{j}: mean {:+.5}, sd {:.5}, median |r| {:.5}, max |r| {:.5}, kurtosis {:.1}",
            r.mean, r.std, r.median_abs, r.max_abs, r.kurtosis
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reference_defaults_to_the_hstar_file_beside_the_labels() {
        let r = default_reference(Path::new("/x/human_annotations/h3_blue.csv")).unwrap();
        assert_eq!(r, PathBuf::from("/x/human_annotations/hstar_blue.csv"));
        assert!(default_reference(Path::new("labels.csv")).is_err());
        assert!(
            references(
                &[PathBuf::from("a_b.csv")],
                &[PathBuf::new(), PathBuf::new()]
            )
            .is_err()
        );
    }
}
