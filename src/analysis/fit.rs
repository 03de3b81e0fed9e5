//! What a least-squares fit needs around its optimiser: bounded parameters
//! mapped to the unit cube (linearly or logarithmically), and the local
//! statistics of a fitted point from a finite-difference Jacobian of its
//! residuals (Gauss–Newton covariance, sensitivities).
//!
//! Pure: no model, no optimiser, no I/O.

use nalgebra::{DMatrix, DVector};

/// How a parameter is searched between its bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scale {
    Linear,
    /// Uniform in `ln θ`; bounds must be positive.
    Log,
}

/// A bounded parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    pub min: f64,
    pub max: f64,
    pub scale: Scale,
}

impl Bounds {
    /// The search coordinate `q` of a value: `θ` or `ln θ`.
    pub fn q(&self, theta: f64) -> f64 {
        match self.scale {
            Scale::Linear => theta,
            Scale::Log => theta.ln(),
        }
    }

    fn q_range(&self) -> (f64, f64) {
        (self.q(self.min), self.q(self.max))
    }

    /// The unit-cube coordinate of a value (0 at `min`, 1 at `max`).
    pub fn to_unit(&self, theta: f64) -> f64 {
        let (a, b) = self.q_range();
        (self.q(theta) - a) / (b - a)
    }

    /// The value at unit coordinate `u`, clamped to the bounds.
    pub fn from_unit(&self, u: f64) -> f64 {
        // The bounds themselves exactly, not `exp(ln max)`.
        if !(u > 0.0) {
            return self.min;
        }
        if u >= 1.0 {
            return self.max;
        }
        let (a, b) = self.q_range();
        let q = a + u.clamp(0.0, 1.0) * (b - a);
        let theta = match self.scale {
            Scale::Linear => q,
            Scale::Log => q.exp(),
        };
        theta.clamp(self.min, self.max)
    }

    /// `dq / du`: the search coordinate per unit coordinate.
    pub fn q_per_unit(&self) -> f64 {
        let (a, b) = self.q_range();
        b - a
    }
}

/// The local statistics of a fitted point.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalFit {
    /// Approximate standard error of each parameter in its own unit (for a
    /// log parameter: `θ·σ(ln θ)`); `None` where the Jacobian is rank
    /// deficient or there are no more residuals than parameters.
    pub std_error: Vec<Option<f64>>,
    /// `‖∂r/∂q_j‖`: how strongly the residuals respond to the parameter per
    /// unit of its search coordinate (per e-fold for a log parameter).
    pub sensitivity: Vec<f64>,
    /// Residual variance `Σr² / (N − p)`, `None` if `N ≤ p`.
    pub residual_variance: Option<f64>,
}

/// Gauss–Newton statistics from the residuals `r` at the fit and the
/// Jacobian `jac[i][j] = ∂r_i/∂q_j` in search coordinates; `theta` the
/// fitted values and `scales` their scales.
pub fn local_fit(r: &[f64], jac: &[Vec<f64>], theta: &[f64], scales: &[Scale]) -> LocalFit {
    let (n, p) = (r.len(), theta.len());
    let j = DMatrix::from_fn(n, p, |i, k| jac.get(i).and_then(|row| row.get(k)).copied().unwrap_or(0.0));
    let sensitivity: Vec<f64> = (0..p).map(|k| j.column(k).norm()).collect();
    let residual_variance = (n > p).then(|| DVector::from_row_slice(r).norm_squared() / (n - p) as f64);
    let jtj = j.transpose() * &j;
    // A relative pivot threshold: singular values below 1e-10 of the largest
    // mean the parameter is not determined by these residuals.
    let svd = jtj.clone().svd(true, true);
    let smax = svd.singular_values.iter().copied().fold(0.0, f64::max);
    let well_posed = smax > 0.0 && svd.singular_values.iter().all(|s| *s > 1e-10 * smax);
    let cov = match (residual_variance, well_posed) {
        (Some(s2), true) => jtj.try_inverse().map(|inv| inv * s2),
        _ => None,
    };
    let std_error = (0..p)
        .map(|k| {
            let c = cov.as_ref()?;
            let sq = c[(k, k)].max(0.0).sqrt();
            Some(match scales[k] {
                Scale::Linear => sq,
                Scale::Log => theta[k] * sq,
            })
        })
        .collect();
    LocalFit { std_error, sensitivity, residual_variance }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_coordinates_round_trip_and_clamp() {
        let log = Bounds { min: 10.0, max: 1000.0, scale: Scale::Log };
        assert!((log.to_unit(100.0) - 0.5).abs() < 1e-12);
        assert!((log.from_unit(0.5) - 100.0).abs() < 1e-9);
        assert_eq!((log.from_unit(-1.0), log.from_unit(2.0)), (10.0, 1000.0));
        let lin = Bounds { min: -1.0, max: 3.0, scale: Scale::Linear };
        assert_eq!((lin.to_unit(1.0), lin.from_unit(0.25), lin.q_per_unit()), (0.5, 0.0, 4.0));
    }

    #[test]
    fn a_straight_line_fit_gives_the_textbook_standard_error() {
        // r_i = a·x_i − y_i with noise; for y = a x the slope's error is
        // sqrt(s² / Σx²).
        let x = [1.0, 2.0, 3.0, 4.0];
        let noise = [0.1, -0.2, 0.15, -0.05];
        let r: Vec<f64> = noise.to_vec();
        let jac: Vec<Vec<f64>> = x.iter().map(|x| vec![*x]).collect();
        let f = local_fit(&r, &jac, &[2.0], &[Scale::Linear]);
        let s2 = noise.iter().map(|e| e * e).sum::<f64>() / 3.0;
        assert!((f.std_error[0].unwrap() - (s2 / 30.0).sqrt()).abs() < 1e-12);
        assert!((f.sensitivity[0] - 30f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn an_undetermined_parameter_has_no_standard_error() {
        let jac = vec![vec![1.0, 0.0], vec![2.0, 0.0], vec![3.0, 0.0]];
        let f = local_fit(&[0.1, 0.2, 0.3], &jac, &[1.0, 5.0], &[Scale::Linear, Scale::Log]);
        assert_eq!(f.std_error, vec![None, None]);
        assert_eq!(f.sensitivity[1], 0.0);
        let exact = local_fit(&[0.0], &[vec![1.0]], &[1.0], &[Scale::Linear]);
        assert_eq!((exact.std_error[0], exact.residual_variance), (None, None), "N = p");
    }

    #[test]
    fn a_log_parameter_error_is_relative() {
        let jac = vec![vec![1.0], vec![1.0], vec![1.0]];
        let f = local_fit(&[0.1, -0.1, 0.0], &jac, &[50.0], &[Scale::Log]);
        let sq = (0.02f64 / 2.0 / 3.0).sqrt();
        assert!((f.std_error[0].unwrap() - 50.0 * sq).abs() < 1e-12);
    }
}
