//! What the tests share, as dev-dependency of every crate that tests against an outside
//! resource: one rule for a resource a test needs (the authors' data, a browser, a Python
//! with numpy, root for a network namespace, a PostgreSQL server: [`Postgres`]).
//!
//! [`need`]: found, the test runs; missing, it fails when the `CI` environment variable
//! is set and non-empty (CI always provides its resources: a test must not pass because
//! what it checks is absent) and otherwise skips with a notice on stderr.
//!
//! ```
//! let found: Result<u32, String> = Err("not installed".into());
//! if std::env::var_os("CI").is_none_or(|v| v.is_empty()) {
//!     assert_eq!(teleop_testkit::need("the example", found), None);
//! }
//! ```

use std::path::{Path, PathBuf};

mod page;
mod postgres;

pub use page::{PngStats, bottom_px, chromium, fetches, png_stats, retry, screenshot};
pub use postgres::{PG_BIN_ENV, Postgres};

/// The environment variable that points at a copy of the authors' data folder (the
/// same one `cteleop reproduce` and the libraries read).
pub const PAPER_DATA_ENV: &str = "CTELEOP_PAPER_DATA";

/// Whether this is CI: `CI` set and non-empty.
pub fn under_ci() -> bool {
    std::env::var_os("CI").is_some_and(|v| !v.is_empty())
}

/// A resource the test `what` needs: `Some` when `found`; when not, a panic under CI,
/// else `None` after a notice (the test returns early: skipped).
pub fn need<T>(what: &str, found: Result<T, String>) -> Option<T> {
    need_in(under_ci(), what, found)
}

fn need_in<T>(ci: bool, what: &str, found: Result<T, String>) -> Option<T> {
    match found {
        Ok(t) => Some(t),
        Err(why) => {
            assert!(
                !ci,
                "{what}: {why} (CI is set, so this test fails instead of skipping)"
            );
            eprintln!("notice: skipping {what}: {why}");
            None
        }
    }
}

/// The workspace's root folder.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The authors' data for the test `what` ([`need`]): `$CTELEOP_PAPER_DATA`, else
/// `../shared/paper-data` beside the workspace (the rule `cteleop reproduce` applies to
/// its working directory, from the workspace root, since tests run in their crate's
/// folder).
pub fn paper_data(what: &str) -> Option<PathBuf> {
    let dir = std::env::var_os(PAPER_DATA_ENV)
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace().join("../shared/paper-data"));
    let found = if dir.join("README.md").is_file() {
        Ok(dir)
    } else {
        Err(format!(
            "the authors' data is not at {} (set {PAPER_DATA_ENV})",
            dir.display()
        ))
    };
    need(what, found)
}

/// A throwaway PostgreSQL server for the test `what` ([`need`], [`Postgres::start`]).
pub fn postgres(what: &str) -> Option<Postgres> {
    need(what, Postgres::start())
}

/// A file of the workspace's `tests/fixtures`.
pub fn fixture(rel: &str) -> PathBuf {
    workspace().join("tests/fixtures").join(rel)
}

/// The largest magnitude an f32 network takes, as f64.
pub const F32_MAX: f64 = f32::MAX as f64;

/// Small values every store must give back bit for bit: zeros of both signs,
/// the smallest subnormals, the smallest normals and values between.
pub const TINY: [f64; 9] = [
    0.0,
    -0.0,
    f64::from_bits(1),
    -f64::from_bits(1),
    f64::MIN_POSITIVE,
    -f64::MIN_POSITIVE,
    f64::MIN_POSITIVE / 3.0,
    -f64::MIN_POSITIVE / 7.0,
    f32::MIN_POSITIVE as f64 / 5.0,
];

/// The other end: the largest values an f32 network takes, with zeros and one.
pub const LARGEST: [f64; 6] = [F32_MAX, -F32_MAX, F32_MAX / 2.0, 0.0, -0.0, 1.0];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_paper_data_skips_outside_ci() {
        let absent: Result<(), String> = Err("absent".into());
        assert_eq!(need_in(false, "a test", absent), None);
        assert_eq!(need_in(true, "a test", Ok::<_, String>(1)), Some(1));
    }

    #[test]
    #[should_panic(expected = "CI is set")]
    fn missing_paper_data_fails_under_ci() {
        let _ = need_in(true, "a test", Err::<(), _>("absent".to_string()));
    }

    #[test]
    fn a_found_resource_is_given_and_the_workspace_holds_the_fixtures() {
        assert_eq!(need("x", Ok::<_, String>(3)), Some(3));
        assert!(workspace().join("Cargo.toml").is_file());
        assert!(fixture("paper-data").is_dir());
    }
}
