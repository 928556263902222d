//! The report's section "The paper's figures, claim by claim": a summary
//! table of the verdicts, then each claim with the paper's words, the data,
//! the rule and the numbers (`crate::figure_claims`).

use super::{Block, Table};
use crate::figure_claims::{FigureClaim, MOSTLY, THROUGHOUT};
use crate::results::{Results, Verdict};

/// The section's title.
pub(super) const TITLE: &str = "The paper's figures, claim by claim";

/// The section's blocks: always its heading, the claims when the authors'
/// data was there.
pub(super) fn blocks(results: &Results) -> Vec<Block<'static>> {
    let claims = &results.figure_claims;
    let mut b = vec![Block::H2(TITLE.into())];
    if claims.is_empty() {
        b.push(Block::Para(
            "Not checked: the authors' data was not found (pass --paper-data DIR).".into(),
        ));
        return b;
    }
    let count = |v: Verdict| claims.iter().filter(|c| c.verdict == v).count();
    b.push(Block::Para(format!(
        "What the paper says its figures show, judged on the authors' own published runs and human labels as replayed above \
         (their weights and recordings, ACQR and QR in the published arithmetic, each run at the paper's beta). Figures are \
         numbered in the order of the LaTeX source: Fig. 1 is the joystick figure of the introduction, Fig. 2 \
         (fig:qr_regressor) the schematic of the approach, which makes no claim about data, Figs. 3-7 those of the results, \
         8-11 the appendix's. Positions inside a trajectory are fractions of its own length (step i of n lies in its tenth \
         floor(10 i / n)), pooled over the user's trajectories unless a rule says otherwise; \"the start\" is the first \
         tenth, \"the end\" the last. Where the paper says \"only\" or \"become covered\" the rule asks for {} (the paper's \
         target coverage); where it says \"throughout\", each tenth flagging at least {} of the run's overall flagged \
         fraction. The rules were written before the numbers were read. {} claims: {} hold, {} do not, {} cannot be judged.",
        pct(MOSTLY),
        pct(THROUGHOUT),
        claims.len(),
        count(Verdict::Holds),
        count(Verdict::DoesNotHold),
        count(Verdict::CannotBeJudged)
    )));
    b.push(Block::Table(Table {
        caption: "The figures' claims: verdicts".into(),
        header: ["Claim", "Where", "Verdict"].map(String::from).to_vec(),
        rows: claims
            .iter()
            .map(|c| {
                vec![
                    c.id.to_string(),
                    c.figure.to_string(),
                    c.verdict.label().to_string(),
                ]
            })
            .collect(),
        note: "Each claim's words, data, rule and numbers follow.".into(),
    }));
    b.extend(claims.iter().map(|c| Block::Para(paragraph(c))));
    b
}

fn pct(x: f64) -> String {
    format!("{:.0} %", 100.0 * x)
}

/// `fig4-alice (Fig. 4 (center)): holds. The paper: "...". Judged on: ...`
fn paragraph(c: &FigureClaim) -> String {
    let numbers = match c.verdict {
        Verdict::CannotBeJudged => "Why not",
        _ => "Numbers",
    };
    format!(
        "{} ({}): {}. The paper: \u{201c}{}\u{201d} Judged on: {}. Rule: {} {numbers}: {}.",
        c.id,
        c.figure,
        c.verdict.label(),
        c.quote,
        c.data,
        c.rule,
        c.detail
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn claim(verdict: Verdict) -> FigureClaim {
        FigureClaim {
            id: "fig6-tunnel",
            figure: "Fig. 6",
            quote: "Inside the tunnel, uncertainty is low.",
            data: "a run".into(),
            rule: "A rule.".into(),
            verdict,
            detail: "why".into(),
        }
    }

    #[test]
    fn a_claim_reads_with_its_words_rule_and_numbers() {
        let p = paragraph(&claim(Verdict::DoesNotHold));
        assert!(p.starts_with("fig6-tunnel (Fig. 6): DOES NOT HOLD."), "{p}");
        assert!(p.contains("\u{201c}Inside the tunnel, uncertainty is low.\u{201d}"));
        assert!(p.contains("Rule: A rule. Numbers: why."), "{p}");
        let open = paragraph(&claim(Verdict::CannotBeJudged));
        assert!(open.contains("Why not: why."), "{open}");
    }
}
