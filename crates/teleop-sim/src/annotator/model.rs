//! The annotator model: how a person turns a robot motion into a joystick
//! label, relative to the in-distribution input H* of the same motion.
//!
//! For step t of a trajectory, with x_t = H*'s input (10 (dx, dy), 2-vector)
//! and u_{t-1} the person's previous label:
//!
//! - with probability `hold` the person does not click again: u_t = u_{t-1};
//! - otherwise u_t = q(rho . u_{t-1} + A x_t + b + e_t), where
//!   e_t ~ N(0, diag sigma^2) with probability 1 - `lapse` and
//!   e_t ~ N(0, diag tau^2) (a wide "lapse" click) with probability `lapse`,
//!   and q rounds each axis to the joystick's click grid
//!   (`grid_origin + k quantum`; no rounding when `quantum` = 0).
//!
//! A trajectory's first label is q(`start` + e_0), e_0 ~ N(0, diag sigma^2).
//!
//! Why this form (what the authors' `human_annotations/` show, per step
//! against H*): the real people's labels persist (regressed on their own
//! previous label: rho 0.6 to 0.98; H4's stick drifts with the arm's
//! position rather than its velocity, an integrator, and starts far left at
//! (-0.18, 0) with the arm at rest); they repeat the previous label exactly
//! on 7 % (H2) to 45 % (H3) of steps; their residuals are heavy-tailed
//! (kurtosis 5 to 46); their gain on H* is small (0.02 to 0.06 per step) and
//! mixes the axes (A is a full 2 x 2: rotation, gain, sign and swap in one);
//! and their clicks sit on a grid of about 0.0006.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// Which terms of the model are free (the rest are fixed at zero).
///
/// The fit compares the nested models [`Terms::LADDER`] by BIC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Terms {
    /// Persistence rho on the previous label.
    pub persistence: bool,
    /// Exact repeats of the previous label (needs gridded labels).
    pub hold: bool,
    /// A wide second noise component.
    pub lapse: bool,
}

impl Terms {
    /// The nested models, simplest first: a memoryless linear map of H* with
    /// Gaussian noise; + persistence; + holds; + lapses.
    pub const LADDER: [Terms; 4] = [
        Terms {
            persistence: false,
            hold: false,
            lapse: false,
        },
        Terms {
            persistence: true,
            hold: false,
            lapse: false,
        },
        Terms {
            persistence: true,
            hold: true,
            lapse: false,
        },
        Terms {
            persistence: true,
            hold: true,
            lapse: true,
        },
    ];

    /// Every term free.
    pub const FULL: Terms = Terms::LADDER[3];

    /// A short name: `linear`, `+persistence`, `+hold`, `+lapse`.
    pub fn name(&self) -> &'static str {
        match (self.persistence, self.hold, self.lapse) {
            (false, false, false) => "linear",
            (true, false, false) => "+persistence",
            (true, true, false) => "+hold",
            (true, true, true) => "+lapse",
            (false, true, false) => "linear+hold",
            (false, false, true) => "linear+lapse",
            (false, true, true) => "linear+hold+lapse",
            (true, false, true) => "+persistence+lapse",
        }
    }

    /// Free parameters of the conditional likelihood: A (4), b (2) and
    /// sigma (2), then rho (2), hold (1), lapse and tau (3).
    pub fn parameters(&self) -> usize {
        8 + 2 * usize::from(self.persistence) + usize::from(self.hold) + 3 * usize::from(self.lapse)
    }
}

/// The parameters of one annotator (see the module docs for the model).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnnotatorModel {
    /// A: `gain[j][k]` is label axis j's gain on H*'s axis k.
    pub gain: [[f64; 2]; 2],
    /// b: a constant push on each label axis, input units.
    pub offset: [f64; 2],
    /// rho: each label axis's weight on its own previous label.
    pub persistence: [f64; 2],
    /// sigma: standard deviation of a click's noise per axis, input units.
    pub noise_std: [f64; 2],
    /// Probability that the label repeats the previous one exactly.
    pub hold: f64,
    /// Probability that a click is a lapse (noise of `lapse_std`).
    pub lapse: f64,
    /// tau: standard deviation of a lapse per axis (at least `noise_std`).
    pub lapse_std: [f64; 2],
    /// The click grid's step, input units (0 = continuous labels).
    pub quantum: f64,
    /// A point of the click grid (labels are `grid_origin + k quantum`).
    pub grid_origin: f64,
    /// The mean first label of a trajectory (the stick at rest).
    pub start: [f64; 2],
    /// The mean length |x_t| of H*'s input per step of the fitted data: the
    /// arm's motion between two of the person's clicks. The authors'
    /// annotated trajectories move about 0.18 per step, 20 to 30 of our
    /// simulators' steps, so a [`crate::Labeller`] clicks once the arm has
    /// moved this far (see [`crate::Scheme::Fitted`]); 0 = every step.
    pub reference_step: f64,
}

impl AnnotatorModel {
    /// The noiseless heuristic u = H* (identity gain, nothing else).
    pub const IDENTITY: AnnotatorModel = AnnotatorModel {
        gain: [[1.0, 0.0], [0.0, 1.0]],
        offset: [0.0; 2],
        persistence: [0.0; 2],
        noise_std: [0.0; 2],
        hold: 0.0,
        lapse: 0.0,
        lapse_std: [0.0; 2],
        quantum: 0.0,
        grid_origin: 0.0,
        start: [0.0; 2],
        reference_step: 0.0,
    };

    /// The mean of a click's label given the previous label and H*'s input.
    pub fn mean(&self, previous: [f64; 2], reference: [f64; 2]) -> [f64; 2] {
        std::array::from_fn(|j| {
            self.persistence[j] * previous[j]
                + self.gain[j][0] * reference[0]
                + self.gain[j][1] * reference[1]
                + self.offset[j]
        })
    }

    /// Rounds a value to the click grid (unchanged when `quantum` = 0).
    pub fn quantise(&self, v: f64) -> f64 {
        if self.quantum > 0.0 {
            self.grid_origin + ((v - self.grid_origin) / self.quantum).round() * self.quantum
        } else {
            v
        }
    }

    /// Draws the label for H*'s input `reference`, after `previous` (`None`
    /// at a trajectory's first step).
    pub fn sample(
        &self,
        previous: Option<[f64; 2]>,
        reference: [f64; 2],
        rng: &mut impl Rng,
    ) -> [f64; 2] {
        let Some(previous) = previous else {
            return std::array::from_fn(|j| {
                let z: f64 = StandardNormal.sample(rng);
                self.quantise(self.start[j] + self.noise_std[j] * z)
            });
        };
        if self.hold > 0.0 && rng.random::<f64>() < self.hold {
            return previous;
        }
        let lapse = self.lapse > 0.0 && rng.random::<f64>() < self.lapse;
        let std = if lapse {
            self.lapse_std
        } else {
            self.noise_std
        };
        let m = self.mean(previous, reference);
        std::array::from_fn(|j| {
            let z: f64 = StandardNormal.sample(rng);
            self.quantise(m[j] + std[j] * z)
        })
    }

    /// The model's parameters as one vector, each on a scale where a normal
    /// spread makes sense (probabilities as logits, standard deviations as
    /// logs), for drawing new people: see [`PARAMETER_NAMES`].
    pub fn to_vector(&self) -> [f64; N_PARAMETERS] {
        let logit = |p: f64| {
            let p = p.clamp(1e-3, 1.0 - 1e-3);
            (p / (1.0 - p)).ln()
        };
        let log = |s: f64| s.max(1e-9).ln();
        [
            self.gain[0][0],
            self.gain[0][1],
            self.gain[1][0],
            self.gain[1][1],
            self.offset[0],
            self.offset[1],
            self.persistence[0],
            self.persistence[1],
            log(self.noise_std[0]),
            log(self.noise_std[1]),
            logit(self.hold),
            logit(self.lapse),
            log(self.lapse_std[0]),
            log(self.lapse_std[1]),
            self.start[0],
            self.start[1],
        ]
    }

    /// The inverse of [`AnnotatorModel::to_vector`], with the click grid and
    /// the reference step given; persistence is kept in [-0.99, 1] and
    /// tau >= sigma.
    pub fn from_vector(
        v: &[f64; N_PARAMETERS],
        quantum: f64,
        grid_origin: f64,
        reference_step: f64,
    ) -> Self {
        let sigmoid = |x: f64| 1.0 / (1.0 + (-x).exp());
        let noise_std = [v[8].exp(), v[9].exp()];
        AnnotatorModel {
            gain: [[v[0], v[1]], [v[2], v[3]]],
            offset: [v[4], v[5]],
            persistence: [v[6].clamp(-0.99, 1.0), v[7].clamp(-0.99, 1.0)],
            noise_std,
            hold: sigmoid(v[10]),
            lapse: sigmoid(v[11]),
            lapse_std: [v[12].exp().max(noise_std[0]), v[13].exp().max(noise_std[1])],
            quantum,
            grid_origin,
            start: [v[14], v[15]],
            reference_step,
        }
    }
}

/// Length of [`AnnotatorModel::to_vector`].
pub const N_PARAMETERS: usize = 16;

/// The entries of [`AnnotatorModel::to_vector`], in order, named on their
/// natural scale (see [`natural_scale`]).
pub const PARAMETER_NAMES: [&str; N_PARAMETERS] = [
    "gain[0][0]",
    "gain[0][1]",
    "gain[1][0]",
    "gain[1][1]",
    "offset[0]",
    "offset[1]",
    "persistence[0]",
    "persistence[1]",
    "noise_std[0]",
    "noise_std[1]",
    "hold",
    "lapse",
    "lapse_std[0]",
    "lapse_std[1]",
    "start[0]",
    "start[1]",
];

/// Entry `index` of [`AnnotatorModel::to_vector`] back on its natural scale
/// (standard deviations from logs, probabilities from logits); monotone, so
/// a percentile interval maps to a percentile interval.
pub fn natural_scale(index: usize, value: f64) -> f64 {
    match index {
        8 | 9 | 12 | 13 => value.exp(),
        10 | 11 => 1.0 / (1.0 + (-value).exp()),
        _ => value,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn person() -> AnnotatorModel {
        AnnotatorModel {
            gain: [[0.05, 0.02], [-0.01, 0.04]],
            offset: [0.001, -0.002],
            persistence: [0.7, 0.6],
            noise_std: [0.004, 0.003],
            hold: 0.3,
            lapse: 0.1,
            lapse_std: [0.03, 0.02],
            quantum: 0.0006,
            grid_origin: 0.0003,
            start: [-0.18, 0.0],
            reference_step: 0.18,
        }
    }

    #[test]
    fn identity_model_returns_hstar() {
        let m = AnnotatorModel::IDENTITY;
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        assert_eq!(
            m.sample(Some([5.0, 5.0]), [0.1, -0.2], &mut rng),
            [0.1, -0.2]
        );
    }

    #[test]
    fn samples_lie_on_the_grid_and_repeat_with_the_seed() {
        let m = person();
        let run = |seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut prev = None;
            (0..50)
                .map(|t| {
                    let u = m.sample(prev, [0.1 * (t as f64).sin(), 0.05], &mut rng);
                    prev = Some(u);
                    u
                })
                .collect::<Vec<_>>()
        };
        let a = run(3);
        assert_eq!(a, run(3));
        assert_ne!(a, run(4));
        for u in &a {
            for v in u {
                let k = (v - m.grid_origin) / m.quantum;
                assert!((k - k.round()).abs() < 1e-6, "{v} off the grid");
            }
        }
        let repeats = a.windows(2).filter(|w| w[0] == w[1]).count();
        assert!(repeats > 5, "holds happen: {repeats} of 49");
    }

    #[test]
    fn vector_round_trips() {
        let m = person();
        let back = AnnotatorModel::from_vector(&m.to_vector(), m.quantum, m.grid_origin, 0.18);
        for (a, b) in m.to_vector().iter().zip(back.to_vector()) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
    }
}
