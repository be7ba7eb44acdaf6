//! Robust kernels (M-estimators) for outlier-tolerant least squares, applied to the squared
//! Mahalanobis norm `s = eᵀΩe` of a factor's residual.
//!
//! A kernel replaces `s` by `ρ(s)` in the cost and is minimised by iteratively reweighted least
//! squares with weight `w = ρ'(s)` on that factor's normal-equation block. With this scaling
//! `½·ρ(s)` equals GTSAM's `mEstimator::loss(√s)`, so robust costs compare with GTSAM's
//! `graph.error`. See Z. Zhang, "Parameter estimation techniques: a tutorial with application to
//! conic fitting" (1997), and the g2o robust-kernel conventions (Kümmerle et al., ICRA 2011).

/// A robust kernel with its width parameter `k` (in units of the whitened residual norm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RobustKernel {
    /// Huber: quadratic for `√s ≤ k`, linear beyond.
    Huber(f64),
    /// Cauchy (Lorentzian): `k²·ln(1 + s/k²)`.
    Cauchy(f64),
}

impl RobustKernel {
    /// Parses `huber:K` or `cauchy:K` (K > 0).
    pub fn parse(s: &str) -> Option<Self> {
        let (name, k) = s.split_once(':')?;
        let k: f64 = k.trim().parse().ok()?;
        if !(k.is_finite() && k > 0.0) {
            return None;
        }
        match name.trim().to_ascii_lowercase().as_str() {
            "huber" => Some(Self::Huber(k)),
            "cauchy" => Some(Self::Cauchy(k)),
            _ => None,
        }
    }

    /// Robustified squared error `ρ(s)`.
    pub fn rho(&self, s: f64) -> f64 {
        match *self {
            Self::Huber(k) => {
                if s <= k * k {
                    s
                } else {
                    2.0 * k * s.sqrt() - k * k
                }
            }
            Self::Cauchy(k) => k * k * (s / (k * k)).ln_1p(),
        }
    }

    /// IRLS weight `ρ'(s)`, in `(0, 1]`.
    pub fn weight(&self, s: f64) -> f64 {
        match *self {
            Self::Huber(k) => {
                if s <= k * k {
                    1.0
                } else {
                    k / s.sqrt()
                }
            }
            Self::Cauchy(k) => 1.0 / (1.0 + s / (k * k)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weight_is_derivative_of_rho() {
        for kern in [RobustKernel::Huber(1.3), RobustKernel::Cauchy(0.7)] {
            for s in [0.01, 0.5, 1.0, 4.0, 30.0] {
                let h = 1e-6 * s;
                let num = (kern.rho(s + h) - kern.rho(s - h)) / (2.0 * h);
                assert!((num - kern.weight(s)).abs() < 1e-6, "{kern:?} s={s}");
            }
        }
    }

    #[test]
    fn parse_kernels() {
        assert_eq!(
            RobustKernel::parse("huber:1.5"),
            Some(RobustKernel::Huber(1.5))
        );
        assert_eq!(
            RobustKernel::parse("Cauchy:2"),
            Some(RobustKernel::Cauchy(2.0))
        );
        assert_eq!(RobustKernel::parse("huber:-1"), None);
        assert_eq!(RobustKernel::parse("tukey:1"), None);
    }
}
