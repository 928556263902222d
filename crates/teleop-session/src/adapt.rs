//! The controller learns its user ([`Adaptation`]): the session keeps the answered
//! steps, fine-tunes a copy of the controller on them after every `every` new answers
//! (off the control thread unless the settings say wait), and the copy takes over at
//! a step boundary. The calibrator goes on across the swap.
//!
//! Why the guarantee survives the swap: adaptive conformal inference's long-run bound
//! on the miscoverage (Gibbs and Candès 2021; the paper's eq. 9 with eq. 10) holds for
//! any sequence of scores, so for any sequence of predictors, including one that
//! changes with the answers. What a swap can cost is a transient: `lambda_t` was
//! learnt for the old weights, so the first steps after a swap may be wider or
//! narrower than needed until the update catches up.

use std::sync::Arc;
use std::thread::JoinHandle;

use serde::{Deserialize, Serialize};
use teleop_model::{
    ControllerScratch, FineTuned, Predictor, PredictorDims, QuantileController, QuantileOutput,
    TrainingData,
};

use crate::error::{Error, Result};
use crate::settings::AdaptSettings;

/// One adapted version of the controller: what it was trained on and when it
/// took over. Version 0 is the controller the session was made with.
#[derive(Debug, Clone)]
pub struct AdaptedVersion {
    /// Its number, from 1.
    pub version: u32,
    /// The answers the session had when its round started (it trained on the
    /// most recent `window` of them).
    pub answers: u64,
    /// The step at which its round started (the step the last answer ended).
    pub started_at: u64,
    /// The first step it decided.
    pub took_over_at: u64,
    /// The round's loss before and after, on its own rows.
    pub loss_before: f64,
    /// See [`AdaptedVersion::loss_before`].
    pub loss_after: f64,
    /// The round's rows from the user and from the replay population.
    pub user_rows: usize,
    /// See [`AdaptedVersion::user_rows`].
    pub replay_rows: usize,
    /// The weights, while a store may still have to write them: a version
    /// gives them up when one of a later step takes over, by when a store
    /// has written it with the step it took over at (the step's commit comes
    /// before the next step decides). So a long session holds the weights of
    /// the version deciding, not one copy per round (3,207 `f32`, 12.8 KB, for
    /// the paper's 7-DoF controller: at 10 steps a second, a quarter of them
    /// answered and a round every 20 answers, one copy per round would grow a
    /// session by some 6 MB an hour), and a resumed one is given only the last
    /// version's. `None` once given up.
    pub model: Option<Arc<QuantileController>>,
}

/// A round whose weights were refused (a diverged loss, no replay population):
/// counted and reported, never served; the last good weights stay.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RefusedRound {
    /// The round's number (the version it would have been).
    pub round: u32,
    /// The answers it would have trained on.
    pub answers: u64,
    /// The step at which it was refused.
    pub at: u64,
    /// Why.
    pub reason: String,
}

/// What a session's adaptation has done, for the front ends' JSON and reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct AdaptationSummary {
    /// The version deciding now (0: the controller the session was made with).
    pub version: u32,
    /// Answers kept so far.
    pub answers: u64,
    /// Per version in use or used, the step it took over.
    pub took_over_at: Vec<u64>,
    /// Whether a round is training now.
    pub training: bool,
    /// Rounds refused and why.
    pub refused: Vec<RefusedRound>,
}

/// What a store keeps of a session's adaptation, to restore it
/// ([`Adaptation::restore`]).
#[derive(Debug, Clone, Default)]
pub struct StoredAdaptation {
    /// Answers the session had in all.
    pub answers: u64,
    /// The most recent of them (at least the last `window`, or all), oldest
    /// first: `state ++ input` per row, as `f32` (the cast the session makes).
    pub x: Vec<f32>,
    /// Their intended actions, as `f32`.
    pub y: Vec<f32>,
    /// The versions that took over, in order.
    pub versions: Vec<AdaptedVersion>,
    /// The rounds refused, in order.
    pub refused: Vec<RefusedRound>,
}

enum Job {
    Running(JoinHandle<teleop_model::Result<FineTuned>>),
    Done(teleop_model::Result<FineTuned>),
}

struct Round {
    job: Job,
    number: u32,
    answers: u64,
    started_at: u64,
}

/// A session's adaptation: the answered steps, the versions, the round training now.
pub struct Adaptation {
    settings: AdaptSettings,
    /// The quantile level the controller was trained at (its loss's).
    alpha: f64,
    dims: PredictorDims,
    replay: Option<Arc<TrainingData>>,
    /// The kept answers, `state ++ input` and the intended action, as the network sees them.
    x: Vec<f32>,
    y: Vec<f32>,
    answers: u64,
    /// The version in use once one took over: its number, weights and buffers.
    current: Option<(u32, Arc<QuantileController>, ControllerScratch)>,
    base: Arc<QuantileController>,
    round: Option<Round>,
    /// A round came due while another was training: it starts when that one ends.
    due: bool,
    versions: Vec<AdaptedVersion>,
    refused: Vec<RefusedRound>,
}

impl std::fmt::Debug for Adaptation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Adaptation")
            .field("settings", &self.settings)
            .field("answers", &self.answers)
            .field("version", &self.version())
            .field("training", &self.round.is_some())
            .field("refused", &self.refused)
            .finish_non_exhaustive()
    }
}

impl Adaptation {
    /// Adaptation of `predictor` as `settings` say: it must be the paper's
    /// quantile controller ([`Predictor::quantile_controller`]).
    pub fn new<P: Predictor>(predictor: &P, settings: AdaptSettings) -> Result<Self> {
        settings.check()?;
        let Some(base) = predictor.quantile_controller() else {
            return Err(Error::NotAdaptable {
                kind: match predictor.kind() {
                    teleop_model::PredictorKind::Quantile => "a chain MLP or an ONNX graph",
                    k => k.name(),
                },
            });
        };
        let dims = predictor.dims();
        Ok(Self {
            alpha: base.metadata().alpha.unwrap_or(0.1),
            dims,
            replay: None,
            x: Vec::new(),
            y: Vec::new(),
            answers: 0,
            current: None,
            base: Arc::new(base.clone()),
            round: None,
            due: false,
            versions: Vec::new(),
            refused: Vec::new(),
            settings,
        })
    }

    /// The settings.
    pub fn settings(&self) -> &AdaptSettings {
        &self.settings
    }

    /// Sets the training population a round replays a share of: rows of
    /// `state ++ input` and the action, the controller's widths.
    pub fn set_replay_population(&mut self, rows: Arc<TrainingData>) -> Result<()> {
        if rows.in_dim() != self.dims.input_width() || rows.out_dim() != self.dims.action {
            return Err(Error::ReplayPopulation {
                reason: format!(
                    "rows of {} inputs and {} actions; the controller takes {} and gives {}",
                    rows.in_dim(),
                    rows.out_dim(),
                    self.dims.input_width(),
                    self.dims.action
                ),
            });
        }
        self.replay = Some(rows);
        Ok(())
    }

    /// Whether a round would be refused for want of a replay population.
    pub fn needs_replay_population(&self) -> bool {
        self.settings.replay_share > 0.0 && self.replay.is_none()
    }

    /// The version deciding now (0: the session's own controller).
    pub fn version(&self) -> u32 {
        self.current.as_ref().map_or(0, |(v, _, _)| *v)
    }

    /// Answers kept so far.
    pub fn answers(&self) -> u64 {
        self.answers
    }

    /// Every version that took over, in order.
    pub fn versions(&self) -> &[AdaptedVersion] {
        &self.versions
    }

    /// Rounds refused, in order.
    pub fn refused(&self) -> &[RefusedRound] {
        &self.refused
    }

    /// Whether a round is training now.
    pub fn training(&self) -> bool {
        self.round.is_some()
    }

    /// What adaptation has done.
    pub fn summary(&self) -> AdaptationSummary {
        AdaptationSummary {
            version: self.version(),
            answers: self.answers,
            took_over_at: self.versions.iter().map(|v| v.took_over_at).collect(),
            training: self.training(),
            refused: self.refused.clone(),
        }
    }

    /// Restores what a stored session had ([`StoredAdaptation`]): its
    /// answered steps, the versions that took over (the last deciding) and
    /// the rounds refused, after `steps` steps. A round that was due or
    /// training when the session stopped starts again (the same answers and
    /// seed give the same weights). Refuses, changing nothing, what does not
    /// fit this session: other widths, rounds not numbered 1, 2, ... in
    /// order, a version or refusal later than the stored log.
    pub fn restore(&mut self, stored: StoredAdaptation, steps: u64) -> Result<()> {
        let StoredAdaptation {
            answers,
            x,
            y,
            versions,
            refused,
        } = stored;
        let (w, a) = (self.dims.input_width(), self.dims.action);
        let kept = y.len() / a;
        if x.len() != kept * w || y.len() != kept * a || kept as u64 > answers {
            return Err(Error::StoredAnswers {
                reason: format!(
                    "stored answers ({} inputs and {} actions for {answers} answers) do not fit the controller's widths ({w} and {a})",
                    x.len(),
                    y.len()
                ),
            });
        }
        if kept < (answers as usize).min(self.settings.window) {
            return Err(Error::StoredAnswers {
                reason: format!(
                    "{kept} stored answers of {answers}: a round trains on the last {}",
                    self.settings.window
                ),
            });
        }
        // Every round has one number, versions and refusals together.
        let mut numbers: Vec<u32> = versions
            .iter()
            .map(|v| v.version)
            .chain(refused.iter().map(|r| r.round))
            .collect();
        numbers.sort_unstable();
        if let Some((i, &n)) = numbers
            .iter()
            .enumerate()
            .find(|&(i, &n)| n as usize != i + 1)
        {
            return Err(Error::AdaptedVersion {
                version: n,
                reason: format!(
                    "rounds are numbered 1 to {}; this is number {}",
                    numbers.len(),
                    i + 1
                ),
            });
        }
        for pair in versions.windows(2) {
            if pair[1].version < pair[0].version || pair[1].took_over_at < pair[0].took_over_at {
                return Err(Error::AdaptedVersion {
                    version: pair[1].version,
                    reason: "the versions are not in the order they took over".into(),
                });
            }
        }
        if let Some(last) = versions.last()
            && last.model.is_none()
        {
            return Err(Error::AdaptedVersion {
                version: last.version,
                reason: "the last version, which decides, comes without its weights".into(),
            });
        }
        for v in &versions {
            let problem = if v.model.as_ref().is_some_and(|m| m.dims() != self.dims) {
                Some("its widths differ from the controller's")
            } else if v.answers > answers || v.took_over_at > steps {
                Some("it is later than the stored log")
            } else {
                None
            };
            if let Some(reason) = problem {
                return Err(Error::AdaptedVersion {
                    version: v.version,
                    reason: reason.into(),
                });
            }
        }
        if let Some(r) = refused.iter().find(|r| r.answers > answers || r.at > steps) {
            return Err(Error::AdaptedVersion {
                version: r.round,
                reason: "the refused round is later than the stored log".into(),
            });
        }
        self.x = x;
        self.y = y;
        self.answers = answers;
        self.trim();
        self.current = versions.last().and_then(|v| {
            let model = v.model.as_ref()?;
            Some((v.version, Arc::clone(model), ControllerScratch::default()))
        });
        // The answers the last round, taken over or refused, came due at.
        let done = versions
            .iter()
            .map(|v| v.answers)
            .chain(refused.iter().map(|r| r.answers))
            .max()
            .unwrap_or(0);
        self.versions = versions;
        self.refused = refused;
        self.give_up_weights_before(steps);
        self.round = None;
        self.due = false;
        // A round was due, or training, when the session stopped.
        let every = self.settings.every;
        if self.answers / every > done / every {
            self.start_round(steps);
        }
        Ok(())
    }

    /// The versions that took over at step `n` and the rounds refused at it:
    /// what a store writes with step `n` (each took over, or was refused, at
    /// the step boundary before step `n` decided, or while its answer was
    /// taken).
    pub fn at_step(&self, n: u64) -> (&[AdaptedVersion], &[RefusedRound]) {
        fn tail<T>(all: &[T], at: impl Fn(&T) -> u64, n: u64) -> &[T] {
            let from = all.iter().rposition(|x| at(x) < n).map_or(0, |i| i + 1);
            let to = all.iter().rposition(|x| at(x) <= n).map_or(0, |i| i + 1);
            &all[from.min(to)..to]
        }
        (
            tail(&self.versions, |v| v.took_over_at, n),
            tail(&self.refused, |r| r.at, n),
        )
    }

    /// Predicts with the adapted weights, if a version took over; `None`
    /// means the session's own controller decides.
    pub(crate) fn predict_into(
        &mut self,
        state: &[f64],
        input: &[f64],
        out: &mut QuantileOutput,
    ) -> Option<teleop_model::Result<()>> {
        let (_, model, scratch) = self.current.as_mut()?;
        Some(model.predict_into(state, input, scratch, out))
    }

    /// The step boundary before step `t` decides: a finished round takes over
    /// (or is refused), and a round that came due meanwhile starts.
    pub(crate) fn boundary(&mut self, t: u64) {
        let finished = match &self.round {
            Some(Round {
                job: Job::Running(h),
                ..
            }) => h.is_finished(),
            Some(Round {
                job: Job::Done(_), ..
            }) => true,
            None => false,
        };
        if !finished {
            return;
        }
        let Some(round) = self.round.take() else {
            return;
        };
        let result = match round.job {
            Job::Done(r) => r,
            Job::Running(h) => h.join().unwrap_or(Err(teleop_model::Error::WorkerPanicked)),
        };
        match result {
            Ok(tuned) => {
                let model = Arc::new(tuned.model);
                self.versions.push(AdaptedVersion {
                    version: round.number,
                    answers: round.answers,
                    started_at: round.started_at,
                    took_over_at: t,
                    loss_before: tuned.loss_before,
                    loss_after: tuned.loss_after,
                    user_rows: tuned.user_rows,
                    replay_rows: tuned.replay_rows,
                    model: Some(Arc::clone(&model)),
                });
                self.give_up_weights_before(t);
                self.current = Some((round.number, model, ControllerScratch::default()));
            }
            Err(e) => self.refused.push(RefusedRound {
                round: round.number,
                answers: round.answers,
                at: t,
                reason: e.to_string(),
            }),
        }
        if std::mem::take(&mut self.due) {
            self.start_round(t);
        }
    }

    /// Drops the weights of the versions that took over before step `t`,
    /// but the last one's (it decides until the next takes over): a store
    /// wrote each with the step it took over at, and nothing else reads
    /// them. Versions that took over at one step all keep theirs until a
    /// later step's does, as a store writes them together.
    fn give_up_weights_before(&mut self, t: u64) {
        let Some(keep) = self.versions.len().checked_sub(1) else {
            return;
        };
        for v in self.versions[..keep].iter_mut().rev() {
            if v.model.is_none() {
                break;
            }
            if v.took_over_at < t {
                v.model = None;
            }
        }
    }

    /// Keeps an answered step (ended at step `t`) and starts a round when
    /// `every` new answers have come.
    pub(crate) fn observe(&mut self, state: &[f64], input: &[f64], action: &[f64], t: u64) {
        // The session checked each value is a finite f32 before it got here.
        self.x.extend(state.iter().chain(input).map(|&v| v as f32));
        self.y.extend(action.iter().map(|&v| v as f32));
        self.answers += 1;
        self.trim();
        if self.answers.is_multiple_of(self.settings.every) {
            if self.round.is_some() {
                self.due = true;
            } else {
                self.start_round(t);
            }
        }
    }

    /// Drops answers beyond the window (the oldest), in chunks so the copy is rare.
    fn trim(&mut self) {
        let (w, a) = (self.dims.input_width(), self.dims.action);
        let kept = self.y.len() / a;
        if kept > self.settings.window + self.settings.window / 4 {
            let drop = kept - self.settings.window;
            self.x.drain(..drop * w);
            self.y.drain(..drop * a);
        }
    }

    fn start_round(&mut self, t: u64) {
        let number = self.versions.len() as u32 + self.refused.len() as u32 + 1;
        let (w, a) = (self.dims.input_width(), self.dims.action);
        let kept = (self.y.len() / a).min(self.settings.window);
        let (x, y) = (
            &self.x[self.x.len() - kept * w..],
            &self.y[self.y.len() - kept * a..],
        );
        let refuse = |reason: String| RefusedRound {
            round: number,
            answers: self.answers,
            at: t,
            reason,
        };
        if self.needs_replay_population() {
            let r = refuse("no replay population was given (replay_share is above 0)".into());
            self.refused.push(r);
            return;
        }
        let options = match self.settings.train_options(self.alpha, number) {
            Ok(o) => o,
            Err(e) => {
                let r = refuse(e.to_string());
                self.refused.push(r);
                return;
            }
        };
        let user = match TrainingData::from_f32(x, y, w, a) {
            Ok(u) => u,
            Err(e) => {
                let r = refuse(e.to_string());
                self.refused.push(r);
                return;
            }
        };
        let base = self
            .current
            .as_ref()
            .map_or_else(|| Arc::clone(&self.base), |(_, c, _)| Arc::clone(c));
        let replay = self.replay.clone();
        let share = self.settings.replay_share;
        let train =
            move || teleop_model::fine_tune(&base, &user, replay.as_deref(), share, &options);
        let job = if self.settings.wait {
            Job::Done(train())
        } else {
            match std::thread::Builder::new()
                .name("cteleop-adapt".into())
                .spawn(train)
            {
                Ok(h) => Job::Running(h),
                Err(e) => Job::Done(Err(teleop_model::Error::Io {
                    path: "adaptation thread".into(),
                    source: e,
                })),
            }
        };
        self.round = Some(Round {
            job,
            number,
            answers: self.answers,
            started_at: t,
        });
    }

    /// Waits for the round training now, if any, and lets it take over before
    /// step `t` (a replay's end, a test).
    pub fn finish(&mut self, t: u64) {
        if let Some(round) = &mut self.round {
            let panicked = || Err(teleop_model::Error::WorkerPanicked);
            round.job = match std::mem::replace(&mut round.job, Job::Done(panicked())) {
                Job::Running(h) => Job::Done(h.join().unwrap_or_else(|_| panicked())),
                done => done,
            };
        }
        self.boundary(t);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Session, SessionSettings};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use teleop_model::{ControllerConfig, TrainOptions, train_controller};

    /// `x` = state ++ input; the population's action is `+0.1 u` per joint, the
    /// user's `-0.1 u` (the other goal), in a part of the state space of its own.
    fn rows(sign: f64, n: usize, seed: u64) -> Vec<([f64; 7], [f64; 2], [f64; 7])> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let mut s: [f64; 7] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
                // The user drives where the population did not (the first joint
                // above 0, the population's below).
                s[0] = -sign * s[0].abs();
                let u: [f64; 2] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
                let a = std::array::from_fn(|j| sign * 0.1 * u[j % 2]);
                (s, u, a)
            })
            .collect()
    }

    fn data(rows: &[([f64; 7], [f64; 2], [f64; 7])]) -> TrainingData {
        let x: Vec<f64> = rows
            .iter()
            .flat_map(|(s, u, _)| s.iter().chain(u))
            .copied()
            .collect();
        let y: Vec<f64> = rows.iter().flat_map(|(_, _, a)| *a).collect();
        TrainingData::from_f64(&x, &y, 9, 7).unwrap()
    }

    fn base() -> (QuantileController, Arc<TrainingData>) {
        let population = data(&rows(1.0, 2000, 1));
        let options = TrainOptions::default()
            .epochs(30)
            .batch_size(256)
            .check()
            .unwrap();
        let net = train_controller(
            ControllerConfig::PAPER_7DOF,
            &population,
            &options,
            &mut |_| {},
        )
        .unwrap()
        .model;
        (net, Arc::new(population))
    }

    /// Appends to `seen` the weights of each version that took over since,
    /// as a store would write them with the step it took over at.
    fn capture(session: &Session<QuantileController>, seen: &mut Vec<Vec<u8>>) {
        let Some(a) = session.adaptation() else {
            return;
        };
        for v in &a.versions()[seen.len()..] {
            let m = v.model.as_ref().expect("a new version holds its weights");
            seen.push(teleop_model::io::to_safetensors_bytes(
                m.mlp(),
                m.metadata(),
            ));
        }
    }

    /// Runs `steps` answered steps of the user; returns the mean absolute error
    /// of the point prediction over the last `tail` steps, the session and
    /// each version's weights as it took over.
    fn run(
        net: &QuantileController,
        population: &Arc<TrainingData>,
        adapt: Option<AdaptSettings>,
        steps: usize,
    ) -> (f64, Session<QuantileController>, Vec<Vec<u8>>) {
        let settings = SessionSettings::new().adapt(adapt).check().unwrap();
        let mut session = Session::new(net.clone(), settings).unwrap();
        if session.adaptation().is_some() {
            session
                .set_replay_population(Arc::clone(population))
                .unwrap();
        }
        let user = rows(-1.0, steps, 7);
        let tail = steps / 3;
        let mut err = 0.0;
        let mut weights = Vec::new();
        for (k, (s, u, a)) in user.iter().enumerate() {
            let d = session.decide(s, u).unwrap();
            if k >= steps - tail {
                err += d
                    .action
                    .iter()
                    .zip(a)
                    .map(|(p, t)| (p - t).abs())
                    .sum::<f64>()
                    / 7.0;
            }
            session.feedback(a).unwrap();
            capture(&session, &mut weights);
        }
        (err / tail as f64, session, weights)
    }

    #[test]
    fn the_controller_learns_its_user_and_a_replay_gives_the_same_versions() {
        let (net, population) = base();
        let wait = AdaptSettings {
            every: 20,
            wait: true,
            ..Default::default()
        };
        let (fixed, _, _) = run(&net, &population, None, 120);
        let (adapted, session, weights) = run(&net, &population, Some(wait.clone()), 120);
        assert!(
            adapted < 0.5 * fixed,
            "last-third error {fixed} -> {adapted}"
        );
        let a = session.adaptation().unwrap();
        // A round after every 20 answers; each takes over at the next step.
        let at: Vec<u64> = a.versions().iter().map(|v| v.took_over_at).collect();
        assert_eq!(at, [20, 40, 60, 80, 100]);
        assert_eq!(a.version(), 5);
        assert!(a.refused().is_empty());
        assert!(a.versions().iter().all(|v| v.loss_after < v.loss_before));
        // Only the version deciding still holds its weights.
        let held: Vec<bool> = a.versions().iter().map(|v| v.model.is_some()).collect();
        assert_eq!(held, [false, false, false, false, true]);
        // The same answers and seed: the same weights, bit for bit.
        let (_, _, again) = run(&net, &population, Some(wait.clone()), 120);
        assert_eq!(weights.len(), 5);
        assert_eq!(weights, again);
        // Off the control thread the weights are the same; they take over at
        // the first boundary after each round ends, never before it is due.
        let (_, live, mut live_bytes) = run(
            &net,
            &population,
            Some(AdaptSettings {
                wait: false,
                ..wait
            }),
            120,
        );
        let mut live = live;
        live.adaptation_mut().unwrap().finish(120);
        capture(&live, &mut live_bytes);
        let lv = live.adaptation().unwrap().versions();
        assert!(lv.iter().zip(&at).all(|(v, &t)| v.took_over_at >= t));
        // A round that started on the same answers (all rounds before it did too)
        // made the same weights; one the machine delayed past the next answers
        // started later, on more of them, and may differ. The first never waits.
        let same_start = lv
            .iter()
            .zip(a.versions())
            .take_while(|(l, i)| l.answers == i.answers)
            .count();
        assert!(
            same_start >= 1,
            "the first round started at {}",
            lv[0].answers
        );
        assert_eq!(live_bytes[..same_start], weights[..same_start]);
    }

    #[test]
    fn a_restore_that_does_not_fit_is_refused_and_changes_nothing() {
        let (net, population) = base();
        let wait = AdaptSettings {
            every: 10,
            epochs: 3,
            wait: true,
            ..Default::default()
        };
        let (_, session, _) = run(&net, &population, Some(wait.clone()), 35);
        let a = session.adaptation().unwrap();
        let rows = rows(-1.0, 35, 7);
        let x: Vec<f32> = rows
            .iter()
            .flat_map(|(s, u, _)| s.iter().chain(u))
            .map(|&v| v as f32)
            .collect();
        let y: Vec<f32> = rows
            .iter()
            .flat_map(|(_, _, a)| a)
            .map(|&v| v as f32)
            .collect();
        let stored = StoredAdaptation {
            answers: 35,
            x,
            y,
            versions: a.versions().to_vec(),
            refused: a.refused().to_vec(),
        };
        let settings = SessionSettings::new().adapt(Some(wait)).check().unwrap();
        let mut fresh = Session::new(net.clone(), settings).unwrap();
        fresh.set_replay_population(population).unwrap();
        let fresh = fresh.adaptation_mut().unwrap();
        let bad = [
            // Version 2 missing.
            StoredAdaptation {
                versions: vec![a.versions()[0].clone(), a.versions()[2].clone()],
                ..stored.clone()
            },
            // A version later than the log.
            StoredAdaptation {
                answers: 5,
                x: stored.x[..5 * 9].to_vec(),
                y: stored.y[..5 * 7].to_vec(),
                ..stored.clone()
            },
            // Fewer answers than the window needs.
            StoredAdaptation {
                x: stored.x[..9].to_vec(),
                y: stored.y[..7].to_vec(),
                ..stored.clone()
            },
            // Ragged rows.
            StoredAdaptation {
                x: stored.x[1..].to_vec(),
                ..stored.clone()
            },
            // The last version, which would decide, without its weights.
            StoredAdaptation {
                versions: {
                    let mut v = stored.versions.clone();
                    if let Some(last) = v.last_mut() {
                        last.model = None;
                    }
                    v
                },
                ..stored.clone()
            },
        ];
        for b in bad {
            assert!(fresh.restore(b, 35).is_err());
            assert_eq!((fresh.version(), fresh.answers()), (0, 0));
        }
        assert!(
            fresh.restore(stored.clone(), 2).is_err(),
            "versions after step 2"
        );
        fresh.restore(stored, 35).unwrap();
        assert_eq!(fresh.version(), a.version());
        assert_eq!(fresh.summary(), a.summary());
    }

    #[test]
    fn adaptation_refuses_what_it_cannot_do_and_keeps_the_last_good_weights() {
        let (net, _) = base();
        let settings = SessionSettings::new()
            .adapt(Some(AdaptSettings {
                every: 5,
                wait: true,
                ..Default::default()
            }))
            .check()
            .unwrap();
        // No replay population: each round is refused, counted, never served.
        let mut session = Session::new(net.clone(), settings.clone()).unwrap();
        assert!(session.adaptation().unwrap().needs_replay_population());
        for (s, u, a) in rows(-1.0, 12, 3) {
            session.decide(&s, &u).unwrap();
            session.feedback(&a).unwrap();
        }
        session.decide(&[0.0; 7], &[0.0; 2]).unwrap();
        let a = session.adaptation().unwrap();
        assert_eq!(a.version(), 0);
        assert_eq!(a.refused().len(), 2);
        assert!(a.refused()[0].reason.contains("replay population"));
        // Wrong widths, a controller we cannot fine-tune: typed errors.
        let narrow = TrainingData::from_f64(&[0.0; 8], &[0.0; 7], 8, 7).unwrap();
        assert!(matches!(
            session.set_replay_population(Arc::new(narrow)),
            Err(Error::ReplayPopulation { .. })
        ));
        let ensemble = teleop_model::GaussianEnsemble::init(
            ControllerConfig::PAPER_7DOF,
            2,
            0,
            Default::default(),
        )
        .unwrap();
        assert!(matches!(
            Session::new(ensemble, settings),
            Err(Error::NotAdaptable { kind: "ensemble" })
        ));
        let plain = Session::new(net, SessionSettings::new().check().unwrap()).unwrap();
        assert!(plain.adaptation().is_none());
    }
}
