//! Writer for the g2o text format (the tags [`super::read`] understands), with atomic file
//! replacement (write to a temporary name in the same directory, then rename).
//!
//! SE(3) information matrices are permuted back from this crate's (rotation, translation) order
//! to g2o's (translation, rotation). Numbers are printed with the shortest representation that
//! round-trips exactly. Priors and range-bearing factors have no g2o tag and are omitted with a
//! comment line.

use super::read::swap_blocks;
use crate::error::{GraphError, Result};
use crate::graph::{FactorKind, Graph, Variable};
use nalgebra::SMatrix;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;

fn upper<const D: usize>(out: &mut String, m: &SMatrix<f64, D, D>) {
    for r in 0..D {
        for c in r..D {
            let _ = write!(out, " {}", m[(r, c)]);
        }
    }
}

/// Serialises `graph` (current estimate, factors and `FIX` lines) as g2o text.
pub fn to_g2o_string(graph: &Graph) -> String {
    let mut out = String::new();
    if graph
        .factors()
        .iter()
        .any(|f| matches!(f.kind, FactorKind::PointSe3 { .. }))
    {
        out.push_str("PARAMS_SE3OFFSET 0 0 0 0 0 0 0 1\n");
    }
    let mut order: Vec<usize> = (0..graph.len()).collect();
    order.sort_by_key(|&i| graph.id(i));
    for &i in &order {
        let id = graph.id(i);
        match &graph.values()[i] {
            Variable::Pose2(p) => {
                let _ = writeln!(
                    out,
                    "VERTEX_SE2 {id} {} {} {}",
                    p.translation.x,
                    p.translation.y,
                    p.rotation.angle()
                );
            }
            Variable::Pose3(p) => {
                let (t, q) = (p.translation.vector, p.rotation.coords);
                let _ = writeln!(
                    out,
                    "VERTEX_SE3:QUAT {id} {} {} {} {} {} {} {}",
                    t.x, t.y, t.z, q[0], q[1], q[2], q[3]
                );
            }
            Variable::Point2(p) => {
                let _ = writeln!(out, "VERTEX_XY {id} {} {}", p.x, p.y);
            }
            Variable::Point3(p) => {
                let _ = writeln!(out, "VERTEX_TRACKXYZ {id} {} {} {}", p.x, p.y, p.z);
            }
        }
    }
    let mut omitted = 0;
    for f in graph.factors() {
        let (a, b) = f.kind.vars();
        let ia = graph.id(a);
        let ib = b.map(|b| graph.id(b)).unwrap_or(0);
        match &f.kind {
            FactorKind::BetweenSe2 { z, info, .. } => {
                let _ = write!(
                    out,
                    "EDGE_SE2 {ia} {ib} {} {} {}",
                    z.translation.x,
                    z.translation.y,
                    z.rotation.angle()
                );
                upper(&mut out, info);
            }
            FactorKind::BetweenSe3 { z, info, .. } => {
                let (t, q) = (z.translation.vector, z.rotation.coords);
                let _ = write!(
                    out,
                    "EDGE_SE3:QUAT {ia} {ib} {} {} {} {} {} {} {}",
                    t.x, t.y, t.z, q[0], q[1], q[2], q[3]
                );
                upper(&mut out, &swap_blocks(info));
            }
            FactorKind::PointSe2 { z, info, .. } => {
                let _ = write!(out, "EDGE_SE2_XY {ia} {ib} {} {}", z.x, z.y);
                upper(&mut out, info);
            }
            FactorKind::PointSe3 { z, info, .. } => {
                let _ = write!(out, "EDGE_SE3_TRACKXYZ {ia} {ib} 0 {} {} {}", z.x, z.y, z.z);
                upper(&mut out, info);
            }
            FactorKind::PriorSe2 { .. }
            | FactorKind::PriorSe3 { .. }
            | FactorKind::RangeBearing2 { .. } => {
                omitted += 1;
                continue;
            }
        }
        out.push('\n');
    }
    let fixed: Vec<String> = order
        .iter()
        .filter(|&&i| graph.fixed()[i])
        .map(|&i| graph.id(i).to_string())
        .collect();
    if !fixed.is_empty() {
        let _ = writeln!(out, "FIX {}", fixed.join(" "));
    }
    if omitted > 0 {
        let _ = writeln!(
            out,
            "# {omitted} factor(s) without a g2o tag (priors, range-bearing) omitted"
        );
    }
    out
}

/// Writes `graph` to `path` atomically: a temporary file next to it is written, flushed and
/// renamed into place, so readers never see a partial file.
pub fn write_g2o(graph: &Graph, path: &Path) -> Result<()> {
    let io = |source| GraphError::Io {
        path: path.display().to_string(),
        source,
    };
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "graph.g2o".into());
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(to_g2o_string(graph).as_bytes())?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(io)
}
