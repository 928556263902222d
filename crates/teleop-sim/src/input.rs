//! Low-dimensional input schemes: how a person turns a robot motion into a
//! joystick input.
//!
//! All schemes start from the end-effector displacement between consecutive
//! states, d = FK(s_{t+1}) - FK(s_t) (metres, base frame):
//! - [`Scheme::HStar`]: u = 10 (dx, dy, dz), written as three columns as in the
//!   authors' files (their controller reads u0, u1).
//! - [`Scheme::H1`]: u = 10 (dx, -dz).
//! - [`Scheme::Person`]: a simulated person, see [`Person`].
//! - [`Scheme::Fitted`]: a person fitted to the authors' annotators, see
//!   [`crate::annotator`]: `fitted:h1`..`fitted:h4`, or `fitted:new`, a new
//!   person drawn from the spread across the real ones. Its labels depend on
//!   its own previous label, so a [`Labeller`] starts each trajectory afresh
//!   ([`Labeller::start_trajectory`]); its dynamics are per step of the
//!   authors' annotated trajectories (about 0.18 of H* per step, 20 to 30 of
//!   our simulators' steps), so it clicks once the arm has moved
//!   [`crate::annotator::AnnotatorModel::reference_step`] since its last
//!   click, on that motion, and holds its label in between.

use nalgebra::Vector3;
use rand::SeedableRng;

use crate::annotator::{FittedPeople, FittedPerson, FittedWho};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::error::{Error, Result};

/// A simulated person's joystick: u = quantise(scale R(rotation) 10 (dx, dy) +
/// noise), each person with its own noise seed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Person {
    /// Rotation of the person's frame against the robot's x-y, degrees.
    pub rotation_deg: f64,
    /// Gain on the displacement.
    pub scale: f64,
    /// Standard deviation of additive Gaussian noise, input units.
    pub noise_std: f64,
    /// Quantisation step of the joystick, input units (0 = none).
    pub quantum: f64,
    /// Seed of this person's noise.
    pub seed: u64,
}

impl Person {
    /// The built-in simulated people `h2`, `h3`, `h4` (index 2..=4), loosely
    /// shaped after the three real annotators of `human_annotations/`: mild
    /// rotation and small gain; small gain and a coarse quantiser; a mirrored,
    /// strongly rotated frame with large gain.
    pub fn preset(index: u8) -> Option<Self> {
        match index {
            2 => Some(Self {
                rotation_deg: 20.0,
                scale: 0.35,
                noise_std: 0.001,
                quantum: 0.0,
                seed: 2,
            }),
            3 => Some(Self {
                rotation_deg: -10.0,
                scale: 0.25,
                noise_std: 0.0005,
                quantum: 0.0006,
                seed: 3,
            }),
            4 => Some(Self {
                rotation_deg: 170.0,
                scale: 1.2,
                noise_std: 0.002,
                quantum: 0.003,
                seed: 4,
            }),
            _ => None,
        }
    }

    /// Checks the parameters.
    pub fn check(self) -> Result<Self> {
        let finite = |name, value: f64| {
            if value.is_finite() {
                Ok(())
            } else {
                Err(Error::InvalidParameter {
                    name,
                    value,
                    reason: "must be finite",
                })
            }
        };
        finite("rotation_deg", self.rotation_deg)?;
        finite("scale", self.scale)?;
        if !(self.noise_std >= 0.0 && self.noise_std.is_finite()) {
            return Err(Error::InvalidParameter {
                name: "noise_std",
                value: self.noise_std,
                reason: "must be >= 0",
            });
        }
        if !(self.quantum >= 0.0 && self.quantum.is_finite()) {
            return Err(Error::InvalidParameter {
                name: "quantum",
                value: self.quantum,
                reason: "must be >= 0",
            });
        }
        Ok(self)
    }
}

/// Which input scheme labels the steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scheme {
    /// 10 (dx, dy, dz): the in-distribution heuristic of the training demos.
    HStar,
    /// 10 (dx, -dz).
    H1,
    /// A simulated person.
    Person(Person),
    /// A person fitted to the authors' annotators (clicking once per
    /// annotation step's worth of arm motion).
    Fitted(FittedPerson),
}

impl Scheme {
    /// Parses `hstar`, `h1`, or `h2`..`h4` (the [`Person::preset`]s). A
    /// fitted name (`fitted:h3`) needs the annotations: see
    /// [`Scheme::parse_with`].
    pub fn parse(name: &str) -> Result<Self> {
        Self::parse_with(name, None, 0)
    }

    /// Parses a scheme name as [`Scheme::parse`] does, and also
    /// `fitted:h1`..`fitted:h4` and `fitted:new` from `people` (the fits of
    /// the authors' files); `seed` seeds a fitted person's clicks and the
    /// draw of a new person.
    pub fn parse_with(name: &str, people: Option<&FittedPeople>, seed: u64) -> Result<Self> {
        let lower = name.to_ascii_lowercase();
        if let Some(stem) = lower.strip_prefix("fitted:") {
            let who = FittedWho::parse(stem).ok_or_else(|| Error::UnknownName {
                what: "fitted input scheme",
                value: name.to_string(),
                expected: "fitted:h1, fitted:h2, fitted:h3, fitted:h4, fitted:new",
            })?;
            let people = people.ok_or_else(|| Error::AnnotationsRequired {
                name: name.to_string(),
            })?;
            return Ok(Scheme::Fitted(people.person(who, seed)?));
        }
        match lower.as_str() {
            "hstar" | "h*" | "h0" => Ok(Scheme::HStar),
            "h1" => Ok(Scheme::H1),
            other => other
                .strip_prefix('h')
                .and_then(|n| n.parse::<u8>().ok())
                .and_then(Person::preset)
                .map(Scheme::Person)
                .ok_or_else(|| Error::UnknownName {
                    what: "input scheme",
                    value: name.to_string(),
                    expected: "hstar, h1, h2, h3, h4, fitted:h1, fitted:h2, fitted:h3, fitted:h4, fitted:new",
                }),
        }
    }

    /// Short name: `hstar`, `h1`, `h2` to `h4` for a [`Person::preset`],
    /// `person` for any other person, `fitted:h1`..`fitted:new` for a fitted
    /// one.
    pub fn name(&self) -> &'static str {
        match self {
            Scheme::HStar => "hstar",
            Scheme::H1 => "h1",
            Scheme::Person(p) => match (2..=4).find(|&i| Person::preset(i) == Some(*p)) {
                Some(2) => "h2",
                Some(3) => "h3",
                Some(4) => "h4",
                _ => "person",
            },
            Scheme::Fitted(p) => p.who.scheme_name(),
        }
    }

    /// Number of input columns the scheme writes.
    pub fn width(&self) -> usize {
        match self {
            Scheme::HStar => 3,
            _ => 2,
        }
    }

    /// A labeller for one data set (a person's noise stream starts from its
    /// own seed).
    pub fn labeller(&self) -> Result<Labeller> {
        let noise = match self {
            Scheme::Person(p) => {
                let p = p.check()?;
                let normal =
                    Normal::new(0.0, p.noise_std).map_err(|_| Error::InvalidParameter {
                        name: "noise_std",
                        value: p.noise_std,
                        reason: "must be >= 0",
                    })?;
                Some((ChaCha8Rng::seed_from_u64(p.seed), normal))
            }
            Scheme::Fitted(p) => {
                let normal = Normal::new(0.0, 1.0).map_err(|_| Error::InvalidParameter {
                    name: "noise_std",
                    value: 1.0,
                    reason: "must be >= 0",
                })?;
                Some((ChaCha8Rng::seed_from_u64(p.seed), normal))
            }
            _ => None,
        };
        Ok(Labeller {
            scheme: *self,
            noise,
            previous: None,
            pending: ([0.0; 2], 0.0),
        })
    }
}

/// Turns end-effector displacements into inputs, in order.
#[derive(Debug, Clone)]
pub struct Labeller {
    scheme: Scheme,
    noise: Option<(ChaCha8Rng, Normal<f64>)>,
    /// The previous label of this trajectory (fitted people remember it).
    previous: Option<[f64; 2]>,
    /// H*'s input summed since a fitted person's last click, and its path
    /// length.
    pending: ([f64; 2], f64),
}

impl Labeller {
    /// Starts a new trajectory: a fitted person's next label is its first
    /// (the stick at rest), not a continuation of the last trajectory's.
    pub fn start_trajectory(&mut self) {
        self.previous = None;
        self.pending = ([0.0; 2], 0.0);
    }

    /// The input for displacement `d` = FK(next) - FK(current), metres.
    pub fn label(&mut self, d: &Vector3<f64>) -> Vec<f64> {
        let u = d * 10.0;
        match self.scheme {
            Scheme::HStar => vec![u.x, u.y, u.z],
            Scheme::H1 => vec![u.x, -u.z],
            Scheme::Person(p) => {
                let (s, c) = p.rotation_deg.to_radians().sin_cos();
                let mut out = [p.scale * (c * u.x - s * u.y), p.scale * (s * u.x + c * u.y)];
                if let Some((rng, normal)) = self.noise.as_mut() {
                    for x in &mut out {
                        *x += normal.sample(rng);
                    }
                }
                if p.quantum > 0.0 {
                    for x in &mut out {
                        *x = (*x / p.quantum).round() * p.quantum;
                    }
                }
                out.to_vec()
            }
            Scheme::Fitted(p) => {
                // The fitted dynamics are per step of the authors' annotated
                // trajectories, each a longer motion than one of ours: the
                // person clicks once the arm has moved that far (on the motion
                // since the last click) and holds the stick in between.
                let (sum, length) = &mut self.pending;
                sum[0] += u.x;
                sum[1] += u.y;
                *length += u.x.hypot(u.y);
                let click = self.previous.is_none() || *length >= p.model.reference_step;
                let label = match (self.previous, click) {
                    (Some(previous), false) => previous,
                    _ => {
                        let reference = *sum;
                        self.pending = ([0.0; 2], 0.0);
                        match self.noise.as_mut() {
                            Some((rng, _)) => p.model.sample(self.previous, reference, rng),
                            None => reference,
                        }
                    }
                };
                self.previous = Some(label);
                label.to_vec()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hstar_and_h1_follow_their_formulas() {
        let d = Vector3::new(0.001, -0.002, 0.003);
        let mut h = Scheme::HStar.labeller().unwrap();
        let u = h.label(&d);
        assert!(
            (u[0] - 0.01).abs() < 1e-15
                && (u[1] + 0.02).abs() < 1e-15
                && (u[2] - 0.03).abs() < 1e-15
        );
        let mut h1 = Scheme::H1.labeller().unwrap();
        let u = h1.label(&d);
        assert_eq!(u.len(), 2);
        assert!((u[0] - 0.01).abs() < 1e-15 && (u[1] + 0.03).abs() < 1e-15);
    }

    #[test]
    fn person_is_rotated_scaled_quantised_and_seeded() {
        let p = Person {
            rotation_deg: 90.0,
            scale: 2.0,
            noise_std: 0.0,
            quantum: 0.01,
            seed: 9,
        };
        let mut l = Scheme::Person(p).labeller().unwrap();
        let u = l.label(&Vector3::new(0.001, 0.0, 0.0));
        assert!((u[0]).abs() < 1e-12 && (u[1] - 0.02).abs() < 1e-12);
        let noisy = Scheme::Person(Person {
            noise_std: 0.01,
            quantum: 0.0,
            ..p
        });
        let d = Vector3::new(0.001, 0.002, 0.0);
        let a: Vec<Vec<f64>> = {
            let mut l = noisy.labeller().unwrap();
            (0..5).map(|_| l.label(&d)).collect()
        };
        let b: Vec<Vec<f64>> = {
            let mut l = noisy.labeller().unwrap();
            (0..5).map(|_| l.label(&d)).collect()
        };
        assert_eq!(a, b);
        assert_ne!(a[0], a[1]);
    }

    #[test]
    fn parse_knows_the_scheme_names() {
        assert_eq!(Scheme::parse("hstar").unwrap(), Scheme::HStar);
        assert_eq!(Scheme::parse("H1").unwrap(), Scheme::H1);
        assert!(matches!(Scheme::parse("h3").unwrap(), Scheme::Person(_)));
        assert!(Scheme::parse("h9").is_err());
    }

    #[test]
    fn fitted_schemes_parse_from_the_annotations_and_label_deterministically() {
        let people = FittedPeople::from_dir(&crate::annotator::testing::fixture_dir()).unwrap();
        assert!(matches!(
            Scheme::parse("fitted:h3"),
            Err(Error::AnnotationsRequired { .. })
        ));
        assert!(matches!(
            Scheme::parse_with("fitted:h9", Some(&people), 0),
            Err(Error::UnknownName { .. })
        ));
        let h3 = Scheme::parse_with("fitted:H3", Some(&people), 5).unwrap();
        assert_eq!(h3.name(), "fitted:h3");
        assert_eq!(h3.width(), 2);
        let new = Scheme::parse_with("fitted:new", Some(&people), 5).unwrap();
        assert_eq!(new.name(), "fitted:new");
        let run = |scheme: Scheme| {
            let mut l = scheme.labeller().unwrap();
            let d = Vector3::new(0.01, 0.005, 0.0);
            let mut out: Vec<Vec<f64>> = (0..20).map(|_| l.label(&d)).collect();
            l.start_trajectory();
            out.push(l.label(&d));
            out
        };
        let a = run(h3);
        assert_eq!(a, run(h3));
        assert_ne!(
            a,
            run(Scheme::parse_with("fitted:h3", Some(&people), 6).unwrap())
        );
        // Fitted H4's stick starts far left at the first step of every trajectory.
        let h4 = Scheme::parse_with("fitted:h4", Some(&people), 1).unwrap();
        let b = run(h4);
        assert!(
            b[0][0] < -0.15 && b[20][0] < -0.15,
            "{:?} {:?}",
            b[0],
            b[20]
        );
    }
}
