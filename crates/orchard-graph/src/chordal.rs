//! Chordal initialisation of pose graphs: rotations by linear least squares on the relaxed
//! constraints `Rⱼ = Rᵢ·Rᵢⱼ` (entries of the rotation matrices as unknowns, then projection onto
//! SO(2)/SO(3)), followed by translations by linear least squares with the rotations fixed.
//!
//! See L. Carlone, R. Tron, K. Daniilidis, F. Dellaert, "Initialization techniques for 3D SLAM:
//! a survey on rotation estimation and its use in pose graph optimization" (ICRA 2015), and
//! D. Martinec, T. Pajdla, "Robust rotation and translation estimation in multiview
//! reconstruction" (CVPR 2007). Edges are weighted isotropically by the mean diagonal of the
//! rotation and translation blocks of their information matrices.

use crate::error::{GraphError, Result};
use crate::graph::{FactorKind, Graph, Variable};
use crate::solver::linear::SparseCholesky;
use nalgebra::{
    DMatrix, Matrix2, Matrix3, Rotation3, UnitComplex, UnitQuaternion, Vector2, Vector3,
};
use orchard_core::{Iso2, Iso3};

/// One relative constraint `Xⱼ = A·Xᵢ + C` between unknown (or anchored) blocks.
struct Rel {
    i: usize,
    j: usize,
    a: DMatrix<f64>,
    c: DMatrix<f64>,
    w: f64,
}

/// Weighted linear least squares over `d × k` blocks; `known[i]` holds anchored blocks.
fn solve_blocks(
    nb: usize,
    d: usize,
    k: usize,
    rels: &[Rel],
    known: &[Option<DMatrix<f64>>],
) -> Result<Vec<DMatrix<f64>>> {
    let mut slot = vec![usize::MAX; nb];
    let mut n = 0;
    for b in 0..nb {
        if known[b].is_none() {
            slot[b] = n;
            n += 1;
        }
    }
    let dim = n * d;
    let mut trip: Vec<(usize, usize, f64)> = Vec::new();
    let mut rhs = DMatrix::<f64>::zeros(dim, k);
    let add_block =
        |trip: &mut Vec<(usize, usize, f64)>, bi: usize, bj: usize, m: &DMatrix<f64>| {
            // Upper triangle only: block (bi, bj) with bi ≤ bj.
            let (bi, bj, m) = if bi <= bj {
                (bi, bj, m.clone())
            } else {
                (bj, bi, m.transpose())
            };
            for c in 0..d {
                for r in 0..d {
                    if bi == bj && r > c {
                        continue;
                    }
                    trip.push((bi * d + r, bj * d + c, m[(r, c)]));
                }
            }
        };
    let eye = DMatrix::<f64>::identity(d, d);
    for rel in rels {
        let xi = known[rel.i].clone().unwrap_or_else(|| DMatrix::zeros(d, k));
        let xj = known[rel.j].clone().unwrap_or_else(|| DMatrix::zeros(d, k));
        let r0 = &xj - &rel.a * &xi - &rel.c;
        let (si, sj) = (slot[rel.i], slot[rel.j]);
        if si != usize::MAX {
            add_block(&mut trip, si, si, &(rel.a.transpose() * &rel.a * rel.w));
            let mut v = rhs.rows_mut(si * d, d);
            v += rel.a.transpose() * &r0 * rel.w;
        }
        if sj != usize::MAX {
            add_block(&mut trip, sj, sj, &(&eye * rel.w));
            let mut v = rhs.rows_mut(sj * d, d);
            v -= &r0 * rel.w;
        }
        if si != usize::MAX && sj != usize::MAX {
            add_block(&mut trip, si, sj, &(-rel.a.transpose() * rel.w));
        }
    }
    if dim == 0 {
        return Ok(known
            .iter()
            .map(|x| x.clone().unwrap_or_else(|| DMatrix::zeros(d, k)))
            .collect());
    }
    // Triplets to CSC (sorted, duplicates summed).
    trip.sort_unstable_by_key(|&(r, c, _)| (c, r));
    let mut col_ptr = vec![0usize; dim + 1];
    let mut row_idx = Vec::with_capacity(trip.len());
    let mut vals: Vec<f64> = Vec::with_capacity(trip.len());
    let mut last: Option<(usize, usize)> = None;
    for &(r, c, v) in &trip {
        if last == Some((r, c)) {
            if let Some(x) = vals.last_mut() {
                *x += v;
            }
        } else {
            row_idx.push(r);
            vals.push(v);
            col_ptr[c + 1] += 1;
            last = Some((r, c));
        }
    }
    for c in 0..dim {
        col_ptr[c + 1] += col_ptr[c];
    }
    let mut chol = SparseCholesky::new(dim, col_ptr, row_idx, true)?;
    chol.factor(&vals).map_err(|_| {
        GraphError::Linear(
            "chordal initialisation: singular system (graph not connected to its anchor?)".into(),
        )
    })?;
    let mut sol = rhs;
    for col in 0..k {
        let mut v: Vec<f64> = sol.column(col).iter().copied().collect();
        chol.solve_in_place(&mut v)?;
        sol.column_mut(col).copy_from_slice(&v);
    }
    Ok((0..nb)
        .map(|b| {
            known[b]
                .clone()
                .unwrap_or_else(|| sol.rows(slot[b] * d, d).into_owned())
        })
        .collect())
}

fn mean_diag<const D: usize>(m: &nalgebra::SMatrix<f64, D, D>, from: usize, len: usize) -> f64 {
    (from..from + len).map(|k| m[(k, k)]).sum::<f64>() / len as f64
}

/// Replaces the estimate of every pose by the chordal initialisation (anchored at the fixed
/// poses, or at the pose with the smallest id), then places points at their first observation.
/// Priors are ignored. Fails on graphs mixing SE(2) and SE(3) poses or with poses unreachable
/// from the anchor.
pub fn chordal_initialise(graph: &mut Graph) -> Result<()> {
    let nv = graph.len();
    let poses: Vec<usize> = (0..nv).filter(|&i| graph.values()[i].is_pose()).collect();
    if poses.is_empty() {
        return Ok(());
    }
    let three_d = matches!(graph.values()[poses[0]], Variable::Pose3(_));
    if poses
        .iter()
        .any(|&i| matches!(graph.values()[i], Variable::Pose3(_)) != three_d)
    {
        return Err(GraphError::BadVariable {
            context: "chordal initialisation".into(),
            msg: "mixed SE(2) and SE(3) poses".into(),
        });
    }
    let mut block = vec![usize::MAX; nv];
    for (b, &i) in poses.iter().enumerate() {
        block[i] = b;
    }
    let mut anchors: Vec<usize> = poses
        .iter()
        .copied()
        .filter(|&i| graph.fixed()[i])
        .collect();
    if anchors.is_empty() {
        if let Some(&i) = poses.iter().min_by_key(|&&i| graph.id(i)) {
            anchors.push(i);
        }
    }
    let nb = poses.len();
    let d = if three_d { 3 } else { 2 };
    let k = if three_d { 3 } else { 1 };
    // Rotations: X = Rᵀ (3D) or (cos θ, sin θ) (2D); Xⱼ = A·Xᵢ.
    let rot_block = |v: &Variable| -> DMatrix<f64> {
        match v {
            Variable::Pose3(p) => DMatrix::from_iterator(
                3,
                3,
                p.rotation
                    .to_rotation_matrix()
                    .matrix()
                    .transpose()
                    .iter()
                    .copied(),
            ),
            Variable::Pose2(p) => DMatrix::from_column_slice(2, 1, &[p.rotation.re, p.rotation.im]),
            _ => DMatrix::zeros(d, k),
        }
    };
    let mut known: Vec<Option<DMatrix<f64>>> = vec![None; nb];
    for &a in &anchors {
        known[block[a]] = Some(rot_block(&graph.values()[a]));
    }
    let mut rels = Vec::new();
    for f in graph.factors() {
        match &f.kind {
            FactorKind::BetweenSe3 { from, to, z, info } => {
                let r = z.rotation.to_rotation_matrix().into_inner();
                let a = DMatrix::from_iterator(3, 3, r.transpose().iter().copied());
                rels.push(Rel {
                    i: block[*from],
                    j: block[*to],
                    a,
                    c: DMatrix::zeros(3, 3),
                    w: mean_diag(info, 0, 3),
                });
            }
            FactorKind::BetweenSe2 { from, to, z, info } => {
                let r = z.rotation.to_rotation_matrix().into_inner();
                let a = DMatrix::from_iterator(2, 2, r.iter().copied());
                rels.push(Rel {
                    i: block[*from],
                    j: block[*to],
                    a,
                    c: DMatrix::zeros(2, 1),
                    w: info[(2, 2)],
                });
            }
            _ => {}
        }
    }
    let rot = solve_blocks(nb, d, k, &rels, &known)?;
    let rotations3: Vec<Matrix3<f64>> = if three_d {
        rot.iter()
            .map(|x| {
                let m = Matrix3::from_iterator(x.iter().copied()).transpose();
                let svd = m.svd(true, true);
                match (svd.u, svd.v_t) {
                    (Some(u), Some(vt)) => {
                        let mut r = u * vt;
                        if r.determinant() < 0.0 {
                            let fix = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
                            r = u * fix * vt;
                        }
                        r
                    }
                    _ => Matrix3::identity(),
                }
            })
            .collect()
    } else {
        Vec::new()
    };
    let rotations2: Vec<Matrix2<f64>> = if three_d {
        Vec::new()
    } else {
        rot.iter()
            .map(|x| {
                UnitComplex::new(x[(1, 0)].atan2(x[(0, 0)]))
                    .to_rotation_matrix()
                    .into_inner()
            })
            .collect()
    };
    // Translations with rotations fixed: tⱼ = tᵢ + Rᵢ·tᵢⱼ.
    let mut known_t: Vec<Option<DMatrix<f64>>> = vec![None; nb];
    for &a in &anchors {
        let t = match &graph.values()[a] {
            Variable::Pose3(p) => DMatrix::from_column_slice(3, 1, p.translation.vector.as_slice()),
            Variable::Pose2(p) => DMatrix::from_column_slice(2, 1, p.translation.vector.as_slice()),
            _ => DMatrix::zeros(d, 1),
        };
        known_t[block[a]] = Some(t);
    }
    let mut rels_t = Vec::new();
    for f in graph.factors() {
        match &f.kind {
            FactorKind::BetweenSe3 { from, to, z, info } => {
                let c = rotations3[block[*from]] * z.translation.vector;
                rels_t.push(Rel {
                    i: block[*from],
                    j: block[*to],
                    a: DMatrix::identity(3, 3),
                    c: DMatrix::from_column_slice(3, 1, c.as_slice()),
                    w: mean_diag(info, 3, 3),
                });
            }
            FactorKind::BetweenSe2 { from, to, z, info } => {
                let c = rotations2[block[*from]] * z.translation.vector;
                rels_t.push(Rel {
                    i: block[*from],
                    j: block[*to],
                    a: DMatrix::identity(2, 2),
                    c: DMatrix::from_column_slice(2, 1, c.as_slice()),
                    w: mean_diag(info, 0, 2),
                });
            }
            _ => {}
        }
    }
    let trans = solve_blocks(nb, d, 1, &rels_t, &known_t)?;
    let mut values = graph.values().to_vec();
    for (b, &i) in poses.iter().enumerate() {
        if anchors.contains(&i) {
            continue;
        }
        values[i] = if three_d {
            let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
                rotations3[b],
            ));
            Variable::Pose3(Iso3::from_parts(
                Vector3::new(trans[b][0], trans[b][1], trans[b][2]).into(),
                q,
            ))
        } else {
            let ang = rotations2[b][(1, 0)].atan2(rotations2[b][(0, 0)]);
            Variable::Pose2(Iso2::new(Vector2::new(trans[b][0], trans[b][1]), ang))
        };
    }
    // Points from their first observation.
    let mut placed = vec![false; nv];
    for f in graph.factors() {
        match &f.kind {
            FactorKind::PointSe2 { pose, point, z, .. }
                if !placed[*point] && !graph.fixed()[*point] =>
            {
                if let Variable::Pose2(x) = &values[*pose] {
                    values[*point] = Variable::Point2((x * nalgebra::Point2::from(*z)).coords);
                    placed[*point] = true;
                }
            }
            FactorKind::PointSe3 { pose, point, z, .. }
                if !placed[*point] && !graph.fixed()[*point] =>
            {
                if let Variable::Pose3(x) = &values[*pose] {
                    values[*point] = Variable::Point3((x * nalgebra::Point3::from(*z)).coords);
                    placed[*point] = true;
                }
            }
            _ => {}
        }
    }
    graph.set_values(values)
}
