//! The transitions table: one row per control step.
//!
//! One file per concept: `table` (the [`Transitions`] type, its [`Dims`] and accessors, and
//! the check every row passes), `read` (parsing and checking a CSV), `write` (writing one,
//! row by row with [`TransitionsWriter`], atomically via [`write_atomic`]) and `builder`
//! ([`TransitionsBuilder`]). The reader, writer and builder each depend on the table only.

mod builder;
mod read;
mod table;
mod write;

pub use builder::TransitionsBuilder;
pub use table::{Dims, ID_COLUMNS, Transitions};
pub use write::{TransitionsWriter, write_atomic};

/// Test fixtures shared by the files of this module.
#[cfg(test)]
mod fixtures {
    use super::Transitions;
    use crate::error::Result;

    pub(super) const GRID: &str = "episode,traj,t,s0,s1,u0,a0,a1\n\
        1,12,0,0.0,12.0,1.0,1.0,0.0\n\
        1,12,1,1.0,12.0,1.0,1.0,0.0\n\
        1,13,0,0.0,12.0,1.0,0.0,1.0\n";

    pub(super) fn read(text: &str) -> Result<Transitions> {
        Transitions::from_reader("mem.csv", text.as_bytes())
    }
}
