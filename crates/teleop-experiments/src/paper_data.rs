//! The authors' published data: where it is and which runs it holds.

use std::path::{Path, PathBuf};
use teleop_model::AnyPredictor;

use anyhow::{Context as _, Result, bail};
use conformal::MethodKind;
use teleop_data::Transitions;
use teleop_model::{GaussianEnsemble, PredictorKind, QuantileController};
use teleop_session::SessionSettings;

use crate::keys::{Context, Env, RunKey, Who};
use crate::replay::ReplayOptions;

/// Environment variable that points at a copy of the paper's data folder.
pub const PAPER_DATA_ENV: &str = "CTELEOP_PAPER_DATA";

/// Where the authors' data is looked for when neither `--paper-data` nor
/// [`PAPER_DATA_ENV`] names it, relative to the working directory.
pub const DEFAULT_PAPER_DATA: &str = "../shared/paper-data";

/// How the authors' data folder was named.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PaperDataOrigin {
    /// Given explicitly (`--paper-data DIR`, `root=` in Python).
    Given,
    /// By [`PAPER_DATA_ENV`].
    Environment,
    /// Found at [`DEFAULT_PAPER_DATA`].
    Default,
}

/// The authors' data folder and how it was found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PaperData {
    /// The folder (it holds the data's `README.md`).
    pub dir: PathBuf,
    /// How it was named.
    pub origin: PaperDataOrigin,
}

/// Finds the authors' data, the one way every tool does: `given` (`--paper-data
/// DIR`), else `$CTELEOP_PAPER_DATA`, else [`DEFAULT_PAPER_DATA`] relative to the
/// working directory. A folder named by the first two that is not the data (no
/// `README.md`) is an error; the default place may simply be absent (`None`).
/// Nothing depends on where this program was built.
pub fn locate_paper_data(given: Option<&Path>) -> Result<Option<PaperData>> {
    let named = match given {
        Some(p) => Some((p.to_path_buf(), PaperDataOrigin::Given, "--paper-data")),
        None => std::env::var_os(PAPER_DATA_ENV)
            .filter(|v| !v.is_empty())
            .map(|v| {
                (
                    PathBuf::from(v),
                    PaperDataOrigin::Environment,
                    PAPER_DATA_ENV,
                )
            }),
    };
    if let Some((dir, origin, by)) = named {
        if !dir.join("README.md").is_file() {
            bail!(
                "{by} {}: not the authors' data folder (no README.md in it)",
                dir.display()
            );
        }
        return Ok(Some(PaperData { dir, origin }));
    }
    let dir = PathBuf::from(DEFAULT_PAPER_DATA);
    Ok(dir.join("README.md").is_file().then_some(PaperData {
        dir,
        origin: PaperDataOrigin::Default,
    }))
}

/// The line a run starts with: `authors' data: DIR (from ...)`, or that it was not
/// found and the run uses the simulators only.
pub fn describe_paper_data(found: Option<&PaperData>) -> String {
    match found {
        Some(p) => format!(
            "authors' data: {} ({})",
            p.dir.display(),
            match p.origin {
                PaperDataOrigin::Given => "given",
                PaperDataOrigin::Environment => PAPER_DATA_ENV,
                PaperDataOrigin::Default => "the default place",
            }
        ),
        None => format!(
            "authors' data: not found (--paper-data, {PAPER_DATA_ENV} or {DEFAULT_PAPER_DATA}), simulators only"
        ),
    }
}

/// Calibration method of a published run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PublishedMethod {
    /// Adaptive conformalized quantile regression.
    Acqr,
    /// The uncalibrated quantile regressor.
    Qr,
    /// The 5-member Gaussian ensemble.
    Ensemble,
}

impl PublishedMethod {
    /// Every published method.
    pub const ALL: [PublishedMethod; 3] = [
        PublishedMethod::Acqr,
        PublishedMethod::Qr,
        PublishedMethod::Ensemble,
    ];

    /// The method that replays this run in the published arithmetic: the
    /// published ACQR or QR loop; for the ensemble, `qr-paper` on the
    /// ensemble predictor (its own interval, float32 numpy semantics).
    pub fn paper_method(self) -> MethodKind {
        match self {
            PublishedMethod::Acqr => MethodKind::AcqrPaper,
            PublishedMethod::Qr | PublishedMethod::Ensemble => MethodKind::QrPaper,
        }
    }

    /// The name used in the authors' folders.
    pub fn name(self) -> &'static str {
        match self {
            PublishedMethod::Acqr => "acqr",
            PublishedMethod::Qr => "qr",
            PublishedMethod::Ensemble => "ensemble",
        }
    }
}

/// One run whose metrics the authors published.
#[derive(Debug, Clone, PartialEq)]
pub struct PublishedRun {
    /// Environment.
    pub env: Env,
    /// Uncertainty context.
    pub context: Context,
    /// Method.
    pub method: PublishedMethod,
    /// Target user (Alice or Bob).
    pub user: Who,
    /// Model folder under `models/`.
    pub model_dir: String,
    /// Calibration file under the data root.
    pub data: String,
    /// Rows kept (`group` column), if filtered.
    pub group: Option<&'static str>,
    /// Uncertainty threshold.
    pub beta: f64,
    /// Results file under the data root.
    pub results: String,
}

impl PublishedRun {
    /// A short unique label, e.g. `goal/latent_prefs/acqr/alice`.
    pub fn label(&self) -> String {
        format!(
            "{}/{}/{}/{}",
            self.env,
            self.context,
            self.method.name(),
            self.user
        )
    }

    /// Which user run this is.
    pub fn key(&self) -> RunKey {
        RunKey::User {
            env: self.env,
            context: self.context,
            user: self.user,
        }
    }

    /// The run's model under `root`: its quantile controller, or the five
    /// ensemble members (from the safetensors copies).
    pub fn load_model(&self, root: &Path) -> Result<AnyPredictor> {
        self.load_model_as(root, WeightFormat::Safetensors)
    }

    /// [`Self::load_model`] from the files of `format`: the authors' original
    /// `.pt` checkpoints hold the same weights as the safetensors copies.
    pub fn load_model_as(&self, root: &Path, format: WeightFormat) -> Result<AnyPredictor> {
        let files = self.model_files_as(root, format);
        Ok(match (self.method, files.as_slice()) {
            (PublishedMethod::Ensemble, _) => AnyPredictor::Ensemble(
                GaussianEnsemble::load_members(&files)
                    .with_context(|| format!("loading the ensemble of {}", self.label()))?,
            ),
            (_, [file, ..]) => AnyPredictor::from(
                QuantileController::load(file)
                    .with_context(|| format!("loading {}", file.display()))?,
            ),
            (_, []) => bail!("{}: no model file", self.label()),
        })
    }

    /// The run's calibration data under `root`, filtered to its group.
    pub fn load_data(&self, root: &Path) -> Result<Transitions> {
        let path = root.join(&self.data);
        let mut data =
            Transitions::read_csv(&path).with_context(|| format!("reading {}", path.display()))?;
        if let Some(g) = self.group {
            data = data.filter_id("group", g)?;
        }
        Ok(data)
    }

    /// Replay options of `method` at the run's beta.
    pub fn options(&self, method: MethodKind) -> Result<ReplayOptions> {
        let settings = SessionSettings::new()
            .method(method.spec())
            .beta(self.beta)
            .check()?;
        Ok(ReplayOptions::new(settings))
    }

    /// The model files of this run under `root` (five for the ensemble), the
    /// safetensors copies.
    pub fn model_files(&self, root: &Path) -> Vec<PathBuf> {
        self.model_files_as(root, WeightFormat::Safetensors)
    }

    /// The model files of this run under `root` in `format`.
    pub fn model_files_as(&self, root: &Path, format: WeightFormat) -> Vec<PathBuf> {
        let dir = root.join("models").join(&self.model_dir);
        let ext = format.extension();
        match self.method {
            PublishedMethod::Ensemble => (0..5)
                .map(|i| dir.join(format!("remapping_{i}_epoch_final.{ext}")))
                .collect(),
            _ => vec![dir.join(format!("epoch_final.{ext}"))],
        }
    }
}

/// The two files the authors' weights come in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightFormat {
    /// The safetensors copies.
    Safetensors,
    /// The original PyTorch checkpoints (`torch.save` of a `state_dict`).
    PyTorch,
}

impl WeightFormat {
    /// The file extension.
    pub fn extension(self) -> &'static str {
        match self {
            WeightFormat::Safetensors => "safetensors",
            WeightFormat::PyTorch => "pt",
        }
    }
}

/// Every run with published metrics, with the betas and groups of the data
/// README ("How the published numbers were computed").
pub fn published_runs() -> Vec<PublishedRun> {
    use Context::{ControlPrecision, LatentPreferences};
    // (env, context, data folder, model folder prefix, beta, users)
    type Setting = (
        Env,
        Context,
        &'static str,
        &'static str,
        f64,
        &'static [Who],
    );
    #[rustfmt::skip]
    let settings: [Setting; 6] = [
        (Env::GridWorld, LatentPreferences, "gridworld/latent_prefs", "2d_nav_latent_prefs", 1.5, &[Who::Alice, Who::Bob]),
        (Env::GridWorld, ControlPrecision, "gridworld/control_prec", "2d_nav_controlprec", 1.0, &[Who::Alice]),
        (Env::Goal, LatentPreferences, "goal7dof/latent_prefs", "7dof_goal_latent_prefs", 0.05, &[Who::Alice, Who::Bob]),
        (Env::Goal, ControlPrecision, "goal7dof/control_prec", "7dof_goal_controlprec", 0.05, &[Who::Alice]),
        (Env::Cup, LatentPreferences, "cup7dof/latent_prefs", "7dof_cup_latent_prefs", 0.15, &[Who::Alice, Who::Bob]),
        (Env::Cup, ControlPrecision, "cup7dof/control_prec", "7dof_cup_controlprec", 0.12, &[Who::Alice]),
    ];
    let mut runs = Vec::new();
    for (env, context, data_dir, model_prefix, beta, users) in settings {
        for method in PublishedMethod::ALL {
            for &user in users {
                // The cup-grasping files hold both users' trajectories.
                let group = match (env, context, user) {
                    (Env::Cup, LatentPreferences, Who::Alice) => Some("010"),
                    (Env::Cup, LatentPreferences, Who::Bob) => Some("009"),
                    _ => None,
                };
                let model_dir = format!("{model_prefix}_{}", method.name());
                runs.push(PublishedRun {
                    env,
                    context,
                    method,
                    user,
                    results: format!(
                        "results/{model_dir}/{}_calibration_results_{user}.json",
                        method.name()
                    ),
                    model_dir,
                    data: format!("{data_dir}/calib_{user}.csv"),
                    group,
                    beta,
                });
            }
        }
    }
    runs
}

/// Metrics the authors published for one run.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PublishedMetrics {
    /// Pooled coverage.
    pub coverage: f64,
    /// Mean interval size (for the ensemble: the mean 1-sigma half-width).
    pub mean_interval_size: f64,
    /// Standard deviation of the interval size.
    pub std_interval_size: f64,
    /// Student's t statistic, flagged vs unflagged error (ACQR runs).
    pub t_statistic: Option<f64>,
    /// Its degrees of freedom.
    pub t_df: Option<f64>,
    /// Its p-value.
    pub t_pvalue: Option<f64>,
    /// Mean prediction error at flagged steps (ACQR runs).
    pub mean_error_uncertain: Option<f64>,
    /// Mean prediction error at unflagged steps (ACQR runs).
    pub mean_error_certain: Option<f64>,
}

fn field(text: &str, key: &str) -> Option<f64> {
    let start = text.find(&format!("{key}="))? + key.len() + 1;
    let rest = &text[start..];
    let end = rest.find([',', ')']).unwrap_or(rest.len());
    rest[..end].trim().parse().ok()
}

/// Reads a published results file (all values are strings there; the
/// t-test is scipy's `TtestResult(statistic=.., pvalue=.., df=..)` repr).
pub fn read_published(path: &Path) -> Result<PublishedMetrics> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let num = |k: &str| -> Option<f64> { v.get(k)?.as_str()?.parse().ok() };
    let need = |k: &str| -> Result<f64> {
        match num(k) {
            Some(x) => Ok(x),
            None => bail!("{}: missing or non-numeric `{k}`", path.display()),
        }
    };
    let ttest = v.get("ttest_result").and_then(|t| t.as_str()).unwrap_or("");
    Ok(PublishedMetrics {
        coverage: need("coverage")?,
        mean_interval_size: need("mean_interval_size")?,
        std_interval_size: need("std_interval_size")?,
        t_statistic: field(ttest, "statistic"),
        t_df: field(ttest, "df"),
        t_pvalue: field(ttest, "pvalue"),
        mean_error_uncertain: num("mean_prediction_error_at_uncertain_states"),
        mean_error_certain: num("mean_prediction_error_at_certain_states"),
    })
}

/// The paper's algorithm a run stands for, if it is one of the paper's rows.
pub(crate) fn paper_algorithm(
    method: MethodKind,
    predictor: PredictorKind,
) -> Option<PublishedMethod> {
    match (method, predictor) {
        (MethodKind::AcqrPaper, PredictorKind::Quantile) => Some(PublishedMethod::Acqr),
        (MethodKind::QrPaper, PredictorKind::Quantile) => Some(PublishedMethod::Qr),
        (MethodKind::Qr | MethodKind::QrPaper, PredictorKind::Ensemble) => {
            Some(PublishedMethod::Ensemble)
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_scipy_ttest_repr() {
        let t =
            "TtestResult(statistic=26.54708515618037, pvalue=2.0910101845978502e-146, df=5627.0)";
        assert_eq!(field(t, "statistic"), Some(26.54708515618037));
        assert_eq!(field(t, "pvalue"), Some(2.0910101845978502e-146));
        assert_eq!(field(t, "df"), Some(5627.0));
    }

    #[test]
    fn lists_every_published_run() {
        let runs = published_runs();
        // 6 settings x 3 methods, Alice everywhere and Bob in the 3 latent settings.
        assert_eq!(runs.len(), 27);
        assert!(
            runs.iter()
                .any(|r| r.label() == "cup/latent_prefs/acqr/bob" && r.group == Some("009"))
        );
    }
}
