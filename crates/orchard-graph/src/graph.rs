//! The factor-graph model: typed variables (SE(2)/SE(3) poses, 2D/3D points) addressed by
//! external ids, factors with full information matrices and optional robust kernels, and the
//! set of fixed (anchored) variables.
//!
//! Follows the factor-graph formulation of F. Dellaert and M. Kaess, "Factor Graphs for Robot
//! Perception" (2017), and the graph-SLAM tutorial of G. Grisetti et al. (2010).

use crate::error::{GraphError, Result};
use crate::robust::RobustKernel;
use nalgebra::{Matrix2, Matrix3, Matrix6, Vector2, Vector3};
use orchard_core::{Iso2, Iso3};
use std::collections::HashMap;

/// An optimisation variable.
#[derive(Debug, Clone, PartialEq)]
pub enum Variable {
    /// Planar pose, tangent `(x, y, θ)`.
    Pose2(Iso2),
    /// Spatial pose, tangent `(ω, v)`.
    Pose3(Iso3),
    /// Planar point.
    Point2(Vector2<f64>),
    /// Spatial point.
    Point3(Vector3<f64>),
}

impl Variable {
    /// Tangent-space dimension.
    pub fn dim(&self) -> usize {
        match self {
            Self::Pose2(_) => 3,
            Self::Pose3(_) => 6,
            Self::Point2(_) => 2,
            Self::Point3(_) => 3,
        }
    }

    /// Applies the update `δ` (length [`Variable::dim`]): `x·exp(δ)` for poses, `x + δ` for points.
    pub fn retract(&mut self, d: &[f64]) {
        match self {
            Self::Pose2(p) => *p = orchard_core::se2::retract(p, &Vector3::from_column_slice(d)),
            Self::Pose3(p) => {
                *p = orchard_core::se3::retract(p, &nalgebra::Vector6::from_column_slice(d))
            }
            Self::Point2(p) => *p += Vector2::from_column_slice(d),
            Self::Point3(p) => *p += Vector3::from_column_slice(d),
        }
    }

    /// Whether this is a pose (as opposed to a point).
    pub fn is_pose(&self) -> bool {
        matches!(self, Self::Pose2(_) | Self::Pose3(_))
    }
}

/// The measurement model of a factor. Variable fields are internal indices into [`Graph`].
#[derive(Debug, Clone, PartialEq)]
pub enum FactorKind {
    /// SE(2) relative pose `z ≈ x_from⁻¹·x_to`; residual `log(z⁻¹·x_from⁻¹·x_to)`.
    BetweenSe2 {
        /// First pose.
        from: usize,
        /// Second pose.
        to: usize,
        /// Measured relative pose.
        z: Iso2,
        /// Information matrix in `(x, y, θ)` order.
        info: Matrix3<f64>,
    },
    /// SE(3) relative pose; residual `log(z⁻¹·x_from⁻¹·x_to)` in `(ω, v)` order.
    BetweenSe3 {
        /// First pose.
        from: usize,
        /// Second pose.
        to: usize,
        /// Measured relative pose.
        z: Iso3,
        /// Information matrix in `(ω, v)` order.
        info: Matrix6<f64>,
    },
    /// SE(2) prior; residual `log(z⁻¹·x)`.
    PriorSe2 {
        /// Pose.
        var: usize,
        /// Measured pose.
        z: Iso2,
        /// Information matrix in `(x, y, θ)` order.
        info: Matrix3<f64>,
    },
    /// SE(3) prior; residual `log(z⁻¹·x)` in `(ω, v)` order.
    PriorSe3 {
        /// Pose.
        var: usize,
        /// Measured pose.
        z: Iso3,
        /// Information matrix in `(ω, v)` order.
        info: Matrix6<f64>,
    },
    /// 2D point seen from an SE(2) pose: residual `R⁻¹(p − t) − z` (g2o `EDGE_SE2_XY`).
    PointSe2 {
        /// Observing pose.
        pose: usize,
        /// Observed point.
        point: usize,
        /// Point in the pose frame.
        z: Vector2<f64>,
        /// Information matrix.
        info: Matrix2<f64>,
    },
    /// Range and bearing to a 2D point: residual `(wrap(bearing(q) − b), |q| − r)` with
    /// `q = R⁻¹(p − t)` (GTSAM's `BearingRangeFactor2D` order).
    RangeBearing2 {
        /// Observing pose.
        pose: usize,
        /// Observed point.
        point: usize,
        /// Measured bearing (rad).
        bearing: f64,
        /// Measured range.
        range: f64,
        /// Information matrix in `(bearing, range)` order.
        info: Matrix2<f64>,
    },
    /// 3D point seen from an SE(3) pose: residual `R⁻¹(p − t) − z`.
    PointSe3 {
        /// Observing pose.
        pose: usize,
        /// Observed point.
        point: usize,
        /// Point in the pose frame.
        z: Vector3<f64>,
        /// Information matrix.
        info: Matrix3<f64>,
    },
}

impl FactorKind {
    /// Internal indices of the variables the factor connects (one or two).
    pub fn vars(&self) -> (usize, Option<usize>) {
        match *self {
            Self::BetweenSe2 { from, to, .. } | Self::BetweenSe3 { from, to, .. } => {
                (from, Some(to))
            }
            Self::PriorSe2 { var, .. } | Self::PriorSe3 { var, .. } => (var, None),
            Self::PointSe2 { pose, point, .. }
            | Self::RangeBearing2 { pose, point, .. }
            | Self::PointSe3 { pose, point, .. } => (pose, Some(point)),
        }
    }

    /// Residual dimension.
    pub fn dim(&self) -> usize {
        match self {
            Self::BetweenSe2 { .. } | Self::PriorSe2 { .. } | Self::PointSe3 { .. } => 3,
            Self::BetweenSe3 { .. } | Self::PriorSe3 { .. } => 6,
            Self::PointSe2 { .. } | Self::RangeBearing2 { .. } => 2,
        }
    }

    /// The same factor on other variables: each index `i` becomes `map(i)`.
    fn remapped(&self, map: impl Fn(usize) -> usize) -> Self {
        let mut f = self.clone();
        match &mut f {
            Self::BetweenSe2 { from, to, .. } | Self::BetweenSe3 { from, to, .. } => {
                *from = map(*from);
                *to = map(*to);
            }
            Self::PriorSe2 { var, .. } | Self::PriorSe3 { var, .. } => *var = map(*var),
            Self::PointSe2 { pose, point, .. }
            | Self::RangeBearing2 { pose, point, .. }
            | Self::PointSe3 { pose, point, .. } => {
                *pose = map(*pose);
                *point = map(*point);
            }
        }
        f
    }

    /// Whether the information matrix is symmetric positive definite and everything is finite.
    fn check(&self) -> std::result::Result<(), &'static str> {
        fn spd<const D: usize>(m: &nalgebra::SMatrix<f64, D, D>) -> bool {
            m.iter().all(|v| v.is_finite())
                && (m - m.transpose()).amax() <= 1e-9 * m.amax().max(1.0)
                && m.cholesky().is_some()
        }
        let (finite, ok) = match self {
            Self::BetweenSe2 { z, info, .. } | Self::PriorSe2 { z, info, .. } => (
                z.translation.vector.iter().all(|v| v.is_finite())
                    && z.rotation.angle().is_finite(),
                spd(info),
            ),
            Self::BetweenSe3 { z, info, .. } | Self::PriorSe3 { z, info, .. } => (
                z.translation
                    .vector
                    .iter()
                    .chain(z.rotation.coords.iter())
                    .all(|v| v.is_finite()),
                spd(info),
            ),
            Self::PointSe2 { z, info, .. } => (z.iter().all(|v| v.is_finite()), spd(info)),
            Self::RangeBearing2 {
                bearing,
                range,
                info,
                ..
            } => (bearing.is_finite() && range.is_finite(), spd(info)),
            Self::PointSe3 { z, info, .. } => (z.iter().all(|v| v.is_finite()), spd(info)),
        };
        if !finite {
            Err("non-finite measurement")
        } else if !ok {
            Err("information matrix is not positive definite")
        } else {
            Ok(())
        }
    }
}

/// A factor: measurement model plus optional robust kernel.
#[derive(Debug, Clone, PartialEq)]
pub struct Factor {
    /// Measurement model.
    pub kind: FactorKind,
    /// Robust kernel, if any.
    pub kernel: Option<RobustKernel>,
}

/// A factor graph with its current estimate.
#[derive(Debug, Clone, Default)]
pub struct Graph {
    ids: Vec<u64>,
    values: Vec<Variable>,
    fixed: Vec<bool>,
    factors: Vec<Factor>,
    index: HashMap<u64, usize>,
}

impl Graph {
    /// An empty graph.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a variable with external id `id`; returns its internal index.
    pub fn add_variable(&mut self, id: u64, v: Variable) -> Result<usize> {
        if self.index.contains_key(&id) {
            return Err(GraphError::BadVariable {
                context: format!("vertex {id}"),
                msg: "duplicate vertex id".into(),
            });
        }
        let finite = match &v {
            Variable::Pose2(p) => {
                p.translation.vector.iter().all(|x| x.is_finite()) && p.rotation.angle().is_finite()
            }
            Variable::Pose3(p) => p
                .translation
                .vector
                .iter()
                .chain(p.rotation.coords.iter())
                .all(|x| x.is_finite()),
            Variable::Point2(p) => p.iter().all(|x| x.is_finite()),
            Variable::Point3(p) => p.iter().all(|x| x.is_finite()),
        };
        if !finite {
            return Err(GraphError::NonFinite {
                context: format!("vertex {id}"),
            });
        }
        let i = self.values.len();
        self.ids.push(id);
        self.values.push(v);
        self.fixed.push(false);
        self.index.insert(id, i);
        Ok(i)
    }

    /// Adds a factor after checking variable indices/types, finiteness and that the information
    /// matrix is symmetric positive definite; returns its index.
    pub fn add_factor(&mut self, f: Factor) -> Result<usize> {
        let ctx = || format!("factor {}", self.factors.len());
        let (a, b) = f.kind.vars();
        for v in std::iter::once(a).chain(b) {
            if v >= self.values.len() {
                return Err(GraphError::BadVariable {
                    context: ctx(),
                    msg: format!("unknown variable index {v}"),
                });
            }
        }
        let ty = |i: usize| &self.values[i];
        let types_ok = match &f.kind {
            FactorKind::BetweenSe2 { from, to, .. } => {
                matches!(ty(*from), Variable::Pose2(_)) && matches!(ty(*to), Variable::Pose2(_))
            }
            FactorKind::BetweenSe3 { from, to, .. } => {
                matches!(ty(*from), Variable::Pose3(_)) && matches!(ty(*to), Variable::Pose3(_))
            }
            FactorKind::PriorSe2 { var, .. } => matches!(ty(*var), Variable::Pose2(_)),
            FactorKind::PriorSe3 { var, .. } => matches!(ty(*var), Variable::Pose3(_)),
            FactorKind::PointSe2 { pose, point, .. }
            | FactorKind::RangeBearing2 { pose, point, .. } => {
                matches!(ty(*pose), Variable::Pose2(_)) && matches!(ty(*point), Variable::Point2(_))
            }
            FactorKind::PointSe3 { pose, point, .. } => {
                matches!(ty(*pose), Variable::Pose3(_)) && matches!(ty(*point), Variable::Point3(_))
            }
        };
        if !types_ok {
            return Err(GraphError::BadVariable {
                context: ctx(),
                msg: "variable types do not match the factor".into(),
            });
        }
        if b == Some(a) {
            return Err(GraphError::BadVariable {
                context: ctx(),
                msg: "factor connects a variable to itself".into(),
            });
        }
        if let Some(k) = f.kernel {
            let width = match k {
                RobustKernel::Huber(w) | RobustKernel::Cauchy(w) => w,
            };
            if !(width.is_finite() && width > 0.0) {
                return Err(GraphError::BadVariable {
                    context: ctx(),
                    msg: "robust kernel width must be positive".into(),
                });
            }
        }
        match f.kind.check() {
            Ok(()) => {}
            Err("non-finite measurement") => return Err(GraphError::NonFinite { context: ctx() }),
            Err(_) => return Err(GraphError::NotPositiveDefinite { context: ctx() }),
        }
        self.factors.push(f);
        Ok(self.factors.len() - 1)
    }

    /// Marks the variable with external id `id` as fixed (held constant).
    pub fn fix(&mut self, id: u64) -> Result<()> {
        let i = self.index_of(id).ok_or_else(|| GraphError::BadVariable {
            context: format!("vertex {id}"),
            msg: "cannot fix an unknown vertex".into(),
        })?;
        self.fixed[i] = true;
        Ok(())
    }

    /// The part of the graph that moves when only the variables marked in `free` (by internal
    /// index; fixed ones stay fixed) may: those variables, every factor on at least one of
    /// them, and the factors' other variables, held fixed. Optimising it costs what the moving
    /// part costs, however large the rest of the graph (a sliding window over a long drive).
    /// Returns the subgraph and, for each of its variables, the internal index in `self`; see
    /// [`Graph::update_from`].
    pub fn subgraph(&self, free: &[bool]) -> Result<(Graph, Vec<usize>)> {
        if free.len() != self.values.len() {
            return Err(GraphError::BadVariable {
                context: "subgraph".into(),
                msg: format!(
                    "{} free flags for {} variables",
                    free.len(),
                    self.values.len()
                ),
            });
        }
        let moves = |i: usize| free[i] && !self.fixed[i];
        let mut sub = Graph::new();
        let mut to_sub: HashMap<usize, usize> = HashMap::new();
        let mut parent: Vec<usize> = Vec::new();
        for f in &self.factors {
            let (a, b) = f.kind.vars();
            if !(moves(a) || b.is_some_and(moves)) {
                continue;
            }
            for v in std::iter::once(a).chain(b) {
                if let std::collections::hash_map::Entry::Vacant(e) = to_sub.entry(v) {
                    let i = sub.add_variable(self.ids[v], self.values[v].clone())?;
                    sub.fixed[i] = !moves(v);
                    e.insert(i);
                    parent.push(v);
                }
            }
            sub.factors.push(Factor {
                kind: f.kind.remapped(|v| to_sub[&v]),
                kernel: f.kernel,
            });
        }
        Ok((sub, parent))
    }

    /// Takes the estimate of the free variables of `sub`, a [`Graph::subgraph`] of this graph
    /// whose variables are at `parent` here.
    pub fn update_from(&mut self, sub: &Graph, parent: &[usize]) -> Result<()> {
        if parent.len() != sub.values.len() || parent.iter().any(|&p| p >= self.values.len()) {
            return Err(GraphError::BadVariable {
                context: "subgraph".into(),
                msg: "does not match this graph".into(),
            });
        }
        for (i, &p) in parent.iter().enumerate() {
            if !sub.fixed[i] {
                if std::mem::discriminant(&sub.values[i]) != std::mem::discriminant(&self.values[p])
                {
                    return Err(GraphError::BadVariable {
                        context: format!("vertex {}", self.ids[p]),
                        msg: "variable type differs from the subgraph's".into(),
                    });
                }
                self.values[p] = sub.values[i].clone();
            }
        }
        Ok(())
    }

    /// Internal index of external id `id`.
    pub fn index_of(&self, id: u64) -> Option<usize> {
        self.index.get(&id).copied()
    }

    /// External id of internal index `i`.
    pub fn id(&self, i: usize) -> u64 {
        self.ids[i]
    }

    /// All variables (current estimate), by internal index.
    pub fn values(&self) -> &[Variable] {
        &self.values
    }

    /// Mutable access to the current estimate (types must be preserved).
    pub(crate) fn values_mut(&mut self) -> &mut [Variable] {
        &mut self.values
    }

    /// Replaces the whole estimate (must have the same length and types).
    pub fn set_values(&mut self, v: Vec<Variable>) -> Result<()> {
        if v.len() != self.values.len()
            || v.iter()
                .zip(&self.values)
                .any(|(a, b)| std::mem::discriminant(a) != std::mem::discriminant(b))
        {
            return Err(GraphError::BadVariable {
                context: "estimate".into(),
                msg: "does not match the graph's variables".into(),
            });
        }
        self.values = v;
        Ok(())
    }

    /// Fixed flags by internal index.
    pub fn fixed(&self) -> &[bool] {
        &self.fixed
    }

    /// All factors.
    pub fn factors(&self) -> &[Factor] {
        &self.factors
    }

    /// Sets the robust kernel of every factor accepted by `select`.
    pub fn set_kernel(
        &mut self,
        kernel: Option<RobustKernel>,
        mut select: impl FnMut(&Factor) -> bool,
    ) {
        for f in &mut self.factors {
            if select(f) {
                f.kernel = kernel;
            }
        }
    }

    /// Number of variables.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// Whether the graph has no variables.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// Number of pose variables.
    pub fn num_poses(&self) -> usize {
        self.values.iter().filter(|v| v.is_pose()).count()
    }

    /// Whether any factor is a prior.
    pub fn has_prior(&self) -> bool {
        self.factors.iter().any(|f| {
            matches!(
                f.kind,
                FactorKind::PriorSe2 { .. } | FactorKind::PriorSe3 { .. }
            )
        })
    }

    /// Fixes the first pose (smallest id) when the graph has neither fixed variables nor priors,
    /// removing the gauge freedom. Returns the id fixed, if any.
    pub fn anchor_if_needed(&mut self) -> Option<u64> {
        if self.fixed.iter().any(|&f| f) || self.has_prior() {
            return None;
        }
        let i = (0..self.len())
            .filter(|&i| self.values[i].is_pose())
            .min_by_key(|&i| self.ids[i])?;
        self.fixed[i] = true;
        Some(self.ids[i])
    }

    /// Checks that every free variable is connected through factors to a fixed variable or a
    /// prior factor (otherwise the problem has an unconstrained gauge).
    pub fn check_connected(&self) -> Result<()> {
        let n = self.len();
        let mut parent: Vec<usize> = (0..n).collect();
        fn find(p: &mut [usize], mut x: usize) -> usize {
            while p[x] != x {
                p[x] = p[p[x]];
                x = p[x];
            }
            x
        }
        let mut anchored = self.fixed.clone();
        for f in &self.factors {
            match f.kind.vars() {
                (a, Some(b)) => {
                    let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
                    parent[ra] = rb;
                }
                (a, None) => anchored[a] = true,
            }
        }
        let mut root_anchored = vec![false; n];
        for (i, _) in anchored.iter().enumerate().filter(|(_, &a)| a) {
            let r = find(&mut parent, i);
            root_anchored[r] = true;
        }
        let mut bad_roots = std::collections::BTreeSet::new();
        let mut unanchored = 0;
        let mut example = None;
        for i in 0..n {
            let r = find(&mut parent, i);
            if !root_anchored[r] {
                unanchored += 1;
                bad_roots.insert(r);
                example = Some(example.map_or(self.ids[i], |e: u64| e.min(self.ids[i])));
            }
        }
        match example {
            None => Ok(()),
            Some(example) => Err(GraphError::Disconnected {
                unanchored,
                components: bad_roots.len(),
                example,
            }),
        }
    }
}
