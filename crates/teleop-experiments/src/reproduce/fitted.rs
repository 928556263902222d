//! Stage 3b (issue 31, item 3): are the people fitted to the authors'
//! annotators as inconsistent as the real ones? Each real annotator (H2-H4)
//! is predicted leave one out: new people drawn from the other two
//! annotators' fits relabel the authors' H* trajectories, and the authors'
//! published controller replays them exactly as the human labels are
//! replayed (the paper's ACQR and QR at the paper's beta). The prediction is
//! the mean over [`FITTED_PEOPLE`] seeded people, beside the annotator's real
//! number. Each annotator's own fit (H1 too, a formula fitted like a person)
//! gives the in-sample rows: how well the model can do at best.

use std::path::Path;

use anyhow::{Context as _, Result, anyhow};
use conformal::MethodKind;
use teleop_data::Transitions;
use teleop_model::{AnyPredictor, QuantileController};
use teleop_sim::annotator::{FittedPeople, FittedPerson, FittedWho, StepKind, step_residuals};

use super::beta::replay_opts;
use super::setting::{SeedKey, split};
use crate::compare::{HUMAN_MODEL, human_annotation, human_beta};
use crate::figures::{self, Figure, FigureGroup};
use crate::keys::{DataSource, Goal, SchemeKey};
use crate::replay::replay;
use crate::results::{FitKind, FittedPeopleResults, FittedPrediction, FittedRow, SchemeResult};

/// Simulated people behind each prediction: enough that the mean's standard
/// error (the spread / sqrt(20), under 0.05 for a coverage) stays well inside
/// the 0.10 target, few enough to keep the quick run's cost in seconds.
pub const FITTED_PEOPLE: u64 = 20;

/// A prediction within this of the real number is a hit (issue 31's target).
pub const FITTED_TARGET: f64 = 0.10;

/// What one person's replay of one goal measured.
struct Measured {
    qr: f64,
    acqr: f64,
    flagged: f64,
}

/// Replays `data` (a relabelled trajectory) with the paper's ACQR and QR.
fn measure(model: &AnyPredictor, data: &Transitions, goal: Goal) -> Result<Measured> {
    let beta = human_beta(goal);
    let run = |method| -> Result<conformal::RunSummary> {
        Ok(replay(model, data, &replay_opts(method, beta)?)?
            .report
            .summary)
    };
    let acqr = run(MethodKind::AcqrPaper)?;
    let qr = run(MethodKind::QrPaper)?;
    Ok(Measured {
        qr: qr.coverage,
        acqr: acqr.coverage,
        flagged: acqr.n_flagged as f64 / acqr.n_steps.max(1) as f64,
    })
}

/// The real annotator's number from the authors' human-label replay.
fn real(
    schemes: &[SchemeResult],
    scheme: SchemeKey,
    goal: Goal,
    method: MethodKind,
) -> Result<&SchemeResult> {
    schemes
        .iter()
        .find(|s| {
            s.source == DataSource::Authors
                && !s.fitted
                && s.scheme == scheme
                && s.goal == goal
                && s.method == method
        })
        .ok_or_else(|| anyhow!("no replay of the authors' {scheme} labels ({goal:?}, {method})"))
}

/// Leave one out for H2-H4, then every annotator's own fit, on both goals.
/// `schemes` must hold the authors' human-label replays
/// (`schemes::authors`), whose numbers the predictions stand beside.
/// `people` are the annotators' fits (normally those in `root`'s
/// `human_annotations/`).
pub(crate) fn fitted_people(
    root: &Path,
    people: &FittedPeople,
    schemes: &[SchemeResult],
    seed: u64,
) -> Result<FittedPeopleResults> {
    let model_path = root.join(HUMAN_MODEL);
    let model = AnyPredictor::from(
        QuantileController::load(&model_path)
            .with_context(|| format!("loading {}", model_path.display()))?,
    );
    let mut references = Vec::new();
    for goal in Goal::ALL {
        let path = human_annotation(root, SchemeKey::HStar, goal);
        let data =
            Transitions::read_csv(&path).with_context(|| format!("reading {}", path.display()))?;
        references.push((goal, data));
    }
    let mut rows = Vec::new();
    for fit in FitKind::ALL {
        for scheme in SchemeKey::ALL {
            let Some(w) = scheme.fitted_who() else {
                continue;
            };
            // H1 is a formula, not a person: no spread of people to draw it from.
            if fit == FitKind::LeaveOneOut && !FittedWho::PEOPLE.contains(&w) {
                continue;
            }
            let base = SeedKey::FittedPeople(fit, scheme).seed(seed);
            let persons = (0..FITTED_PEOPLE)
                .map(|k| {
                    let s = split(base, k);
                    match fit {
                        FitKind::LeaveOneOut => Ok(FittedPerson {
                            who: FittedWho::New,
                            model: people.draw_new(s, Some(w))?,
                            seed: s,
                        }),
                        FitKind::InSample => people.person(w, s),
                    }
                })
                .collect::<teleop_sim::Result<Vec<FittedPerson>>>()?;
            for (goal, reference) in &references {
                let goal = *goal;
                let mut measured = Vec::new();
                for p in &persons {
                    measured.push(measure(&model, &p.relabel(reference)?, goal)?);
                }
                let of = |f: &dyn Fn(&Measured) -> f64, real: f64| {
                    FittedPrediction::of(&measured.iter().map(f).collect::<Vec<_>>(), real)
                };
                let acqr = real(schemes, scheme, goal, MethodKind::AcqrPaper)?;
                let qr = real(schemes, scheme, goal, MethodKind::QrPaper)?;
                rows.push(FittedRow {
                    fit,
                    annotator: scheme,
                    goal,
                    beta: human_beta(goal),
                    qr_coverage: of(&|m| m.qr, qr.coverage),
                    acqr_coverage: of(&|m| m.acqr, acqr.coverage),
                    fraction_flagged: of(&|m| m.flagged, acqr.fraction_flagged),
                });
            }
        }
    }
    Ok(FittedPeopleResults {
        people: FITTED_PEOPLE,
        target: FITTED_TARGET,
        rows,
    })
}

/// One figure per annotator (H1-H4) of its own fit's residuals over the
/// steps it annotated in `dir`, the holds and lapses marked: where the
/// log-likelihood says how well the model fits, this shows where it does not.
pub(crate) fn residual_figures(dir: &Path, people: &FittedPeople) -> Result<Vec<Figure>> {
    let mut out = Vec::new();
    for who in FittedWho::ANNOTATORS {
        let Some(fit) = people.fit(who) else { continue };
        let data = FittedPeople::annotations(dir, who).with_context(|| {
            format!("reading {}'s annotations in {}", who.stem(), dir.display())
        })?;
        let steps = step_residuals(&data, &fit.model);
        let count = |k| steps.iter().filter(|s| s.kind == k).count();
        let name = who.stem().to_uppercase();
        out.push(Figure {
            group: FigureGroup::FittedPeople,
            name: format!("residuals_{}", who.stem()),
            caption: format!(
                "Residuals of {name}'s own fit: the label minus the fitted model's one-step mean rho u_prev + A H* + b, per stick \
                 axis, over the {} steps {name} annotated (blue goal then red, in file order), stick units. Blue: a click \
                 ({}); red: a lapse, the wide noise explaining it better ({}); grey: a hold, the label repeated ({}). \
                 Log-likelihood {:.1}, BIC {:.1}, {} parameters. What to look at: the blue dots should scatter evenly about \
                 zero with no trend and no long runs on one side (a trend is drift the model misses, runs are persistence \
                 it underweights); the red ones should be the few far points; grey ones sit at minus the model's mean.",
                steps.len(),
                count(StepKind::Click),
                count(StepKind::Lapse),
                count(StepKind::Hold),
                fit.log_likelihood,
                fit.bic,
                fit.parameters,
            ),
            svg: figures::residuals_svg(&format!("{name}: residuals of its own fit"), &steps)?,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The authors' annotations and goal-reaching controller, as copied into
    /// `tests/fixtures/paper-data`.
    fn root() -> std::path::PathBuf {
        teleop_testkit::fixture("paper-data")
    }

    #[test]
    fn every_annotator_is_predicted_beside_its_real_replay_and_the_seed_fixes_the_people() {
        let root = root();
        let schemes = crate::reproduce::schemes::authors(&root).unwrap();
        let people = FittedPeople::from_dir(&root.join("human_annotations")).unwrap();
        let f = fitted_people(&root, &people, &schemes, 0).unwrap();
        assert_eq!(f.people, FITTED_PEOPLE);
        // Leave one out: the three real people; in sample: H1 too; both goals.
        assert_eq!(f.rows.len(), 2 * 3 + 2 * 4);
        assert!(
            f.row(FitKind::LeaveOneOut, SchemeKey::H1, Goal::Blue)
                .is_none()
        );
        for r in &f.rows {
            let acqr = real(&schemes, r.annotator, r.goal, MethodKind::AcqrPaper).unwrap();
            let qr = real(&schemes, r.annotator, r.goal, MethodKind::QrPaper).unwrap();
            assert_eq!(r.qr_coverage.real, qr.coverage);
            assert_eq!(r.acqr_coverage.real, acqr.coverage);
            assert_eq!(r.fraction_flagged.real, acqr.fraction_flagged);
            for p in [&r.qr_coverage, &r.acqr_coverage, &r.fraction_flagged] {
                assert!((0.0..=1.0).contains(&p.predicted.mean), "{r:?}");
                assert!(p.predicted.sd >= 0.0, "{r:?}");
                assert_eq!(p.difference, p.predicted.mean - p.real);
            }
        }
        // People differ from one another: some spread on every
        // leave-one-out row's ACQR coverage.
        assert!(
            f.rows
                .iter()
                .filter(|r| r.fit == FitKind::LeaveOneOut)
                .all(|r| r.acqr_coverage.predicted.sd > 0.0)
        );
        assert_eq!(f, fitted_people(&root, &people, &schemes, 0).unwrap());
        // One residual figure per annotator, with the axes named.
        let figs = residual_figures(&root.join("human_annotations"), &people).unwrap();
        let names: Vec<&str> = figs.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "residuals_h1",
                "residuals_h2",
                "residuals_h3",
                "residuals_h4"
            ]
        );
        for f in &figs {
            assert!(f.svg.contains("residual (stick units)") && f.svg.contains("step"));
            assert!(f.caption.contains("What to look at"));
        }
        assert_ne!(f, fitted_people(&root, &people, &schemes, 1).unwrap());
    }
}
