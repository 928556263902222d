//! Simulated people drawn from the fits: each of the authors' annotators,
//! or a new person from the spread across them.

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use teleop_data::{Transitions, TransitionsBuilder};

use super::fit::{AnnotatorFit, fit};
use super::labels::Annotations;
use super::model::{AnnotatorModel, N_PARAMETERS};
use crate::error::{Error, Result};

/// Whose fit a simulated person follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum FittedWho {
    /// The heuristic H1 = 10 (dx, -dz), as a fitted model of H*.
    H1,
    /// The authors' first annotator.
    H2,
    /// The second.
    H3,
    /// The third.
    H4,
    /// A new person drawn from the spread across H2, H3 and H4.
    New,
}

impl FittedWho {
    /// The annotators with a file of their own, in the authors' order.
    pub const ANNOTATORS: [FittedWho; 4] =
        [FittedWho::H1, FittedWho::H2, FittedWho::H3, FittedWho::H4];
    /// The real people (H1 is a formula, not a person).
    pub const PEOPLE: [FittedWho; 3] = [FittedWho::H2, FittedWho::H3, FittedWho::H4];

    /// The annotator's file stem (`h1`..`h4`), `new` for a new person.
    pub fn stem(self) -> &'static str {
        match self {
            FittedWho::H1 => "h1",
            FittedWho::H2 => "h2",
            FittedWho::H3 => "h3",
            FittedWho::H4 => "h4",
            FittedWho::New => "new",
        }
    }

    /// The input scheme's name: `fitted:h1`..`fitted:h4`, `fitted:new`.
    pub fn scheme_name(self) -> &'static str {
        match self {
            FittedWho::H1 => "fitted:h1",
            FittedWho::H2 => "fitted:h2",
            FittedWho::H3 => "fitted:h3",
            FittedWho::H4 => "fitted:h4",
            FittedWho::New => "fitted:new",
        }
    }

    /// Parses `h1`..`h4` or `new` (the part after `fitted:`).
    pub fn parse(stem: &str) -> Option<Self> {
        [
            FittedWho::H1,
            FittedWho::H2,
            FittedWho::H3,
            FittedWho::H4,
            FittedWho::New,
        ]
        .into_iter()
        .find(|w| w.stem().eq_ignore_ascii_case(stem))
    }
}

/// A simulated person of the [`crate::Scheme::Fitted`] scheme: whose fit it
/// follows, the parameters, and the seed of its clicks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FittedPerson {
    /// Whose fit.
    pub who: FittedWho,
    /// The parameters.
    pub model: AnnotatorModel,
    /// Seed of the person's clicks (holds, lapses, noise).
    pub seed: u64,
}

impl FittedPerson {
    /// The trajectories of `reference` (an H* file: its `u0`, `u1` are H*'s
    /// input) with this person's labels in place of H*'s: one click per row,
    /// the time scale the model was fitted at. Seeded by the person's seed.
    pub fn relabel(&self, reference: &Transitions) -> Result<Transitions> {
        let dims = reference.dims();
        if dims.input < 2 {
            return Err(Error::AnnotationColumn {
                path: reference.source().to_path_buf(),
                row: 0,
                column: format!("u{}", dims.input),
                reason: "missing: an H* file has inputs u0, u1",
            });
        }
        let ids: Vec<&str> = reference.id_columns().iter().map(|s| s.as_str()).collect();
        let mut out = TransitionsBuilder::new(&ids, dims.state, 2, dims.action, dims.next_state);
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        for range in reference.trajectories() {
            let mut previous = None;
            for i in range {
                let x = reference.input(i);
                let u = self.model.sample(previous, [x[0], x[1]], &mut rng);
                previous = Some(u);
                let row_ids: Vec<&str> = reference.ids(i).iter().map(|s| s.as_str()).collect();
                out.push(
                    &row_ids,
                    reference.t(i),
                    reference.state(i),
                    &u,
                    reference.action(i),
                    reference.next_state(i),
                )?;
            }
        }
        Ok(out.build())
    }
}

/// The label files of `who` (blue and red goal) in the authors'
/// `human_annotations/` folder, each with its `hstar_*` reference.
pub fn annotation_files(dir: &Path, who: FittedWho) -> Vec<(PathBuf, PathBuf)> {
    ["blue", "red"]
        .into_iter()
        .map(|goal| {
            (
                dir.join(format!("{}_{goal}.csv", who.stem())),
                dir.join(format!("hstar_{goal}.csv")),
            )
        })
        .collect()
}

/// The fitted annotators, read from the authors' files at run time.
#[derive(Debug, Clone, PartialEq)]
pub struct FittedPeople {
    /// One fit per annotator, in [`FittedWho::ANNOTATORS`] order.
    pub fits: Vec<(FittedWho, AnnotatorFit)>,
}

impl FittedPeople {
    /// Fits H1-H4 to `dir`/`h{1..4}_{blue,red}.csv` against `hstar_*.csv`.
    pub fn from_dir(dir: &Path) -> Result<Self> {
        let mut fits = Vec::new();
        for who in FittedWho::ANNOTATORS {
            fits.push((who, fit(&Self::annotations(dir, who)?)?));
        }
        Ok(Self { fits })
    }

    /// Every step `who` annotated in `dir` (both goals), as
    /// [`FittedPeople::from_dir`] fits them: for looking at a fit's
    /// residuals against the labels it was fitted to.
    pub fn annotations(dir: &Path, who: FittedWho) -> Result<Annotations> {
        let mut data = Annotations::default();
        for (labels, reference) in annotation_files(dir, who) {
            data.extend(Annotations::read(&labels, &reference)?);
        }
        Ok(data)
    }

    /// The fit of `who` (`None` for [`FittedWho::New`] or a missing fit).
    pub fn fit(&self, who: FittedWho) -> Option<&AnnotatorFit> {
        self.fits.iter().find(|(w, _)| *w == who).map(|(_, f)| f)
    }

    /// A simulated person: annotator `who`'s fitted model, or for
    /// [`FittedWho::New`] a draw from [`FittedPeople::draw_new`] with `seed`.
    pub fn person(&self, who: FittedWho, seed: u64) -> Result<FittedPerson> {
        let model = match who {
            FittedWho::New => self.draw_new(seed, None)?,
            _ => {
                self.fit(who)
                    .ok_or_else(|| Error::AnnotationsRequired {
                        name: who.scheme_name().to_string(),
                    })?
                    .model
            }
        };
        Ok(FittedPerson { who, model, seed })
    }

    /// A new person: a draw from the normal distribution with the mean and
    /// sample covariance of the real people's fitted parameters (H2-H4, or
    /// those left when `leave_out` is one of them), on the scales of
    /// [`AnnotatorModel::to_vector`] (logits, logs). With n people the draw
    /// is mean + sum_i z_i (theta_i - mean) / sqrt(n - 1), z_i ~ N(0, 1): the
    /// covariance's own rank, so parameters that trade off across people
    /// (a small gain with a high persistence) stay together. The click grid
    /// and the reference step are the people's means.
    pub fn draw_new(&self, seed: u64, leave_out: Option<FittedWho>) -> Result<AnnotatorModel> {
        let people: Vec<&AnnotatorModel> = FittedWho::PEOPLE
            .into_iter()
            .filter(|w| Some(*w) != leave_out)
            .filter_map(|w| self.fit(w).map(|f| &f.model))
            .collect();
        if people.is_empty() {
            return Err(Error::AnnotationsRequired {
                name: FittedWho::New.scheme_name().to_string(),
            });
        }
        let n = people.len();
        let vectors: Vec<[f64; N_PARAMETERS]> = people.iter().map(|m| m.to_vector()).collect();
        let mean: [f64; N_PARAMETERS] =
            std::array::from_fn(|i| vectors.iter().map(|v| v[i]).sum::<f64>() / n as f64);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(NEW_PERSON_STREAM);
        let mut draw = mean;
        if n > 1 {
            let scale = 1.0 / ((n - 1) as f64).sqrt();
            for v in &vectors {
                let z: f64 = StandardNormal.sample(&mut rng);
                for i in 0..N_PARAMETERS {
                    draw[i] += scale * z * (v[i] - mean[i]);
                }
            }
        }
        let quantum = people.iter().map(|m| m.quantum).sum::<f64>() / n as f64;
        let origin = people.iter().map(|m| m.grid_origin).sum::<f64>() / n as f64;
        let step = people.iter().map(|m| m.reference_step).sum::<f64>() / n as f64;
        Ok(AnnotatorModel::from_vector(&draw, quantum, origin, step))
    }
}

/// The random stream of a new person's parameters (its clicks use stream 0).
const NEW_PERSON_STREAM: u64 = 1;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::annotator::testing::{fixture_dir, hstar_trajectories, simulate};

    fn people() -> FittedPeople {
        FittedPeople::from_dir(&fixture_dir()).unwrap()
    }

    /// Share of steps that repeat the previous label, and each axis's
    /// standard deviation of labels and of their step-to-step change.
    fn statistics(a: &Annotations) -> [f64; 5] {
        let n = a.steps.len() as f64;
        let repeats = a.steps.iter().filter(|s| s.label == s.previous).count() as f64 / n;
        let sd = |f: &dyn Fn(&crate::annotator::AlignedStep) -> f64| {
            let m = a.steps.iter().map(f).sum::<f64>() / n;
            (a.steps.iter().map(|s| (f(s) - m).powi(2)).sum::<f64>() / n).sqrt()
        };
        [
            repeats,
            sd(&|s| s.label[0]),
            sd(&|s| s.label[1]),
            sd(&|s| s.label[0] - s.previous[0]),
            sd(&|s| s.label[1] - s.previous[1]),
        ]
    }

    #[test]
    fn a_fitted_persons_labels_on_the_authors_trajectories_have_the_real_statistics() {
        let people = people();
        let trajectories = hstar_trajectories();
        for who in FittedWho::PEOPLE {
            let mut real = Annotations::default();
            for (l, r) in annotation_files(&fixture_dir(), who) {
                real.extend(Annotations::read(&l, &r).unwrap());
            }
            let real = statistics(&real);
            let person = people.person(who, 0).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(11);
            let sims: Vec<[f64; 5]> = (0..400)
                .map(|_| statistics(&simulate(&person.model, &trajectories, &mut rng)))
                .collect();
            // The fitted hold rate is what the simulated people repeat.
            let repeats = sims.iter().map(|s| s[0]).sum::<f64>() / sims.len() as f64;
            assert!(
                (repeats - person.model.hold).abs() < 0.02,
                "{who:?}: simulated repeats {repeats}, fitted hold {}",
                person.model.hold
            );
            // Every real statistic lies inside the simulated people's 99 % range.
            for k in 0..5 {
                let mut v: Vec<f64> = sims.iter().map(|s| s[k]).collect();
                v.sort_by(f64::total_cmp);
                let (lo, hi) = (v[2], v[v.len() - 3]);
                assert!(
                    lo <= real[k] && real[k] <= hi,
                    "{who:?} statistic {k}: real {} outside the simulated [{lo}, {hi}]",
                    real[k]
                );
            }
        }
    }

    #[test]
    fn relabelling_keeps_the_trajectory_and_replaces_the_inputs() {
        let people = people();
        let hstar = Transitions::read_csv(fixture_dir().join("hstar_red.csv")).unwrap();
        let person = people.person(FittedWho::H4, 2).unwrap();
        let a = person.relabel(&hstar).unwrap();
        assert_eq!(a.len(), hstar.len());
        assert_eq!(a.state(10), hstar.state(10));
        assert_eq!(a.action(10), hstar.action(10));
        assert!(
            a.input(0)[0] < -0.15,
            "H4 starts far left: {:?}",
            a.input(0)
        );
        assert_eq!(a, person.relabel(&hstar).unwrap());
    }

    #[test]
    fn a_new_person_is_deterministic_in_its_seed_and_lies_among_the_people() {
        let people = people();
        let a = people.draw_new(3, None).unwrap();
        assert_eq!(a, people.draw_new(3, None).unwrap());
        assert_ne!(a, people.draw_new(4, None).unwrap());
        // Leaving H4 out, a new person starts near the others' rest (0, 0),
        // not at H4's far-left stick.
        let b = people.draw_new(3, Some(FittedWho::H4)).unwrap();
        assert!(b.start[0].abs() < 0.01, "{:?}", b.start);
        assert!(b.quantum > 0.0005 && b.quantum < 0.0007, "{}", b.quantum);
        for m in [a, b] {
            assert!(m.hold > 0.0 && m.hold < 1.0 && m.lapse > 0.0 && m.lapse < 1.0);
            assert!(m.persistence.iter().all(|p| (-0.99..=1.0).contains(p)));
        }
    }

    #[test]
    fn the_fits_of_the_authors_people_choose_every_term() {
        let people = people();
        for who in FittedWho::PEOPLE {
            let f = people.fit(who).unwrap();
            assert_eq!(f.terms, crate::annotator::Terms::FULL, "{who:?}");
            assert!(f.model.quantum > 0.0, "{who:?} clicks on a grid");
        }
        // H1 is a formula of the arm's motion: continuous, no holds.
        let h1 = people.fit(FittedWho::H1).unwrap();
        assert_eq!(h1.model.quantum, 0.0);
        assert!((h1.model.gain[0][0] - 1.0).abs() < 1e-9, "u0 = H*'s u0");
    }
}
