//! What to generate: environment, context, user, input scheme, seed and
//! counts; [`generate`] turns a [`GenerateSpec`] into a [`Dataset`].

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::arm_data::{GRIPPER_OPEN, StateLayout, to_trajectory};
use crate::cup::{self, Grasp};
use crate::dataset::Dataset;
use crate::error::{Error, Result};
use crate::goal::{self, Goal, Style};
use crate::gridworld::{GridMap, Side, latent_demo, precision_demo, push_goal_step};
use crate::input::Scheme;
use crate::kinematics::{Gen3, HOME, Joints};
use crate::reaching::{Controller, rollout, uniform};

/// The environment. Serialises as its name (`gridworld`, `goal`, `cup`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Env {
    /// 25 x 25 GridWorld.
    GridWorld,
    /// 7-DoF goal reaching.
    Goal,
    /// 7-DoF cup grasping.
    Cup,
}

/// Where the uncertainty comes from. Serialises as its name
/// (`latent_prefs`, `control_prec`: the authors' data folders).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Context {
    /// Demonstrators with two preferences (path, goal or grasp).
    LatentPreferences,
    /// One preference, noisy in free space and precise near the object.
    ControlPrecision,
}

/// Whose data. Serialises as its name (`train`, `alice`, `bob`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Who {
    /// The training population.
    Train,
    /// In-distribution target user: near-expert, direct paths.
    Alice,
    /// Out-of-distribution target user: indirect, wandering paths.
    Bob,
}

macro_rules! names {
    ($ty:ty, $what:literal, $( $name:literal $(| $alias:literal)* => $v:expr ),+ $(,)?) => {
        impl $ty {
            /// Every value.
            pub const ALL: &'static [$ty] = &[$($v),+];

            /// Parses the name (or an alias).
            pub fn parse(s: &str) -> Result<Self> {
                match s.to_ascii_lowercase().as_str() {
                    $( $name $(| $alias)* => Ok($v), )+
                    _ => Err(Error::UnknownName {
                        what: $what,
                        value: s.to_string(),
                        expected: concat!($($name, " "),+),
                    }),
                }
            }
            /// The name (on the command line, in files and reports).
            pub fn name(&self) -> &'static str {
                $( if *self == $v { return $name; } )+
                ""
            }
        }

        impl std::fmt::Display for $ty {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }

        impl serde::Serialize for $ty {
            fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
                s.serialize_str(self.name())
            }
        }

        impl<'de> serde::Deserialize<'de> for $ty {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
                let name = <std::borrow::Cow<'de, str>>::deserialize(d)?;
                Self::parse(&name).map_err(serde::de::Error::custom)
            }
        }
    };
}

names!(Env, "environment", "gridworld" | "grid" => Env::GridWorld, "goal" | "goal7dof" => Env::Goal, "cup" | "cup7dof" => Env::Cup);
names!(Context, "context", "latent_prefs" | "latent-prefs" | "latent" => Context::LatentPreferences,
       "control_prec" | "control-precision" | "control" => Context::ControlPrecision);
names!(Who, "user", "train" => Who::Train, "alice" => Who::Alice, "bob" => Who::Bob);

/// Number of trajectories per preference. The preferences, in file order:
/// GridWorld latent `above`, `below`; goal `blue`, `red`; cup `handle`, `lip`.
/// In the control-precision context only the first preference exists
/// (`tunnel`, `blue`, `handle`) and `second` must be 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Counts {
    /// Trajectories of the first preference.
    pub first: usize,
    /// Trajectories of the second preference.
    pub second: usize,
}

impl Counts {
    /// The paper's sizes: GridWorld latent 36 + 36 training demos (72: the
    /// paper's text says 48, but the authors' `gridworld/latent_prefs/train.csv`
    /// holds 2952 rows = 72 demonstrations of 41 steps, 12 above and 12 below
    /// in turn, and their configs' 700 epochs at batch 1024 were run on it),
    /// Alice 18 above, Bob 18 below; GridWorld control 60 training, 36 per user
    /// (as in the authors' files); goal latent 60 + 60, 6 + 6 per user; goal
    /// control 60 training, 6 per user; cup latent 7 + 7, Alice 3 by the lip,
    /// Bob 3 by the handle (the authors' files: Alice = group `010`, the lip;
    /// Bob = group `009`); cup control 7 training, 3 per user.
    pub fn paper(env: Env, context: Context, who: Who) -> Self {
        use Context::*;
        use Who::*;
        let (first, second) = match (env, context, who) {
            (Env::GridWorld, LatentPreferences, Train) => (36, 36),
            (Env::GridWorld, LatentPreferences, Alice) => (18, 0),
            (Env::GridWorld, LatentPreferences, Bob) => (0, 18),
            (Env::GridWorld, ControlPrecision, Train) => (60, 0),
            (Env::GridWorld, ControlPrecision, _) => (36, 0),
            (Env::Goal, LatentPreferences, Train) => (60, 60),
            (Env::Goal, LatentPreferences, _) => (6, 6),
            (Env::Goal, ControlPrecision, Train) => (60, 0),
            (Env::Goal, ControlPrecision, _) => (6, 0),
            (Env::Cup, LatentPreferences, Train) => (7, 7),
            (Env::Cup, LatentPreferences, Alice) => (0, 3),
            (Env::Cup, LatentPreferences, Bob) => (3, 0),
            (Env::Cup, ControlPrecision, Train) => (7, 0),
            (Env::Cup, ControlPrecision, _) => (3, 0),
        };
        Self { first, second }
    }
}

/// Everything [`generate`] needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GenerateSpec {
    /// The environment.
    pub env: Env,
    /// The uncertainty context.
    pub context: Context,
    /// Training population or target user.
    pub who: Who,
    /// Input scheme ([`Scheme::HStar`] for GridWorld, whose input is the
    /// constant 1).
    pub scheme: Scheme,
    /// Seed of all randomness (besides a simulated person's own seed).
    pub seed: u64,
    /// Counts per preference; `None` = [`Counts::paper`].
    pub counts: Option<Counts>,
}

impl GenerateSpec {
    /// A spec with the H* scheme and the paper's counts.
    pub fn new(env: Env, context: Context, who: Who, seed: u64) -> Self {
        Self {
            env,
            context,
            who,
            scheme: Scheme::HStar,
            seed,
            counts: None,
        }
    }

    /// The counts in force.
    pub fn counts(&self) -> Counts {
        self.counts
            .unwrap_or_else(|| Counts::paper(self.env, self.context, self.who))
    }

    fn check(&self) -> Result<Counts> {
        if self.env == Env::GridWorld && self.scheme != Scheme::HStar {
            return Err(Error::UnsupportedScheme {
                env: self.env.name(),
                scheme: self.scheme.name().to_string(),
            });
        }
        let c = self.counts();
        if self.context == Context::ControlPrecision && c.second != 0 {
            return Err(Error::InvalidParameter {
                name: "counts.second",
                value: c.second as f64,
                reason: "the control-precision context has one preference; must be 0",
            });
        }
        Ok(c)
    }

    /// The random stream of trajectory `index`: independent per environment,
    /// context, user and trajectory, so changing one count does not shift the
    /// others and Alice's data never repeats the training data.
    fn rng(&self, index: usize) -> ChaCha8Rng {
        let code = (self.env as u64) * 100 + (self.context as u64) * 10 + self.who as u64;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream((code << 32) | index as u64);
        rng
    }
}

impl GenerateSpec {
    /// The elbow posture (null-space target offset, rad) of the person behind
    /// trajectory `index`. Every training demonstration is a different
    /// demonstrator; a target user is one person, the same in all of her
    /// trajectories, drawn from the same population but never pooled with it,
    /// so her intended actions are not the training population's average
    /// (the paper's QR under-covers its users for this reason: 0.53 on cup
    /// Alice). Drawn from its own stream, so the motions do not shift.
    fn posture(&self, index: usize) -> Joints {
        let person = if self.who == Who::Train {
            PERSON_STREAM + index
        } else {
            PERSON_STREAM
        };
        let mut rng = self.rng(person);
        std::array::from_fn(|_| uniform(&mut rng, -POSTURE_SPREAD, POSTURE_SPREAD))
    }
}

/// First stream index of the people behind the trajectories.
const PERSON_STREAM: usize = 1 << 31;
/// Half-range of a person's elbow posture offset per joint, rad.
const POSTURE_SPREAD: f64 = 0.3;

/// Which preference a trajectory has: 0 = first, 1 = second.
fn preferences(c: Counts) -> impl Iterator<Item = usize> {
    std::iter::repeat_n(0, c.first).chain(std::iter::repeat_n(1, c.second))
}

/// Generates the data set of `spec`.
///
/// Trajectory ids are `0..n` in file order (first preference first); the
/// `group` column names the preference.
pub fn generate(spec: &GenerateSpec) -> Result<Dataset> {
    let counts = spec.check()?;
    let mut trajectories = Vec::with_capacity(counts.first + counts.second);
    match spec.env {
        Env::GridWorld => {
            for (i, pref) in preferences(counts).enumerate() {
                let id = i.to_string();
                let (mut t, map) = match spec.context {
                    Context::LatentPreferences => {
                        let side = if pref == 0 { Side::Above } else { Side::Below };
                        let group = if pref == 0 { "above" } else { "below" };
                        (latent_demo(side, group, &id), GridMap::LatentPreferences)
                    }
                    Context::ControlPrecision => {
                        let noise = if spec.who == Who::Bob {
                            0.25
                        } else {
                            1.0 / 6.0
                        };
                        let t = precision_demo(&mut spec.rng(i), noise, 2000, "tunnel", &id);
                        (t, GridMap::ControlPrecision)
                    }
                };
                // The authors' calibration users end on the goal cell; their
                // training demonstrations stop one cell before it.
                if spec.who != Who::Train {
                    push_goal_step(&mut t, map);
                }
                trajectories.push(t);
            }
        }
        Env::Goal | Env::Cup => {
            let arm = Gen3::new();
            let ctl = Controller::default();
            let start = arm.forward(&HOME);
            let mut labeller = spec.scheme.labeller()?;
            let style = match (spec.context, spec.who) {
                (Context::LatentPreferences, Who::Train) => Style::Expert,
                (Context::LatentPreferences, Who::Alice) => Style::Direct,
                (Context::LatentPreferences, Who::Bob) => Style::Wandering,
                (Context::ControlPrecision, Who::Bob) => Style::WanderingFast,
                (Context::ControlPrecision, _) => Style::Imprecise,
            };
            for (i, pref) in preferences(counts).enumerate() {
                let mut rng = spec.rng(i);
                let (motion, group, layout) = if spec.env == Env::Goal {
                    let g = if pref == 0 { Goal::Blue } else { Goal::Red };
                    (
                        goal::motion(g, style, &start, &mut rng),
                        g.label(),
                        StateLayout::Arm,
                    )
                } else {
                    let g = if pref == 0 { Grasp::Handle } else { Grasp::Lip };
                    let style = if style == Style::WanderingFast {
                        Style::Wandering
                    } else {
                        style
                    };
                    let layout = StateLayout::ArmGripper {
                        gripper: GRIPPER_OPEN,
                    };
                    (cup::motion(g, style, &start, &mut rng), g.label(), layout)
                };
                let mut motion = motion;
                motion.posture_offset = spec.posture(i);
                let path = rollout(&arm, &ctl, &HOME, &motion, &mut rng, i)?;
                trajectories.push(to_trajectory(
                    &arm,
                    &path,
                    &mut labeller,
                    layout,
                    group,
                    &i.to_string(),
                ));
            }
        }
    }
    Ok(Dataset { trajectories })
}
