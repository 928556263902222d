//! Typed keys: which environment, context, user, goal, input scheme and data
//! source a result belongs to. Results are looked up by these, never by
//! matching names; each serialises as its one name.

use std::fmt;

use serde::Serialize;
pub use teleop_sim::goal::Goal;
pub use teleop_sim::{Context, Env, Who};

/// The paper's input schemes (section "Results", Takeaway 3): `hstar` is the
/// training heuristic (in distribution), `h1`..`h4` are other people's ways
/// of giving joystick inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SchemeKey {
    /// The in-distribution heuristic of the training demos.
    HStar,
    /// 10 (dx, -dz).
    H1,
    /// Person preset 2.
    H2,
    /// Person preset 3.
    H3,
    /// Person preset 4.
    H4,
}

impl SchemeKey {
    /// Every scheme, in the paper's order.
    pub const ALL: [SchemeKey; 5] = [
        SchemeKey::HStar,
        SchemeKey::H1,
        SchemeKey::H2,
        SchemeKey::H3,
        SchemeKey::H4,
    ];

    /// The name (as in the authors' `human_annotations/` files).
    pub fn name(self) -> &'static str {
        match self {
            SchemeKey::HStar => "hstar",
            SchemeKey::H1 => "h1",
            SchemeKey::H2 => "h2",
            SchemeKey::H3 => "h3",
            SchemeKey::H4 => "h4",
        }
    }

    /// The simulator's labeller of this scheme.
    pub fn scheme(self) -> teleop_sim::Result<teleop_sim::Scheme> {
        use teleop_sim::{Person, Scheme};
        let person = |i: u8| {
            Person::preset(i)
                .map(Scheme::Person)
                .ok_or(teleop_sim::Error::UnknownName {
                    what: "person preset",
                    value: i.to_string(),
                    expected: "2, 3, 4",
                })
        };
        match self {
            SchemeKey::HStar => Ok(Scheme::HStar),
            SchemeKey::H1 => Ok(Scheme::H1),
            SchemeKey::H2 => person(2),
            SchemeKey::H3 => person(3),
            SchemeKey::H4 => person(4),
        }
    }

    /// The authors' annotator of this name, whom a person can be fitted to
    /// (`None` for H*, the reference every annotator is fitted against).
    pub fn fitted_who(self) -> Option<teleop_sim::annotator::FittedWho> {
        use teleop_sim::annotator::FittedWho;
        match self {
            SchemeKey::HStar => None,
            SchemeKey::H1 => Some(FittedWho::H1),
            SchemeKey::H2 => Some(FittedWho::H2),
            SchemeKey::H3 => Some(FittedWho::H3),
            SchemeKey::H4 => Some(FittedWho::H4),
        }
    }

    /// The name of the scheme, or of the person fitted to it when `fitted`
    /// (`fitted:h3`, as `cteleop generate --scheme` takes it).
    pub fn name_fitted(self, fitted: bool) -> &'static str {
        match self.fitted_who() {
            Some(w) if fitted => w.scheme_name(),
            _ => self.name(),
        }
    }

    /// Whether the scheme is the training population's own (in distribution).
    pub fn in_distribution(self) -> bool {
        self == SchemeKey::HStar
    }
}

impl fmt::Display for SchemeKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Where a result's data comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DataSource {
    /// Our simulators and controllers.
    Simulated,
    /// The authors' published weights, recordings and human labels.
    Authors,
}

impl DataSource {
    /// The name.
    pub fn name(self) -> &'static str {
        match self {
            DataSource::Simulated => "simulated",
            DataSource::Authors => "authors",
        }
    }
}

impl fmt::Display for DataSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// What a replayed run is: a target user's calibration run of a setting, or
/// one of the authors' human-annotation trajectories.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(tag = "run", rename_all = "snake_case")]
pub enum RunKey {
    /// A target user's calibration data in an environment and context.
    User {
        /// The environment.
        env: Env,
        /// The uncertainty context.
        context: Context,
        /// The target user.
        user: Who,
    },
    /// One goal's trajectory labelled by people following an input scheme.
    HumanLabels {
        /// The input scheme.
        scheme: SchemeKey,
        /// The goal.
        goal: Goal,
    },
}

impl RunKey {
    /// Whether this is a human-annotation trajectory.
    pub fn is_human(&self) -> bool {
        matches!(self, RunKey::HumanLabels { .. })
    }

    /// The target user, for a user run.
    pub fn user(&self) -> Option<Who> {
        match self {
            RunKey::User { user, .. } => Some(*user),
            RunKey::HumanLabels { .. } => None,
        }
    }

    /// The input scheme, for a human-annotation run.
    pub fn scheme(&self) -> Option<SchemeKey> {
        match self {
            RunKey::HumanLabels { scheme, .. } => Some(*scheme),
            RunKey::User { .. } => None,
        }
    }
}

impl fmt::Display for RunKey {
    /// `goal/latent_prefs/alice` or `human/h2/red`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RunKey::User { env, context, user } => write!(f, "{env}/{context}/{user}"),
            RunKey::HumanLabels { scheme, goal } => write!(f, "human/{scheme}/{}", goal.label()),
        }
    }
}

/// An environment under an uncertainty context: `goal/latent_prefs`.
pub fn setting_label(env: Env, context: Context) -> String {
    format!("{env}/{context}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_print_and_serialise_as_their_names() {
        let k = RunKey::User {
            env: Env::Goal,
            context: Context::LatentPreferences,
            user: Who::Alice,
        };
        assert_eq!(k.to_string(), "goal/latent_prefs/alice");
        assert_eq!(
            serde_json::to_string(&k).unwrap(),
            r#"{"run":"user","env":"goal","context":"latent_prefs","user":"alice"}"#
        );
        let h = RunKey::HumanLabels {
            scheme: SchemeKey::H2,
            goal: Goal::Red,
        };
        assert_eq!(h.to_string(), "human/h2/red");
        assert!(h.is_human() && !k.is_human());
        assert_eq!(
            setting_label(Env::Cup, Context::ControlPrecision),
            "cup/control_prec"
        );
        // Each key is its simulated scheme, and the scheme names itself so.
        for s in SchemeKey::ALL {
            assert_eq!(s.scheme().unwrap().name(), s.name(), "{s}");
        }
    }
}
