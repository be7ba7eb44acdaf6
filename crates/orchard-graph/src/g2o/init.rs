//! Initial estimate for g2o graphs: either the file's vertex values, or the chain of odometry
//! edges composed from the first pose (what GTSAM's `readG2o` produces for files without
//! `VERTEX` lines). Vertices still unknown after the chain are reached breadth-first over the
//! remaining edges (spanning tree); points are placed from their first observation.

use super::read::Edge;
use crate::error::Result;
use crate::graph::Variable;
use nalgebra::{Matrix2, Matrix3, Matrix6, Vector2, Vector3};
use orchard_core::{Iso2, Iso3};
use std::collections::{BTreeMap, HashMap, VecDeque};

/// Where the initial estimate comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InitMode {
    /// Vertex values from the file (missing ones from the edges).
    File,
    /// Compose odometry edges `i → i+1` from the first pose, ignoring pose values in the file.
    Odometry,
}

/// Kind of a vertex.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VertexKind {
    /// SE(2) pose.
    Pose2,
    /// SE(3) pose.
    Pose3,
    /// 2D point.
    Point2,
    /// 3D point.
    Point3,
}

/// A parsed edge measurement (information already in this crate's tangent order).
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // short-lived, one per edge while reading
pub(super) enum Meas {
    Se2(Iso2, Matrix3<f64>),
    Se3(Iso3, Matrix6<f64>),
    Xy(Vector2<f64>, Matrix2<f64>),
    Xyz(Vector3<f64>, Matrix3<f64>),
}

impl Meas {
    pub fn kinds(&self) -> (VertexKind, VertexKind) {
        match self {
            Meas::Se2(..) => (VertexKind::Pose2, VertexKind::Pose2),
            Meas::Se3(..) => (VertexKind::Pose3, VertexKind::Pose3),
            Meas::Xy(..) => (VertexKind::Pose2, VertexKind::Point2),
            Meas::Xyz(..) => (VertexKind::Pose3, VertexKind::Point3),
        }
    }
}

fn origin(kind: VertexKind) -> Variable {
    match kind {
        VertexKind::Pose2 => Variable::Pose2(Iso2::identity()),
        VertexKind::Pose3 => Variable::Pose3(Iso3::identity()),
        VertexKind::Point2 => Variable::Point2(Vector2::zeros()),
        VertexKind::Point3 => Variable::Point3(Vector3::zeros()),
    }
}

/// Predicts the value of the `to` (`forward`) or `from` end of an edge from the other end.
fn propagate(m: &Meas, known: &Variable, forward: bool) -> Option<Variable> {
    match (m, known) {
        (Meas::Se2(z, _), Variable::Pose2(x)) => Some(Variable::Pose2(if forward {
            x * z
        } else {
            x * z.inverse()
        })),
        (Meas::Se3(z, _), Variable::Pose3(x)) => Some(Variable::Pose3(if forward {
            x * z
        } else {
            x * z.inverse()
        })),
        (Meas::Xy(z, _), Variable::Pose2(x)) if forward => {
            Some(Variable::Point2((x * nalgebra::Point2::from(*z)).coords))
        }
        (Meas::Xyz(z, _), Variable::Pose3(x)) if forward => {
            Some(Variable::Point3((x * nalgebra::Point3::from(*z)).coords))
        }
        _ => None,
    }
}

/// Returns the initial value of every vertex (sorted by id) and how many came from edges.
pub(super) fn initialise(
    vertices: &BTreeMap<u64, (usize, VertexKind, Option<Variable>)>,
    edges: &[Edge],
    mode: InitMode,
) -> Result<(Vec<(u64, Variable)>, usize)> {
    let is_pose = |k: VertexKind| matches!(k, VertexKind::Pose2 | VertexKind::Pose3);
    // Without any pose value in the file, the odometry chain is the only sensible start.
    let mode = if vertices
        .values()
        .any(|(_, k, v)| is_pose(*k) && v.is_some())
    {
        mode
    } else {
        InitMode::Odometry
    };
    let mut known: HashMap<u64, Variable> = HashMap::with_capacity(vertices.len());
    let mut from_file = 0;
    for (&id, (_, kind, v)) in vertices {
        if let Some(v) = v {
            if mode == InitMode::File || !is_pose(*kind) {
                known.insert(id, v.clone());
                from_file += 1;
            }
        }
    }
    if mode == InitMode::Odometry {
        if let Some((&id, (_, kind, v))) = vertices.iter().find(|(_, (_, k, _))| is_pose(*k)) {
            known.insert(id, v.clone().unwrap_or_else(|| origin(*kind)));
            from_file += usize::from(v.is_some());
        }
        let mut chain: Vec<&Edge> = edges
            .iter()
            .filter(|e| {
                matches!(e.meas, Meas::Se2(..) | Meas::Se3(..)) && e.to == e.from.wrapping_add(1)
            })
            .collect();
        chain.sort_by_key(|e| e.from);
        for e in chain {
            if known.contains_key(&e.to) {
                continue;
            }
            if let Some(v) = known.get(&e.from).and_then(|x| propagate(&e.meas, x, true)) {
                known.insert(e.to, v);
            }
        }
    }
    if known.len() < vertices.len() {
        // Breadth-first over all edges from the known vertices; new seeds for unreached parts.
        let mut adj: HashMap<u64, Vec<usize>> = HashMap::new();
        for (k, e) in edges.iter().enumerate() {
            adj.entry(e.from).or_default().push(k);
            adj.entry(e.to).or_default().push(k);
        }
        let mut queue: VecDeque<u64> = known.keys().copied().collect();
        let mut seeds = vertices
            .iter()
            .filter(|(_, (_, k, _))| is_pose(*k))
            .map(|(id, (_, k, _))| (*id, *k));
        loop {
            while let Some(id) = queue.pop_front() {
                let Some(list) = adj.get(&id) else { continue };
                for &k in list {
                    let e = &edges[k];
                    let (other, forward) = if e.from == id {
                        (e.to, true)
                    } else {
                        (e.from, false)
                    };
                    if known.contains_key(&other) {
                        continue;
                    }
                    if let Some(v) = known.get(&id).and_then(|x| propagate(&e.meas, x, forward)) {
                        known.insert(other, v);
                        queue.push_back(other);
                    }
                }
            }
            if known.len() == vertices.len() {
                break;
            }
            // A part not reachable from known values: seed it at the origin (the optimiser will
            // report it as disconnected unless it is anchored).
            match seeds.find(|(id, _)| !known.contains_key(id)) {
                Some((id, kind)) => {
                    known.insert(id, origin(kind));
                    queue.push_back(id);
                }
                None => {
                    for (&id, (_, kind, _)) in vertices {
                        known.entry(id).or_insert_with(|| origin(*kind));
                    }
                    break;
                }
            }
        }
    }
    let mut out = Vec::with_capacity(vertices.len());
    for (&id, (_, kind, _)) in vertices {
        out.push((id, known.remove(&id).unwrap_or_else(|| origin(*kind))));
    }
    Ok((out, vertices.len() - from_file))
}
