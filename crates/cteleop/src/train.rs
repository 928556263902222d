//! `cteleop train`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use teleop_model::{
    ChainShape, ControllerConfig, TrainOptions, TrainingData, train_chain, train_controller,
    train_ensemble,
};

/// Arguments of `cteleop train`.
#[derive(Debug, Args)]
pub(crate) struct TrainArgs {
    /// Training recording: a transitions CSV, a LeRobot dataset, a ROS 2 bag or an .npz.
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
    /// Hidden width H of the paper's network; or, with several widths (`64,64`) or
    /// --activation, the hidden layers of your own chain MLP, saved with its
    /// `<out>.json` sidecar (the paper's network needs none).
    #[arg(long, value_delimiter = ',', default_value = "30")]
    hidden: Vec<usize>,
    /// The activation after every hidden layer of your own chain MLP: gelu, tanh, relu,
    /// sigmoid or identity (makes a chain MLP; the output layer is linear).
    #[arg(long)]
    activation: Option<teleop_model::Activation>,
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
    #[command(flatten)]
    recording: crate::import::RecordingArgs,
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
    let (_, data) = args.recording.read(&args.data)?;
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
    if args.hidden.is_empty() || args.hidden.contains(&0) {
        bail!("--hidden: every width must be at least 1");
    }
    let wants_chain = args.activation.is_some() || args.hidden.len() > 1;
    if wants_chain && args.ensemble {
        bail!("--ensemble trains the paper's trunk: one --hidden width and no --activation");
    }
    let chain = wants_chain.then(|| ChainShape {
        state_dim: s,
        input_dim: l,
        action_dim: d.action,
        hidden: args.hidden.clone(),
        activation: args.activation.unwrap_or(teleop_model::Activation::Gelu),
    });
    let paper_hidden = if wants_chain { 30 } else { args.hidden[0] };
    let config = ControllerConfig::try_new(s, l, paper_hidden, d.action)?;
    let (x, y) = data.rows_for(s, l, d.action)?;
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
    } else if let Some(shape) = &chain {
        let trained = train_chain(shape, &td, &options, &mut |r| {
            bar.inc(1);
            last = r.train_loss;
            bar.set_message(format!("loss {:.5}", r.train_loss));
        })?;
        bar.finish();
        trained.model.save(&args.out)?;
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
    let shape = match &chain {
        Some(c) => format!("a chain MLP, hidden {:?} {}", c.hidden, c.activation.name()),
        None => format!("H={paper_hidden}"),
    };
    println!(
        "trained on {} rows (S={s}, L={l}, {shape}, A={}), final loss {last:.5}; wrote {}{}",
        data.len(),
        d.action,
        args.out.display(),
        if chain.is_some() {
            " and its sidecar"
        } else {
            ""
        }
    );
    Ok(())
}
