//! Annotator models fitted to the authors' human joystick labels (issue 31):
//! how a real person turns a robot motion into a label, relative to the
//! in-distribution input H* of the same motion.
//!
//! - [`Annotations`]: a label file paired with its `hstar_*` reference, row
//!   by row by state.
//! - [`AnnotatorModel`]: the parametric person (gain and offset on H*,
//!   persistence, holds, lapses, click grid, start); [`Terms`] says which
//!   terms are free.
//! - [`fit`]: maximum likelihood by EM over the nested models of
//!   [`Terms::LADDER`], the lowest BIC kept, with residual summaries
//!   ([`AnnotatorFit`]), and each step's residual marked hold, click or
//!   lapse ([`step_residuals`]); [`Bootstrap`] gives seeded percentile
//!   intervals.
//! - [`FittedPeople`]: the fits of H1-H4 read from a `human_annotations/`
//!   folder, and [`FittedPerson`]s drawn from them for
//!   [`crate::Scheme::Fitted`] (one annotator, or a new person from the
//!   spread across the real ones).

mod bootstrap;
mod fit;
mod labels;
mod model;
mod people;

pub use bootstrap::Bootstrap;
pub use fit::{
    AnnotatorFit, LadderRow, ResidualSummary, StepKind, StepResidual, click_grid, fit, fit_terms,
    step_residuals,
};
pub use labels::{AlignedStep, Annotations, MIN_STEPS};
pub use model::{AnnotatorModel, N_PARAMETERS, PARAMETER_NAMES, Terms, natural_scale};
pub use people::{FittedPeople, FittedPerson, FittedWho, annotation_files};

#[cfg(test)]
pub(crate) mod testing {
    //! The authors' annotation files, copied into `tests/fixtures/paper-data`.

    use std::path::PathBuf;

    use rand::Rng;
    use teleop_data::Transitions;

    use super::{Annotations, AnnotatorModel};

    /// `tests/fixtures/paper-data/human_annotations`.
    pub(crate) fn fixture_dir() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/fixtures/paper-data/human_annotations")
    }

    /// H*'s inputs along the authors' two annotated trajectories (blue, red).
    pub(crate) fn hstar_trajectories() -> Vec<Vec<[f64; 2]>> {
        ["blue", "red"]
            .iter()
            .map(|g| {
                let t = Transitions::read_csv(fixture_dir().join(format!("hstar_{g}.csv")))
                    .expect("fixture");
                (0..t.len())
                    .map(|i| [t.input(i)[0], t.input(i)[1]])
                    .collect()
            })
            .collect()
    }

    /// Labels of `model` along `trajectories`, as annotations.
    pub(crate) fn simulate(
        model: &AnnotatorModel,
        trajectories: &[Vec<[f64; 2]>],
        rng: &mut impl Rng,
    ) -> Annotations {
        let labelled: Vec<Vec<([f64; 2], [f64; 2])>> = trajectories
            .iter()
            .map(|traj| {
                let mut previous = None;
                traj.iter()
                    .map(|x| {
                        let u = model.sample(previous, *x, rng);
                        previous = Some(u);
                        (*x, u)
                    })
                    .collect()
            })
            .collect();
        Annotations::from_trajectories(&labelled)
    }
}
