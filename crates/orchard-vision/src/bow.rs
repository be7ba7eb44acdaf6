//! Appearance-based loop-closure detection as RTAB-Map does it (Labbé & Michaud 2013), the
//! second paper's Equations (4) and (5):
//!
//! - an incremental visual vocabulary: each keyframe's ORB descriptors are quantised to their
//!   nearest word, and a descriptor farther than [`BowParams::new_word_distance`] from every
//!   word becomes a new word (RTAB-Map's incremental dictionary, no training set);
//! - the similarity of Equation (4), s(L_t, L_c) = N_p / max(N_zt, N_zc), N_p the word pairs the
//!   two signatures share;
//! - the discrete Bayes filter of Equation (5) over "no loop" and every keyframe in working
//!   memory (the keyframes older than the short-term memory), with RTAB-Map's transition model
//!   (a loop stays near the same place; 0.9 to stay without a loop) and likelihood (a
//!   similarity counts when it stands out of the mean by more than a standard deviation).
//!
//! A hypothesis whose posterior passes [`BowParams::loop_threshold`] is a candidate, to be
//! checked geometrically before it is believed.

use std::collections::BTreeMap;

use crate::matching::{passes_ratio_test, Nearest};
use crate::orb::{hamming, Descriptor};

/// Approximate nearest-word search by locality-sensitive hashing, as RTAB-Map searches its
/// binary dictionary (FLANN's LSH): the 256 bits are cut into 16 chunks of 16, and the words
/// that share at least one chunk exactly with a query are its candidates. A word within about
/// 25 bits of the query is found almost surely (at 20 bits, 99 %), one at 40 bits two times in
/// three; random words collide once per 4 096 per table.
#[derive(Debug, Clone)]
struct WordIndex {
    tables: Vec<std::collections::HashMap<u16, Vec<u32>>>,
    seen: Vec<u32>,
    stamp: u32,
}

fn chunk(d: &Descriptor, t: usize) -> u16 {
    (d[t / 4] >> ((t % 4) * 16)) as u16
}

impl WordIndex {
    fn new() -> Self {
        WordIndex {
            tables: vec![std::collections::HashMap::new(); 16],
            seen: Vec::new(),
            stamp: 0,
        }
    }

    fn insert(&mut self, id: u32, d: &Descriptor) {
        for (t, table) in self.tables.iter_mut().enumerate() {
            table.entry(chunk(d, t)).or_default().push(id);
        }
        self.seen.push(0);
    }

    /// Nearest and second-nearest candidate words of `d`.
    fn nearest_two(&mut self, d: &Descriptor, words: &[Descriptor]) -> Option<Nearest> {
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.seen.iter_mut().for_each(|s| *s = 0);
            self.stamp = 1;
        }
        let mut out: Option<Nearest> = None;
        for (t, table) in self.tables.iter().enumerate() {
            let Some(ids) = table.get(&chunk(d, t)) else {
                continue;
            };
            for &id in ids {
                let i = id as usize;
                if self.seen[i] == self.stamp {
                    continue;
                }
                self.seen[i] = self.stamp;
                out = Some(Nearest::offer(out, i, hamming(d, &words[i])));
            }
        }
        out
    }
}

/// Settings (RTAB-Map's defaults where it has them).
#[derive(Debug, Clone, PartialEq)]
pub struct BowParams {
    /// A descriptor farther than this from every word starts a new word (bits).
    pub new_word_distance: u32,
    /// Nearest-to-second-nearest word distance ratio below which a descriptor joins its
    /// nearest word (RTAB-Map's `Kp/NndrRatio` 0.8).
    pub word_ratio: f64,
    /// Keyframes kept out of loop detection because they are recent (short-term memory).
    pub short_term_memory: usize,
    /// Posterior a loop hypothesis must reach (`Rtabmap/LoopThr` 0.11).
    pub loop_threshold: f64,
    /// Probability of staying in "no loop" (RTAB-Map: 0.9).
    pub no_loop_stay: f64,
    /// Half-width of the neighbourhood a loop hypothesis spreads to (keyframes).
    pub neighbourhood: usize,
}

impl Default for BowParams {
    fn default() -> Self {
        BowParams {
            new_word_distance: 48,
            word_ratio: 0.8,
            short_term_memory: 20,
            loop_threshold: 0.11,
            no_loop_stay: 0.9,
            neighbourhood: 4,
        }
    }
}

/// A keyframe's bag of words: word id → occurrences.
pub type Signature = BTreeMap<u32, u32>;

/// Equation (4): shared word pairs over the larger signature's word count.
pub fn similarity(a: &Signature, b: &Signature) -> f64 {
    let na: u32 = a.values().sum();
    let nb: u32 = b.values().sum();
    if na == 0 || nb == 0 {
        return 0.0;
    }
    let (small, large) = if a.len() < b.len() { (a, b) } else { (b, a) };
    let pairs: u32 = small
        .iter()
        .filter_map(|(w, &c)| large.get(w).map(|&d| c.min(d)))
        .sum();
    pairs as f64 / na.max(nb) as f64
}

/// The vocabulary, the keyframes' signatures and the loop filter's belief.
#[derive(Debug, Clone)]
pub struct LoopDetector {
    params: BowParams,
    words: Vec<Descriptor>,
    index: WordIndex,
    signatures: Vec<Signature>,
    /// Posterior over working-memory keyframes `0..belief.len()`; "no loop" separately.
    belief: Vec<f64>,
    no_loop: f64,
}

/// The detector's verdict on one keyframe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopCandidate {
    /// The earlier keyframe.
    pub keyframe: usize,
    /// Its posterior.
    pub probability: f64,
    /// Its similarity, Equation (4).
    pub similarity: f64,
}

impl LoopDetector {
    /// An empty detector.
    pub fn new(params: BowParams) -> Self {
        LoopDetector {
            params,
            words: Vec::new(),
            index: WordIndex::new(),
            signatures: Vec::new(),
            belief: Vec::new(),
            no_loop: 1.0,
        }
    }

    /// Words in the vocabulary.
    pub fn vocabulary_size(&self) -> usize {
        self.words.len()
    }

    /// Quantises `descriptors` into a signature, growing the vocabulary.
    fn quantise(&mut self, descriptors: &[Descriptor]) -> Signature {
        let mut sig = Signature::new();
        // Words made from this image are not candidates for its own descriptors.
        let mut fresh = Vec::new();
        for d in descriptors {
            let nearest = self.index.nearest_two(d, &self.words);
            // A descriptor joins its nearest word only when that word is near and clearly
            // nearer than the next (RTAB-Map's `Kp/NndrRatio`); an ambiguous one starts a word
            // of its own, so common-looking texture does not make every image alike.
            let word = match nearest {
                Some(n)
                    if passes_ratio_test(
                        &n,
                        self.params.word_ratio,
                        self.params.new_word_distance,
                    ) =>
                {
                    n.index
                }
                _ => {
                    self.words.push(*d);
                    fresh.push(self.words.len() - 1);
                    self.words.len() - 1
                }
            };
            *sig.entry(word as u32).or_insert(0) += 1;
        }
        for w in fresh {
            let d = self.words[w];
            self.index.insert(w as u32, &d);
        }
        sig
    }

    /// Adds keyframe `signatures.len()` with `descriptors`, updates the filter with it, and
    /// returns the most probable loop if it passes the threshold.
    pub fn add_keyframe(&mut self, descriptors: &[Descriptor]) -> Option<LoopCandidate> {
        let sig = self.quantise(descriptors);
        let current = self.signatures.len();
        self.signatures.push(sig);
        // Working memory: keyframes older than the short-term memory.
        let wm = current.saturating_sub(self.params.short_term_memory);
        if wm == 0 {
            return None;
        }
        // New working-memory nodes enter with no belief.
        self.belief.resize(wm, 0.0);
        let s: Vec<f64> = (0..wm)
            .map(|i| similarity(&self.signatures[current], &self.signatures[i]))
            .collect();
        // Prediction (Equation (5)'s transition term).
        let p = &self.params;
        let n = wm as f64;
        let mut prior = vec![(1.0 - p.no_loop_stay) * self.no_loop / n; wm];
        let mut prior_no_loop = p.no_loop_stay * self.no_loop;
        let spread: Vec<f64> = (0..=p.neighbourhood)
            .map(|k| {
                (-(k as f64).powi(2) / (2.0 * (p.neighbourhood as f64 / 2.0).max(0.5).powi(2)))
                    .exp()
            })
            .collect();
        for (j, &b) in self.belief.iter().enumerate() {
            if b <= 0.0 {
                continue;
            }
            prior_no_loop += (1.0 - p.no_loop_stay) * b;
            let lo = j.saturating_sub(p.neighbourhood);
            let hi = (j + p.neighbourhood).min(wm - 1);
            let total: f64 = (lo..=hi).map(|i| spread[i.abs_diff(j)]).sum();
            for (i, pr) in prior.iter_mut().enumerate().take(hi + 1).skip(lo) {
                *pr += p.no_loop_stay * b * spread[i.abs_diff(j)] / total;
            }
        }
        // Likelihood: a similarity counts when it stands out of the crowd.
        let mean = s.iter().sum::<f64>() / n;
        let sd = (s.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        let likelihood: Vec<f64> = s
            .iter()
            .map(|&v| {
                if sd > 0.0 && v >= mean + sd {
                    (v - sd) / mean.max(1e-9)
                } else {
                    1.0
                }
            })
            .collect();
        let like_no_loop = if sd > 0.0 { mean / sd + 1.0 } else { 1.0 };
        let mut post: Vec<f64> = prior.iter().zip(&likelihood).map(|(a, b)| a * b).collect();
        let mut post_no_loop = prior_no_loop * like_no_loop;
        let z: f64 = post.iter().sum::<f64>() + post_no_loop;
        if z > 0.0 {
            post.iter_mut().for_each(|v| *v /= z);
            post_no_loop /= z;
        }
        self.belief = post;
        self.no_loop = post_no_loop;
        let (best, &prob) = self
            .belief
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))?;
        (prob >= self.params.loop_threshold).then_some(LoopCandidate {
            keyframe: best,
            probability: prob,
            similarity: s[best],
        })
    }

    /// Forgets the belief in a loop (after a hypothesis failed its geometric check, or was
    /// accepted), so the next keyframe starts from "no loop".
    pub fn reset_belief(&mut self) {
        self.belief.iter_mut().for_each(|b| *b = 0.0);
        self.no_loop = 1.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64Mcg;

    fn random_desc(rng: &mut Pcg64Mcg) -> Descriptor {
        [rng.random(), rng.random(), rng.random(), rng.random()]
    }

    fn noisy(d: &Descriptor, bits: u32, rng: &mut Pcg64Mcg) -> Descriptor {
        let mut out = *d;
        for _ in 0..bits {
            let b = rng.random_range(0..256);
            out[b / 64] ^= 1 << (b % 64);
        }
        out
    }

    #[test]
    fn similarity_is_equation_4() {
        let a: Signature = [(1, 2), (2, 1), (3, 1)].into_iter().collect();
        let b: Signature = [(1, 1), (3, 1), (9, 4)].into_iter().collect();
        // Shared pairs: word 1 once, word 3 once; the larger signature has 6 words.
        assert!((similarity(&a, &b) - 2.0 / 6.0).abs() < 1e-12);
        assert_eq!(similarity(&a, &Signature::new()), 0.0);
        assert!((similarity(&a, &a) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_revisited_place_is_found_and_new_places_are_not() {
        let mut rng = Pcg64Mcg::seed_from_u64(11);
        // 40 distinct places, each with its own 300 descriptors; the route visits 0..40, then
        // comes back to places 5..15 with noisy views of them.
        let places: Vec<Vec<Descriptor>> = (0..40)
            .map(|_| (0..300).map(|_| random_desc(&mut rng)).collect())
            .collect();
        let mut det = LoopDetector::new(BowParams::default());
        for (k, place) in places.iter().enumerate() {
            let view: Vec<Descriptor> = place.iter().map(|d| noisy(d, 10, &mut rng)).collect();
            assert!(
                det.add_keyframe(&view).is_none(),
                "false loop at new place {k}"
            );
        }
        let mut found = Vec::new();
        for (k, place) in places.iter().enumerate().skip(5).take(10) {
            let view: Vec<Descriptor> = place.iter().map(|d| noisy(d, 12, &mut rng)).collect();
            if let Some(c) = det.add_keyframe(&view) {
                assert!(
                    c.keyframe.abs_diff(k) <= 1,
                    "loop to {} for place {k}",
                    c.keyframe
                );
                found.push(k);
            }
        }
        assert!(found.len() >= 8, "found {found:?}");
    }
}
