//! The report's section "The controller learns its user" (issue 32): what
//! adaptation does to the guarantee, the targets judged per user, each arm's
//! numbers, and the figures over the session.

use super::{Block, Table};
use crate::error_test::format_p;
use crate::fewer_labels::Spread;
use crate::figures::FigureGroup;
use crate::reproduce::adapt::{
    AdaptationTargets, AdaptedUser, COVERAGE_BAND, ERROR_RATIO_TARGET, FLAGGED_RATIO_TARGET,
    LABEL_SHARE_MAX, NON_INFERIORITY_LEVEL, NON_INFERIORITY_MARGIN,
};
use crate::results::Results;

fn spread(s: Spread, digits: usize) -> String {
    if s.mean.is_nan() {
        "-".into()
    } else {
        format!("{:.digits$} ± {:.digits$}", s.mean, s.sd)
    }
}

fn pct(s: Spread) -> String {
    if s.mean.is_nan() {
        "-".into()
    } else {
        format!("{:.1} ± {:.1} %", 100.0 * s.mean, 100.0 * s.sd)
    }
}

/// The section's blocks (none when the stage did not run).
pub(super) fn blocks(results: &Results) -> Vec<Block<'_>> {
    let r = &results.adaptation;
    if r.users.is_empty() {
        return Vec::new();
    }
    let s = &r.settings;
    let mut b = vec![
        Block::H2(FigureGroup::Adaptation.heading().into()),
        Block::Para(format!(
            "The robot asks for the intended action and, beyond a narrower or wider interval, learns the mapping itself from \
             the answers (as in the authors' follow-up, ConformalDAgger). Each latent-preference setting's out-of-distribution \
             user, Bob, drives the setting's first controller for one session over all his trajectories in order (as many as a \
             quick run draws, in a full run too: only the seeds differ); {} a copy of the controller is fine-tuned on the \
             most recent {} answers ({} epochs, Adam at {}, batches of \
             {}, the training loss, warm-started from the weights deciding, {:.0} % of each round's rows replayed from the \
             training population so it does not forget) and takes over at the next step. Bob's routes pass via points the \
             controller cannot see, so his latest answers say most about where he heads next: the rounds follow him closely, \
             and each user's table shows (b) once more at the session's default rounds. Four arms at one label budget \
             ({:.0} % of the steps): (a) no adaptation, queries by our calibrated uncertainty (budget:25,100); (b) the same \
             queries and adaptation; (c) queries by the disagreement of the setting's 5-member ensemble (ask where the \
             members' means spread above the {:.0} % quantile of the last 100 steps' spreads, catching up when 5 labels behind, never beyond the budget: \
             EnsembleDAgger's rule on our ensemble, which is not retrained) and adaptation; (d) random queries (random:{}) \
             and adaptation. The calibrator is exact ACQR at alpha = {}, reset at each trajectory as in the paper; every step \
             is scored, asked or not. Mean ± SD over {} seeds, each a new simulated Bob with its own label and training draws \
             (the independent unit). With the authors' data their annotators H2-H4 are users too: each session is the \
             annotator's blue then red trajectory (134 steps in all) through the authors' goal-reaching controller at the \
             paper's beta of each goal, the authors' 5-member ensemble asking in (c), and the H* labels of the same states as \
             the replay population (the authors' training rows are not published). Their recordings are the same in every \
             seed, so there the spread is the method's, not people's, and a session holds a round or two at most.",
            if s.every == 1 {
                "after every answer".to_string()
            } else {
                format!("after every {} answers", s.every)
            },
            s.window,
            s.epochs,
            s.lr,
            s.batch_size,
            100.0 * s.replay_share,
            100.0 * r.label_budget,
            100.0 * (1.0 - r.label_budget),
            r.label_budget,
            r.alpha,
            r.seeds,
        )),
        Block::Para(
            "What the swap does to the guarantee: adaptive conformal inference's long-run bound on the miscoverage (the \
             paper's eq. 9 with eq. 10) holds for any sequence of scores, hence for any sequence of predictors, including one \
             that changes with the answers; the asked steps are weighted by 1/p_t as without adaptation. What a swap can cost \
             is a transient: lambda_t was learnt for the old weights, so the first steps after a swap may be wider or narrower \
             than needed until the update catches up. Arm (c) asks with probability 1 or 0, so like the flagged policy it is \
             outside the guarantee. A round whose loss is not lower than before it, or not finite, is refused: its weights are \
             never served and the count is in the table."
                .into(),
        ),
    ];
    b.extend(targets_table(&r.users).map(Block::Table));
    for u in &r.users {
        b.push(Block::Table(user_table(u)));
    }
    b.extend(
        results
            .figures
            .iter()
            .filter(|f| f.group == FigureGroup::Adaptation)
            .map(Block::Figure),
    );
    b
}

fn verdict(ok: bool) -> &'static str {
    if ok { "holds" } else { "DOES NOT HOLD" }
}

fn targets_table(users: &[AdaptedUser]) -> Option<Table> {
    let rows: Vec<Vec<String>> = users
        .iter()
        .filter_map(|u| u.targets.as_ref().map(|t| (u, t)))
        .map(|(u, t)| target_row(u, t))
        .collect();
    if rows.is_empty() {
        return None;
    }
    Some(Table {
        caption:
            "Targets for Bob (issue 32): arm (b) against (a) over the last third of the session"
                .into(),
        header: [
            "User",
            "error (b)/(a)",
            "flagged (b)/(a)",
            "coverage (b)",
            "labelled (b)",
            "(b) - (c), error",
            "(b) - (d), error",
            "Verdict",
        ]
        .map(String::from)
        .to_vec(),
        rows,
        note: format!(
            "Targets: error ratio <= {ERROR_RATIO_TARGET}, flagged ratio <= {FLAGGED_RATIO_TARGET}, coverage over every step \
             in [{}, {}], at most {:.0} % of the steps labelled, and (b)'s last-third error no higher than (c)'s and (d)'s \
             (the mean of the per-seed differences at most 0; beside it the one-sample t-test of the differences, df = seeds - 1, \
             two-sided). A mean's sign over a few seeds cannot show \"at least as well\" when two arms are this close, so each \
             difference also gets the paired non-inferiority test a reviewer would ask for: H0 that (b)'s mean error is at \
             least {} times the other arm's (a margin of {:.0} % of theirs, printed in the error's units), the one-sided \
             one-sample t-test of the per-seed (b) - {} x other below 0 (df = seeds - 1), non-inferior at p < {} (the \
             convention of non-inferiority trials). The target stays the issue's reading; the margin was set after a full run \
             had read a tie. Ratios are of the means over seeds.",
            COVERAGE_BAND.0,
            COVERAGE_BAND.1,
            100.0 * LABEL_SHARE_MAX,
            1.0 + NON_INFERIORITY_MARGIN,
            100.0 * NON_INFERIORITY_MARGIN,
            1.0 + NON_INFERIORITY_MARGIN,
            NON_INFERIORITY_LEVEL,
        ),
    })
}

fn target_row(u: &AdaptedUser, t: &AdaptationTargets) -> Vec<String> {
    let paired = |k: usize| {
        t.paired.get(k).map_or("-".into(), |p| {
            let two_sided = match &p.ttest {
                Some(tt) => format!(
                    "{:+.2e} (t({:.0}) = {:.2}, p {})",
                    p.mean_difference,
                    tt.df,
                    tt.statistic,
                    format_p(tt.pvalue)
                ),
                None => format!("{:+.2e}", p.mean_difference),
            };
            match &p.non_inferiority {
                Some(n) => format!(
                    "{two_sided}; within {:.2e}: {} (t({:.0}) = {:.2}, p {})",
                    n.margin,
                    if n.shown { "non-inferior" } else { "not shown" },
                    n.test.df,
                    n.test.statistic,
                    format_p(n.test.pvalue)
                ),
                None => two_sided,
            }
        })
    };
    vec![
        format!("{} {}", u.setting, u.user),
        format!("{:.0} %", 100.0 * t.error_ratio),
        format!("{:.0} %", 100.0 * t.flagged_ratio),
        format!("{:.3}", t.coverage),
        format!("{:.1} %", 100.0 * t.labels_used),
        paired(0),
        paired(1),
        if t.shortfalls.is_empty() {
            verdict(true).into()
        } else {
            format!("{}: {}", verdict(false), t.shortfalls.join("; "))
        },
    ]
}

fn user_table(u: &AdaptedUser) -> Table {
    let rows = u
        .arms
        .iter()
        .chain(std::iter::once(&u.at_session_defaults))
        .map(|a| {
            vec![
                a.name.to_string(),
                spread(a.whole.prediction_error, 4),
                spread(a.last_third.prediction_error, 4),
                pct(a.last_third.flagged_rate),
                spread(a.whole.coverage, 3),
                pct(a.whole.labels_used),
                spread(a.versions, 1),
                a.refused_rounds.to_string(),
            ]
        })
        .collect();
    Table {
        caption: format!(
            "{} {}: {} steps per session, beta = {}",
            u.setting,
            u.user,
            u.steps.mean.round(),
            u.betas
                .iter()
                .map(f64::to_string)
                .collect::<Vec<_>>()
                .join(" then ")
        ),
        header: [
            "Arm",
            "error, every step",
            "error, last third",
            "flagged, last third",
            "coverage",
            "labelled",
            "versions",
            "refused rounds",
        ]
        .map(String::from)
        .to_vec(),
        rows,
        note: "Prediction error: ||mean - truth||_2 of the version deciding, in the action's units; mean ± SD over seeds."
            .into(),
    }
}
