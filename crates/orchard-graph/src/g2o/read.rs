//! Reader for the g2o text format: `VERTEX_SE2`, `EDGE_SE2`, `VERTEX_SE3:QUAT`,
//! `EDGE_SE3:QUAT`, `VERTEX_XY`, `EDGE_SE2_XY`, `VERTEX_TRACKXYZ`, `EDGE_SE3_TRACKXYZ` (with an
//! identity `PARAMS_SE3OFFSET`) and `FIX`.
//!
//! Information matrices are given as row-major upper triangles. For `EDGE_SE3:QUAT` g2o orders
//! the tangent as (translation, rotation) while GTSAM's `Pose3` (and this crate) use
//! (rotation, translation); the matrix is permuted accordingly, exactly as GTSAM's `readG2o`
//! does, so costs compare. Comments (`#`) and blank lines are skipped; unknown tags are skipped
//! with a warning. Errors carry 1-based line numbers. Vertices missing from the file are
//! initialised from the edges (see [`super::init`]). Format reference: R. Kümmerle et al.,
//! "g2o: A General Framework for Graph Optimization" (ICRA 2011) and its file-format wiki.

use super::init::{initialise, InitMode, Meas, VertexKind};
use crate::error::{GraphError, Result};
use crate::graph::{Factor, FactorKind, Graph, Variable};
use nalgebra::{
    Matrix2, Matrix3, Matrix6, Quaternion, SMatrix, Translation3, UnitQuaternion, Vector2, Vector3,
};
use orchard_core::{se2, Iso3};
use std::collections::BTreeMap;

/// A parsed g2o file: the graph with its initial estimate, and what the reader noticed.
#[derive(Debug, Clone)]
pub struct G2oFile {
    /// The factor graph (fixed vertices from `FIX` lines are marked).
    pub graph: Graph,
    /// Number of `VERTEX_*` lines.
    pub vertex_lines: usize,
    /// Number of edges read.
    pub edges: usize,
    /// Vertices whose initial value came from the edges rather than the file.
    pub initialised_from_edges: usize,
    /// Human-readable warnings (skipped tags, re-initialised vertices, ...).
    pub warnings: Vec<String>,
}

pub(super) struct Edge {
    pub line: usize,
    pub from: u64,
    pub to: u64,
    pub meas: Meas,
}

fn perr(line: usize, msg: impl Into<String>) -> GraphError {
    GraphError::Parse {
        line,
        msg: msg.into(),
    }
}

struct Tokens<'a> {
    line: usize,
    tag: &'a str,
    rest: Vec<&'a str>,
}

impl Tokens<'_> {
    fn expect(&self, n: usize) -> Result<()> {
        if self.rest.len() != n {
            return Err(perr(
                self.line,
                format!("{} expects {n} fields, found {}", self.tag, self.rest.len()),
            ));
        }
        Ok(())
    }
    fn id(&self, k: usize) -> Result<u64> {
        let t = self.rest[k];
        t.parse::<u64>()
            .map_err(|_| perr(self.line, format!("{}: invalid vertex id '{t}'", self.tag)))
    }
    fn nums(&self, from: usize) -> Result<Vec<f64>> {
        self.rest[from..]
            .iter()
            .map(|t| {
                let v: f64 = t
                    .parse()
                    .map_err(|_| perr(self.line, format!("{}: invalid number '{t}'", self.tag)))?;
                if v.is_finite() {
                    Ok(v)
                } else {
                    Err(GraphError::NonFinite {
                        context: format!("line {}", self.line),
                    })
                }
            })
            .collect()
    }
}

/// Symmetric matrix from a row-major upper triangle.
fn upper<const D: usize>(v: &[f64]) -> SMatrix<f64, D, D> {
    let mut m = SMatrix::<f64, D, D>::zeros();
    let mut k = 0;
    for r in 0..D {
        for c in r..D {
            m[(r, c)] = v[k];
            m[(c, r)] = v[k];
            k += 1;
        }
    }
    m
}

/// Permutes a g2o (translation, rotation) 6×6 information matrix to (rotation, translation).
pub(super) fn swap_blocks(m: &Matrix6<f64>) -> Matrix6<f64> {
    let p = [3, 4, 5, 0, 1, 2];
    Matrix6::from_fn(|r, c| m[(p[r], p[c])])
}

fn quat(line: usize, v: &[f64]) -> Result<UnitQuaternion<f64>> {
    let q = Quaternion::new(v[3], v[0], v[1], v[2]);
    if q.norm() < 1e-9 {
        return Err(perr(line, "zero quaternion"));
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

/// What to do with an information matrix that is not positive definite.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NonPdPolicy {
    /// Reject the file with an error naming the line (default).
    #[default]
    Error,
    /// Do what GTSAM's `readG2o` does implicitly: take the upper-triangular factor `R` left by a
    /// Cholesky factorisation that stops at the first non-positive pivot (Eigen's `LLT`), and use
    /// `RᵀR` as the information matrix. Needed to reproduce GTSAM's costs on files such as
    /// cubicle.g2o; every affected edge is counted in a warning.
    Gtsam,
}

/// Reader options.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadOptions {
    /// Initial-estimate source.
    pub init: InitMode,
    /// Handling of non-positive-definite information matrices.
    pub non_pd: NonPdPolicy,
}

/// `RᵀR` of Eigen's in-place LLT stopped at the first non-positive pivot (columns from the
/// failing pivot on keep the input's lower-triangular values), as GTSAM ends up using.
fn gtsam_partial_cholesky<const D: usize>(m: &SMatrix<f64, D, D>) -> SMatrix<f64, D, D> {
    let mut l = m.lower_triangle();
    for k in 0..D {
        let mut x = l[(k, k)];
        for j in 0..k {
            x -= l[(k, j)] * l[(k, j)];
        }
        if x <= 0.0 {
            break;
        }
        let x = x.sqrt();
        l[(k, k)] = x;
        for i in k + 1..D {
            let mut v = l[(i, k)];
            for j in 0..k {
                v -= l[(i, j)] * l[(k, j)];
            }
            l[(i, k)] = v / x;
        }
    }
    let r = l.transpose();
    r.transpose() * r
}

/// Applies the non-PD policy to one information matrix.
fn repair<const D: usize>(
    m: SMatrix<f64, D, D>,
    policy: NonPdPolicy,
    repaired: &mut Vec<usize>,
    line: usize,
) -> SMatrix<f64, D, D> {
    if policy == NonPdPolicy::Gtsam && m.cholesky().is_none() {
        repaired.push(line);
        gtsam_partial_cholesky(&m)
    } else {
        m
    }
}

/// Parses g2o text. `mode` chooses between the file's vertex values and the odometry chain;
/// non-positive-definite information matrices are errors.
pub fn parse_g2o(text: &str, mode: InitMode) -> Result<G2oFile> {
    parse_g2o_with(
        text,
        ReadOptions {
            init: mode,
            non_pd: NonPdPolicy::Error,
        },
    )
}

/// Parses g2o text with explicit [`ReadOptions`].
pub fn parse_g2o_with(text: &str, opts: ReadOptions) -> Result<G2oFile> {
    let mode = opts.init;
    let mut repaired: Vec<usize> = Vec::new();
    let mut vertices: BTreeMap<u64, (usize, VertexKind, Option<Variable>)> = BTreeMap::new();
    let mut edges: Vec<Edge> = Vec::new();
    let mut fixed: Vec<(usize, u64)> = Vec::new();
    let mut warnings = Vec::new();
    let mut unknown: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    let mut vertex_lines = 0;
    let mut offsets: BTreeMap<u64, bool> = BTreeMap::new();
    for (k, raw) in text.lines().enumerate() {
        let line = k + 1;
        let body = raw.split('#').next().unwrap_or("").trim();
        if body.is_empty() {
            continue;
        }
        let mut it = body.split_whitespace();
        let Some(tag) = it.next() else { continue };
        let t = Tokens {
            line,
            tag,
            rest: it.collect(),
        };
        let mut vertex = |id: u64, kind: VertexKind, v: Variable| -> Result<()> {
            vertex_lines += 1;
            if let Some((l0, _, _)) = vertices.get(&id) {
                return Err(perr(
                    line,
                    format!("duplicate vertex {id} (first defined on line {l0})"),
                ));
            }
            vertices.insert(id, (line, kind, Some(v)));
            Ok(())
        };
        match tag {
            "VERTEX_SE2" => {
                t.expect(4)?;
                let v = t.nums(1)?;
                vertex(
                    t.id(0)?,
                    VertexKind::Pose2,
                    Variable::Pose2(se2::from_xytheta(v[0], v[1], v[2])),
                )?;
            }
            "VERTEX_SE3:QUAT" => {
                t.expect(8)?;
                let v = t.nums(1)?;
                let p =
                    Iso3::from_parts(Translation3::new(v[0], v[1], v[2]), quat(line, &v[3..7])?);
                vertex(t.id(0)?, VertexKind::Pose3, Variable::Pose3(p))?;
            }
            "VERTEX_XY" => {
                t.expect(3)?;
                let v = t.nums(1)?;
                vertex(
                    t.id(0)?,
                    VertexKind::Point2,
                    Variable::Point2(Vector2::new(v[0], v[1])),
                )?;
            }
            "VERTEX_TRACKXYZ" => {
                t.expect(4)?;
                let v = t.nums(1)?;
                vertex(
                    t.id(0)?,
                    VertexKind::Point3,
                    Variable::Point3(Vector3::new(v[0], v[1], v[2])),
                )?;
            }
            "EDGE_SE2" => {
                t.expect(11)?;
                let v = t.nums(2)?;
                let z = se2::from_xytheta(v[0], v[1], v[2]);
                let info: Matrix3<f64> = repair(upper(&v[3..9]), opts.non_pd, &mut repaired, line);
                edges.push(Edge {
                    line,
                    from: t.id(0)?,
                    to: t.id(1)?,
                    meas: Meas::Se2(z, info),
                });
            }
            "EDGE_SE3:QUAT" => {
                t.expect(30)?;
                let v = t.nums(2)?;
                let z =
                    Iso3::from_parts(Translation3::new(v[0], v[1], v[2]), quat(line, &v[3..7])?);
                let info = repair(
                    swap_blocks(&upper::<6>(&v[7..28])),
                    opts.non_pd,
                    &mut repaired,
                    line,
                );
                edges.push(Edge {
                    line,
                    from: t.id(0)?,
                    to: t.id(1)?,
                    meas: Meas::Se3(z, info),
                });
            }
            "EDGE_SE2_XY" => {
                t.expect(7)?;
                let v = t.nums(2)?;
                let info: Matrix2<f64> = repair(upper(&v[2..5]), opts.non_pd, &mut repaired, line);
                edges.push(Edge {
                    line,
                    from: t.id(0)?,
                    to: t.id(1)?,
                    meas: Meas::Xy(Vector2::new(v[0], v[1]), info),
                });
            }
            "EDGE_SE3_TRACKXYZ" => {
                // g2o writes `from to offset_param x y z info(6)`; the short form without the
                // parameter id is accepted too. Only identity sensor offsets are supported.
                let skip = match t.rest.len() {
                    11 => 2,
                    12 => {
                        let pid = t.id(2)?;
                        match offsets.get(&pid) {
                            Some(false) => {
                                return Err(perr(line, format!("sensor offset parameter {pid} is not the identity (unsupported)")))
                            }
                            Some(true) => {}
                            None => return Err(perr(line, format!("unknown offset parameter {pid}"))),
                        }
                        3
                    }
                    n => {
                        return Err(perr(
                            line,
                            format!("EDGE_SE3_TRACKXYZ expects 11 or 12 fields, found {n}"),
                        ))
                    }
                };
                let v = t.nums(skip)?;
                let info: Matrix3<f64> = repair(upper(&v[3..9]), opts.non_pd, &mut repaired, line);
                edges.push(Edge {
                    line,
                    from: t.id(0)?,
                    to: t.id(1)?,
                    meas: Meas::Xyz(Vector3::new(v[0], v[1], v[2]), info),
                });
            }
            "PARAMS_SE3OFFSET" => {
                t.expect(8)?;
                let v = t.nums(1)?;
                let identity = v[..3].iter().all(|x| x.abs() < 1e-12)
                    && v[3..6].iter().all(|x| x.abs() < 1e-12)
                    && (v[6].abs() - 1.0).abs() < 1e-12;
                offsets.insert(t.id(0)?, identity);
            }
            "FIX" => {
                if t.rest.is_empty() {
                    return Err(perr(line, "FIX expects at least one vertex id"));
                }
                for k in 0..t.rest.len() {
                    fixed.push((line, t.id(k)?));
                }
            }
            other => {
                let e = unknown.entry(other.to_string()).or_insert((line, 0));
                e.1 += 1;
            }
        }
    }
    if let Some(first) = repaired.first() {
        warnings.push(format!(
            "line {first}: {} information matrix/matrices not positive definite, replaced by GTSAM's partial-Cholesky RᵀR",
            repaired.len()
        ));
    }
    for (tag, (line, count)) in unknown {
        warnings.push(format!(
            "line {line}: unknown tag {tag} skipped ({count} line(s))"
        ));
    }
    // Vertex types implied by the edges, checked against declared ones.
    for e in &edges {
        let (ka, kb) = e.meas.kinds();
        for (id, kind) in [(e.from, ka), (e.to, kb)] {
            match vertices.get(&id) {
                Some((_, k, _)) if *k != kind => {
                    return Err(perr(
                        e.line,
                        format!("vertex {id} has type {k:?} but the edge needs {kind:?}"),
                    ));
                }
                Some(_) => {}
                None => {
                    vertices.insert(id, (e.line, kind, None));
                }
            }
        }
        if e.from == e.to {
            return Err(perr(
                e.line,
                format!("edge connects vertex {} to itself", e.from),
            ));
        }
    }
    let (values, n_init) = initialise(&vertices, &edges, mode)?;
    if n_init > 0 && vertex_lines > 0 {
        warnings.push(format!(
            "{n_init} vertex value(s) initialised from the edges"
        ));
    }
    let mut graph = Graph::new();
    for (id, v) in values {
        graph.add_variable(id, v)?;
    }
    let idx = |g: &Graph, id: u64, line: usize| {
        g.index_of(id)
            .ok_or_else(|| perr(line, format!("unknown vertex {id}")))
    };
    for e in &edges {
        let a = idx(&graph, e.from, e.line)?;
        let b = idx(&graph, e.to, e.line)?;
        let kind = match &e.meas {
            Meas::Se2(z, info) => FactorKind::BetweenSe2 {
                from: a,
                to: b,
                z: *z,
                info: *info,
            },
            Meas::Se3(z, info) => FactorKind::BetweenSe3 {
                from: a,
                to: b,
                z: *z,
                info: *info,
            },
            Meas::Xy(z, info) => FactorKind::PointSe2 {
                pose: a,
                point: b,
                z: *z,
                info: *info,
            },
            Meas::Xyz(z, info) => FactorKind::PointSe3 {
                pose: a,
                point: b,
                z: *z,
                info: *info,
            },
        };
        graph
            .add_factor(Factor { kind, kernel: None })
            .map_err(|err| match err {
                GraphError::NotPositiveDefinite { .. } => GraphError::NotPositiveDefinite {
                    context: format!("line {}", e.line),
                },
                GraphError::NonFinite { .. } => GraphError::NonFinite {
                    context: format!("line {}", e.line),
                },
                other => perr(e.line, other.to_string()),
            })?;
    }
    for (line, id) in fixed {
        if graph.index_of(id).is_none() {
            return Err(perr(line, format!("FIX refers to unknown vertex {id}")));
        }
        graph.fix(id)?;
    }
    Ok(G2oFile {
        graph,
        vertex_lines,
        edges: edges.len(),
        initialised_from_edges: n_init,
        warnings,
    })
}

/// Reads and parses a g2o file (non-positive-definite information matrices are errors).
pub fn read_g2o(path: &std::path::Path, mode: InitMode) -> Result<G2oFile> {
    read_g2o_with(
        path,
        ReadOptions {
            init: mode,
            non_pd: NonPdPolicy::Error,
        },
    )
}

/// Reads and parses a g2o file with explicit [`ReadOptions`].
pub fn read_g2o_with(path: &std::path::Path, opts: ReadOptions) -> Result<G2oFile> {
    let text = std::fs::read_to_string(path).map_err(|source| GraphError::Io {
        path: path.display().to_string(),
        source,
    })?;
    parse_g2o_with(&text, opts)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partial_cholesky_of_pd_matrix_is_identity_map() {
        let m = Matrix3::new(4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0);
        assert!((gtsam_partial_cholesky(&m) - m).norm() < 1e-12);
    }

    #[test]
    fn partial_cholesky_keeps_remaining_columns() {
        // Fails at pivot 1: R = [[2, 3], [0, 1]] (second diagonal left as the input's 1).
        let m = Matrix2::new(4.0, 6.0, 6.0, 1.0);
        let r = Matrix2::new(2.0, 3.0, 0.0, 1.0);
        assert!((gtsam_partial_cholesky(&m) - r.transpose() * r).norm() < 1e-12);
    }

    #[test]
    fn gtsam_policy_accepts_and_warns() {
        let text = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 5 0 1 0 1\n";
        assert!(parse_g2o(text, InitMode::File).is_err());
        let f = parse_g2o_with(
            text,
            ReadOptions {
                init: InitMode::File,
                non_pd: NonPdPolicy::Gtsam,
            },
        )
        .unwrap();
        assert!(
            f.warnings.iter().any(|w| w.starts_with("line 3:")),
            "{:?}",
            f.warnings
        );
    }
}
