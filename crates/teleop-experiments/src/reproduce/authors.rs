//! Stage 4: replay every run the authors published, in their arithmetic and
//! with our exact calibrator, beside their numbers.

use std::path::Path;

use anyhow::Result;
use conformal::MethodKind;

use super::{ConformanceRow, Progress};
use crate::paper_data::{PublishedMethod, published_runs, read_published};
use crate::replay::replay;

/// Every published run under `root`, replayed paper-exactly (and, for ACQR,
/// with the exact calibrator too).
pub(crate) fn conformance(root: &Path, progress: &mut dyn Progress) -> Result<Vec<ConformanceRow>> {
    let runs = published_runs();
    progress.start("replay the authors' published runs", runs.len() as u64);
    let mut rows = Vec::new();
    for run in runs {
        let published = read_published(&root.join(&run.results))?;
        let data = run.load_data(root)?;
        let model = run.load_model(root)?;
        let r = replay(&model, &data, &run.options(run.method.paper_method())?)?
            .report
            .summary;
        let exact = (run.method == PublishedMethod::Acqr)
            .then(|| replay(&model, &data, &run.options(MethodKind::Acqr)?))
            .transpose()?
            .map(|o| o.report.summary);
        rows.push(ConformanceRow {
            run: run.label(),
            published_coverage: published.coverage,
            coverage: r.coverage,
            published_size: published.mean_interval_size,
            size: r.mean_interval_size,
            published_t: published.t_statistic,
            t: published.t_statistic.and(r.ttest.map(|t| t.statistic)),
            exact_aci_coverage: exact.as_ref().map(|d| d.coverage),
            exact_aci_unbounded: exact.as_ref().map(|d| d.n_unbounded),
        });
        progress.advance(1, &run.label());
    }
    progress.finish();
    Ok(rows)
}
