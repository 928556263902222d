//! [`TransitionsBuilder`]: a table assembled row by row, every row checked.

use super::table::{Dims, Transitions, check_row};
use crate::error::Result;

/// Builds a [`Transitions`] table row by row, checking every row.
#[derive(Debug, Clone)]
pub struct TransitionsBuilder {
    table: Transitions,
}

impl TransitionsBuilder {
    /// A builder for a table with these id columns and widths.
    pub fn new(
        id_columns: &[&str],
        state_dim: usize,
        input_dim: usize,
        action_dim: usize,
        next_state_dim: usize,
    ) -> Self {
        Self {
            table: Transitions::empty(
                id_columns.iter().map(|s| s.to_string()).collect(),
                Dims {
                    state: state_dim,
                    input: input_dim,
                    action: action_dim,
                    next_state: next_state_dim,
                },
            ),
        }
    }

    /// Appends one row; every slice must have its declared width and every
    /// value must be finite.
    pub fn push(
        &mut self,
        ids: &[&str],
        t: u64,
        state: &[f64],
        input: &[f64],
        action: &[f64],
        next_state: &[f64],
    ) -> Result<()> {
        let row = self.table.len();
        check_row(
            row,
            self.table.id_columns.len(),
            self.table.dims,
            ids.len(),
            [state, input, action, next_state],
        )?;
        self.table
            .push_unchecked(ids, t, state, input, action, next_state);
        Ok(())
    }

    /// Makes room for `rows` more rows (a reader that knows how many saves
    /// the reallocations).
    pub fn reserve(&mut self, rows: usize) {
        self.table.reserve(rows);
    }

    /// Number of rows pushed so far.
    pub fn len(&self) -> usize {
        self.table.len()
    }

    /// Whether no row has been pushed.
    pub fn is_empty(&self) -> bool {
        self.table.is_empty()
    }

    /// The finished table.
    pub fn build(self) -> Transitions {
        self.table
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Error;

    #[test]
    fn builder_rejects_bad_rows() {
        let mut b = TransitionsBuilder::new(&["traj"], 2, 1, 1, 0);
        assert!(matches!(
            b.push(&["0"], 0, &[1.0], &[1.0], &[1.0], &[]),
            Err(Error::DimensionMismatch { what: "state", .. })
        ));
        assert!(matches!(
            b.push(&["0"], 0, &[1.0, f64::NAN], &[1.0], &[1.0], &[]),
            Err(Error::NonFinite { index: 1, .. })
        ));
        assert!(b.is_empty());
    }
}
