//! Notes on the authors' data (issue 34, item 5): which of the recordings
//! their published runs calibrate on are the same rows, and how many rows
//! repeat an earlier one verbatim, found by comparing rows.
//!
//! A row is its state, input and intended action, compared bit for bit.
//! Two recordings are *the same* when they hold the same rows in the same
//! order; otherwise the note gives the share of one's rows found in the
//! other (as multisets) when it is at least [`OVERLAP_NOTED`].

use std::collections::HashMap;
use std::path::Path;

use anyhow::Result;
use serde::Serialize;
use teleop_data::Transitions;

use crate::compare::read_data;
use crate::paper_data::published_runs;

/// The overlap from which two different recordings are noted.
pub const OVERLAP_NOTED: f64 = 0.5;

/// One recording a published run calibrates on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Recording {
    /// The runs that use it (`goal/latent_prefs/alice`).
    pub runs: Vec<String>,
    /// The file under the data root.
    pub file: String,
    /// The `group` kept, if any.
    pub group: Option<String>,
    /// Rows.
    pub rows: u64,
    /// Rows equal to an earlier row of the same recording.
    pub repeated: u64,
    /// Of those, rows whose intended action is zero in every joint (the
    /// arm at rest).
    pub repeated_at_rest: u64,
}

/// Two recordings that share rows.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SharedRows {
    /// The first recording (index into [`DataNotes::recordings`]).
    pub a: usize,
    /// The second.
    pub b: usize,
    /// The same rows in the same order.
    pub identical: bool,
    /// The share of `a`'s rows found in `b` (as multisets).
    pub share_of_a_in_b: f64,
}

/// What comparing the recordings found.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct DataNotes {
    /// Every distinct (file, group) a published run uses, in run order.
    pub recordings: Vec<Recording>,
    /// The pairs that are identical or overlap by at least [`OVERLAP_NOTED`].
    pub shared: Vec<SharedRows>,
    /// Pairs of the runs' files that are byte for byte the same file.
    pub same_files: Vec<(String, String)>,
}

type Row = Vec<u64>;

fn rows_of(data: &Transitions) -> Vec<Row> {
    (0..data.len())
        .map(|i| {
            data.state(i)
                .iter()
                .chain(data.input(i))
                .chain(data.action(i))
                .map(|x| x.to_bits())
                .collect()
        })
        .collect()
}

fn counts(rows: &[Row]) -> HashMap<&Row, u64> {
    let mut m = HashMap::new();
    for r in rows {
        *m.entry(r).or_insert(0) += 1;
    }
    m
}

/// Compares every recording of the published runs under `root`.
pub fn data_notes(root: &Path) -> Result<DataNotes> {
    let mut recordings: Vec<Recording> = Vec::new();
    let mut rows: Vec<Vec<Row>> = Vec::new();
    for run in published_runs() {
        let who = format!("{}/{}/{}", run.env, run.context, run.user);
        let group = run.group.map(str::to_string);
        if let Some(r) = recordings
            .iter_mut()
            .find(|r| r.file == run.data && r.group == group)
        {
            if !r.runs.contains(&who) {
                r.runs.push(who);
            }
            continue;
        }
        let data = read_data(&root.join(&run.data), run.group)?;
        let these = rows_of(&data);
        let mut seen = HashMap::new();
        let (mut repeated, mut at_rest) = (0, 0);
        for (i, r) in these.iter().enumerate() {
            if seen.insert(r, ()).is_some() {
                repeated += 1;
                at_rest += u64::from(data.action(i).iter().all(|a| *a == 0.0));
            }
        }
        recordings.push(Recording {
            runs: vec![who],
            file: run.data.clone(),
            group,
            rows: these.len() as u64,
            repeated,
            repeated_at_rest: at_rest,
        });
        rows.push(these);
    }
    let mut files: Vec<&str> = Vec::new();
    for r in &recordings {
        if !files.contains(&r.file.as_str()) {
            files.push(&r.file);
        }
    }
    let bytes = files
        .iter()
        .map(|f| {
            let path = root.join(f);
            std::fs::read(&path).map_err(|e| anyhow::anyhow!("reading {}: {e}", path.display()))
        })
        .collect::<Result<Vec<_>>>()?;
    let mut same_files = Vec::new();
    for a in 0..files.len() {
        for b in a + 1..files.len() {
            if bytes[a] == bytes[b] {
                same_files.push((files[a].to_string(), files[b].to_string()));
            }
        }
    }
    let mut shared = Vec::new();
    for a in 0..rows.len() {
        for b in 0..rows.len() {
            if a == b {
                continue;
            }
            let identical = rows[a] == rows[b];
            if identical && b < a {
                continue;
            }
            let mut in_b = counts(&rows[b]);
            let found = rows[a]
                .iter()
                .filter(|r| match in_b.get_mut(r) {
                    Some(n) if *n > 0 => {
                        *n -= 1;
                        true
                    }
                    _ => false,
                })
                .count();
            let share = found as f64 / rows[a].len().max(1) as f64;
            if identical || share >= OVERLAP_NOTED {
                shared.push(SharedRows {
                    a,
                    b,
                    identical,
                    share_of_a_in_b: share,
                });
            }
        }
    }
    Ok(DataNotes {
        recordings,
        shared,
        same_files,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_authors_recordings_are_compared_row_by_row() {
        let Some(root) = teleop_testkit::paper_data("the notes on the authors' data") else {
            return;
        };
        let n = data_notes(&root).unwrap();
        let find = |file: &str, group: Option<&str>| {
            n.recordings
                .iter()
                .position(|r| r.file.ends_with(file) && r.group.as_deref() == group)
                .unwrap_or_else(|| panic!("{file} {group:?}"))
        };
        // The identities, found by comparing rows.
        let pair = |a: usize, b: usize| {
            n.shared
                .iter()
                .find(|s| (s.a, s.b) == (a, b) || (s.a, s.b) == (b, a))
        };
        let cup_alice = find("cup7dof/latent_prefs/calib_alice.csv", Some("010"));
        assert!(
            n.same_files.contains(&(
                "cup7dof/latent_prefs/calib_alice.csv".into(),
                "cup7dof/latent_prefs/calib_bob.csv".into()
            )),
            "{:?}",
            n.same_files
        );
        let cup_bob = n
            .recordings
            .iter()
            .position(|r| r.runs.iter().any(|w| w == "cup/latent_prefs/bob"))
            .unwrap();
        let cup_prec = n
            .recordings
            .iter()
            .position(|r| r.runs.iter().any(|w| w == "cup/control_prec/alice"))
            .unwrap();
        assert!(
            pair(cup_bob, cup_prec).is_some_and(|s| s.identical),
            "{n:#?}"
        );
        assert!(n.recordings[cup_alice].rows > 0);
        for r in &n.recordings {
            assert!(r.repeated <= r.rows && r.repeated_at_rest <= r.repeated);
        }
    }
}
