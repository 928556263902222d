//! Simulated people drawn from the fits: each of the authors' annotators,
//! or a new person from the spread across them.

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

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
            let mut data = Annotations::default();
            for (labels, reference) in annotation_files(dir, who) {
                data.extend(Annotations::read(&labels, &reference)?);
            }
            fits.push((who, fit(&data)?));
        }
        Ok(Self { fits })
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
    /// is the people's mean.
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
        Ok(AnnotatorModel::from_vector(&draw, quantum, origin))
    }
}

/// The random stream of a new person's parameters (its clicks use stream 0).
const NEW_PERSON_STREAM: u64 = 1;
