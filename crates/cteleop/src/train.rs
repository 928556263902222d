//! `cteleop train`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use teleop_data::Transitions;
use teleop_model::{
    ControllerConfig, TrainOptions, TrainingData, train_controller, train_ensemble,
};

/// Arguments of `cteleop train`.
#[derive(Debug, Args)]
pub(crate) struct TrainArgs {
    /// Training transitions CSV.
    #[arg(long)]
    data: PathBuf,
    /// Output: a .safetensors file (quantile controller) or, with --ensemble, a folder.
    #[arg(long)]
    out: PathBuf,
    /// State columns fed to the network (default: all s* columns).
    #[arg(long)]
    state_dim: Option<usize>,
    /// Input columns fed to the network (default: all u* columns).
    #[arg(long)]
    input_dim: Option<usize>,
    /// Hidden width H.
    #[arg(long, default_value_t = 30)]
    hidden: usize,
    /// Epochs.
    #[arg(long, default_value_t = 20)]
    epochs: usize,
    /// Batch size.
    #[arg(long, default_value_t = 4064)]
    batch_size: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 0.01)]
    lr: f64,
    /// Multiply the learning rate by --lr-gamma every this many epochs (0: never).
    #[arg(long, default_value_t = 0)]
    lr_step_size: usize,
    /// Learning-rate decay factor.
    #[arg(long, default_value_t = 0.1)]
    lr_gamma: f64,
    /// Miscoverage alpha of the quantile heads (alpha/2 and 1 - alpha/2).
    #[arg(long, default_value_t = 0.1)]
    alpha: f64,
    /// Fraction of rows held out for validation.
    #[arg(long, default_value_t = 0.0)]
    validation_fraction: f64,
    /// Seed of initialisation and data order.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Train a 5-member Gaussian ensemble instead.
    #[arg(long)]
    ensemble: bool,
    /// Train on the raw inputs, as the authors did (by default inputs are standardised during
    /// training and the scaling is folded into the first layer of the saved model).
    #[arg(long)]
    no_standardize: bool,
}

pub(crate) fn run(args: TrainArgs) -> Result<()> {
    let mut options = TrainOptions::default()
        .epochs(args.epochs)
        .batch_size(args.batch_size)
        .lr(args.lr)
        .alpha(args.alpha)
        .seed(args.seed)
        .validation_fraction(args.validation_fraction)
        .standardize_inputs(!args.no_standardize);
    if args.lr_step_size > 0 {
        options = options
            .lr_step_size(args.lr_step_size)
            .lr_gamma(args.lr_gamma);
    }
    let options = options.check()?;
    let data = Transitions::read_csv(&args.data)?;
    let d = data.dims();
    let s = args.state_dim.unwrap_or(d.state);
    let l = args.input_dim.unwrap_or(d.input);
    if s > d.state || l > d.input {
        bail!(
            "{}: has {} state and {} input columns, asked for {s} and {l}",
            args.data.display(),
            d.state,
            d.input
        );
    }
    let config = ControllerConfig::try_new(s, l, args.hidden, d.action)?;
    let mut x = Vec::with_capacity(data.len() * (s + l));
    let mut y = Vec::with_capacity(data.len() * d.action);
    for i in 0..data.len() {
        x.extend_from_slice(&data.state(i)[..s]);
        x.extend_from_slice(&data.input(i)[..l]);
        y.extend_from_slice(data.action(i));
    }
    let td = TrainingData::from_f64(&x, &y, s + l, d.action)?;
    let members = if args.ensemble {
        teleop_model::DEFAULT_MEMBERS
    } else {
        1
    };
    let bar = ProgressBar::with_draw_target(
        Some((args.epochs * members) as u64),
        ProgressDrawTarget::stderr(),
    );
    if let Ok(style) = ProgressStyle::with_template("training [{bar:40}] {pos}/{len} epochs {msg}")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    let mut last = f64::NAN;
    if args.ensemble {
        let trained = train_ensemble(config, &td, &options, members, &mut |_, r| {
            bar.inc(1);
            last = r.train_loss;
            bar.set_message(format!("nll {:.4}", r.train_loss));
        })?;
        bar.finish();
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("creating {}", args.out.display()))?;
        trained.model.save_dir(&args.out)?;
    } else {
        let trained = train_controller(config, &td, &options, &mut |r| {
            bar.inc(1);
            last = r.train_loss;
            bar.set_message(match r.validation_loss {
                Some(v) => format!("loss {:.5} (validation {v:.5})", r.train_loss),
                None => format!("loss {:.5}", r.train_loss),
            });
        })?;
        bar.finish();
        trained.model.save(&args.out)?;
    }
    println!(
        "trained on {} rows (S={s}, L={l}, H={}, A={}), final loss {last:.5}; wrote {}",
        data.len(),
        args.hidden,
        d.action,
        args.out.display()
    );
    Ok(())
}
