//! Dispatch from [`FactorKind`] to the typed SE(2)/SE(3) measurement models: squared Mahalanobis
//! error `s = eᵀΩe` and linearisation `(e, Jᵢ, Jⱼ)` handed to a `Sink` with compile-time block
//! sizes (so normal-equation assembly works on fixed-size nalgebra blocks).

pub mod se2;
pub mod se3;

use crate::graph::{FactorKind, Variable};
use nalgebra::{SMatrix, SVector};

/// Receives linearised factors: residual, Jacobians and information matrix.
pub(crate) trait Sink {
    /// A factor on one variable.
    fn unary<const R: usize, const D: usize>(
        &mut self,
        e: &SVector<f64, R>,
        j: &SMatrix<f64, R, D>,
        info: &SMatrix<f64, R, R>,
    );
    /// A factor on two variables (in the order of [`FactorKind::vars`]).
    fn binary<const R: usize, const D1: usize, const D2: usize>(
        &mut self,
        e: &SVector<f64, R>,
        j1: &SMatrix<f64, R, D1>,
        j2: &SMatrix<f64, R, D2>,
        info: &SMatrix<f64, R, R>,
    );
}

fn quad<const R: usize>(e: &SVector<f64, R>, info: &SMatrix<f64, R, R>) -> f64 {
    (e.transpose() * info * e)[(0, 0)]
}

/// Squared Mahalanobis error `eᵀΩe` of a factor at `v`; `None` when the variable types do not
/// match the factor (prevented by [`crate::Graph::add_factor`]).
pub(crate) fn squared_error(kind: &FactorKind, v: &[Variable]) -> Option<f64> {
    use FactorKind as K;
    use Variable as V;
    Some(match kind {
        K::BetweenSe2 { from, to, z, info } => match (v.get(*from)?, v.get(*to)?) {
            (V::Pose2(a), V::Pose2(b)) => quad(&se2::between_residual(a, b, z), info),
            _ => return None,
        },
        K::BetweenSe3 { from, to, z, info } => match (v.get(*from)?, v.get(*to)?) {
            (V::Pose3(a), V::Pose3(b)) => quad(&se3::between_residual(a, b, z), info),
            _ => return None,
        },
        K::PriorSe2 { var, z, info } => match v.get(*var)? {
            V::Pose2(a) => quad(&se2::prior_residual(a, z), info),
            _ => return None,
        },
        K::PriorSe3 { var, z, info } => match v.get(*var)? {
            V::Pose3(a) => quad(&se3::prior_residual(a, z), info),
            _ => return None,
        },
        K::PointSe2 {
            pose,
            point,
            z,
            info,
        } => match (v.get(*pose)?, v.get(*point)?) {
            (V::Pose2(a), V::Point2(p)) => quad(&se2::point_residual(a, p, z), info),
            _ => return None,
        },
        K::RangeBearing2 {
            pose,
            point,
            bearing,
            range,
            info,
        } => match (v.get(*pose)?, v.get(*point)?) {
            (V::Pose2(a), V::Point2(p)) => {
                quad(&se2::range_bearing_residual(a, p, *bearing, *range), info)
            }
            _ => return None,
        },
        K::PointSe3 {
            pose,
            point,
            z,
            info,
        } => match (v.get(*pose)?, v.get(*point)?) {
            (V::Pose3(a), V::Point3(p)) => quad(&se3::point_residual(a, p, z), info),
            _ => return None,
        },
    })
}

/// Linearises a factor at `v` into `sink`; returns `false` on a variable-type mismatch.
pub(crate) fn linearize(kind: &FactorKind, v: &[Variable], sink: &mut impl Sink) -> bool {
    use FactorKind as K;
    use Variable as V;
    let get = |i: usize| v.get(i);
    match kind {
        K::BetweenSe2 { from, to, z, info } => match (get(*from), get(*to)) {
            (Some(V::Pose2(a)), Some(V::Pose2(b))) => {
                let (e, ja, jb) = se2::between(a, b, z);
                sink.binary(&e, &ja, &jb, info);
            }
            _ => return false,
        },
        K::BetweenSe3 { from, to, z, info } => match (get(*from), get(*to)) {
            (Some(V::Pose3(a)), Some(V::Pose3(b))) => {
                let (e, ja, jb) = se3::between(a, b, z);
                sink.binary(&e, &ja, &jb, info);
            }
            _ => return false,
        },
        K::PriorSe2 { var, z, info } => match get(*var) {
            Some(V::Pose2(a)) => {
                let (e, j) = se2::prior(a, z);
                sink.unary(&e, &j, info);
            }
            _ => return false,
        },
        K::PriorSe3 { var, z, info } => match get(*var) {
            Some(V::Pose3(a)) => {
                let (e, j) = se3::prior(a, z);
                sink.unary(&e, &j, info);
            }
            _ => return false,
        },
        K::PointSe2 {
            pose,
            point,
            z,
            info,
        } => match (get(*pose), get(*point)) {
            (Some(V::Pose2(a)), Some(V::Point2(p))) => {
                let (e, ja, jb) = se2::point(a, p, z);
                sink.binary(&e, &ja, &jb, info);
            }
            _ => return false,
        },
        K::RangeBearing2 {
            pose,
            point,
            bearing,
            range,
            info,
        } => match (get(*pose), get(*point)) {
            (Some(V::Pose2(a)), Some(V::Point2(p))) => {
                let (e, ja, jb) = se2::range_bearing(a, p, *bearing, *range);
                sink.binary(&e, &ja, &jb, info);
            }
            _ => return false,
        },
        K::PointSe3 {
            pose,
            point,
            z,
            info,
        } => match (get(*pose), get(*point)) {
            (Some(V::Pose3(a)), Some(V::Point3(p))) => {
                let (e, ja, jb) = se3::point(a, p, z);
                sink.binary(&e, &ja, &jb, info);
            }
            _ => return false,
        },
    }
    true
}

#[cfg(test)]
pub(crate) mod fd {
    //! Central finite differences of residual functions in the tangent space, for tests.
    use nalgebra::{DVector, SMatrix, SVector, Vector2, Vector3, Vector6};
    use orchard_core::{Iso2, Iso3};

    pub fn perturb_pose2(x: &Iso2, d: &DVector<f64>) -> Iso2 {
        orchard_core::se2::retract(x, &Vector3::from_column_slice(d.as_slice()))
    }
    pub fn perturb_pose3(x: &Iso3, d: &DVector<f64>) -> Iso3 {
        orchard_core::se3::retract(x, &Vector6::from_column_slice(d.as_slice()))
    }
    pub fn perturb_point2(p: &Vector2<f64>, d: &DVector<f64>) -> Vector2<f64> {
        p + Vector2::from_column_slice(d.as_slice())
    }
    pub fn perturb_point3(p: &Vector3<f64>, d: &DVector<f64>) -> Vector3<f64> {
        p + Vector3::from_column_slice(d.as_slice())
    }

    /// Asserts that `j` matches the numerical Jacobian of `f` at δ = 0.
    pub fn check_jac<const R: usize, const D: usize>(
        j: &SMatrix<f64, R, D>,
        f: impl Fn(&DVector<f64>) -> SVector<f64, R>,
        dim: usize,
    ) {
        let h = 1e-6;
        for k in 0..dim {
            let mut d = DVector::zeros(dim);
            d[k] = h;
            let plus = f(&d);
            d[k] = -h;
            let minus = f(&d);
            let num = (plus - minus) / (2.0 * h);
            let err = (num - j.column(k)).norm();
            assert!(
                err < 1e-6,
                "column {k}: numeric {num:?} analytic {:?}",
                j.column(k)
            );
        }
    }
}
