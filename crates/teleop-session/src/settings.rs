//! A session's settings: the calibration method and the monitor's threshold,
//! checked once, with the ranges a live session accepts.

use conformal::{MethodSpec, UncertaintyMonitor, ValidMethodSpec};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::policy::QueryPolicy;

/// Default uncertainty threshold `beta` (the paper's goal-reaching value).
pub const DEFAULT_BETA: f64 = 0.05;

/// The method a live session starts with where a person drives it (the web
/// UI's default). Chosen by measurement: `cteleop reproduce` replays every
/// candidate from a cold start on our runs and the authors' and picks the
/// narrowest method that bounds every first step with coverage near the
/// target (the report's "live session starts with" table,
/// `teleop_experiments::measure_live_default`); its test fails when the
/// measurement picks another. The session API's own default stays exact
/// ACQR, the paper's method.
pub const LIVE_DEFAULT_METHOD: conformal::MethodKind = conformal::MethodKind::Pid;

/// The ranges a live session accepts. They are narrower than what the
/// calibration core allows: a value outside them is legal mathematics but no
/// setting a person should be driven with (alpha 0.9999999999 never flags,
/// gamma 1e308 leaves intervals unbounded for ever).
pub mod ranges {
    /// Target miscoverage alpha: `[ALPHA_MIN, ALPHA_MAX]`.
    pub const ALPHA_MIN: f64 = 0.001;
    /// See [`ALPHA_MIN`].
    pub const ALPHA_MAX: f64 = 0.5;
    /// ACI step size gamma: `(0, GAMMA_MAX]`.
    pub const GAMMA_MAX: f64 = 1.0;
    /// Uncertainty threshold beta, in action units: `[0, BETA_MAX]`.
    pub const BETA_MAX: f64 = 1e6;
    /// Score window of the windowed methods: `[1, WINDOW_MAX]` scores.
    pub const WINDOW_MAX: usize = 10_000_000;
    /// Answers between adaptation rounds: `[1, ADAPT_EVERY_MAX]`.
    pub const ADAPT_EVERY_MAX: u64 = 10_000;
    /// Epochs of one adaptation round: `[1, ADAPT_EPOCHS_MAX]`.
    pub const ADAPT_EPOCHS_MAX: usize = 1000;
    /// Rows per Adam step of an adaptation round: `[1, ADAPT_BATCH_MAX]`.
    pub const ADAPT_BATCH_MAX: usize = 65_536;
    /// Answers one adaptation round trains on: `[1, ADAPT_WINDOW_MAX]`.
    pub const ADAPT_WINDOW_MAX: usize = 100_000;
}

/// Unchecked settings of a session; [`SessionSettings::check`] turns them
/// into [`ValidSessionSettings`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SessionSettings {
    /// The calibration method and its parameters (default exact ACQR):
    /// `{"method": "acqr", "alpha": 0.1, "gamma": 0.005, "score": ...}`, the
    /// fields of the method named by `method`.
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub method: MethodSpec,
    /// A step with `U_t > beta` is flagged (default [`DEFAULT_BETA`]).
    pub beta: f64,
    /// When the robot asks for the intended action ([`QueryPolicy`]; default
    /// `always`): `always`, `random:P`, `flagged`, `uncertainty:PMIN,PMAX` or
    /// `budget:LABELS,STEPS`.
    #[serde(default, skip_serializing_if = "is_always")]
    #[cfg_attr(feature = "openapi", schema(value_type = String, example = "budget:25,100"))]
    pub query: QueryPolicy,
    /// The seed of the policy's draws (default 0): with the step index it
    /// fixes which steps are asked ([`crate::label_draw`]).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub label_seed: u64,
    /// Whether, and how, the controller learns its user from the answers
    /// ([`AdaptSettings`]; default off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adapt: Option<AdaptSettings>,
}

/// How the controller learns its user: after every `every` new answers a
/// copy of it is fine-tuned on the answered steps (warm start, the training
/// loss, a `replay_share` of the training population; [`teleop_model::fine_tune`])
/// and takes over at a step boundary. `{"every": 20}` takes the rest as defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(default, deny_unknown_fields)]
pub struct AdaptSettings {
    /// A round starts after every `every` new answers (default 20; 1 to 10,000).
    /// A user whose intent shifts within a session (a route the controller
    /// cannot see) is followed more closely by a round every answer or two on a
    /// short `window`: `cteleop reproduce` runs 2 and 100 and reports the
    /// defaults beside them (section "The controller learns its user").
    pub every: u64,
    /// Passes over the round's rows (default 30; 1 to 1,000).
    pub epochs: usize,
    /// Adam's learning rate (default 0.0005; above 0, at most 1). A sixth of the
    /// rate the controllers are trained with: a round starts from weights that fit,
    /// and on the quick reproduction's Bobs (`cteleop reproduce --quick`, the section
    /// "The controller learns its user") 0.003 left the last third's prediction error
    /// at 75 % (goal reaching) and 55 % (cup grasping) of the unadapted controller's,
    /// 0.0005 at 52 % and 36 %.
    pub lr: f64,
    /// Rows per Adam step (default 64; 1 to 65,536).
    pub batch_size: usize,
    /// Share of each round's rows replayed from the training population, so
    /// the controller does not forget what the user has not shown it yet
    /// (default 0.5; 0 to 0.9; above 0 the session needs the population:
    /// [`crate::Session::set_replay_population`]).
    pub replay_share: f64,
    /// The most recent answers a round trains on (default 2,000; 1 to
    /// 100,000): it bounds a round's time however long the session runs.
    pub window: usize,
    /// Seed of the rounds: round `k` trains with a seed fixed by `seed` and `k`
    /// (default 0).
    pub seed: u64,
    /// Whether the step after a round waits for it (default false: the round
    /// runs on its own thread and takes over at the first step boundary after
    /// it finishes). A replay waits, so the same answers and seed give the
    /// same versions at the same steps every time.
    pub wait: bool,
}

impl Default for AdaptSettings {
    fn default() -> Self {
        Self {
            every: 20,
            epochs: 30,
            lr: 0.0005,
            batch_size: 64,
            replay_share: 0.5,
            window: 2000,
            seed: 0,
            wait: false,
        }
    }
}

impl AdaptSettings {
    /// Checks every value against [`ranges`].
    pub fn check(&self) -> Result<()> {
        use ranges::*;
        let out = |name, value, range| Err(Error::SettingOutOfRange { name, value, range });
        if !(1..=ADAPT_EVERY_MAX).contains(&self.every) {
            return out("adapt.every", self.every as f64, "1 to 10000 answers");
        }
        if !(1..=ADAPT_EPOCHS_MAX).contains(&self.epochs) {
            return out("adapt.epochs", self.epochs as f64, "1 to 1000");
        }
        if !(self.lr > 0.0 && self.lr <= 1.0) {
            return out("adapt.lr", self.lr, "above 0, at most 1");
        }
        if !(1..=ADAPT_BATCH_MAX).contains(&self.batch_size) {
            return out("adapt.batch_size", self.batch_size as f64, "1 to 65536");
        }
        if !(0.0..=teleop_model::REPLAY_SHARE_MAX).contains(&self.replay_share) {
            return out("adapt.replay_share", self.replay_share, "0 to 0.9");
        }
        if !(1..=ADAPT_WINDOW_MAX).contains(&self.window) {
            return out("adapt.window", self.window as f64, "1 to 100000 answers");
        }
        Ok(())
    }

    /// The training options of round `round` (1-based) for a controller
    /// trained at quantile level `alpha`: one worker thread (the control
    /// loop keeps the other core), no input standardisation (the network
    /// takes raw inputs), a seed mixed from `seed` and the round.
    pub fn train_options(&self, alpha: f64, round: u32) -> Result<teleop_model::ValidTrainOptions> {
        // SplitMix64's increment: rounds of one seed get well-spread seeds.
        let seed = self
            .seed
            .wrapping_add(u64::from(round).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        Ok(teleop_model::TrainOptions::default()
            .epochs(self.epochs)
            .batch_size(self.batch_size)
            .lr(self.lr)
            .alpha(alpha)
            .seed(seed)
            .threads(1)
            .standardize_inputs(false)
            .check()?)
    }
}

fn is_always(q: &QueryPolicy) -> bool {
    *q == QueryPolicy::Always
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

impl Default for SessionSettings {
    fn default() -> Self {
        Self {
            method: MethodSpec::default(),
            beta: DEFAULT_BETA,
            query: QueryPolicy::Always,
            label_seed: 0,
            adapt: None,
        }
    }
}

impl SessionSettings {
    /// The defaults: exact ACQR (alpha 0.1, gamma 0.005, eps 0.001), beta 0.05.
    pub fn new() -> Self {
        Self::default()
    }

    /// The calibration method.
    pub fn method(mut self, method: MethodSpec) -> Self {
        self.method = method;
        self
    }

    /// The uncertainty threshold, in `[0, 1e6]`.
    pub fn beta(mut self, beta: f64) -> Self {
        self.beta = beta;
        self
    }

    /// When to ask for the intended action.
    pub fn query(mut self, query: QueryPolicy) -> Self {
        self.query = query;
        self
    }

    /// The seed of the query policy's draws.
    pub fn label_seed(mut self, seed: u64) -> Self {
        self.label_seed = seed;
        self
    }

    /// Whether, and how, the controller learns its user.
    pub fn adapt(mut self, adapt: Option<AdaptSettings>) -> Self {
        self.adapt = adapt;
        self
    }

    /// Checks every value once, against the calibration core and against
    /// the session [`ranges`]. A policy that leaves steps unlabelled needs a
    /// method that learns from a fraction of the labels (not a published
    /// loop).
    pub fn check(self) -> Result<ValidSessionSettings> {
        let method = self.method.check()?;
        let monitor = UncertaintyMonitor::new(self.beta)?;
        check_ranges(&method, self.beta)?;
        let query = self.query.check()?;
        if query != QueryPolicy::Always && method.kind().props().published {
            return Err(Error::PolicyNeedsIntermittent {
                policy: query.to_string(),
                method: method.name(),
            });
        }
        if let Some(adapt) = &self.adapt {
            adapt.check()?;
        }
        Ok(ValidSessionSettings {
            method,
            monitor,
            query,
            label_seed: self.label_seed,
            adapt: self.adapt,
        })
    }
}

fn check_ranges(method: &ValidMethodSpec, beta: f64) -> Result<()> {
    use ranges::*;
    let out = |name, value, range| Err(Error::SettingOutOfRange { name, value, range });
    let alpha = method.alpha();
    if !(ALPHA_MIN..=ALPHA_MAX).contains(&alpha) {
        return out("alpha", alpha, "0.001 to 0.5");
    }
    if let Some(gamma) = method.gamma()
        && gamma > GAMMA_MAX
    {
        return out("gamma", gamma, "above 0, at most 1");
    }
    if beta > BETA_MAX {
        return out("beta", beta, "0 to 1e6");
    }
    if let Some(w) = method.window()
        && w > WINDOW_MAX
    {
        return out("window", w as f64, "1 to 1e7 scores");
    }
    Ok(())
}

/// Checked [`SessionSettings`]. Serialises as the unchecked form and
/// deserialises through [`SessionSettings::check`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "SessionSettings", into = "SessionSettings")]
pub struct ValidSessionSettings {
    method: ValidMethodSpec,
    monitor: UncertaintyMonitor,
    query: QueryPolicy,
    label_seed: u64,
    adapt: Option<AdaptSettings>,
}

impl TryFrom<SessionSettings> for ValidSessionSettings {
    type Error = Error;

    fn try_from(s: SessionSettings) -> Result<Self> {
        s.check()
    }
}

impl From<ValidSessionSettings> for SessionSettings {
    fn from(v: ValidSessionSettings) -> Self {
        Self {
            method: v.method.into(),
            beta: v.monitor.beta(),
            query: v.query,
            label_seed: v.label_seed,
            adapt: v.adapt,
        }
    }
}

impl ValidSessionSettings {
    /// The calibration method.
    pub fn method(&self) -> &ValidMethodSpec {
        &self.method
    }

    /// The uncertainty monitor (its threshold beta).
    pub fn monitor(&self) -> UncertaintyMonitor {
        self.monitor
    }

    /// The threshold beta.
    pub fn beta(&self) -> f64 {
        self.monitor.beta()
    }

    /// When to ask for the intended action.
    pub fn query(&self) -> QueryPolicy {
        self.query
    }

    /// The seed of the query policy's draws.
    pub fn label_seed(&self) -> u64 {
        self.label_seed
    }

    /// How the controller learns its user, if it does.
    pub fn adapt(&self) -> Option<&AdaptSettings> {
        self.adapt.as_ref()
    }

    /// The same settings with adaptation on (`Some`) or off.
    pub fn with_adapt(&self, adapt: Option<AdaptSettings>) -> Result<Self> {
        SessionSettings::from(self.clone()).adapt(adapt).check()
    }

    /// The same settings asking by `query` with draws seeded by `label_seed`.
    pub fn with_query(&self, query: QueryPolicy, label_seed: u64) -> Result<Self> {
        SessionSettings::from(self.clone())
            .query(query)
            .label_seed(label_seed)
            .check()
    }

    /// The same settings with another threshold (calibration unchanged).
    pub fn with_beta(&self, beta: f64) -> Result<Self> {
        SessionSettings::from(self.clone()).beta(beta).check()
    }

    /// These settings as a predictor of `kind` runs them: a point predictor's
    /// interval has zero width, so it is calibrated with the additive score
    /// (eq. 14 at zero width: `mean -+ lambda_t`, lambda in action units)
    /// whatever score was asked; any other kind keeps them.
    pub fn for_kind(&self, kind: teleop_model::PredictorKind) -> Result<Self> {
        if kind != teleop_model::PredictorKind::Point
            || self.method().score() == conformal::ScoreFunction::Additive
        {
            return Ok(self.clone());
        }
        SessionSettings::new()
            .method(
                MethodSpec::from(self.method().clone()).score(conformal::ScoreFunction::Additive),
            )
            .beta(self.beta())
            .query(self.query)
            .label_seed(self.label_seed)
            .adapt(self.adapt.clone())
            .check()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_check_and_round_trip_through_json() {
        let v = SessionSettings::new().check().unwrap();
        assert_eq!(v.method().name(), "acqr");
        assert_eq!(v.beta(), DEFAULT_BETA);
        let json = serde_json::to_string(&v).unwrap();
        let back: ValidSessionSettings = serde_json::from_str(&json).unwrap();
        assert_eq!(back, v);
    }

    #[test]
    fn adapt_settings_take_defaults_and_refuse_unknown_fields() {
        let v: SessionSettings = serde_json::from_str(
            r#"{"method":{"method":"acqr"},"beta":0.05,"adapt":{"every":10}}"#,
        )
        .unwrap();
        assert_eq!(v.adapt.as_ref().unwrap().every, 10);
        assert_eq!(v.adapt.as_ref().unwrap().epochs, 30);
        let back: SessionSettings =
            serde_json::from_str(&serde_json::to_string(&v.clone().check().unwrap()).unwrap())
                .unwrap();
        assert_eq!(back.check().unwrap(), v.check().unwrap());
        let bad = serde_json::from_str::<SessionSettings>(
            r#"{"method":{"method":"acqr"},"beta":0.05,"adapt":{"evry":10}}"#,
        );
        assert!(bad.unwrap_err().to_string().contains("evry"));
    }

    #[test]
    fn every_out_of_range_value_is_refused() {
        let acqr = MethodSpec::default();
        for s in [
            SessionSettings::new().method(acqr.clone().alpha(0.9999999999)),
            SessionSettings::new().method(acqr.clone().alpha(0.0001)),
            SessionSettings::new().method(acqr.clone().alpha(1.5)),
            SessionSettings::new().method(acqr.clone().gamma(1e308).unwrap()),
            SessionSettings::new().method(acqr.clone().gamma(0.0).unwrap()),
            SessionSettings::new().method(acqr.clone().epsilon(-1.0)),
            SessionSettings::new().beta(f64::NAN),
            SessionSettings::new().beta(-1.0),
            SessionSettings::new().beta(1e7),
            SessionSettings::new().adapt(Some(AdaptSettings {
                every: 0,
                ..Default::default()
            })),
            SessionSettings::new().adapt(Some(AdaptSettings {
                epochs: 0,
                ..Default::default()
            })),
            SessionSettings::new().adapt(Some(AdaptSettings {
                lr: f64::NAN,
                ..Default::default()
            })),
            SessionSettings::new().adapt(Some(AdaptSettings {
                lr: 2.0,
                ..Default::default()
            })),
            SessionSettings::new().adapt(Some(AdaptSettings {
                replay_share: 0.95,
                ..Default::default()
            })),
            SessionSettings::new().adapt(Some(AdaptSettings {
                window: 0,
                ..Default::default()
            })),
            SessionSettings::new().adapt(Some(AdaptSettings {
                batch_size: 0,
                ..Default::default()
            })),
        ] {
            assert!(s.clone().check().is_err(), "{s:?}");
        }
        assert!(
            SessionSettings::new()
                .method(acqr.gamma(1.0).unwrap().alpha(0.5))
                .beta(1e6)
                .check()
                .is_ok()
        );
    }
}
