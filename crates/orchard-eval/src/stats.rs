//! Summary statistics of an error array, computed as numpy does in evo 1.38.1's
//! `PE.get_statistic`.
//!
//! `rmse = sqrt(mean(e²))`, `sse = Σ e²`, `std` is the population standard deviation (ddof 0),
//! `median` averages the two middle values for an even count. Sums use numpy's pairwise
//! summation (blocks of 128, eight accumulators) so results agree to the last few bits.

use serde::Serialize;

/// The statistics evo reports, plus the number of values they summarise.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Stats {
    /// Largest error.
    pub max: f64,
    /// Arithmetic mean.
    pub mean: f64,
    /// Median.
    pub median: f64,
    /// Smallest error.
    pub min: f64,
    /// Root mean square.
    pub rmse: f64,
    /// Sum of squares.
    pub sse: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Number of values (poses for APE, pairs for RPE).
    pub pairs: usize,
}

const BLOCK: usize = 128;

/// numpy's pairwise summation of a contiguous float64 array.
pub fn pairwise_sum(a: &[f64]) -> f64 {
    let n = a.len();
    if n < 8 {
        let mut res = 0.0;
        for &v in a {
            res += v;
        }
        res
    } else if n <= BLOCK {
        let mut r = [0.0; 8];
        r.copy_from_slice(&a[..8]);
        let mut i = 8;
        while i < n - (n % 8) {
            for j in 0..8 {
                r[j] += a[i + j];
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        while i < n {
            res += a[i];
            i += 1;
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        pairwise_sum(&a[..n2]) + pairwise_sum(&a[n2..])
    }
}

/// `np.sum` (the reduction starts from the identity 0).
fn np_sum(a: &[f64]) -> f64 {
    0.0 + pairwise_sum(a)
}

/// The `q` quantile (0-1) of ascending `sorted` by nearest rank: the value at index
/// round(q·(n − 1)); 0 for an empty slice.
pub fn nearest_rank(sorted: &[f64], q: f64) -> f64 {
    match sorted.len() {
        0 => 0.0,
        n => sorted[((q * (n - 1) as f64).round() as usize).min(n - 1)],
    }
}

/// Computes the statistics of `e`; `None` for an empty array (evo cannot either).
pub fn compute(e: &[f64]) -> Option<Stats> {
    if e.is_empty() {
        return None;
    }
    let n = e.len() as f64;
    let sq: Vec<f64> = e.iter().map(|v| v * v).collect();
    let sse = np_sum(&sq);
    let rmse = (sse / n).sqrt();
    let mean = np_sum(e) / n;
    let dev: Vec<f64> = e.iter().map(|v| (v - mean) * (v - mean)).collect();
    let std = (np_sum(&dev) / n).sqrt();
    let has_nan = e.iter().any(|v| v.is_nan());
    let (min, max, median) = if has_nan {
        (f64::NAN, f64::NAN, f64::NAN)
    } else {
        let min = e.iter().copied().fold(f64::INFINITY, f64::min);
        let max = e.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let mut s = e.to_vec();
        let m = s.len() / 2;
        let (lower, mid, _) = s.select_nth_unstable_by(m, |a, b| a.total_cmp(b));
        let mid = *mid;
        let med = if e.len() % 2 == 1 {
            mid
        } else {
            let below = lower.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            (0.0 + below + mid) / 2.0
        };
        (min, max, med)
    };
    Some(Stats {
        max,
        mean,
        median,
        min,
        rmse,
        sse,
        std,
        pairs: e.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_picks_the_rounded_index() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(nearest_rank(&v, 0.5), 3.0);
        assert_eq!(nearest_rank(&v, 0.99), 5.0);
        assert_eq!(nearest_rank(&v, 0.1), 1.0);
        assert_eq!(nearest_rank(&[], 0.5), 0.0);
    }

    #[test]
    fn small_example() {
        let s = compute(&[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert_eq!(s.mean, 2.5);
        assert_eq!(s.median, 2.5);
        assert_eq!(s.sse, 30.0);
        assert_eq!(s.rmse, 7.5f64.sqrt());
        assert_eq!(s.std, 1.25f64.sqrt());
        assert_eq!((s.min, s.max, s.pairs), (1.0, 4.0, 4));
        assert!(compute(&[]).is_none());
    }

    #[test]
    fn json_keys_in_order() {
        let s = compute(&[1.0, 3.0]).unwrap();
        let json = serde_json::to_string(&s).unwrap();
        assert_eq!(
            json,
            r#"{"max":3.0,"mean":2.0,"median":2.0,"min":1.0,"rmse":2.23606797749979,"sse":10.0,"std":1.0,"pairs":2}"#
        );
    }

    #[test]
    fn pairwise_matches_plain_sum_on_integers() {
        let v: Vec<f64> = (0..1000).map(|i| i as f64).collect();
        assert_eq!(pairwise_sum(&v), 499500.0);
        assert_eq!(pairwise_sum(&v[..9]), 36.0);
    }
}
