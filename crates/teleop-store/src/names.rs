//! What a name may be: a session's user, a label's person, group, trajectory and source.
//! A name is stored, exported to CSV and shown back to people, so it must print as itself
//! and nothing else: two names that look the same are the same name, and no name turns into
//! something else where it is shown (issue 27, item 11).
//!
//! Refused: control characters; invisible and bidirectional ones (Unicode's format
//! characters, such as U+200B ZERO WIDTH SPACE, U+202E RIGHT-TO-LEFT OVERRIDE and U+FEFF, the
//! line and paragraph separators, the fillers and joiners that print as nothing, private-use
//! and unassigned code points); spaces other than U+0020, and spaces at either end; and a
//! first character that a spreadsheet opening the CSV reads as the start of a formula
//! (`=`, `+`, `-`, `@`), unless the whole name is a plain number such as `-1`.

use unicode_properties::{GeneralCategory, UnicodeGeneralCategory};

/// Why a name was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum NameProblem {
    /// The name is empty.
    #[error("it is empty")]
    Empty,
    /// The name is longer than allowed.
    #[error("it is {got} bytes, more than {max}")]
    TooLong {
        /// Most bytes allowed.
        max: usize,
        /// Bytes given.
        got: usize,
    },
    /// The name begins or ends with a space.
    #[error("it begins or ends with a space")]
    Padded,
    /// The name holds a character that does not print as itself.
    #[error(
        "it holds U+{code:04X}, a control, invisible, bidirectional or non-ASCII space character"
    )]
    Unprintable {
        /// The character's code point.
        code: u32,
    },
    /// The name begins like a spreadsheet formula.
    #[error("it begins with {first:?}, which a spreadsheet reads as a formula")]
    Formula {
        /// The first character.
        first: char,
    },
}

/// Characters that print as nothing although Unicode files them as letters or marks (the
/// default-ignorable code points outside the format category).
fn invisible(c: char) -> bool {
    matches!(c,
        '\u{034F}' | '\u{115F}' | '\u{1160}' | '\u{17B4}' | '\u{17B5}' | '\u{180B}'..='\u{180F}'
        | '\u{3164}' | '\u{FE00}'..='\u{FE0F}' | '\u{FFA0}' | '\u{E0100}'..='\u{E01EF}')
}

fn prints_as_itself(c: char) -> bool {
    use GeneralCategory as G;
    match c.general_category() {
        G::Control
        | G::Format
        | G::LineSeparator
        | G::ParagraphSeparator
        | G::PrivateUse
        | G::Surrogate
        | G::Unassigned => false,
        G::SpaceSeparator => c == ' ',
        _ => !invisible(c),
    }
}

/// Checks `name`: 1 to `max` bytes that print as themselves (see the module docs).
pub fn check_name(name: &str, max: usize) -> Result<(), NameProblem> {
    if name.is_empty() {
        return Err(NameProblem::Empty);
    }
    if name.len() > max {
        return Err(NameProblem::TooLong {
            max,
            got: name.len(),
        });
    }
    if let Some(c) = name.chars().find(|&c| !prints_as_itself(c)) {
        return Err(NameProblem::Unprintable { code: u32::from(c) });
    }
    if name.trim_matches(' ') != name {
        return Err(NameProblem::Padded);
    }
    let first = name.chars().next().unwrap_or(' ');
    let number = name.parse::<f64>().is_ok_and(f64::is_finite);
    if matches!(first, '=' | '+' | '-' | '@') && !number {
        return Err(NameProblem::Formula { first });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_that_print_as_themselves_pass() {
        for ok in [
            "alice",
            "Zoë",
            "李雷",
            "ann-2",
            "H2 (left hand)",
            "-1",
            "+3.5",
            "a=b",
        ] {
            assert_eq!(check_name(ok, 64), Ok(()), "{ok:?}");
        }
    }

    #[test]
    fn invisible_bidirectional_and_formula_names_are_refused() {
        let unprintable = [
            "alice\u{200b}",
            "ali\u{202e}ce",
            "\u{feff}alice",
            "a\u{2028}b",
            "a\u{2029}b",
            "a\u{00a0}b",
            "a\u{3000}b",
            "a\u{3164}b",
            "a\u{fe0f}",
            "a\u{e000}",
            "a\u{7}b",
            "a\tb",
        ];
        for bad in unprintable {
            assert!(
                matches!(check_name(bad, 64), Err(NameProblem::Unprintable { .. })),
                "{bad:?}"
            );
        }
        for bad in ["=HYPERLINK(\"x\")", "+1+1", "-2+3", "@SUM(A1)", "-cmd"] {
            assert!(
                matches!(check_name(bad, 64), Err(NameProblem::Formula { .. })),
                "{bad:?}"
            );
        }
        assert_eq!(check_name("", 64), Err(NameProblem::Empty));
        assert_eq!(check_name(" a", 64), Err(NameProblem::Padded));
        assert_eq!(check_name("a ", 64), Err(NameProblem::Padded));
        assert_eq!(
            check_name("abc", 2),
            Err(NameProblem::TooLong { max: 2, got: 3 })
        );
    }
}
