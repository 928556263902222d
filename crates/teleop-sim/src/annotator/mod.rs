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
//!   [`Terms::LADDER`], the lowest AIC kept, with residual summaries
//!   ([`AnnotatorFit`]); [`Bootstrap`] gives seeded percentile intervals.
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
pub use fit::{AnnotatorFit, LadderRow, ResidualSummary, click_grid, fit, fit_terms};
pub use labels::{AlignedStep, Annotations, MIN_STEPS};
pub use model::{AnnotatorModel, N_PARAMETERS, PARAMETER_NAMES, Terms, natural_scale};
pub use people::{FittedPeople, FittedPerson, FittedWho, annotation_files};
