//! Annotation files paired with their reference: for each robot step, the
//! in-distribution input H* (the reference file's `u0`, `u1`) and the
//! annotator's joystick label at the same step.
//!
//! Rows are matched by state (the seven joint angles, bit for bit), not by
//! `t`: the authors' `h1_*.csv` hold one extra first row, so their `t` is one
//! ahead of `hstar_*.csv` for the same state.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use teleop_data::Transitions;

use crate::error::{Error, Result};

/// The fewest usable steps (a step with a previous step) a file must give.
pub const MIN_STEPS: usize = 3;

/// One robot step seen by an annotator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlignedStep {
    /// H*'s input at this step: 10 (dx, dy) of the end effector.
    pub reference: [f64; 2],
    /// The annotator's label at this step.
    pub label: [f64; 2],
    /// The annotator's label at the previous step of the same trajectory.
    pub previous: [f64; 2],
}

/// Every step of one annotator, over one or more trajectories.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Annotations {
    /// The steps with a previous step (what the model's likelihood scores).
    pub steps: Vec<AlignedStep>,
    /// Each trajectory's first label (the model's start).
    pub starts: Vec<[f64; 2]>,
    /// Label rows whose state is no step of the reference (left out).
    pub unmatched: usize,
}

impl Annotations {
    /// Reads a label file and its reference (the `hstar_*` file of the same
    /// trajectory), pairing rows by state.
    ///
    /// Errors name the file, row and column: a missing column, a NaN or text
    /// cell (from the reader), an input width other than two (`u2` in a
    /// label file), a state of another width than the reference's, or fewer
    /// than [`MIN_STEPS`] matched steps (a file of one row).
    pub fn read(labels: &Path, reference: &Path) -> Result<Self> {
        let lab = Transitions::read_csv(labels)?;
        let refs = Transitions::read_csv(reference)?;
        check_width(&lab, labels, 2, 2)?;
        check_width(&refs, reference, 2, usize::MAX)?;
        if lab.dims().state != refs.dims().state {
            let n = lab.dims().state.min(refs.dims().state);
            return Err(Error::AnnotationColumn {
                path: labels.to_path_buf(),
                row: 0,
                column: format!("s{n}"),
                reason: "the label file's state has a different width from its reference's",
            });
        }
        let key = |t: &Transitions, i: usize| -> Vec<u64> {
            t.state(i).iter().map(|v| v.to_bits()).collect()
        };
        let mut by_state: HashMap<Vec<u64>, usize> = HashMap::with_capacity(lab.len());
        for i in 0..lab.len() {
            by_state.entry(key(&lab, i)).or_insert(i);
        }
        let mut out = Annotations::default();
        let mut matched = 0;
        for range in refs.trajectories() {
            let mut previous: Option<[f64; 2]> = None;
            for i in range {
                let Some(&j) = by_state.get(&key(&refs, i)) else {
                    previous = None;
                    continue;
                };
                matched += 1;
                let label = pair(lab.input(j));
                let reference = pair(refs.input(i));
                match previous {
                    Some(p) => out.steps.push(AlignedStep {
                        reference,
                        label,
                        previous: p,
                    }),
                    None => out.starts.push(label),
                }
                previous = Some(label);
            }
        }
        out.unmatched = lab.len() - matched.min(lab.len());
        if out.steps.len() < MIN_STEPS {
            return Err(Error::TooFewSteps {
                path: labels.to_path_buf(),
                reference: reference.to_path_buf(),
                row: lab.len(),
                got: out.steps.len(),
                need: MIN_STEPS,
            });
        }
        Ok(out)
    }

    /// Builds the steps of trajectories given as (H*, label) pairs in order.
    pub fn from_trajectories(trajectories: &[Vec<([f64; 2], [f64; 2])>]) -> Self {
        let mut out = Annotations::default();
        for traj in trajectories {
            let Some(first) = traj.first() else { continue };
            out.starts.push(first.1);
            for w in traj.windows(2) {
                out.steps.push(AlignedStep {
                    reference: w[1].0,
                    label: w[1].1,
                    previous: w[0].1,
                });
            }
        }
        out
    }

    /// Appends another file's steps (the same annotator's other trajectory).
    pub fn extend(&mut self, other: Annotations) {
        self.steps.extend(other.steps);
        self.starts.extend(other.starts);
        self.unmatched += other.unmatched;
    }

    /// Every label, first labels included.
    pub fn labels(&self) -> impl Iterator<Item = [f64; 2]> + '_ {
        self.starts
            .iter()
            .copied()
            .chain(self.steps.iter().map(|s| s.label))
    }
}

fn pair(v: &[f64]) -> [f64; 2] {
    [v[0], v[1]]
}

/// The input columns must be `u0`, `u1` (`max` = 2 for a label file; a
/// reference may carry H*'s third column `u2`).
fn check_width(t: &Transitions, path: &Path, min: usize, max: usize) -> Result<()> {
    let width = t.dims().input;
    let (column, reason) = if width < min {
        (
            format!("u{width}"),
            "missing: an annotation file has joystick inputs u0, u1",
        )
    } else if width > max {
        (
            format!("u{max}"),
            "unexpected: a label file has two joystick inputs, u0 and u1",
        )
    } else {
        return Ok(());
    };
    Err(Error::AnnotationColumn {
        path: PathBuf::from(path),
        row: 0,
        column,
        reason,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    const HEADER: &str = "t,s0,s1,u0,u1,a0";

    fn file(dir: &Path, name: &str, header: &str, rows: &[&str]) -> PathBuf {
        let path = dir.join(name);
        let mut f = std::fs::File::create(&path).unwrap();
        writeln!(f, "{header}").unwrap();
        for r in rows {
            writeln!(f, "{r}").unwrap();
        }
        path
    }

    fn reference(dir: &Path) -> PathBuf {
        let rows: Vec<String> = (0..6)
            .map(|i| format!("{i},{i},0.5,{}.0,0.1,0", i))
            .collect();
        let rows: Vec<&str> = rows.iter().map(|s| s.as_str()).collect();
        file(dir, "hstar_blue.csv", HEADER, &rows)
    }

    #[test]
    fn rows_pair_by_state_not_by_t() {
        let dir = tempfile::tempdir().unwrap();
        let r = reference(dir.path());
        // An extra first row (another state), then the reference's states
        // with t one ahead, as in the authors' h1 files.
        let mut rows = vec!["0,99,0.5,7,7,0".to_string()];
        rows.extend((0..6).map(|i| format!("{},{i},0.5,{},0.0,0", i + 1, 2 * i)));
        let rows: Vec<&str> = rows.iter().map(|s| s.as_str()).collect();
        let l = file(dir.path(), "h1_blue.csv", HEADER, &rows);
        let a = Annotations::read(&l, &r).unwrap();
        assert_eq!(a.unmatched, 1);
        assert_eq!(a.starts, vec![[0.0, 0.0]]);
        assert_eq!(a.steps.len(), 5);
        assert_eq!(a.steps[1].reference, [2.0, 0.1]);
        assert_eq!(a.steps[1].label, [4.0, 0.0]);
        assert_eq!(a.steps[1].previous, [2.0, 0.0]);
    }

    #[test]
    fn bad_files_give_errors_naming_file_row_and_column() {
        let dir = tempfile::tempdir().unwrap();
        let r = reference(dir.path());
        let good: Vec<String> = (0..6).map(|i| format!("{i},{i},0.5,0.1,0.2,0")).collect();

        // Missing column u1.
        let rows: Vec<String> = (0..6).map(|i| format!("{i},{i},0.5,0.1,0")).collect();
        let rows: Vec<&str> = rows.iter().map(|s| s.as_str()).collect();
        let l = file(dir.path(), "no_u1.csv", "t,s0,s1,u0,a0", &rows);
        let e = Annotations::read(&l, &r).unwrap_err();
        let text = e.to_string();
        assert!(
            matches!(e, Error::AnnotationColumn { ref column, .. } if column == "u1"),
            "{text}"
        );
        assert!(
            text.contains("no_u1.csv") && text.contains("`u1`"),
            "{text}"
        );

        // Missing a state column the reference has.
        let rows: Vec<String> = (0..6).map(|i| format!("{i},{i},0.1,0.2,0")).collect();
        let rows: Vec<&str> = rows.iter().map(|s| s.as_str()).collect();
        let l = file(dir.path(), "no_s1.csv", "t,s0,u0,u1,a0", &rows);
        let e = Annotations::read(&l, &r).unwrap_err();
        assert!(
            matches!(e, Error::AnnotationColumn { ref column, .. } if column == "s1"),
            "{e}"
        );

        // A NaN cell: the reader names row and column.
        let mut rows: Vec<&str> = good.iter().map(|s| s.as_str()).collect();
        rows[3] = "3,3,0.5,NaN,0.2,0";
        let l = file(dir.path(), "nan.csv", HEADER, &rows);
        let e = Annotations::read(&l, &r).unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("nan.csv") && text.contains("row 4") && text.contains("`u0`"),
            "{text}"
        );

        // Three inputs: not a label file.
        let rows: Vec<String> = (0..6)
            .map(|i| format!("{i},{i},0.5,0.1,0.2,0.3,0"))
            .collect();
        let rows: Vec<&str> = rows.iter().map(|s| s.as_str()).collect();
        let l = file(dir.path(), "wide.csv", "t,s0,s1,u0,u1,u2,a0", &rows);
        let e = Annotations::read(&l, &r).unwrap_err();
        assert!(
            matches!(e, Error::AnnotationColumn { ref column, .. } if column == "u2"),
            "{e}"
        );

        // One row.
        let l = file(dir.path(), "one.csv", HEADER, &[good[0].as_str()]);
        let e = Annotations::read(&l, &r).unwrap_err();
        let text = e.to_string();
        assert!(
            matches!(e, Error::TooFewSteps { got: 0, row: 1, .. }),
            "{text}"
        );
        assert!(text.contains("one.csv") && text.contains("row 1"), "{text}");

        // No such file.
        let e = Annotations::read(&dir.path().join("absent.csv"), &r).unwrap_err();
        assert!(e.to_string().contains("absent.csv"), "{e}");
    }
}
