//! Descriptor matching with Lowe's ratio test, the second paper's Equation (1): a match is
//! kept when the nearest neighbour's Hamming distance d₁ is below a ratio τ of the second
//! nearest's d₂ (the paper uses τ between 0.7 and 0.8) and below an absolute bound.

use crate::orb::{hamming, Descriptor};

/// The nearest and second-nearest candidates of a query.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Nearest {
    /// Index of the nearest candidate.
    pub index: usize,
    /// Its Hamming distance d₁.
    pub best: u32,
    /// The second-nearest distance d₂ (`u32::MAX` when there is one candidate).
    pub second: u32,
}

/// Nearest and second-nearest of `query` among `candidates` (index, descriptor).
pub fn nearest_two<'a>(
    query: &Descriptor,
    candidates: impl IntoIterator<Item = (usize, &'a Descriptor)>,
) -> Option<Nearest> {
    let mut out: Option<Nearest> = None;
    for (i, d) in candidates {
        out = Some(Nearest::offer(out, i, hamming(query, d)));
    }
    out
}

impl Nearest {
    /// `so_far` updated with candidate `index` at Hamming distance `distance`.
    pub fn offer(so_far: Option<Nearest>, index: usize, distance: u32) -> Nearest {
        match so_far {
            None => Nearest {
                index,
                best: distance,
                second: u32::MAX,
            },
            Some(n) if distance < n.best => Nearest {
                index,
                best: distance,
                second: n.best,
            },
            Some(n) if distance < n.second => Nearest {
                second: distance,
                ..n
            },
            Some(n) => n,
        }
    }
}

/// Equation (1): d₁ < τ·d₂, and d₁ ≤ `max_distance`.
pub fn passes_ratio_test(n: &Nearest, ratio: f64, max_distance: u32) -> bool {
    n.best <= max_distance && (n.second == u32::MAX || (n.best as f64) < ratio * n.second as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ratio_test_rejects_ambiguous_matches() {
        let q = [0u64; 4];
        let near = [0b111u64, 0, 0, 0]; // distance 3
        let far = [u64::MAX >> 44, 0, 0, 0]; // distance 20
        let twin = [0b1011u64, 0, 0, 0]; // distance 3
        let n = nearest_two(&q, [(0, &far), (1, &near)]).unwrap();
        assert_eq!((n.index, n.best, n.second), (1, 3, 20));
        assert!(passes_ratio_test(&n, 0.8, 50));
        let amb = nearest_two(&q, [(0, &near), (1, &twin)]).unwrap();
        assert!(!passes_ratio_test(&amb, 0.8, 50));
        assert!(!passes_ratio_test(&n, 0.8, 2));
        let single = nearest_two(&q, [(4, &near)]).unwrap();
        assert!(passes_ratio_test(&single, 0.8, 50));
    }
}
