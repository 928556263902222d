//! "At a glance": the report's first screen (issue 33, item 1). One row per
//! claim the paper makes in its own scope, a column per data source, each
//! cell the verdict with the one row that decides it and a link to the
//! takeaway's detail; then the headline coverage table beside the one
//! figure (Alice against Bob: U_t against beta and the flagged path).

use super::{Block, ScoreRow};
use crate::figures::FigureGroup;
use crate::keys::DataSource;
use crate::results::{BetaSource, Finding, Results, Scope, Verdict};

/// The anchor of takeaway `n`'s section (its heading `Takeaway n`).
pub(super) fn takeaway_anchor(n: u8) -> String {
    format!("takeaway-{n}")
}

/// The row of a finding's detail that decides its verdict: the first that
/// fails, else the first supporting one, else why it cannot be judged.
fn deciding(f: &Finding) -> String {
    let rows = f
        .detail
        .split_once(": ")
        .map_or(f.detail.as_str(), |(_, rows)| rows);
    let rows: Vec<&str> = rows
        .split("; ")
        .filter(|r| !r.starts_with("left out"))
        .collect();
    let pick = match f.verdict {
        Verdict::DoesNotHold => rows.iter().find(|r| r.starts_with("FAILS ")),
        Verdict::Holds => rows
            .iter()
            .find(|r| !r.starts_with("FAILS ") && !r.starts_with("cannot be judged")),
        Verdict::CannotBeJudged => rows.first(),
    };
    let row = pick.copied().unwrap_or(f.detail.as_str());
    row.trim_start_matches("FAILS ")
        .trim_start_matches("cannot be judged: ")
        .to_string()
}

/// The scorecard's rows: every paper-scope claim at the paper's beta (or
/// without one), in takeaway order.
pub(super) fn scorecard(results: &Results) -> Vec<ScoreRow> {
    let mut ids: Vec<(&'static str, u8, String)> = Vec::new();
    for f in results
        .findings
        .iter()
        .filter(|f| f.scope == Scope::Paper && f.beta.is_none_or(|b| b == BetaSource::Paper))
    {
        if !ids.iter().any(|(id, _, _)| *id == f.id) {
            ids.push((f.id, f.takeaway, f.claim.clone()));
        }
    }
    ids.sort_by_key(|(_, t, _)| *t);
    ids.into_iter()
        .map(|(id, takeaway, claim)| {
            let cell = |source: DataSource| {
                results
                    .findings
                    .iter()
                    .find(|f| {
                        f.id == id
                            && f.source == source
                            && f.scope == Scope::Paper
                            && f.beta.is_none_or(|b| b == BetaSource::Paper)
                    })
                    .map(|f| (f.verdict, deciding(f)))
            };
            ScoreRow {
                id,
                claim,
                anchor: takeaway_anchor(takeaway),
                cells: [cell(DataSource::Authors), cell(DataSource::Simulated)],
            }
        })
        .collect()
}

/// The first screen's blocks: the scorecard, then the headline table
/// beside the figure of Alice against Bob (when the run drew it), compact
/// enough that all three fit a 1440 x 900 window.
pub(super) fn blocks<'a>(results: &'a Results, headline: super::Table) -> Vec<Block<'a>> {
    let mut b = vec![
        Block::H2("At a glance".into()),
        Block::Para(
            "The paper's claims in its own scope (each takeaway on the setting it highlights, at the paper's beta), judged \
             on the authors' data (their weights, recordings and human labels) and on our simulators: holds, does not hold, \
             or cannot be judged here, with the row that decides it. Each claim links to its takeaway: the paper's \
             sentence, every row, and our wider readings."
                .into(),
        ),
        Block::Scorecard(scorecard(results)),
    ];
    match results
        .figures
        .iter()
        .find(|f| f.group == FigureGroup::Glance)
    {
        Some(figure) => b.push(Block::Beside(
            vec![Block::Table(headline)],
            vec![Block::Figure(figure)],
        )),
        None => b.push(Block::Table(headline)),
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    fn finding(id: &'static str, verdict: Verdict, detail: &str) -> Finding {
        Finding {
            id,
            takeaway: 1,
            scope: Scope::Paper,
            source: DataSource::Authors,
            beta: None,
            claim: "a claim".into(),
            verdict,
            detail: detail.into(),
        }
    }

    #[test]
    fn the_deciding_row_is_the_failure_or_the_support_or_the_reason() {
        let f = finding(
            "T3a",
            Verdict::DoesNotHold,
            "3 of 4 judged rows support it: FAILS h1: QR 0.457 > 0.100; h2: QR 0.029 < 0.100",
        );
        assert_eq!(deciding(&f), "h1: QR 0.457 > 0.100");
        let f = finding(
            "T2",
            Verdict::Holds,
            "1 of 1 judged rows support it: goal: flagged 24.1% vs 51.1%; left out: gridworld",
        );
        assert_eq!(deciding(&f), "goal: flagged 24.1% vs 51.1%");
        let f = finding(
            "T5",
            Verdict::CannotBeJudged,
            "0 of 0 judged rows support it, 1 cannot be judged: cannot be judged: goal/control_prec alice: no flagged steps",
        );
        assert_eq!(deciding(&f), "goal/control_prec alice: no flagged steps");
    }
}
