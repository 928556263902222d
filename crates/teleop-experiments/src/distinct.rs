//! Distinct values in the order they first appear: the rows and columns
//! of a table, in the order the runs produced them.

/// The values of `items`, each once, in order of first appearance.
pub(crate) fn first_appearance<T: PartialEq>(items: impl IntoIterator<Item = T>) -> Vec<T> {
    let mut out = Vec::new();
    for x in items {
        if !out.contains(&x) {
            out.push(x);
        }
    }
    out
}
