//! A report page in headless Chromium (issue 33): a 1440 x 900 screenshot, and its first
//! contentful paint read over the DevTools protocol with the web UI test's harness.
//! Without Chromium the checks fail under `CI` and are skipped elsewhere
//! ([`teleop_testkit::chromium`]).

use std::path::Path;
use std::time::{Duration, Instant};

use serde_json::json;

#[path = "../ui_e2e/harness.rs"]
#[allow(dead_code)] // the web UI test's harness; these tests use its browser and client
mod harness;

/// The milliseconds from navigation start to the first contentful paint of `page`, as
/// the page's own `performance` entry records it: a fresh headless Chromium (its profile
/// in a temporary folder) navigates to the file and the entry is polled for, in real time.
fn first_paint_ms(chromium: &Path, page: &Path) -> f64 {
    let profile = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let (_chrome, mut cdp) = harness::browser(chromium, profile.path());
    cdp.call(
        "Page.navigate",
        json!({"url": format!("file://{}", page.display())}),
    );
    let start = Instant::now();
    loop {
        let v = cdp.eval(
            "(performance.getEntriesByName('first-contentful-paint')[0] || {}).startTime || null",
        );
        if let Some(ms) = v.as_f64() {
            return ms;
        }
        assert!(
            start.elapsed() < harness::TIMEOUT,
            "{}: no first contentful paint",
            page.display()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `page` in headless Chromium: a 1440 x 900 screenshot that is not blank, saved to
/// `shot`, and the first contentful paint within 2 s. Returns Chromium, or `None` when
/// it is missing outside CI.
pub(crate) fn shows_fast(page: &Path, shot: &Path) -> Option<std::path::PathBuf> {
    let chromium = teleop_testkit::chromium("a report in headless Chromium")?;
    teleop_testkit::retry(3, || teleop_testkit::screenshot(&chromium, page, shot))
        .unwrap_or_else(|e| panic!("{e}"));
    let png = std::fs::read(shot).unwrap_or_else(|e| panic!("{e}"));
    let stats = teleop_testkit::png_stats(&png).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((stats.width, stats.height), (1440, 900), "{stats:?}");
    assert!(stats.colors > 50, "a blank screenshot: {stats:?}");
    let fcp = first_paint_ms(&chromium, page);
    eprintln!(
        "{}: first contentful paint after {fcp:.0} ms",
        page.display()
    );
    assert!(fcp <= 2000.0, "first contentful paint after {fcp} ms");
    Some(chromium)
}
