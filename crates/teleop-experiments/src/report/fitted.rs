//! The report's tables of the fitted people (issue 31): each of the authors'
//! annotators predicted by simulated people, leave one out and from its own
//! fit, beside the annotator's real numbers.

use super::Table;
use crate::results::{FitKind, FittedPeopleResults, FittedPrediction, Results};

/// `0.013 ± 0.020`.
fn predicted(p: &FittedPrediction) -> String {
    format!("{:.3} ± {:.3}", p.predicted.mean, p.predicted.sd)
}

/// `+0.052`, or `-0.160 (miss)` past the target.
fn difference(p: &FittedPrediction, target: f64) -> String {
    let miss = if p.misses(target) { " (miss)" } else { "" };
    format!("{:+.3}{miss}", p.difference)
}

/// The caption of `fit`'s table (the leave-one-out one is named in issue 31).
fn caption(fit: FitKind) -> &'static str {
    match fit {
        FitKind::LeaveOneOut => "Fitted people, leave one annotator out",
        FitKind::InSample => "Fitted people, each annotator's own fit (in sample)",
    }
}

fn table(f: &FittedPeopleResults, fit: FitKind) -> Option<Table> {
    let rows: Vec<Vec<String>> = f
        .rows
        .iter()
        .filter(|r| r.fit == fit)
        .map(|r| {
            let mut row = vec![
                r.annotator.name().to_uppercase(),
                format!("{} (beta {})", r.goal.label(), r.beta),
            ];
            for p in [&r.qr_coverage, &r.acqr_coverage, &r.fraction_flagged] {
                row.extend([
                    predicted(p),
                    format!("{:.3}", p.real),
                    difference(p, f.target),
                ]);
            }
            row
        })
        .collect();
    if rows.is_empty() {
        return None;
    }
    let misses = f
        .rows
        .iter()
        .filter(|r| r.fit == fit)
        .flat_map(|r| [&r.qr_coverage, &r.acqr_coverage, &r.fraction_flagged])
        .filter(|p| p.misses(f.target))
        .count();
    let how = match fit {
        FitKind::LeaveOneOut => {
            "each of H2-H4 is predicted by new people drawn from the other two annotators' fits (a normal with their mean \
             and covariance), so the annotator's own labels play no part"
        }
        FitKind::InSample => {
            "each annotator is predicted by its own fitted model (H1 too: the formula fitted like a person), so these \
             rows are in sample, the best the model can do"
        }
    };
    Some(Table {
        caption: caption(fit).into(),
        header: [
            "Annotator",
            "Goal",
            "QR coverage, predicted",
            "real",
            "difference",
            "ACQR coverage, predicted",
            "real",
            "difference",
            "Flagged, predicted",
            "real",
            "difference",
        ]
        .map(String::from)
        .to_vec(),
        rows,
        note: format!(
            "The authors' H* trajectory to each goal relabelled by {} seeded simulated people per row (the same people on \
             both goals) and replayed with the authors' published goal-reaching controller exactly as their human labels \
             are (the paper's ACQR and QR, flags at the paper's beta); {how}. Predicted: mean ± standard deviation over the \
             people; real: the annotator's own labels, same replay; difference: predicted mean minus real, marked (miss) \
             beyond the {} target. {misses} of {} numbers miss.",
            f.people,
            f.target,
            3 * f.rows.iter().filter(|r| r.fit == fit).count()
        ),
    })
}

/// Both tables (none without the authors' data).
pub(super) fn tables(results: &Results) -> Vec<Table> {
    let Some(f) = &results.fitted_people else {
        return Vec::new();
    };
    FitKind::ALL
        .into_iter()
        .filter_map(|fit| table(f, fit))
        .collect()
}
