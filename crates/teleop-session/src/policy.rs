//! When to ask the person for the intended action: the query policies.
//!
//! The paper's calibrators learn from a label at every step; its open
//! problem is "relaxing the need for per-timestep labels". A [`QueryPolicy`]
//! gives each step the probability `p_t` that the robot asks, from the past
//! and the current interval only (its `U_t` and flag, the labels asked so
//! far), before the answer exists. The step is asked when a uniform draw
//! `u_t < p_t`; `u_t` is a function of the session's label seed and the step
//! index alone ([`label_draw`]), so a resumed session asks the same
//! questions. A labelled step reaches the calibrator with its `p_t`, which
//! weights the update by `1 / p_t` (intermittent quantile tracking,
//! `conformal::IqtCalibrator`, and the weighted ACI steps of ACQR, PID and
//! DtACI), so the long-run coverage over *all* steps holds in expectation
//! while every `p_t >= p_min > 0`. `flagged` asks with `p_t = 0` on every
//! unflagged step: it never sees the misses it does not flag, so it is
//! outside that guarantee ([`QueryPolicy::p_min`] is 0).

use std::fmt;
use std::str::FromStr;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{Error, Result};

/// `budget`'s shape: a step with `U_t >= beta` is asked this many times more
/// often than one with `U_t = 0` (the weight is `1 + BUDGET_SHAPE * min(1,
/// U_t / beta)`). Fixed before any run on the authors' labels.
pub const BUDGET_SHAPE: f64 = 3.0;

/// `budget`'s gain: each label asked beyond (or short of) the budget scales
/// the asking rate by `exp(-BUDGET_GAIN)` (or `exp(BUDGET_GAIN)`): a run settles within
/// `ln(1 + BUDGET_SHAPE / 2) / BUDGET_GAIN` (4.6) labels of its budget.
pub const BUDGET_GAIN: f64 = 0.2;

/// Most steps `budget:LABELS,STEPS` may spread its labels over.
pub const MAX_BUDGET_STEPS: u32 = 1_000_000;

/// When the robot asks the person for the intended action.
///
/// Written `always`, `random:P`, `flagged`, `uncertainty:PMIN,PMAX` or
/// `budget:LABELS,STEPS`; parsed with [`str::parse`] (checked) and printed
/// the same way (JSON carries the string).
///
/// ```
/// use teleop_session::QueryPolicy;
///
/// let p: QueryPolicy = "uncertainty:0.1,1".parse()?;
/// assert_eq!(p.to_string(), "uncertainty:0.1,1");
/// // U_t at half of beta: p_t halfway from p_min to p_max.
/// assert_eq!(p.label_prob(0.1, false, 0.2, 0, 0), 0.55);
/// assert!("random:0".parse::<QueryPolicy>().is_err(), "p in (0, 1]");
/// # Ok::<(), teleop_session::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum QueryPolicy {
    /// Every step (`p_t = 1`): the paper's setting and today's default.
    #[default]
    Always,
    /// Each step with the same probability `p` in (0, 1].
    Random {
        /// `p_t`.
        p: f64,
    },
    /// Only the flagged steps (`U_t > beta`), `p_t = 1` there and 0
    /// elsewhere: outside the coverage guarantee.
    Flagged,
    /// `p_t = p_min + (p_max - p_min) * min(1, U_t / beta)`: never below
    /// `p_min`, `p_max` from `U_t = beta` on.
    Uncertainty {
        /// Probability at `U_t = 0`, in (0, 1].
        p_min: f64,
        /// Probability from `U_t = beta` on, in `[p_min, 1]`.
        p_max: f64,
    },
    /// At most `labels` labels per `per_steps` steps on average, asked where
    /// `U_t` is large: `p_t = min(1, m_t * (1 + 3 min(1, U_t / beta)))` with
    /// `m_t = r / 2.5 * exp(0.2 (r t - asked_t))`, `r = labels / per_steps`, `m_t`
    /// held in `[r / 8, 1]` and `p_t` in `[r / 4, 1]` ([`BUDGET_SHAPE`],
    /// [`BUDGET_GAIN`]).
    Budget {
        /// Labels per `per_steps` steps, at least 1.
        labels: u32,
        /// Steps, at least `labels`, at most [`MAX_BUDGET_STEPS`].
        per_steps: u32,
    },
}

impl QueryPolicy {
    /// The policy, checked: probabilities in (0, 1], `p_min <= p_max`, a
    /// budget of at least one label per at most 1e6 steps.
    pub fn check(self) -> Result<Self> {
        let bad = |reason: String| Err(Error::InvalidQueryPolicy { reason });
        let prob = |name: &str, p: f64| {
            if p > 0.0 && p <= 1.0 {
                Ok(())
            } else {
                Err(Error::InvalidQueryPolicy {
                    reason: format!("{name} = {p} is not in (0, 1]"),
                })
            }
        };
        match self {
            Self::Always | Self::Flagged => {}
            Self::Random { p } => prob("p", p)?,
            Self::Uncertainty { p_min, p_max } => {
                prob("p_min", p_min)?;
                prob("p_max", p_max)?;
                if p_max < p_min {
                    return bad(format!("p_max = {p_max} is below p_min = {p_min}"));
                }
            }
            Self::Budget { labels, per_steps } => {
                if labels == 0 {
                    return bad("a budget needs at least 1 label".into());
                }
                if per_steps < labels || per_steps > MAX_BUDGET_STEPS {
                    return bad(format!(
                        "budget:{labels},{per_steps} needs {labels} <= STEPS <= {MAX_BUDGET_STEPS}"
                    ));
                }
            }
        }
        Ok(self)
    }

    /// The smallest `p_t` this policy gives any step: the guarantee's
    /// `p_min`. Zero for `flagged`, which is outside the guarantee.
    pub fn p_min(self) -> f64 {
        match self {
            Self::Always => 1.0,
            Self::Random { p } => p,
            Self::Flagged => 0.0,
            Self::Uncertainty { p_min, .. } => p_min,
            Self::Budget { labels, per_steps } => {
                budget_rate(labels, per_steps) / (1.0 + BUDGET_SHAPE)
            }
        }
    }

    /// Whether every step may be asked (`p_min > 0`): the long-run coverage
    /// over all steps holds in expectation only then.
    pub fn within_guarantee(self) -> bool {
        self.p_min() > 0.0
    }

    /// `p_t` for a step whose interval has size `uncertainty` (`U_t`, eq.
    /// 11; `inf` when unbounded) and flag `flagged` under threshold `beta`,
    /// after `steps` steps of which `asked` were asked.
    pub fn label_prob(
        self,
        uncertainty: f64,
        flagged: bool,
        beta: f64,
        steps: u64,
        asked: u64,
    ) -> f64 {
        // min(1, U_t / beta): 1 when flagged (U_t > beta) or unbounded, 0 at
        // U_t = 0 = beta.
        let level = if flagged || uncertainty >= beta {
            if uncertainty > 0.0 { 1.0 } else { 0.0 }
        } else {
            (uncertainty / beta).clamp(0.0, 1.0)
        };
        match self {
            Self::Always => 1.0,
            Self::Random { p } => p,
            Self::Flagged => {
                if flagged {
                    1.0
                } else {
                    0.0
                }
            }
            Self::Uncertainty { p_min, p_max } => (p_min + (p_max - p_min) * level).min(p_max),
            Self::Budget { labels, per_steps } => {
                let r = budget_rate(labels, per_steps);
                let deficit = r * steps as f64 - asked as f64;
                // m_t may fall below the floor that p_t keeps, so that a
                // budget whose every step is flagged still corrects both ways.
                let floor = r / (1.0 + BUDGET_SHAPE);
                // Centred between a calm run (weight 1) and a flagged one
                // (weight 1 + shape), so that either settles within
                // ln(1 + shape / 2) / gain labels of its budget.
                let m = (r / (1.0 + BUDGET_SHAPE / 2.0) * (BUDGET_GAIN * deficit).exp())
                    .clamp(floor / 2.0, 1.0);
                (m * (1.0 + BUDGET_SHAPE * level)).clamp(floor, 1.0)
            }
        }
    }
}

fn budget_rate(labels: u32, per_steps: u32) -> f64 {
    f64::from(labels) / f64::from(per_steps)
}

/// The uniform draw `u_t` in `[0, 1)` of step `t` under `seed`: the step is
/// asked when `u_t < p_t`. A function of `(seed, t)` alone (ChaCha8, stream
/// `t`), so a session resumed from its log draws the same.
pub fn label_draw(seed: u64, t: u64) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(t);
    rng.random::<f64>()
}

impl fmt::Display for QueryPolicy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Always => write!(f, "always"),
            Self::Random { p } => write!(f, "random:{p}"),
            Self::Flagged => write!(f, "flagged"),
            Self::Uncertainty { p_min, p_max } => write!(f, "uncertainty:{p_min},{p_max}"),
            Self::Budget { labels, per_steps } => write!(f, "budget:{labels},{per_steps}"),
        }
    }
}

impl FromStr for QueryPolicy {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        let bad = || Error::InvalidQueryPolicy {
            reason: format!(
                "{s:?} is not a query policy: always, random:P, flagged, uncertainty:PMIN,PMAX or budget:LABELS,STEPS"
            ),
        };
        let (name, args): (&str, Vec<&str>) = match s.split_once(':') {
            Some((name, args)) => (name, args.split(',').collect()),
            None => (s, Vec::new()),
        };
        let real = |a: &str| a.trim().parse::<f64>().map_err(|_| bad());
        let count = |a: &str| a.trim().parse::<u32>().map_err(|_| bad());
        let policy = match (name, args.as_slice()) {
            ("always", []) => Self::Always,
            ("flagged", []) => Self::Flagged,
            ("random", [p]) => Self::Random { p: real(p)? },
            ("uncertainty", [a, b]) => Self::Uncertainty {
                p_min: real(a)?,
                p_max: real(b)?,
            },
            ("budget", [l, n]) => Self::Budget {
                labels: count(l)?,
                per_steps: count(n)?,
            },
            _ => return Err(bad()),
        };
        policy.check()
    }
}

impl serde::Serialize for QueryPolicy {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for QueryPolicy {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let s = <std::borrow::Cow<'de, str>>::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn policies_parse_print_and_refuse() {
        for s in [
            "always",
            "random:0.25",
            "flagged",
            "uncertainty:0.1,1",
            "budget:25,100",
        ] {
            let p: QueryPolicy = s.parse().unwrap();
            assert_eq!(p.to_string(), s);
            let json = serde_json::to_string(&p).unwrap();
            assert_eq!(serde_json::from_str::<QueryPolicy>(&json).unwrap(), p);
        }
        for s in [
            "",
            "never",
            "always:1",
            "random",
            "random:0",
            "random:1.5",
            "random:nan",
            "random:-0.1",
            "uncertainty:0.5",
            "uncertainty:0.5,0.2",
            "uncertainty:0,1",
            "budget:0,100",
            "budget:25,10",
            "budget:25,100,3",
            "budget:1,2000000",
            "budget:-1,100",
            "flagged:",
        ] {
            assert!(
                matches!(
                    s.parse::<QueryPolicy>(),
                    Err(Error::InvalidQueryPolicy { .. })
                ),
                "{s}"
            );
        }
        assert!(serde_json::from_str::<QueryPolicy>("\"random:2\"").is_err());
    }

    #[test]
    fn label_probabilities_follow_the_definitions() {
        let beta = 0.2;
        let u: QueryPolicy = "uncertainty:0.1,0.9".parse().unwrap();
        assert_eq!(u.label_prob(0.0, false, beta, 0, 0), 0.1);
        assert!((u.label_prob(0.1, false, beta, 0, 0) - 0.5).abs() < 1e-12);
        assert_eq!(u.label_prob(0.3, true, beta, 0, 0), 0.9);
        assert_eq!(u.label_prob(f64::INFINITY, true, beta, 0, 0), 0.9);
        let f = QueryPolicy::Flagged;
        assert_eq!(
            (
                f.label_prob(0.3, true, beta, 0, 0),
                f.label_prob(0.1, false, beta, 0, 0)
            ),
            (1.0, 0.0)
        );
        assert!(!f.within_guarantee());
        assert!(QueryPolicy::Always.within_guarantee());
        // At beta = 0 nothing is flagged at U = 0 and everything above it.
        assert_eq!(u.label_prob(0.0, false, 0.0, 0, 0), 0.1);
        // The budget asks more where U_t is larger, never below r / 4, and
        // asks less once it has asked more than its share.
        let b: QueryPolicy = "budget:25,100".parse().unwrap();
        assert_eq!(b.p_min(), 0.0625);
        let calm = b.label_prob(0.0, false, beta, 100, 25);
        let loud = b.label_prob(1.0, true, beta, 100, 25);
        assert_eq!((calm, loud), (0.1, 0.4));
        assert!(b.label_prob(0.0, false, beta, 100, 60) < calm);
        assert!(b.label_prob(0.0, false, beta, 100, 0) > calm);
        assert_eq!(b.label_prob(0.0, false, beta, 100, 100), 0.0625);
    }

    #[test]
    fn a_budget_keeps_its_rate() {
        // Any U_t sequence: the asked fraction ends near labels / per_steps.
        for (flag_every, n) in [(1_u64, 4000_u64), (2, 4000), (7, 4000), (1000, 4000)] {
            let b: QueryPolicy = "budget:25,100".parse().unwrap();
            let mut asked = 0;
            for t in 0..n {
                let flagged = t % flag_every == 0;
                let u = if flagged { 0.5 } else { 0.01 };
                let p = b.label_prob(u, flagged, 0.2, t, asked);
                asked += u64::from(label_draw(7, t) < p);
            }
            let rate = asked as f64 / n as f64;
            assert!(
                (rate - 0.25).abs() < 0.01,
                "flag every {flag_every}: {rate}"
            );
        }
    }

    #[test]
    fn draws_are_uniform_and_depend_on_seed_and_step_only() {
        assert_eq!(label_draw(3, 10), label_draw(3, 10));
        assert_ne!(label_draw(3, 10), label_draw(4, 10));
        assert_ne!(label_draw(3, 10), label_draw(3, 11));
        let n = 20_000;
        let below = (0..n).filter(|&t| label_draw(1, t) < 0.3).count();
        // Binomial(20000, 0.3): SD 65; 5 SD.
        assert!((below as f64 - 6000.0).abs() < 325.0, "{below}");
    }
}
