//! Stage 3: coverage per input scheme (the paper's H*, H1-H4), on simulated
//! people with our goal-reaching controller and on the authors' human
//! labels with their published weights.

use std::path::Path;
use teleop_model::AnyPredictor;

use anyhow::{Context as _, Result};
use conformal::MethodKind;
use teleop_data::Transitions;
use teleop_model::QuantileController;
use teleop_sim::annotator::FittedPeople;
use teleop_sim::{Counts, GenerateSpec, Scheme, generate};

use super::beta::replay_opts;
use super::setting::{SeedKey, split};
use crate::compare::{HUMAN_MODEL, human_annotation, human_beta};
use crate::distinct::first_appearance;
use crate::figures;
use crate::figures::{Figure, FigureGroup};
use crate::keys::{Context, DataSource, Env, Goal, SchemeKey, Who};
use crate::replay::replay;
use crate::reproduce::options::ReproduceOptions;
use crate::reproduce::progress::Progress;
use crate::results::BetaSource;
use crate::results::SchemeResult;

#[allow(clippy::too_many_arguments)]
fn scheme_rows(
    source: DataSource,
    scheme: SchemeKey,
    fitted: bool,
    goal: Goal,
    model: &AnyPredictor,
    data: &Transitions,
    methods: &[MethodKind],
    derived_beta: Option<f64>,
) -> Result<Vec<SchemeResult>> {
    let beta = human_beta(goal);
    methods
        .iter()
        .map(|&method| {
            let outcome = replay(model, data, &replay_opts(method, beta)?)?;
            let r = &outcome.report.summary;
            let n = r.n_steps.max(1) as f64;
            let uncertainty: Vec<f64> = outcome.trace.iter().map(|t| t.uncertainty).collect();
            // The monitor flags U_t > beta (unbounded steps included), so the
            // trace gives the flags at any other beta exactly.
            let at_derived =
                derived_beta.map(|b| uncertainty.iter().filter(|u| **u > b).count() as f64 / n);
            Ok(SchemeResult {
                source,
                scheme,
                fitted,
                goal,
                method,
                n_steps: r.n_steps,
                coverage: r.coverage,
                fraction_flagged: r.n_flagged as f64 / n,
                fraction_unbounded: r.n_unbounded as f64 / n,
                beta,
                derived_beta,
                fraction_flagged_at_derived_beta: at_derived,
                uncertainty,
            })
        })
        .collect()
}

/// Simulated people following each scheme reach both goals once; our
/// goal-reaching controller calibrates each trajectory afresh. With
/// `people` (the authors' annotators fitted, issue 31), a person fitted to
/// each of H1-H4 does the same beside our hand-set ones, as rows marked
/// `fitted`: Takeaway 3 on people as inconsistent as the real ones.
pub(crate) fn simulated(
    model: &AnyPredictor,
    derived_beta: f64,
    people: Option<&FittedPeople>,
    opts: &ReproduceOptions,
    progress: &mut dyn Progress,
) -> Result<Vec<SchemeResult>> {
    let mut runs: Vec<(SchemeKey, bool, Scheme, u64)> = Vec::new();
    for scheme in SchemeKey::ALL {
        let seed = SeedKey::SchemeData(scheme).seed(opts.seed);
        runs.push((scheme, false, scheme.scheme()?, seed));
    }
    if let Some(people) = people {
        for scheme in SchemeKey::ALL {
            let Some(who) = scheme.fitted_who() else {
                continue;
            };
            let seed = SeedKey::FittedSchemeData(scheme).seed(opts.seed);
            // The person's clicks take their own stream, apart from the
            // trajectories' (the same seed would tie the two together).
            let person = people.person(who, split(seed, 1))?;
            runs.push((scheme, true, Scheme::Fitted(person), seed));
        }
    }
    let mut rows = Vec::new();
    progress.start("input schemes (simulated people)", runs.len() as u64);
    for (scheme, fitted, labeller, seed) in runs {
        let mut spec = GenerateSpec::new(Env::Goal, Context::LatentPreferences, Who::Alice, seed);
        spec.scheme = labeller;
        spec.counts = Some(Counts {
            first: 1,
            second: 1,
        });
        let data = generate(&spec)?.to_transitions()?;
        for goal in Goal::ALL {
            let part = data.filter_id("group", goal.label())?;
            rows.extend(scheme_rows(
                DataSource::Simulated,
                scheme,
                fitted,
                goal,
                model,
                &part,
                &[MethodKind::AcqrPaper, MethodKind::Acqr, MethodKind::QrPaper],
                Some(derived_beta),
            )?);
        }
        progress.advance(1, scheme.name_fitted(fitted));
    }
    progress.finish();
    Ok(rows)
}

/// The authors' human-annotation trajectories with their goal-reaching
/// latent-preference controller.
pub(crate) fn authors(root: &Path) -> Result<Vec<SchemeResult>> {
    let model_path = root.join(HUMAN_MODEL);
    let model = AnyPredictor::from(
        QuantileController::load(&model_path)
            .with_context(|| format!("loading {}", model_path.display()))?,
    );
    let mut rows = Vec::new();
    for scheme in SchemeKey::ALL {
        for goal in Goal::ALL {
            let path = human_annotation(root, scheme, goal);
            let data = Transitions::read_csv(&path)
                .with_context(|| format!("reading {}", path.display()))?;
            rows.extend(scheme_rows(
                DataSource::Authors,
                scheme,
                false,
                goal,
                &model,
                &data,
                &[MethodKind::AcqrPaper, MethodKind::Acqr, MethodKind::QrPaper],
                None,
            )?);
        }
    }
    Ok(rows)
}

/// Coverage bars per scheme (paper figs. 5 and 11, right) and the monitor's
/// flag timelines per scheme (their middle), one figure per data source and
/// goal (the timelines once per threshold).
pub(crate) fn figures(schemes: &[SchemeResult]) -> Result<Vec<Figure>> {
    let mut out = Vec::new();
    for source in [DataSource::Simulated, DataSource::Authors] {
        let rows: Vec<&SchemeResult> = schemes.iter().filter(|s| s.source == source).collect();
        if rows.is_empty() {
            continue;
        }
        let methods = first_appearance(rows.iter().map(|r| r.method));
        for goal in Goal::ALL {
            let groups = first_appearance(
                rows.iter()
                    .filter(|r| r.goal == goal)
                    .map(|r| (r.scheme, r.fitted)),
            );
            let series: Vec<(String, Vec<f64>)> = methods
                .iter()
                .map(|&m| {
                    let v = groups
                        .iter()
                        .map(|&g| {
                            rows.iter()
                                .find(|r| {
                                    r.goal == goal && (r.scheme, r.fitted) == g && r.method == m
                                })
                                .map_or(0.0, |r| r.coverage)
                        })
                        .collect();
                    (m.name().to_string(), v)
                })
                .collect();
            let names: Vec<String> = groups
                .iter()
                .map(|&(s, f)| s.name_fitted(f).to_string())
                .collect();
            let label = goal.label();
            out.push(Figure {
                group: FigureGroup::InputSchemes,
                name: format!("schemes_{source}_{label}"),
                caption: format!(
                    "Coverage per input scheme, {label} goal, {source} data (target 0.9, dashed; paper figs. 5 and 11, right). What to look at: which schemes each method keeps near the line; QR's bars fall as the scheme leaves the training data, ACQR's should not."
                ),
                svg: figures::bars_svg(
                    &format!("{source} input schemes, {label} goal"),
                    &names,
                    &series,
                    0.9,
                )?,
            });
            let acqr: Vec<&&SchemeResult> = rows
                .iter()
                .filter(|r| r.goal == goal && r.method == MethodKind::AcqrPaper)
                .collect();
            let Some(first) = acqr.first() else { continue };
            let mut thresholds = vec![(BetaSource::Paper, first.beta)];
            thresholds.extend(first.derived_beta.map(|b| (BetaSource::Derived, b)));
            for (which, beta) in thresholds {
                let lines: Vec<(String, Vec<bool>)> = acqr
                    .iter()
                    .map(|r| {
                        (
                            r.scheme_name().to_string(),
                            r.uncertainty.iter().map(|u| *u > beta).collect(),
                        )
                    })
                    .collect();
                out.push(Figure {
                group: FigureGroup::InputSchemes,
                    name: format!("flags_{source}_{label}_{}", beta_stem(which)),
                    caption: format!(
                        "When ACQR's monitor flags, per input scheme, {label} goal, {source} data, at {which} {beta:.4} \
                         (orange: U_t > beta; paper figs. 5 and 11, middle). What to look at: more orange on the schemes further from the training data (H1-H4) than on H*."
                    ),
                    svg: figures::flag_timeline_svg(
                        &format!("{source} input schemes, {label} goal: flagged steps at {which}"),
                        &lines,
                    )?,
                });
            }
        }
    }
    Ok(out)
}

fn beta_stem(b: BetaSource) -> &'static str {
    match b {
        BetaSource::Paper => "paper_beta",
        BetaSource::Derived => "derived_beta",
    }
}
