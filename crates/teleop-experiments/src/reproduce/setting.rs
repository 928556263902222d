//! The paper's six experiment settings and the seeds derived from them.

use teleop_model::ControllerConfig;
use teleop_sim::Counts;

use crate::keys::{Context, Env, SchemeKey, Who, setting_label};
use crate::results::FitKind;

/// One experiment setting: an environment under an uncertainty context, with
/// the paper's threshold beta (section V).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Setting {
    pub env: Env,
    pub context: Context,
    pub beta: f64,
}

/// The paper's six settings, in the order of its tables.
pub(crate) const SETTINGS: [Setting; 6] = [
    Setting::new(Env::GridWorld, Context::LatentPreferences, 1.5),
    Setting::new(Env::GridWorld, Context::ControlPrecision, 1.0),
    Setting::new(Env::Goal, Context::LatentPreferences, 0.05),
    Setting::new(Env::Goal, Context::ControlPrecision, 0.05),
    Setting::new(Env::Cup, Context::LatentPreferences, 0.15),
    Setting::new(Env::Cup, Context::ControlPrecision, 0.12),
];

impl Setting {
    const fn new(env: Env, context: Context, beta: f64) -> Self {
        Self { env, context, beta }
    }

    /// `goal/latent_prefs`.
    pub fn label(&self) -> String {
        setting_label(self.env, self.context)
    }

    /// Position in [`SETTINGS`].
    fn index(&self) -> u64 {
        SETTINGS
            .iter()
            .position(|s| s.env == self.env && s.context == self.context)
            .unwrap_or(0) as u64
    }

    /// The target users: Alice and Bob under latent preferences, Alice alone
    /// under low control precision (as in the paper).
    pub fn users(&self) -> &'static [Who] {
        match self.context {
            Context::LatentPreferences => &[Who::Alice, Who::Bob],
            Context::ControlPrecision => &[Who::Alice],
        }
    }

    pub fn config(&self) -> ControllerConfig {
        match self.env {
            Env::GridWorld => ControllerConfig::GRIDWORLD,
            _ => ControllerConfig::PAPER_7DOF,
        }
    }

    /// Independently trained controllers whose replays are pooled (`replay_pooled`).
    /// Every GridWorld trajectory of a user is the same 42 steps, so one network decides a
    /// row by a handful of steps: on the GridWorld data (the authors' paths) QR < ACQR held
    /// for 12 of 24 single networks on Alice, and pooled over 16 the two differed by 0.018
    /// on average with a spread of 0.017 over seeds, hence 64 there. Under low control
    /// precision the finding at stake is ACQR's coverage band, which 16 already keep (ACQR
    /// 0.90-0.93 over quick seeds 0-15). The 7-DoF rows, thousands of steps each, use one.
    pub fn pooled_nets(&self) -> u64 {
        match (self.env, self.context) {
            (Env::GridWorld, Context::LatentPreferences) => 64,
            (Env::GridWorld, Context::ControlPrecision) => 16,
            _ => 1,
        }
    }

    /// Epochs and batch size of the authors' configs (`experiment_configs/`).
    pub fn training(&self) -> (usize, usize) {
        match (self.env, self.context) {
            (Env::GridWorld, Context::LatentPreferences) => (700, 1024),
            (Env::GridWorld, Context::ControlPrecision) => (700, 2048),
            (Env::Goal, Context::ControlPrecision) => (20, 1024),
            _ => (20, 4064),
        }
    }

    /// The simulator's counts, shrunk in a quick run. GridWorld and cup
    /// grasping are small already; only goal reaching (120 demonstrations)
    /// shrinks.
    pub fn counts(&self, counts: Counts, quick: bool) -> Counts {
        if !quick || self.env != Env::Goal {
            return counts;
        }
        let f = |n: usize| n.div_ceil(4);
        Counts {
            first: f(counts.first),
            second: f(counts.second),
        }
    }
}

/// What a random choice of a reproduction is for. Each gets its own seed,
/// derived from the run's seed and this key alone, so adding an experiment
/// shifts no other.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum SeedKey {
    /// The training population of a setting.
    TrainingData(Setting),
    /// A target user's calibration data in a setting.
    UserData(Setting, Who),
    /// The training of a setting's controllers and ensemble.
    Training(Setting),
    /// The simulated people of an input scheme.
    SchemeData(SchemeKey),
    /// The trajectories (and, split off, the clicks) of the person fitted
    /// to the authors' annotator of an input scheme, on our simulator.
    FittedSchemeData(SchemeKey),
    /// A fresh draw of a setting's training population, for its derived beta.
    HeldOut(Setting),
    /// The bootstrap of the derived beta over its held-out trajectories.
    BetaBootstrap(Setting),
    /// The simulated people fitted to the authors' annotators that predict
    /// an annotator (leave one out, or from its own fit).
    FittedPeople(FitKind, SchemeKey),
    /// The `k`-th simulated user of a setting whose sessions the controller
    /// learns from (`reproduce::adapt`), and that session's label and
    /// adaptation draws.
    AdaptUser(Setting, u64),
    /// The `k`-th session of the authors' annotator of an input scheme as a
    /// user the controller learns from: its label and adaptation draws.
    AdaptAnnotator(SchemeKey, u64),
}

impl SeedKey {
    /// The stream of this key.
    fn stream(self) -> u64 {
        match self {
            SeedKey::TrainingData(s) => 10 * s.index(),
            SeedKey::UserData(s, who) => {
                let u = s.users().iter().position(|w| *w == who).unwrap_or(0) as u64;
                10 * s.index() + 1 + u
            }
            SeedKey::Training(s) => 1000 + s.index(),
            SeedKey::HeldOut(s) => 2000 + s.index(),
            SeedKey::BetaBootstrap(s) => 3000 + s.index(),
            SeedKey::FittedPeople(fit, k) => {
                let f = FitKind::ALL.iter().position(|x| *x == fit).unwrap_or(0) as u64;
                4000 + 10 * f + SchemeKey::ALL.iter().position(|x| *x == k).unwrap_or(0) as u64
            }
            SeedKey::SchemeData(k) => {
                500 + SchemeKey::ALL.iter().position(|x| *x == k).unwrap_or(0) as u64
            }
            SeedKey::FittedSchemeData(k) => {
                600 + SchemeKey::ALL.iter().position(|x| *x == k).unwrap_or(0) as u64
            }
            SeedKey::AdaptUser(s, k) => 5000 + 100 * s.index() + k.min(99),
            SeedKey::AdaptAnnotator(scheme, k) => {
                7000 + 100
                    * SchemeKey::ALL
                        .iter()
                        .position(|x| *x == scheme)
                        .unwrap_or(0) as u64
                    + k.min(99)
            }
        }
    }

    /// The seed of this key under the run's `seed`.
    pub fn seed(self, seed: u64) -> u64 {
        split(seed, self.stream())
    }
}

/// SplitMix64 step: distinct, well-mixed seeds per stream.
pub(crate) fn split(seed: u64, k: u64) -> u64 {
    let mut z = seed.wrapping_add(k.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_random_choice_has_its_own_stream() {
        let mut keys = Vec::new();
        for s in SETTINGS {
            keys.push(SeedKey::TrainingData(s));
            keys.push(SeedKey::Training(s));
            keys.push(SeedKey::HeldOut(s));
            keys.extend(s.users().iter().map(|&u| SeedKey::UserData(s, u)));
            keys.extend((0..5).map(|k| SeedKey::AdaptUser(s, k)));
        }
        keys.extend(SchemeKey::ALL.map(SeedKey::SchemeData));
        keys.extend(SchemeKey::ALL.map(SeedKey::FittedSchemeData));
        for k in 0..5 {
            keys.extend(SchemeKey::ALL.map(|s| SeedKey::AdaptAnnotator(s, k)));
        }
        for fit in FitKind::ALL {
            keys.extend(SchemeKey::ALL.map(|k| SeedKey::FittedPeople(fit, k)));
        }
        let mut streams: Vec<u64> = keys.iter().map(|k| k.stream()).collect();
        streams.sort_unstable();
        let n = streams.len();
        streams.dedup();
        assert_eq!(streams.len(), n, "two random choices share a stream");
        // The collision this replaced: goal reaching's two contexts trained
        // from one seed (same label length, same beta).
        let goal = |c| {
            SETTINGS
                .iter()
                .find(|s| s.env == Env::Goal && s.context == c)
                .copied()
        };
        let (a, b) = (
            goal(Context::LatentPreferences).unwrap(),
            goal(Context::ControlPrecision).unwrap(),
        );
        assert_ne!(SeedKey::Training(a).seed(0), SeedKey::Training(b).seed(0));
    }
}
