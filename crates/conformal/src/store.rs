//! A multiset of scores with O(log n) insertion, eviction and rank queries.

use std::collections::VecDeque;

use wabi_tree::OSBTreeSet;

use crate::error::{Error, Result};

/// Maps a finite `f64` to a `u64` whose unsigned order is the numeric order.
fn order_bits(x: f64) -> u64 {
    let b = x.to_bits();
    if b >> 63 == 1 { !b } else { b | (1 << 63) }
}

fn from_order_bits(k: u64) -> f64 {
    let b = if k >> 63 == 1 { k & !(1 << 63) } else { !k };
    f64::from_bits(b)
}

/// The scores seen so far, optionally only the last `w` of them.
///
/// Backed by an order-statistic B-tree (`wabi_tree`), so inserting a score,
/// evicting the oldest one and reading the k-th smallest all cost O(log n),
/// where the published code re-sorts every score at every step (O(n log n)).
/// Each score is keyed by `(value, arrival number)` so equal scores stay
/// distinct and the oldest can be removed exactly. Memory is O(n), or O(w)
/// with a window.
#[derive(Debug, Clone)]
pub struct ScoreStore {
    tree: OSBTreeSet<u128>,
    arrivals: VecDeque<u128>,
    window: Option<usize>,
    next: u64,
}

impl Default for ScoreStore {
    fn default() -> Self {
        Self::new()
    }
}

impl ScoreStore {
    /// An unbounded store: every score is kept.
    pub fn new() -> Self {
        Self {
            tree: OSBTreeSet::new(),
            arrivals: VecDeque::new(),
            window: None,
            next: 0,
        }
    }

    /// A store that keeps only the last `window` scores (`window >= 1`).
    pub fn with_window(window: usize) -> Result<Self> {
        if window == 0 {
            return Err(Error::InvalidWindow { value: window });
        }
        Ok(Self {
            window: Some(window),
            arrivals: VecDeque::with_capacity(window.min(1 << 20)),
            ..Self::new()
        })
    }

    /// A store of `window` scores, or unbounded with `None`.
    pub fn windowed(window: Option<usize>) -> Result<Self> {
        match window {
            Some(w) => Self::with_window(w),
            None => Ok(Self::new()),
        }
    }

    /// A store of `window` holding a saved calibrator's `scores` (oldest
    /// first), as it held them: a saved state with more scores than the window
    /// holds, or one that is not finite, is an [`Error::InvalidState`].
    pub(crate) fn restored(window: Option<usize>, scores: Vec<f64>) -> Result<Self> {
        let invalid = |reason| Error::InvalidState { reason };
        if window.is_some_and(|w| scores.len() > w) {
            return Err(invalid("more scores than the window holds"));
        }
        let mut store = Self::windowed(window)?;
        for s in scores {
            store
                .push(s)
                .map_err(|_| invalid("a stored score is not finite"))?;
        }
        Ok(store)
    }

    /// The window size, if any.
    pub fn window(&self) -> Option<usize> {
        self.window
    }

    /// Number of scores held.
    pub fn len(&self) -> usize {
        self.arrivals.len()
    }

    /// Whether no score is held.
    pub fn is_empty(&self) -> bool {
        self.arrivals.is_empty()
    }

    /// Adds a finite score; returns the evicted oldest score when the
    /// window is full.
    pub fn push(&mut self, score: f64) -> Result<Option<f64>> {
        if !score.is_finite() {
            return Err(Error::NonFinite {
                what: "score",
                index: 0,
                value: score,
            });
        }
        let mut evicted = None;
        if let Some(w) = self.window
            && self.arrivals.len() == w
            && let Some(old) = self.arrivals.pop_front()
        {
            self.tree.remove(&old);
            evicted = Some(from_order_bits((old >> 64) as u64));
        }
        let key = (u128::from(order_bits(score)) << 64) | u128::from(self.next);
        self.next += 1;
        self.tree.insert(key);
        self.arrivals.push_back(key);
        Ok(evicted)
    }

    /// The `k`-th smallest score, 1-based (`k = 1` is the minimum).
    pub fn kth_smallest(&self, k: usize) -> Option<f64> {
        let i = k.checked_sub(1)?;
        self.tree
            .get_by_rank(i)
            .map(|key| from_order_bits((key >> 64) as u64))
    }

    /// Scores in arrival order, oldest first.
    pub fn iter_arrival(&self) -> impl Iterator<Item = f64> + '_ {
        self.arrivals
            .iter()
            .map(|k| from_order_bits((k >> 64) as u64))
    }

    /// Removes every score.
    pub fn clear(&mut self) {
        self.tree.clear();
        self.arrivals.clear();
        self.next = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn order_bits_preserve_order_and_round_trip() {
        let xs = [-1e300, -2.5, -0.0, 0.0, 1e-310, 0.01, 3.0, f64::MAX];
        for w in xs.windows(2) {
            assert!(order_bits(w[0]) < order_bits(w[1]), "{w:?}");
        }
        for x in xs {
            assert_eq!(from_order_bits(order_bits(x)).to_bits(), x.to_bits());
        }
    }

    #[test]
    fn kth_smallest_matches_sort_on_random_data() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut store = ScoreStore::new();
        let mut reference = Vec::new();
        for step in 0..3000 {
            // Coarse values force many ties.
            let x = if step % 3 == 0 {
                f64::from(rng.random_range(0..20u32)) / 4.0
            } else {
                rng.random_range(-5.0..5.0)
            };
            store.push(x).unwrap();
            reference.push(x);
            if step % 97 == 0 {
                let mut sorted = reference.clone();
                sorted.sort_by(f64::total_cmp);
                for k in 1..=sorted.len() {
                    assert_eq!(store.kth_smallest(k), Some(sorted[k - 1]));
                }
            }
        }
        assert_eq!(store.kth_smallest(0), None);
        assert_eq!(store.kth_smallest(3001), None);
    }

    #[test]
    fn window_keeps_the_last_w_scores() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let w = 50;
        let mut store = ScoreStore::with_window(w).unwrap();
        let mut all = Vec::new();
        for step in 0..1000 {
            let x = f64::from(rng.random_range(0..30u32));
            let evicted = store.push(x).unwrap();
            all.push(x);
            if step >= w {
                assert_eq!(evicted, Some(all[step - w]));
            } else {
                assert_eq!(evicted, None);
            }
            let start = all.len().saturating_sub(w);
            let mut sorted = all[start..].to_vec();
            sorted.sort_by(f64::total_cmp);
            assert_eq!(store.len(), sorted.len());
            for (k, v) in sorted.iter().enumerate() {
                assert_eq!(store.kth_smallest(k + 1), Some(*v));
            }
        }
        assert!(
            store
                .iter_arrival()
                .eq(all[all.len() - w..].iter().copied())
        );
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(matches!(
            ScoreStore::with_window(0),
            Err(Error::InvalidWindow { value: 0 })
        ));
        let mut s = ScoreStore::new();
        assert!(matches!(s.push(f64::NAN), Err(Error::NonFinite { .. })));
        assert!(s.is_empty());
    }
}
