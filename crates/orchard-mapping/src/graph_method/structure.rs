//! The block-structure prior of the graph method (module docs of [`super`], "Block structure
//! prior"): straight rows through their end posts and trunks, the row ends of each side on one
//! line with the ragged ones left out, bowed rows left free, and corner landmarks square to
//! their rows.

use super::*;

/// The block structure of the optimised graph `out` as line priors: the structure of its posts
/// ([`crate::landmark_map::structure`], `corners` as for the map) pairs them into rows; each
/// row's line holds its two end posts and every trunk landmark within [`ROW_LINE_GATE_M`] of
/// the segment between them (extended by [`ROW_LINE_END_MARGIN_M`]) with
/// [`ROW_LINE_SIGMA_M`], and each side's row-end posts (not the corner posts) lie on one line
/// with [`HEADLAND_LINE_SIGMA_M`] when there are at least three of them, the ragged ends
/// ([`on_one_line`]) left out, and, with `judge_bows`, rows that bow ([`row_bow`]) not held
/// straight. With `corners`, each corner landmark's segment to the nearest row-end post stands
/// square to that post's row ([`CORNER_RIGHT_ANGLE_SIGMA_RAD`]), as the paper sets them out.
pub(super) fn structure_lines(out: &SlamOutput, corners: bool, judge_bows: bool) -> StructureLines {
    let posts: Vec<&graph_slam::Landmark> = out
        .landmarks
        .iter()
        .filter(|l| l.label.is_some_and(|lab| lab < TRUNK_LABEL_BASE))
        .collect();
    let points: Vec<Vec2> = posts
        .iter()
        .map(|l| Vec2::new(l.position.x, l.position.y))
        .collect();
    let Some(st) = crate::landmark_map::structure(&points, Vec2::zeros(), corners) else {
        return StructureLines::default();
    };
    let trunks: Vec<(u64, Vec2)> = out
        .landmarks
        .iter()
        .filter_map(|l| {
            l.label
                .filter(|&lab| lab >= TRUNK_LABEL_BASE)
                .map(|lab| (lab, Vec2::new(l.position.x, l.position.y)))
        })
        .collect();
    let bow_members = if judge_bows {
        let positions: Vec<Vec2> = trunks.iter().map(|t| t.1).collect();
        members_by_row(&points, &st.rows, &positions)
    } else {
        Vec::new()
    };
    // The bow of every row seen in its middle; `None` for the others (and on sloped drives).
    let bows: Vec<Option<f64>> = st
        .rows
        .iter()
        .enumerate()
        .map(|(r, &(a, b))| {
            bow_members
                .get(r)
                .and_then(|m| row_bow(points[a], points[b], m))
        })
        .collect();
    // Planted rows bow alike: once one row bows past the gate, the rows not seen in their
    // middle are not held straight either, nor is a seen row whose bow the drift along its
    // lane has shrunk under the gate (crate::graph_method, "Block structure prior").
    let curved_block = is_curved_block(bows.iter().flatten().copied());
    let mut curved_rows = Vec::new();
    // Each row's line (rows with a zero length, an unlabelled end post or a bow have none),
    // and the index it gets among the priors.
    let mut row_prior = |r: usize, &(a, b): &(usize, usize)| -> Option<graph_slam::LinePrior> {
        let (pa, pb) = (points[a], points[b]);
        let len = (pb - pa).norm();
        if len < 1e-6 {
            return None;
        }
        if curved_block {
            if let Some(bow) = bows[r] {
                curved_rows.push(bow);
            }
            return None;
        }
        let u = (pb - pa) / len;
        let mut labels = vec![posts[a].label?, posts[b].label?];
        for (lab, p) in &trunks {
            let d = p - pa;
            let s = u.dot(&d);
            if (u.x * d.y - u.y * d.x).abs() <= ROW_LINE_GATE_M
                && s >= -ROW_LINE_END_MARGIN_M
                && s <= len + ROW_LINE_END_MARGIN_M
            {
                labels.push(*lab);
            }
        }
        Some(graph_slam::LinePrior {
            labels,
            sigma_m: ROW_LINE_SIGMA_M,
        })
    };
    let mut lines: Vec<graph_slam::LinePrior> = Vec::new();
    let row_line: Vec<Option<usize>> = st
        .rows
        .iter()
        .enumerate()
        .map(|(i, r)| {
            row_prior(i, r).map(|l| {
                lines.push(l);
                lines.len() - 1
            })
        })
        .collect();
    let mut ragged = Vec::new();
    for side in [|r: &(usize, usize)| r.0, |r: &(usize, usize)| r.1] {
        let ends: Vec<usize> = st
            .rows
            .iter()
            .map(side)
            .filter(|&i| posts[i].label.is_some())
            .collect();
        let side_points: Vec<Vec2> = ends.iter().map(|&i| points[i]).collect();
        let (kept, off) = on_one_line(&side_points, HEADLAND_LINE_GATE_M);
        ragged.extend(off.iter().map(|&(_, d)| d));
        let labels: Vec<u64> = kept.iter().filter_map(|&k| posts[ends[k]].label).collect();
        if labels.len() >= 3 {
            lines.push(graph_slam::LinePrior {
                labels,
                sigma_m: HEADLAND_LINE_SIGMA_M,
            });
        }
    }
    let right_angles = st
        .corners
        .iter()
        .filter_map(|&c| {
            let (row, end) = st
                .rows
                .iter()
                .enumerate()
                .flat_map(|(r, &(a, b))| [(r, a), (r, b)])
                .min_by(|x, y| {
                    (points[x.1] - points[c])
                        .norm()
                        .total_cmp(&(points[y.1] - points[c]).norm())
                })?;
            Some(graph_slam::RightAnglePrior {
                line: row_line[row]?,
                from: posts[end].label?,
                to: posts[c].label?,
                sigma_rad: CORNER_RIGHT_ANGLE_SIGMA_RAD,
            })
        })
        .collect();
    StructureLines {
        lines,
        right_angles,
        ragged_row_ends: ragged,
        curved_rows,
    }
}

/// Each row's end posts and the trunks nearest its chord (within [`ROW_BOW_MEMBER_GATE_M`],
/// and no further than [`ROW_LINE_END_MARGIN_M`] beyond its ends), for [`row_bow`]; `rows` as
/// pairs of indices into `points`.
pub(crate) fn members_by_row(
    points: &[Vec2],
    rows: &[(usize, usize)],
    trunks: &[Vec2],
) -> Vec<Vec<Vec2>> {
    let chord_distance = |(a, b): (usize, usize), p: Vec2| -> Option<f64> {
        let (pa, pb) = (points[a], points[b]);
        let len = (pb - pa).norm();
        let u = (pb - pa).try_normalize(1e-9)?;
        let d = p - pa;
        let s = u.dot(&d);
        (s >= -ROW_LINE_END_MARGIN_M && s <= len + ROW_LINE_END_MARGIN_M)
            .then(|| (u.x * d.y - u.y * d.x).abs())
    };
    let mut members: Vec<Vec<Vec2>> = rows
        .iter()
        .map(|&(a, b)| vec![points[a], points[b]])
        .collect();
    for p in trunks {
        let nearest = rows
            .iter()
            .enumerate()
            .filter_map(|(r, &row)| chord_distance(row, *p).map(|d| (r, d)))
            .min_by(|x, y| x.1.total_cmp(&y.1));
        if let Some((r, _)) = nearest.filter(|&(_, d)| d <= ROW_BOW_MEMBER_GATE_M) {
            members[r].push(*p);
        }
    }
    members
}

/// The block-structure priors of [`structure_lines`] and what was left out of them.
#[derive(Debug, Default)]
pub(super) struct StructureLines {
    pub(super) lines: Vec<graph_slam::LinePrior>,
    pub(super) right_angles: Vec<graph_slam::RightAnglePrior>,
    /// Distances of the ragged row ends from their side's line (m).
    pub(super) ragged_row_ends: Vec<f64>,
    /// Bows of the rows seen in their middle when the block is curved (m); empty otherwise.
    pub(super) curved_rows: Vec<f64>,
}

/// Whether a block whose rows seen in their middle bow by `bows` (m) is curved: one of them
/// past [`ROW_BOW_GATE_M`] either way. Then no row is held straight, and each keeps its bow.
pub fn is_curved_block(bows: impl IntoIterator<Item = f64>) -> bool {
    bows.into_iter().any(|b| b.abs() > ROW_BOW_GATE_M)
}

/// How far the row from `pa` to `pb` bows across at its middle (m, positive to the left of
/// `pa` → `pb`), from its `members` (its end posts and trunks): least squares of their
/// distance from the chord on 1, t and 1 − t² (t from −1 at `pa` to 1 at `pb`), the members
/// further than three [`ROW_LINE_SIGMA_M`] from the fit left out and the fit made again, twice
/// (ground clutter taken for a trunk). `None` unless at least [`ROW_BOW_MIN_MIDDLE`] members
/// are kept in the middle half of the row (|t| ≤ 0.5): a row seen only near its ends, as the
/// inner rows are from the headlands, does not show its bow.
pub fn row_bow(pa: Vec2, pb: Vec2, members: &[Vec2]) -> Option<f64> {
    let len = (pb - pa).norm();
    let u = (pb - pa).try_normalize(1e-9)?;
    let samples: Vec<(f64, f64)> = members
        .iter()
        .map(|p| {
            let d = p - pa;
            (2.0 * u.dot(&d) / len - 1.0, u.x * d.y - u.y * d.x)
        })
        .collect();
    let mut kept: Vec<bool> = vec![true; samples.len()];
    let mut coef = nalgebra::Vector3::zeros();
    for _ in 0..3 {
        let mut ata = nalgebra::Matrix3::zeros();
        let mut atb = nalgebra::Vector3::zeros();
        let mut n = 0;
        for (&(t, y), _) in samples.iter().zip(&kept).filter(|(_, k)| **k) {
            let a = nalgebra::Vector3::new(1.0, t, 1.0 - t * t);
            ata += a * a.transpose();
            atb += a * y;
            n += 1;
        }
        if n < 5 {
            return None;
        }
        coef = ata.try_inverse()? * atb;
        for (k, &(t, y)) in kept.iter_mut().zip(&samples) {
            let fit = coef[0] + coef[1] * t + coef[2] * (1.0 - t * t);
            *k = (y - fit).abs() <= 3.0 * ROW_LINE_SIGMA_M;
        }
    }
    let middle = samples
        .iter()
        .zip(&kept)
        .filter(|(&(t, _), &k)| k && t.abs() <= 0.5)
        .count();
    (middle >= ROW_BOW_MIN_MIDDLE).then_some(coef[2])
}

/// Which of `points` lie on one straight line within `gate` (m): the total-least-squares line
/// is fitted to all of them, the point furthest from it is left out while it is further than
/// `gate`, and the line refitted, down to two points. Returns the indices kept and, for each
/// left out, its index and distance from the final line.
pub fn on_one_line(points: &[Vec2], gate: f64) -> (Vec<usize>, Vec<(usize, f64)>) {
    let mut kept: Vec<usize> = (0..points.len()).collect();
    let mut left_out = Vec::new();
    let line = |kept: &[usize]| {
        let (c, normal) = fit_line(kept.iter().map(|&i| points[i]));
        move |p: Vec2| normal.dot(&(p - c)).abs()
    };
    while kept.len() > 2 {
        let dist = line(&kept);
        let (worst, d) = kept
            .iter()
            .enumerate()
            .map(|(k, &i)| (k, dist(points[i])))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .expect("more than two points kept");
        if d <= gate {
            break;
        }
        left_out.push(kept.remove(worst));
    }
    let dist = line(&kept);
    let left_out = left_out.into_iter().map(|i| (i, dist(points[i]))).collect();
    (kept, left_out)
}

/// The total-least-squares line through `points`: a point on it (their mean) and its unit
/// normal (NaN for no points).
pub fn fit_line(points: impl Iterator<Item = Vec2> + Clone) -> (Vec2, Vec2) {
    let (sum, n) = points
        .clone()
        .fold((Vec2::zeros(), 0usize), |(s, n), p| (s + p, n + 1));
    let c = sum / n as f64;
    let mut m = nalgebra::Matrix2::zeros();
    for p in points {
        m += (p - c) * (p - c).transpose();
    }
    let eig = m.symmetric_eigen();
    let k = usize::from(eig.eigenvalues[1] < eig.eigenvalues[0]);
    (c, eig.eigenvectors.column(k).into())
}
