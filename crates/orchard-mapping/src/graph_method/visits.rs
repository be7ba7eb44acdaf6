//! Association across visits for the graph method (module docs of [`super`], "Association"
//! and "Negative evidence"): each visit's posts are registered onto the landmarks so far by a
//! similarity checked against what the earlier viewpoints should have seen, its passes join
//! the landmarks within the gate, glimpses that agree on two laps found a landmark, and
//! landmarks the optimised graph puts on top of each other are merged.

use super::*;

/// A landmark during association.
pub(super) struct Candidate {
    pub(super) position: Vec2,
    pub(super) last_distance: f64,
}

/// A 2D similarity `p ↦ s·R(θ)·p + t` with s near 1: a visit's registration (rotation and
/// shift of the drift, and the few per cent by which wheel slip stretches one pass of a
/// headland against another).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Similarity {
    pub(super) theta: f64,
    pub(super) scale: f64,
    pub(super) t: Vec2,
}

impl Similarity {
    pub(super) fn rigid(theta: f64, t: Vec2) -> Self {
        Self {
            theta,
            scale: 1.0,
            t,
        }
    }
    pub(super) fn apply(&self, p: Vec2) -> Vec2 {
        let (s, c) = self.theta.sin_cos();
        self.scale * Vec2::new(c * p.x - s * p.y, s * p.x + c * p.y) + self.t
    }
}

/// Passes' mean positions placed with the latest estimate (raw odometry before the first).
pub(super) fn predicted_mean(p: &Pass, estimate: Option<&SlamOutput>) -> Vec2 {
    let poses: Vec<PlanarPose> = p.sightings.iter().map(|s| s.pose).collect();
    let corrected = estimate.map_or_else(|| poses.clone(), |e| e.corrected_track(&poses));
    let sum = p
        .sightings
        .iter()
        .zip(&corrected)
        .fold(Vec2::zeros(), |a, (s, q)| {
            a + Sighting { pose: *q, ..*s }.position(0.0, 0.0, 0.0)
        });
    sum / p.sightings.len().max(1) as f64
}

/// Inliers of `h`: the number of distinct targets that a visit point lands within
/// [`PASS_GATE_M`] of after the transform (two passes of one post count once), and their soft
/// count Σ exp(−d²/2σ²) over those targets (σ = [`REGISTRATION_SIGMA_M`], d the nearest
/// point's distance), with the matched (point, target) pairs.
pub(super) fn inliers(
    h: &Similarity,
    points: &[Vec2],
    targets: &[Vec2],
) -> (usize, f64, Vec<(usize, usize)>) {
    let mut best: Vec<Option<(usize, f64)>> = vec![None; targets.len()];
    for (i, p) in points.iter().enumerate() {
        let q = h.apply(*p);
        if let Some((j, d)) = targets
            .iter()
            .enumerate()
            .map(|(j, t)| (j, (t - q).norm()))
            .filter(|(_, d)| *d <= PASS_GATE_M)
            .min_by(|a, b| a.1.total_cmp(&b.1))
        {
            if best[j].is_none_or(|(_, e)| d < e) {
                best[j] = Some((i, d));
            }
        }
    }
    let pairs: Vec<(usize, usize)> = best
        .iter()
        .enumerate()
        .filter_map(|(j, b)| b.map(|(i, _)| (i, j)))
        .collect();
    let soft = best
        .iter()
        .flatten()
        .map(|(_, d)| (-0.5 * (d / REGISTRATION_SIGMA_M).powi(2)).exp())
        .sum();
    (pairs.len(), soft, pairs)
}

/// The similarity that best maps `points[i]` onto `targets[j]` over `pairs` in the least
/// squares sense (Umeyama 1991, in 2D), its scale limited to 1 ± [`MAX_VISIT_STRETCH`];
/// `None` for fewer than two pairs.
pub(super) fn refine(
    points: &[Vec2],
    targets: &[Vec2],
    pairs: &[(usize, usize)],
) -> Option<Similarity> {
    if pairs.len() < 2 {
        return None;
    }
    let n = pairs.len() as f64;
    let pc = pairs.iter().fold(Vec2::zeros(), |a, &(i, _)| a + points[i]) / n;
    let tc = pairs
        .iter()
        .fold(Vec2::zeros(), |a, &(_, j)| a + targets[j])
        / n;
    let (mut sxx, mut sxy, mut suu) = (0.0, 0.0, 0.0);
    for &(i, j) in pairs {
        let (u, v) = (points[i] - pc, targets[j] - tc);
        sxx += u.x * v.x + u.y * v.y;
        sxy += u.x * v.y - u.y * v.x;
        suu += u.norm_squared();
    }
    if suu <= 0.0 {
        return None;
    }
    let theta = sxy.atan2(sxx);
    let scale = ((sxx * sxx + sxy * sxy).sqrt() / suu)
        .clamp(1.0 - MAX_VISIT_STRETCH, 1.0 + MAX_VISIT_STRETCH);
    let r = Similarity {
        theta,
        scale,
        t: Vec2::zeros(),
    };
    Some(Similarity {
        theta,
        scale,
        t: tc - r.apply(pc),
    })
}

/// A vehicle pose from which posts were sighted, as the place it had in view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Viewpoint {
    pub(super) at: Vec2,
    pub(super) heading: f64,
}

/// The places in view during a registration: the earlier visits' (in the targets' frame) and
/// the registered visit's own (in its points' frame).
#[derive(Debug, Clone, Default, PartialEq)]
pub(super) struct Views {
    pub(super) earlier: Vec<Viewpoint>,
    pub(super) own: Vec<Viewpoint>,
}

impl Viewpoint {
    pub(super) fn sees(&self, p: Vec2) -> bool {
        let d = p - self.at;
        d.norm() <= VIEW_RANGE_M
            && orchard_core::wrap_angle(d.y.atan2(d.x) - self.heading).abs() <= VIEW_HALF_ANGLE_RAD
    }
}

/// The two kinds of negative evidence against `h`: visit points that `h` puts in a place an
/// earlier visit had in view (`views.earlier`) but farther than [`CONTRADICTION_RADIUS_M`] from
/// every target (posts the earlier visit would have seen), plus targets that `h` puts in view of
/// this visit's own vehicle poses (`views.own`, moved by `h`) but farther than
/// [`CONTRADICTION_RADIUS_M`] from every visit point (posts this visit would have seen).
pub(super) fn contradictions(
    h: &Similarity,
    points: &[Vec2],
    targets: &[Vec2],
    views: &Views,
) -> usize {
    let placed: Vec<Vec2> = points.iter().map(|p| h.apply(*p)).collect();
    let unseen_by_earlier = placed
        .iter()
        .filter(|q| {
            targets
                .iter()
                .all(|t| (t - *q).norm() > CONTRADICTION_RADIUS_M)
                && views.earlier.iter().any(|v| v.sees(**q))
        })
        .count();
    let own: Vec<Viewpoint> = views
        .own
        .iter()
        .map(|v| Viewpoint {
            at: h.apply(v.at),
            heading: v.heading + h.theta,
        })
        .collect();
    let unseen_by_this = targets
        .iter()
        .filter(|t| {
            placed
                .iter()
                .all(|q| (*t - q).norm() > CONTRADICTION_RADIUS_M)
                && own.iter().any(|v| v.sees(**t))
        })
        .count();
    unseen_by_earlier + unseen_by_this
}

/// Mean displacement of the visit points under `h` (m).
pub(super) fn displacement(h: &Similarity, points: &[Vec2]) -> f64 {
    points.iter().map(|p| (h.apply(*p) - p).norm()).sum::<f64>() / points.len().max(1) as f64
}

/// Registers a visit's points to the revisitable landmarks: every pair of visit points and
/// every pair of targets of about the same length define a rigid hypothesis (two-point
/// RANSAC, exhaustive at these sizes); the one with the highest score — the soft count of
/// distinct targets matched ([`inliers`]) less the [`contradictions`] with the earlier visits'
/// `views` — wins, ties (within [`SCORE_TIE_TOLERANCE`]) to the smallest displacement (drift grows with distance, so the smaller correction is the likelier
/// one on a row of evenly spaced posts). Accepted only with at least
/// [`MIN_REGISTRATION_INLIERS`] targets matched.
pub(super) fn register(points: &[Vec2], targets: &[Vec2], views: &Views) -> Option<Similarity> {
    // (score, displacement, hypothesis)
    let mut hypotheses: Vec<(f64, f64, Similarity)> = Vec::new();
    for (i, a) in points.iter().enumerate() {
        for b in &points[i + 1..] {
            let u = b - a;
            if u.norm() < PASS_GATE_M {
                continue;
            }
            for (k, p) in targets.iter().enumerate() {
                for (l, q) in targets.iter().enumerate() {
                    let v = q - p;
                    if k == l || (v.norm() - u.norm()).abs() > PAIR_LENGTH_TOLERANCE_M {
                        continue;
                    }
                    let theta = orchard_core::wrap_angle(v.y.atan2(v.x) - u.y.atan2(u.x));
                    if theta.abs() > MAX_REGISTRATION_ROTATION_RAD {
                        continue;
                    }
                    let r = Similarity::rigid(theta, Vec2::zeros());
                    let h = Similarity::rigid(theta, (p + q) / 2.0 - r.apply((a + b) / 2.0));
                    let shift = displacement(&h, points);
                    if shift > MAX_REGISTRATION_SHIFT_M {
                        continue;
                    }
                    let (n, _, pairs) = inliers(&h, points, targets);
                    if n < MIN_REGISTRATION_INLIERS {
                        continue;
                    }
                    // Scored after a least-squares refit on its matches (a similarity, for the
                    // stretch), so the two points that defined it weigh no more than the others.
                    let h = refine(points, targets, &pairs).unwrap_or(h);
                    let (n, soft, _) = inliers(&h, points, targets);
                    if n < MIN_REGISTRATION_INLIERS {
                        continue;
                    }
                    hypotheses.push((
                        soft - contradictions(&h, points, targets, views) as f64,
                        displacement(&h, points),
                        h,
                    ));
                }
            }
        }
    }
    let top = hypotheses
        .iter()
        .map(|h| h.0)
        .fold(f64::NEG_INFINITY, f64::max);
    hypotheses
        .into_iter()
        .filter(|h| h.0 >= top - SCORE_TIE_TOLERANCE)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|h| h.2)
}

/// Spacing of the viewpoints kept from earlier visits (m driven).
pub(super) const VIEWPOINT_SPACING_M: f64 = 1.0;

/// The vehicle poses (placed with the latest estimate) of the sightings of the passes
/// `passes`, about one per [`VIEWPOINT_SPACING_M`] driven.
pub(super) fn viewpoints(
    det: &Detections,
    passes: impl Iterator<Item = usize>,
    estimate: Option<&SlamOutput>,
) -> Vec<Viewpoint> {
    let mut poses: Vec<PlanarPose> = passes
        .flat_map(|i| det.passes[i].sightings.iter().map(|s| s.pose))
        .collect();
    poses.sort_by(|a, b| a.distance.total_cmp(&b.distance));
    poses.dedup_by(|b, a| (b.distance - a.distance).abs() < VIEWPOINT_SPACING_M);
    let placed = estimate.map_or_else(|| poses.clone(), |e| e.corrected_track(&poses));
    placed
        .iter()
        .map(|q| Viewpoint {
            at: Vec2::new(q.x, q.y),
            heading: q.theta,
        })
        .collect()
}

/// The landmark among `among` nearest to `q` within [`PASS_GATE_M`].
pub(super) fn nearest_within(cands: &[Candidate], among: &[usize], q: Vec2) -> Option<usize> {
    among
        .iter()
        .map(|&j| (j, (cands[j].position - q).norm()))
        .filter(|(_, e)| *e <= PASS_GATE_M)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(j, _)| j)
}

/// Relabels the passes of post landmarks that the optimised graph `out` puts within
/// [`DUPLICATE_RADIUS_M`] of each other with one label (the lower); whether any was merged.
pub(super) fn merge_duplicates(out: &SlamOutput, labels: &mut [u64]) -> bool {
    let posts: Vec<(u64, Vec2)> = out
        .landmarks
        .iter()
        .filter_map(|l| {
            l.label
                .filter(|&lab| lab < TRUNK_LABEL_BASE)
                .map(|lab| (lab, Vec2::new(l.position.x, l.position.y)))
        })
        .collect();
    let mut into: std::collections::HashMap<u64, u64> = std::collections::HashMap::new();
    for (i, (a, pa)) in posts.iter().enumerate() {
        for (b, pb) in &posts[i + 1..] {
            if (pa - pb).norm() < DUPLICATE_RADIUS_M {
                let (keep, drop) = (*a.min(b), *a.max(b));
                let keep = *into.get(&keep).unwrap_or(&keep);
                into.entry(drop).or_insert(keep);
            }
        }
    }
    for l in labels.iter_mut() {
        if let Some(&k) = into.get(l) {
            *l = k;
        }
    }
    !into.is_empty()
}

/// Cross-lap association of the passes by visit registration (module documentation):
/// labels per pass, the label of each glimpse that confirms a landmark, and the numbers of
/// registered and unregistered visits.
pub(super) fn associate(
    det: &Detections,
    odometry: &[PlanarPose],
    cfg: &SlamConfig,
) -> (Vec<u64>, Vec<Option<u64>>, usize, usize) {
    let n = det.passes.len();
    let mut labels: Vec<u64> = vec![0; n];
    let mut cands: Vec<Candidate> = Vec::new();
    let mut estimate: Option<SlamOutput> = None;
    let (mut registered_visits, mut unregistered_visits) = (0, 0);
    // Visits: passes in order of distance driven, split at gaps.
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| pass_distance(&det.passes[a]).total_cmp(&pass_distance(&det.passes[b])));
    let mut visits: Vec<Vec<usize>> = Vec::new();
    let mut prev = f64::NEG_INFINITY;
    for &i in &order {
        let d = pass_distance(&det.passes[i]);
        match visits.last_mut() {
            Some(v) if d - prev <= VISIT_GAP_M => v.push(i),
            _ => visits.push(vec![i]),
        }
        prev = d;
    }
    let mut done: Vec<usize> = Vec::with_capacity(n);
    for visit in &visits {
        let start = visit
            .first()
            .map_or(0.0, |&i| pass_distance(&det.passes[i]));
        let points: Vec<Vec2> = visit
            .iter()
            .map(|&i| predicted_mean(&det.passes[i], estimate.as_ref()))
            .collect();
        // Landmarks of earlier laps that this visit could be seeing again.
        let old: Vec<usize> = (0..cands.len())
            .filter(|&j| {
                start - cands[j].last_distance > REVISIT_DISTANCE_M
                    && points
                        .iter()
                        .any(|p| (cands[j].position - p).norm() <= MAX_REGISTRATION_SHIFT_M)
            })
            .collect();
        let targets: Vec<Vec2> = old.iter().map(|&j| cands[j].position).collect();
        let h = if targets.len() >= MIN_REGISTRATION_INLIERS
            && points.len() >= MIN_REGISTRATION_INLIERS
        {
            let earlier = done
                .iter()
                .copied()
                .filter(|&i| old.contains(&(labels[i] as usize)));
            let views = Views {
                earlier: viewpoints(det, earlier, estimate.as_ref()),
                own: viewpoints(det, visit.iter().copied(), estimate.as_ref()),
            };
            register(&points, &targets, &views)
        } else {
            None
        };
        match (h, targets.is_empty()) {
            (Some(_), _) => registered_visits += 1,
            (None, false) => unregistered_visits += 1,
            _ => {}
        }
        // First round: with a registration, the passes it brings onto a revisited landmark;
        // the others wait for the optimisation those loop closures allow.
        let mut pending: Vec<usize> = Vec::new();
        let mut revisited = false;
        match h {
            Some(h) => {
                for (&i, p) in visit.iter().zip(&points) {
                    let q = h.apply(*p);
                    match nearest_within(&cands, &old, q) {
                        Some(j) => {
                            cands[j].last_distance =
                                cands[j].last_distance.max(pass_distance(&det.passes[i]));
                            labels[i] = j as u64;
                            done.push(i);
                            revisited = true;
                        }
                        None => pending.push(i),
                    }
                }
            }
            None => pending.extend(visit.iter().copied()),
        }
        if revisited {
            // Optimise what has been associated so far, so the remaining passes and the next
            // visits are predicted with the correction these loop closures bring.
            let end = visit
                .iter()
                .map(|&i| det.passes[i].last().stamp)
                .max()
                .unwrap_or_default();
            let k = odometry.partition_point(|q| q.stamp <= end);
            let track = &odometry[..(k + 1).min(odometry.len())];
            let passes: Vec<Pass> = done.iter().map(|&i| det.passes[i].clone()).collect();
            let lab: Vec<u64> = done.iter().map(|&i| labels[i]).collect();
            if let Ok(e) = graph_slam::run(track, &to_slam(&passes, &lab), cfg) {
                for l in &e.landmarks {
                    if let Some(c) = l.label.and_then(|j| cands.get_mut(j as usize)) {
                        c.position = Vec2::new(l.position.x, l.position.y);
                    }
                }
                estimate = Some(e);
            }
        }
        // Second round: the remaining passes, placed with the latest estimate, join the nearest
        // landmark within the gate or found a new one.
        for i in pending {
            let q = predicted_mean(&det.passes[i], estimate.as_ref());
            let d = pass_distance(&det.passes[i]);
            let all: Vec<usize> = (0..cands.len()).collect();
            match nearest_within(&cands, &all, q) {
                Some(j) => {
                    cands[j].last_distance = cands[j].last_distance.max(d);
                    labels[i] = j as u64;
                }
                None => {
                    labels[i] = cands.len() as u64;
                    cands.push(Candidate {
                        position: q,
                        last_distance: d,
                    });
                }
            }
            done.push(i);
        }
    }
    // Glimpses, placed with the last estimate, confirm the landmark within the gate, and
    // confirm nothing where a bright object was rejected by shape (a sign's edge can pass for
    // tape on one line).
    let suspects: Vec<Vec2> = det
        .rejected_passes
        .iter()
        .map(|r| predicted_mean(r, estimate.as_ref()))
        .collect();
    let clear_of_suspects = |p: Vec2| suspects.iter().all(|q| (q - p).norm() > SUSPECT_RADIUS_M);
    let glimpsed: Vec<Vec2> = det
        .glimpses
        .iter()
        .map(|g| predicted_mean(g, estimate.as_ref()))
        .collect();
    let all: Vec<usize> = (0..cands.len()).collect();
    let mut glimpse_labels: Vec<Option<u64>> = glimpsed
        .iter()
        .map(|&q| {
            nearest_within(&cands, &all, q)
                .filter(|&j| clear_of_suspects(cands[j].position))
                .map(|j| j as u64)
        })
        .collect();
    found_on_glimpses(
        det,
        &glimpsed,
        &mut glimpse_labels,
        &mut cands,
        clear_of_suspects,
    );
    (
        labels,
        glimpse_labels,
        registered_visits,
        unregistered_visits,
    )
}

/// Founds a landmark where glimpses of two laps agree (module documentation): one scan line
/// is no evidence of a post, but the same place crossed so on laps [`REVISIT_DISTANCE_M`]
/// apart is. The glimpses must agree within [`PASS_GATE_M`], stand clear of every landmark by
/// [`GLIMPSE_FOUNDING_CLEARANCE_M`] (a glimpse placed outside the gate of its post's landmark
/// founds no twin) and of every bright object rejected by shape. Founded landmarks are
/// appended to `cands` and label their glimpses in `labels`.
pub(super) fn found_on_glimpses(
    det: &Detections,
    glimpsed: &[Vec2],
    labels: &mut [Option<u64>],
    cands: &mut Vec<Candidate>,
    clear_of_suspects: impl Fn(Vec2) -> bool,
) {
    let free: Vec<usize> = (0..glimpsed.len())
        .filter(|&i| {
            labels[i].is_none()
                && clear_of_suspects(glimpsed[i])
                && cands
                    .iter()
                    .all(|c| (c.position - glimpsed[i]).norm() > GLIMPSE_FOUNDING_CLEARANCE_M)
        })
        .collect();
    for (k, &a) in free.iter().enumerate() {
        if labels[a].is_some() {
            continue;
        }
        let da = pass_distance(&det.glimpses[a]);
        let others: Vec<usize> = free[k + 1..]
            .iter()
            .copied()
            .filter(|&b| {
                labels[b].is_none()
                    && (pass_distance(&det.glimpses[b]) - da).abs() > REVISIT_DISTANCE_M
                    && (glimpsed[b] - glimpsed[a]).norm() <= PASS_GATE_M
            })
            .collect();
        if others.is_empty() {
            continue;
        }
        let members: Vec<usize> = std::iter::once(a).chain(others).collect();
        let position = members.iter().map(|&i| glimpsed[i]).sum::<Vec2>() / members.len() as f64;
        let label = cands.len() as u64;
        cands.push(Candidate {
            position,
            last_distance: members
                .iter()
                .map(|&i| pass_distance(&det.glimpses[i]))
                .fold(f64::NEG_INFINITY, f64::max),
        });
        for i in members {
            labels[i] = Some(label);
        }
    }
}
