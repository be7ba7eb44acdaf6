//! From corrected sightings to the block map: merging repeated sightings of the same post,
//! consistency across laps, the block structure (two headland sides, rows between them, the
//! four extra corner landmarks) and the block frame (origin at the start-corner landmark, x
//! along the rows, as the paper's maps).
//!
//! - Passes are merged greedily in time order: a pass joins the nearest landmark within
//!   [`MERGE_GATE_M`] of its corrected mean, else founds a new one. The landmark position is the
//!   mean of all its sightings and its 1-sigma ellipse their spread (the paper gives no
//!   uncertainty; the spread of the merged sightings is the honest one it implies).
//! - A landmark seen in fewer than two separate visits of a drive of two or more laps is dropped
//!   as inconsistent (a person in a vest, a passing vehicle). Visits are counted from the
//!   distances driven at its passes ([`Merged::visits`]): passes more than
//!   [`VISIT_GAP_FRACTION`] of a lap apart are separate visits. Counting laps by fixed lap
//!   boundaries instead drops real posts: the start-corner post is seen just before and just
//!   after each return to the start corner, so both of its sightings can fall in the same lap.
//! - Structure: the rows are the long axis of the landmark cloud; the sides are split at the
//!   largest gap along it; the start side is the one with the landmark nearest the start pose;
//!   the start corner is the outermost regular post of that side nearer the start pose (a drive
//!   that starts beside the second row still numbers the rows from the block's edge); rows pair
//!   the posts of the two sides by the row direction most of them share, whatever their
//!   lengths ([`ROW_PAIR_TOLERANCE`]: ragged row ends).
//!   With corner landmarks, the corners are told from the row ends by that pairing too, one
//!   end of the block at a time ([`corner_landmarks`]): a corner post seen on one lap only and
//!   dropped leaves its side's last row end a row end, where taking the outermost landmark of
//!   each side for a corner paired every row with its neighbour's end and lost a row.
//!
//! Known failure cases: a block wider than its rows are long has its long axis across the rows
//! and gets sides and rows swapped (`landmark_map::tests::wide_blocks_swap_rows_and_sides`).

use orchard_core::Vec2;
use orchard_io::map::{LandmarkRole, Side};

use crate::paper::pass_distance;
use crate::registration::{Pass, Sighting};

/// Largest distance between a pass and a landmark for the pass to be merged into it (m): just
/// under half the ~4.5-5 m between neighbouring posts, so a pass joins the post it is nearest
/// to; the loop-closed residual drift of the paper's method reaches metres on a 110 m block.
pub const MERGE_GATE_M: f64 = 2.2;
/// Smallest gap along the rows between the two headland sides (m).
pub const MIN_SIDE_GAP_M: f64 = 10.0;
/// Smallest distance between two passes of a landmark, as a share of one lap's distance, for
/// them to count as separate visits: a post is passed once per lap, and passes of one visit (the
/// scan plane losing and finding the tape again while the vehicle turns) lie within a few tens
/// of metres of each other.
pub const VISIT_GAP_FRACTION: f64 = 0.5;
/// Variance floor added to each landmark covariance (m²): (2 cm)² for range noise and the
/// post-radius assumption, so a landmark seen once still has an ellipse.
pub const COVARIANCE_FLOOR_M2: f64 = 0.0004;

/// A merged landmark in the odometry frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Merged {
    /// Mean position (m).
    pub position: Vec2,
    /// Covariance `[xx, xy, yy]` (m²).
    pub covariance: [f64; 3],
    /// Number of sightings.
    pub sightings: usize,
    /// Distance driven at each merged pass (m), in merge order.
    pub pass_distances: Vec<f64>,
    /// Number of passes merged.
    pub passes: usize,
    /// Role, once the structure is known.
    pub role: LandmarkRole,
    /// Side, once known.
    pub side: Option<Side>,
    /// Row, once known.
    pub row: Option<usize>,
}

impl Merged {
    /// Number of separate visits: clusters of [`Merged::pass_distances`] separated by more than
    /// `min_gap` metres of driving.
    pub fn visits(&self, min_gap: f64) -> usize {
        let mut d = self.pass_distances.clone();
        d.sort_by(f64::total_cmp);
        if d.is_empty() {
            return 0;
        }
        1 + d.windows(2).filter(|w| w[1] - w[0] > min_gap).count()
    }
}

/// Merges passes whose sightings are placed by `place`.
pub fn merge(passes: &[Pass], place: impl Fn(&Sighting) -> Vec2) -> Vec<Merged> {
    let mut groups: Vec<(Vec2, Vec<Vec2>, Vec<f64>, usize)> = Vec::new();
    for p in passes {
        let pts: Vec<Vec2> = p.sightings.iter().map(&place).collect();
        let mean = pts.iter().fold(Vec2::zeros(), |a, q| a + q) / pts.len().max(1) as f64;
        let best = groups
            .iter()
            .enumerate()
            .map(|(i, g)| (i, (g.0 - mean).norm()))
            .filter(|(_, d)| *d <= MERGE_GATE_M)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        match best {
            Some((i, _)) => {
                let g = &mut groups[i];
                g.1.extend(pts);
                g.0 = g.1.iter().fold(Vec2::zeros(), |a, q| a + q) / g.1.len() as f64;
                g.2.push(pass_distance(p));
                g.3 += 1;
            }
            None => groups.push((mean, pts, vec![pass_distance(p)], 1)),
        }
    }
    groups
        .into_iter()
        .map(|(position, pts, pass_distances, passes)| {
            let n = pts.len() as f64;
            let mut c = [0.0; 3];
            for q in &pts {
                let d = q - position;
                c[0] += d.x * d.x / n;
                c[1] += d.x * d.y / n;
                c[2] += d.y * d.y / n;
            }
            c[0] += COVARIANCE_FLOOR_M2;
            c[2] += COVARIANCE_FLOOR_M2;
            Merged {
                position,
                covariance: c,
                sightings: pts.len(),
                pass_distances,
                passes,
                role: LandmarkRole::Unknown,
                side: None,
                row: None,
            }
        })
        .collect()
}

/// The block's structure over a landmark list.
#[derive(Debug, Clone, PartialEq)]
pub struct Structure {
    /// Indices of the start side, ordered away from the start corner.
    pub start: Vec<usize>,
    /// Indices of the end side, ordered the same way.
    pub end: Vec<usize>,
    /// Unit vector along the rows, start side to end side.
    pub along: Vec2,
    /// Rows: (start landmark, end landmark), index = row number.
    pub rows: Vec<(usize, usize)>,
    /// Index of the start-corner landmark.
    pub origin: usize,
    /// The extra corner landmarks found (with `corners`): at most one at each end of each
    /// side, none where a side lacks its own ([`corner_landmarks`]).
    pub corners: Vec<usize>,
}

/// Finds sides, rows and the start corner; `corners` says the block has the extra corner
/// landmarks beside its outermost row ends ([`corner_landmarks`] tells which they are). `None`
/// when the landmarks do not form two sides.
pub fn structure(points: &[Vec2], start_pose: Vec2, corners: bool) -> Option<Structure> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let c = points.iter().fold(Vec2::zeros(), |a, p| a + p) / n;
    let mut m = nalgebra::Matrix2::zeros();
    for p in points {
        let d = p - c;
        m += d * d.transpose();
    }
    let eig = m.symmetric_eigen();
    let k = if eig.eigenvalues[0] >= eig.eigenvalues[1] {
        0
    } else {
        1
    };
    let mut along: Vec2 = eig.eigenvectors.column(k).into();
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by(|&a, &b| along.dot(&points[a]).total_cmp(&along.dot(&points[b])));
    let (cut, gap) = order
        .windows(2)
        .enumerate()
        .map(|(i, w)| (i + 1, along.dot(&(points[w[1]] - points[w[0]]))))
        .max_by(|a, b| a.1.total_cmp(&b.1))?;
    if gap < MIN_SIDE_GAP_M {
        return None;
    }
    let (mut a, mut b) = (order[..cut].to_vec(), order[cut..].to_vec());
    let nearest = |ids: &[usize]| {
        ids.iter()
            .map(|&i| (points[i] - start_pose).norm())
            .fold(f64::INFINITY, f64::min)
    };
    if nearest(&b) < nearest(&a) {
        std::mem::swap(&mut a, &mut b);
        along = -along;
    }
    let across = Vec2::new(-along.y, along.x);
    for side in [&mut a, &mut b] {
        side.sort_by(|&p, &q| across.dot(&points[p]).total_cmp(&across.dot(&points[q])));
    }
    let corner_ids = if corners {
        corner_landmarks(points, &a, &b, across)
    } else {
        Vec::new()
    };
    let is_regular = |_: &[usize], i: usize| !corner_ids.contains(&i);
    // The start corner: of the two outermost row-end posts of the start side, the one nearer
    // the start pose (the vehicle may start beside any row; the corner is the block's).
    let regular: Vec<usize> = a.iter().copied().filter(|&i| is_regular(&a, i)).collect();
    let (first, last) = (*regular.first()?, *regular.last()?);
    let origin = if (points[last] - start_pose).norm() < (points[first] - start_pose).norm() {
        last
    } else {
        first
    };
    // Order both sides away from the start corner.
    if origin != first {
        a.reverse();
        b.reverse();
    }
    let ra: Vec<usize> = a.iter().copied().filter(|&i| is_regular(&a, i)).collect();
    let rb: Vec<usize> = b.iter().copied().filter(|&i| is_regular(&b, i)).collect();
    let start_idx = ra.iter().position(|&i| i == origin)?;
    let rows = pair_rows(points, &ra[start_idx..], &rb, across, corners);
    Some(Structure {
        start: a,
        end: b,
        along,
        rows,
        origin,
        corners: corner_ids,
    })
}

/// The extra corner landmarks among the two sides `a` and `b` (each ordered along `across`).
/// The corner landmarks pair across the block like the row ends (the segment from each to its
/// row end is perpendicular to the rows), so both sides' landmarks are paired with one row
/// vector ([`pair_rows`]) and each end of the block is judged on its own: the two outermost
/// landmarks paired with each other are both corners; when one side's outermost landmark has
/// no partner and the other's is paired further in, only the unpaired one is a corner, and the
/// other side lacks its own there (a corner post seen on one lap only and dropped as
/// inconsistent: taking that side's last row end for its corner would pair every row with its
/// neighbour's end and turn the block frame by the post spacing over the row length). A side
/// of fewer than 4 landmarks has none.
pub fn corner_landmarks(points: &[Vec2], a: &[usize], b: &[usize], across: Vec2) -> Vec<usize> {
    if a.len() < 4 && b.len() < 4 {
        return Vec::new();
    }
    let pairs = pair_rows(points, a, b, across, true);
    let partner = |i: usize| {
        pairs
            .iter()
            .find(|&&(p, q)| p == i || q == i)
            .map(|&(p, q)| if p == i { q } else { p })
    };
    let mut out = Vec::new();
    for (ea, eb) in [(a.first(), b.first()), (a.last(), b.last())] {
        let (Some(&ea), Some(&eb)) = (ea, eb) else {
            continue;
        };
        let (pa, pb) = (partner(ea), partner(eb));
        let (ca, cb) = match (pa, pb) {
            (Some(q), _) if q == eb => (true, true),
            (None, Some(_)) => (true, false),
            (Some(_), None) => (false, true),
            _ => (true, true),
        };
        if ca && a.len() >= 4 {
            out.push(ea);
        }
        if cb && b.len() >= 4 {
            out.push(eb);
        }
    }
    out
}

/// Share of the post spacing within which a row's end post must lie from the line the row
/// direction draws through its start post.
pub const ROW_PAIR_TOLERANCE: f64 = 0.35;

/// Pairs start-side posts `ra` with end-side posts `rb` into rows. The rows of a block are
/// parallel, so the true pairs share one row direction (end minus start), though not one length:
/// a real block's row ends are ragged, a row a metre or two longer than its neighbours. Every
/// pair's direction is a candidate; the one that the most start posts agree with (an end post
/// within [`ROW_PAIR_TOLERANCE`] of the spacing of the line it draws through them, measured
/// across the rows) wins, ties to the smaller sum of residuals, and each start post takes the
/// end post nearest to the line of the mean agreeing direction. Missing posts on either side
/// cost only their own rows: pairing by order, or by the nearest post across the long axis of
/// the cloud (which tilts when one side misses posts) shifts every row after the gap.
///
/// With `perpendicular` (the corner-landmark blocks, whose rows the paper takes perpendicular
/// to the row-end lines) a tie in the count goes to the vector nearer perpendicular to the
/// sides (their chords) instead: with one post missing at an end, the true vector and the one shifted by a
/// post agree with the same number of posts.
fn pair_rows(
    points: &[Vec2],
    ra: &[usize],
    rb: &[usize],
    across: Vec2,
    perpendicular: bool,
) -> Vec<(usize, usize)> {
    let mut gaps: Vec<f64> = [ra, rb]
        .iter()
        .flat_map(|side| {
            side.windows(2)
                .map(|w| across.dot(&(points[w[1]] - points[w[0]])).abs())
        })
        .filter(|g| *g > 0.0)
        .collect();
    if gaps.is_empty() {
        // One post per side: a single row.
        return ra
            .first()
            .zip(rb.first())
            .map(|(&p, &q)| vec![(p, q)])
            .unwrap_or_default();
    }
    gaps.sort_by(f64::total_cmp);
    let tol = ROW_PAIR_TOLERANCE * gaps[gaps.len() / 2];
    // Start posts that the row direction of `d` pairs, with the end post and the residual of
    // each: the end post's distance from the line through the start post, ahead of it.
    let agreeing = |d: Vec2| -> Vec<(usize, usize, f64)> {
        let Some(u) = d.try_normalize(1e-9) else {
            return Vec::new();
        };
        ra.iter()
            .filter_map(|&p| {
                rb.iter()
                    .filter_map(|&q| {
                        let e = points[q] - points[p];
                        (u.dot(&e) > 0.0).then(|| (p, q, (u.x * e.y - u.y * e.x).abs()))
                    })
                    .filter(|m| m.2 < tol)
                    .min_by(|x, y| x.2.total_cmp(&y.2))
            })
            .collect()
    };
    // The row-end lines' direction: the two sides' chords (the cloud's own axis tilts when a
    // side misses a post).
    let chord = |side: &[usize]| match (side.first(), side.last()) {
        (Some(&f), Some(&l)) => (points[l] - points[f])
            .try_normalize(1e-9)
            .unwrap_or(across),
        _ => across,
    };
    let side_dir = (chord(ra) + chord(rb))
        .try_normalize(1e-9)
        .unwrap_or(across);
    let mut best: Option<(usize, f64, Vec2)> = None;
    for &p in ra {
        for &q in rb {
            let m = agreeing(points[q] - points[p]);
            let d = m
                .iter()
                .fold(Vec2::zeros(), |a, &(p, q, _)| a + (points[q] - points[p]))
                / m.len().max(1) as f64;
            let residual: f64 = if perpendicular {
                d.try_normalize(1e-12)
                    .map_or(1.0, |u| u.dot(&side_dir).abs())
            } else {
                m.iter().map(|x| x.2).sum()
            };
            if best.is_none_or(|(n, r, _)| m.len() > n || (m.len() == n && residual < r)) {
                best = Some((m.len(), residual, d));
            }
        }
    }
    let Some((_, _, d)) = best else {
        return Vec::new();
    };
    let mut used = std::collections::HashSet::new();
    agreeing(d)
        .into_iter()
        .filter(|&(_, q, _)| used.insert(q))
        .map(|(p, q, _)| (p, q))
        .collect()
}

/// Writes roles, sides and rows from `s` into `landmarks`.
pub fn label(landmarks: &mut [Merged], s: &Structure, corners: bool) {
    for (side_ids, side) in [(&s.start, Side::Start), (&s.end, Side::End)] {
        for &i in side_ids.iter() {
            let l = &mut landmarks[i];
            l.side = Some(side);
            l.role = if corners && s.corners.contains(&i) {
                LandmarkRole::Corner
            } else {
                LandmarkRole::RowEnd
            };
        }
    }
    for (r, &(p, q)) in s.rows.iter().enumerate() {
        landmarks[p].row = Some(r);
        landmarks[q].row = Some(r);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn block(rows: usize, len: f64, spacing: f64) -> Vec<Vec2> {
        let mut v = Vec::new();
        for r in 0..rows {
            v.push(Vec2::new(0.0, r as f64 * spacing));
            v.push(Vec2::new(len, r as f64 * spacing));
        }
        v
    }

    #[test]
    fn finds_sides_rows_and_start_corner() {
        let pts = block(8, 110.0, 5.0);
        let s = structure(&pts, Vec2::new(-4.0, 0.5), false).unwrap();
        assert_eq!(s.origin, 0);
        assert_eq!(s.rows.len(), 8);
        assert_eq!(s.rows[0], (0, 1));
        assert_eq!(s.rows[7], (14, 15));
        assert!((s.along - Vec2::new(1.0, 0.0)).norm() < 1e-9);
        // Start at the other end of the start side: rows are numbered from there.
        let s = structure(&pts, Vec2::new(-4.0, 35.0), false).unwrap();
        assert_eq!(s.origin, 14);
        assert_eq!(s.rows[0], (14, 15));
        // Starting beside the second row: the corner is still the outermost post, and no row
        // is lost before it.
        let s = structure(&pts, Vec2::new(-4.0, 6.5), false).unwrap();
        assert_eq!(s.origin, 0);
        assert_eq!(s.rows.len(), 8);
    }

    #[test]
    fn corner_landmarks_are_outermost_and_not_rows() {
        let mut pts = block(8, 100.0, 5.0);
        pts.extend([
            Vec2::new(0.0, -4.5),
            Vec2::new(100.0, -4.5),
            Vec2::new(0.0, 39.5),
            Vec2::new(100.0, 39.5),
        ]);
        let s = structure(&pts, Vec2::new(-4.0, 0.5), true).unwrap();
        assert_eq!(s.rows.len(), 8);
        assert_eq!(s.origin, 0);
        let mut merged: Vec<Merged> = pts
            .iter()
            .map(|&p| Merged {
                position: p,
                covariance: [0.0; 3],
                sightings: 1,
                pass_distances: vec![0.0],
                passes: 1,
                role: LandmarkRole::Unknown,
                side: None,
                row: None,
            })
            .collect();
        label(&mut merged, &s, true);
        assert_eq!(merged[16].role, LandmarkRole::Corner);
        assert_eq!(merged[0].role, LandmarkRole::RowEnd);
        assert_eq!(merged[0].row, Some(0));
    }

    #[test]
    fn a_side_missing_one_corner_landmark_keeps_its_last_row_end_and_every_row() {
        // The start side's far corner was dropped. Its last post is row 7's start, not a
        // corner: every row keeps its own end post, and the pairing is not shifted by a post.
        // The block is skewed by 0.5° (odometry), so the shifted pairing is not exactly as
        // perpendicular as the true one either way.
        let skew = 0.5f64.to_radians();
        let mut pts: Vec<Vec2> = block(8, 100.0, 5.0)
            .into_iter()
            .map(|p| Vec2::new(p.x + p.y * skew, p.y))
            .collect();
        pts.extend([
            Vec2::new(-4.5 * skew, -4.5),
            Vec2::new(100.0 - 4.5 * skew, -4.5),
            Vec2::new(100.0 + 39.5 * skew, 39.5),
        ]);
        let s = structure(&pts, Vec2::new(-4.0, 0.5), true).unwrap();
        assert_eq!(s.rows.len(), 8, "{:?}", s.rows);
        for (r, &(p, q)) in s.rows.iter().enumerate() {
            assert_eq!((p, q), (2 * r, 2 * r + 1), "row {r}");
        }
        let mut corners = s.corners.clone();
        corners.sort();
        assert_eq!(corners, vec![16, 17, 18]);
        assert_eq!(s.origin, 0);
    }

    #[test]
    fn visits_are_counted_from_driving_distance_not_lap_boundaries() {
        // The start-corner post seen at 297 m and 609 m of a 313 m lap: two visits, although a
        // lap boundary placed at the neighbouring post (297 m) puts both in the same lap.
        let m = Merged {
            position: Vec2::zeros(),
            covariance: [0.0; 3],
            sightings: 2,
            pass_distances: vec![608.8, 297.6, 299.0],
            passes: 3,
            role: LandmarkRole::Unknown,
            side: None,
            row: None,
        };
        assert_eq!(m.visits(0.5 * 313.0), 2);
        let once = Merged {
            pass_distances: vec![150.0, 171.0],
            ..m
        };
        assert_eq!(once.visits(0.5 * 313.0), 1);
    }

    #[test]
    fn missing_end_posts_cost_only_their_rows() {
        // Ten rows 3 m apart and 82 m long; the end side misses the posts of rows 7 and 8, which
        // tilts the cloud's long axis by 1.6° and shifts "nearest across" by 2.3 m at the far
        // side, almost a spacing.
        let pts: Vec<Vec2> = block(10, 82.0, 3.0)
            .into_iter()
            .enumerate()
            .filter(|(i, _)| *i != 15 && *i != 17)
            .map(|(_, p)| p)
            .collect();
        let s = structure(&pts, Vec2::new(-4.0, -0.5), false).unwrap();
        assert_eq!(s.rows.len(), 8);
        for &(p, q) in &s.rows {
            assert!(
                (pts[q].y - pts[p].y).abs() < 1e-9 && pts[q].x > pts[p].x,
                "row {:?} -> {:?}",
                pts[p],
                pts[q]
            );
        }
        // One spurious post on the end side between two rows changes nothing.
        let mut with_spurious = pts.clone();
        with_spurious.push(Vec2::new(82.0, 4.4));
        let s = structure(&with_spurious, Vec2::new(-4.0, -0.5), false).unwrap();
        assert_eq!(s.rows.len(), 8);
        assert!(s
            .rows
            .iter()
            .all(|&(p, q)| (with_spurious[q].y - with_spurious[p].y).abs() < 1e-9));
    }

    #[test]
    fn rows_of_different_lengths_are_paired_by_direction() {
        // Ragged ends: row 3 is 2.5 m longer at its far end, row 5 starts 1.8 m further out,
        // row 6 ends 1.9 m short; the rows are still parallel. A row vector shared by every row
        // (end minus start) leaves those three unpaired.
        let mut pts = block(8, 110.0, 5.0);
        pts[7].x += 2.5;
        pts[10].x -= 1.8;
        pts[13].x -= 1.9;
        let s = structure(&pts, Vec2::new(-4.0, 0.5), false).unwrap();
        assert_eq!(s.rows.len(), 8);
        for (r, &(p, q)) in s.rows.iter().enumerate() {
            assert_eq!((p, q), (2 * r, 2 * r + 1), "row {r}");
        }
        // Turned 20° and with the outer row's far end short as well: the same rows.
        pts[1].x -= 1.2;
        let turn = nalgebra::Rotation2::new(20f64.to_radians());
        let turned: Vec<Vec2> = pts.iter().map(|p| turn * p).collect();
        let s = structure(&turned, turn * Vec2::new(-4.0, 0.5), false).unwrap();
        assert_eq!(s.rows.len(), 8);
        for (r, &(p, q)) in s.rows.iter().enumerate() {
            assert_eq!((p, q), (2 * r, 2 * r + 1), "turned, row {r}");
        }
    }

    #[test]
    fn wide_blocks_swap_rows_and_sides() {
        // 20 rows 5 m apart (95 m wide) but only 30 m long: the long axis runs across the rows.
        let pts = block(20, 30.0, 5.0);
        assert!(structure(&pts, Vec2::new(-4.0, 0.5), false).is_none_or(|s| s.rows.len() != 20));
    }
}
