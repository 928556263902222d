//! `cteleop replay`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use conformal::MethodKind;
use teleop_experiments::{
    ReplayOptions, load_options_from, load_replay_model, needs_split, replay, replay_settings,
    write_json, write_trace,
};
use teleop_model::{LoadOptions, OutputLayout, Predictor, PredictorKind};

/// Arguments of `cteleop replay`.
#[derive(Debug, Args)]
pub(crate) struct ReplayArgs {
    /// The controller: the paper's network (safetensors, .pt, .pth), your own chain MLP
    /// (weights with a `<name>.json` sidecar beside them) or an ONNX graph (.onnx, in a
    /// build with the `onnx` feature); give it once per member to replay an ensemble.
    #[arg(long = "model", required = true)]
    models: Vec<PathBuf>,
    /// The recording: a transitions CSV (columns s*, u*, a*, optional ids, t and
    /// next_s*), a LeRobot dataset, a ROS 2 bag or an .npz (see the recording options).
    #[arg(long)]
    data: PathBuf,
    /// Calibration method (one of the method table's names; on an ensemble, qr is the
    /// ensemble's own interval, the paper's ensemble baseline).
    #[arg(long, default_value = "acqr", value_parser = parse_method, help = method_help(
        "On an ensemble, qr is the ensemble's own interval (the paper's ensemble baseline)."
    ))]
    method: MethodKind,
    /// Reproduce the published code's arithmetic and quirks exactly (acqr and qr:
    /// the same as --method acqr-paper or qr-paper).
    #[arg(long)]
    paper_exact: bool,
    /// Uncertainty threshold: steps with U > beta are flagged.
    #[arg(long, default_value_t = teleop_session::DEFAULT_BETA)]
    beta: f64,
    /// Target miscoverage alpha, in [0.001, 0.5].
    #[arg(long, default_value_t = conformal::DEFAULT_ALPHA)]
    alpha: f64,
    /// ACI step size gamma, in (0, 1] (the methods that have one; default 0.005).
    #[arg(long, help = format!(
        "ACI step size gamma, in (0, 1] ({}; default 0.005)",
        MethodKind::ALL.into_iter().filter(|m| m.props().gamma).map(MethodKind::name)
            .collect::<Vec<_>>().join(", ")
    ))]
    gamma: Option<f64>,
    /// Half-width floor epsilon of the multiplicative score, > 0 (default 0.001).
    #[arg(long)]
    epsilon: Option<f64>,
    /// When to ask for the intended action: always (every step, the paper),
    /// random:P, flagged (only U > beta; outside the coverage guarantee),
    /// uncertainty:PMIN,PMAX or budget:LABELS,STEPS. A step not asked ends
    /// with no label; coverage is still over every step.
    #[arg(long, default_value = "always", value_name = "POLICY")]
    query: teleop_session::QueryPolicy,
    /// Seed of the query policy's draws: the same seed asks the same steps.
    #[arg(long, default_value_t = 0, value_name = "N")]
    label_seed: u64,
    /// Keep only rows whose `group` column equals this (e.g. 010).
    #[arg(long)]
    group: Option<String>,
    /// Ensemble interval half-width in standard deviations (not in --paper-exact).
    #[arg(long, default_value_t = 1.0)]
    ensemble_k: f64,
    /// Write the metrics as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write one CSV row per step here.
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Write a self-contained HTML report of the replay into this folder
    /// (DIR/report.html: the numbers, coverage over time, each action's interval, U_t
    /// against beta, alpha_t and lambda_t).
    #[arg(long, value_name = "DIR")]
    report: Option<PathBuf>,
    /// Per-user state of a persistent-* method: continued from this JSON file
    /// when it exists, and written back (atomically) after the replay, so the
    /// calibration carries over to the user's next session.
    #[arg(long)]
    state: Option<PathBuf>,
    /// Held-out transitions whose scores under the model warm-start a fresh
    /// persistent-* method or calibrate split-cqr (ignored when --state resumes).
    #[arg(long)]
    warm_start: Option<PathBuf>,
    /// State width S of an ONNX controller whose metadata does not give its input's split
    /// (default: the recording's state columns).
    #[arg(long, value_name = "S")]
    state_dim: Option<usize>,
    /// Joystick width L of such an ONNX controller (default: the recording's input columns).
    #[arg(long, value_name = "L")]
    input_dim: Option<usize>,
    /// What an ONNX controller's single output holds where its metadata does not say: a
    /// width that is not a multiple of 3 is a point; a 3A-wide one is read as
    /// [lower | mean | upper] unless this says point.
    #[arg(long, value_enum)]
    onnx_output: Option<OnnxOutput>,
    #[command(flatten)]
    recording: crate::import::RecordingArgs,
    #[command(flatten)]
    adapt: crate::adapt_args::AdaptArgs,
}

/// `--onnx-output`.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum OnnxOutput {
    /// `[lower | mean | upper]`, 3A wide.
    Quantile,
    /// The action alone.
    Point,
}

/// `--method`: a name from the method table. "ensemble", the word the paper
/// and earlier versions used, is explained rather than only refused.
pub(crate) fn parse_method(name: &str) -> std::result::Result<MethodKind, String> {
    if name.eq_ignore_ascii_case("ensemble") {
        return Err(
            "an ensemble is not a calibration method: give each member with its own \
                    --model (several --model make an ensemble), with --method qr for the \
                    ensemble's own interval (the paper's baseline) or acqr to calibrate it"
                .into(),
        );
    }
    name.parse().map_err(|e: conformal::Error| e.to_string())
}

/// `--method`'s help: every method of the table with its one line, then `extra`.
pub(crate) fn method_help(extra: &str) -> String {
    let lines: Vec<String> = MethodKind::ALL
        .iter()
        .map(|m| format!("  {}: {}", m.name(), m.props().help))
        .collect();
    format!("Calibration method, one of:\n{}\n{extra}", lines.join("\n"))
}

pub(crate) fn run(args: ReplayArgs) -> Result<()> {
    let settings = replay_settings(
        args.method,
        args.paper_exact,
        args.alpha,
        args.gamma,
        args.epsilon,
        args.beta,
    )?
    .with_query(args.query, args.label_seed)
    .context("--query")?;
    // A replay waits for each round: the same seed gives the same versions.
    let adapt = args.adapt.read(true)?;
    let settings = match &adapt {
        Some(a) => settings
            .with_adapt(Some(a.settings.clone()))
            .context("--adapt")?,
        None => settings,
    };
    let kind = settings.method().kind();
    if args.state.is_some() && !kind.is_persistent() {
        bail!("--state needs a persistent-* method, not {kind}");
    }
    if args.warm_start.is_some() && !kind.takes_warm_start() {
        bail!("--warm-start needs split-cqr or a persistent-* method, not {kind}");
    }
    let score = settings.method().score();
    let mut opts = ReplayOptions {
        ensemble_k: args.ensemble_k,
        ..ReplayOptions::new(settings)
    };
    let output = args.onnx_output.map(|o| match o {
        OnnxOutput::Quantile => OutputLayout::Quantile,
        OnnxOutput::Point => OutputLayout::Point,
    });
    let given = args.state_dim.is_some() || args.input_dim.is_some();
    let flags = LoadOptions {
        state_dim: args.state_dim,
        input_dim: args.input_dim,
        source: "--state-dim/--input-dim",
        output,
    };
    // The model first, so that its errors come before the recording's; an
    // ONNX graph that does not say its split takes it from the recording.
    let first = match load_replay_model(&args.models, &flags) {
        Ok(m) => Some(m),
        Err(e) if !given && needs_split(&e) => None,
        Err(e) => return Err(e),
    };
    let (_, mut data) = args.recording.read(&args.data)?;
    let model = match first {
        Some(m) => m,
        None => load_replay_model(
            &args.models,
            &LoadOptions {
                output,
                ..load_options_from(&data)
            },
        )?,
    };
    if model.output_guessed() {
        println!(
            "note: the controller's one output is {} wide, read as [lower | mean | upper] of {} actions; --onnx-output point reads it as a point prediction",
            3 * model.dims().action,
            model.dims().action
        );
    }
    if let Some(g) = &args.group {
        data = data.filter_id("group", g)?;
    }
    if let Some(a) = &adapt {
        opts.adapt_population = a.population(model.dims())?;
    }
    if let Some(path) = args.state.as_ref().filter(|p| p.exists()) {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        opts.resume = Some(
            serde_json::from_str(&text)
                .with_context(|| format!("{}: not a saved calibrator state", path.display()))?,
        );
    } else if let Some(path) = &args.warm_start {
        let (_, held_out) = args.recording.read(path)?;
        // A point predictor is calibrated with the additive score.
        let score = match model.kind() {
            PredictorKind::Point => conformal::ScoreFunction::Additive,
            _ => score,
        };
        opts.warm_start = teleop_experiments::model_scores(&model, &held_out, score)?;
    }
    let outcome = replay(&model, &data, &opts)?;
    if let Some(path) = &args.state {
        write_json(&outcome.state, path)?;
        println!("saved the calibration state to {}", path.display());
    }
    let r = &outcome.report;
    let m = &r.summary;
    println!(
        "{} ({}) on {}: {} steps in {} trajectories",
        r.method,
        if r.paper_exact {
            "paper-exact"
        } else {
            "exact ACI"
        },
        args.data.display(),
        m.n_steps,
        m.n_trajectories
    );
    let p = &r.predictor;
    println!(
        "  predictor           {} ({}, state {}, input {}, action {})",
        p.engine.name(),
        p.kind.name(),
        p.state_dim,
        p.input_dim,
        p.action_dim
    );
    if r.predictor.kind == PredictorKind::Point {
        println!("  a point predictor: its interval is mean +- lambda_t (the additive score)");
    }
    println!("  coverage            {:.4}", m.coverage);
    if r.query != "always" {
        println!(
            "  labels              {} of {} steps ({:.1} %, --query {}; coverage over every step)",
            r.labels,
            m.n_steps,
            100.0 * r.labels as f64 / m.n_steps.max(1) as f64,
            r.query
        );
    }
    println!(
        "  mean interval size  {:.6} (std {:.6})",
        m.mean_interval_size, m.std_interval_size
    );
    if let Some(a) = &r.adaptation {
        println!(
            "  adaptation          {} versions from {} answers (taking over at steps {}), {} rounds refused",
            a.took_over_at.len(),
            a.answers,
            if a.took_over_at.is_empty() {
                "-".to_string()
            } else {
                a.took_over_at
                    .iter()
                    .map(u64::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            },
            a.refused.len()
        );
    }
    println!("  unbounded steps     {}", m.n_unbounded);
    println!("  flagged (U > {})  {}", r.beta, m.n_flagged);
    println!("  longest miss streak {}", m.longest_miss_streak);
    if let (Some(t), Some(w)) = (&m.ttest, &m.welch_ttest) {
        println!(
            "  error flagged {:.6} vs unflagged {:.6}: Student t({}) = {:.4}, p {}; Welch t({:.1}) = {:.4}, p {}",
            m.mean_prediction_error_at_uncertain_states,
            m.mean_prediction_error_at_certain_states,
            t.df,
            t.statistic,
            teleop_experiments::format_p(t.pvalue),
            w.df,
            w.statistic,
            teleop_experiments::format_p(w.pvalue)
        );
    } else {
        println!("  error test          none (fewer than two flagged or unflagged steps)");
    }
    if let Some(path) = &args.json {
        write_json(r, path)?;
        println!("wrote {}", path.display());
    }
    if let Some(path) = &args.trace {
        write_trace(&outcome.trace, path)?;
        println!("wrote {}", path.display());
    }
    if let Some(dir) = &args.report {
        let about = teleop_experiments::ReplayAbout {
            model: args
                .models
                .iter()
                .map(|m| m.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
            data: args.data.display().to_string(),
            alpha: args.alpha,
        };
        let path = teleop_experiments::write_replay_report(&outcome, &about, dir)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
