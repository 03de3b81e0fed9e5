//! Cab pitch and roll accelerations from four floor sensors (MODEL.md §9).
//!
//! Two methods: the exact pair formulas (corrected eq. 37), and a
//! least-squares rigid-plane fit `a = heave + x·φ̈ + y·θ̈` whose residual
//! flags a faulty sensor or a flexing floor. Sensor positions are data
//! (from `rig/`), never constants here. Per-sample calls allocate nothing.

/// Sensor position in cab coordinates (x rearward, y toward side 2), m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorXY {
    pub x_m: f64,
    pub y_m: f64,
}

/// The layout of four sensors from their `[x, y]` positions, m (as
/// `model::dynamics::Geometry::floor_sensor_xy_m` gives them).
pub fn sensors_at(xy_m: [[f64; 2]; 4]) -> [SensorXY; 4] {
    xy_m.map(|[x_m, y_m]| SensorXY { x_m, y_m })
}

/// Why a sensor layout cannot resolve pitch and roll.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum KinematicsError {
    #[error("sensors {a} and {b} must share y for the pitch pair and differ in x")]
    BadPitchPair { a: usize, b: usize },
    #[error("sensors {a} and {b} must share x for the roll pair and differ in y")]
    BadRollPair { a: usize, b: usize },
    #[error("the four sensors are collinear: a plane cannot be fitted")]
    Collinear,
}

/// Result of a rigid-plane fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneFit {
    /// Vertical acceleration at the cab origin, m/s².
    pub heave_m_s2: f64,
    pub pitch_rad_s2: f64,
    pub roll_rad_s2: f64,
    /// RMS of the four sensor residuals, m/s².
    pub residual_rms_m_s2: f64,
    /// Per-sensor residuals, m/s².
    pub residual_m_s2: [f64; 4],
}

/// The four-sensor layout with its precomputed solvers.
#[derive(Debug, Clone, PartialEq)]
pub struct FloorKinematics {
    pos: [SensorXY; 4],
    /// Rows of the least-squares pseudo-inverse `(AᵀA)⁻¹Aᵀ`.
    pinv: [[f64; 4]; 3],
}

impl FloorKinematics {
    /// Sensors 1..4 in MODEL.md order: 1 front side 1, 2 front side 2,
    /// 3 rear side 1, 4 rear side 2. Pairs (2, 4) and (1, 2) must be aligned.
    pub fn new(pos: [SensorXY; 4]) -> Result<Self, KinematicsError> {
        let tol = 1e-9;
        if (pos[1].y_m - pos[3].y_m).abs() > tol || (pos[3].x_m - pos[1].x_m).abs() < tol {
            return Err(KinematicsError::BadPitchPair { a: 2, b: 4 });
        }
        if (pos[0].x_m - pos[1].x_m).abs() > tol || (pos[1].y_m - pos[0].y_m).abs() < tol {
            return Err(KinematicsError::BadRollPair { a: 1, b: 2 });
        }
        let a = nalgebra::SMatrix::<f64, 4, 3>::from_fn(|r, c| match c {
            0 => 1.0,
            1 => pos[r].x_m,
            _ => pos[r].y_m,
        });
        let ata = a.transpose() * a;
        let inv = ata.try_inverse().ok_or(KinematicsError::Collinear)?;
        let p = inv * a.transpose();
        let mut pinv = [[0.0; 4]; 3];
        for r in 0..3 {
            for c in 0..4 {
                pinv[r][c] = p[(r, c)];
            }
        }
        Ok(Self { pos, pinv })
    }

    /// Pitch and roll by the pair formulas: `φ̈ = (a4 − a2)/l_c`, `θ̈ = (a2 − a1)/b_c`.
    #[inline]
    pub fn pairs(&self, a_m_s2: &[f64; 4]) -> (f64, f64) {
        let l_c = self.pos[3].x_m - self.pos[1].x_m;
        let b_c = self.pos[1].y_m - self.pos[0].y_m;
        ((a_m_s2[3] - a_m_s2[1]) / l_c, (a_m_s2[1] - a_m_s2[0]) / b_c)
    }

    /// The other two pairs, for when a sensor of the main pairs is stale:
    /// pitch from sensors 1 and 3, roll from 3 and 4. Exact for a rigid cab
    /// when those pairs are aligned; `None` for a layout where they are not.
    #[inline]
    pub fn fallback_pairs(&self, a_m_s2: &[f64; 4]) -> (Option<f64>, Option<f64>) {
        let p = &self.pos;
        let tol = 1e-9;
        let pitch = ((p[0].y_m - p[2].y_m).abs() < tol && (p[2].x_m - p[0].x_m).abs() > tol)
            .then(|| (a_m_s2[2] - a_m_s2[0]) / (p[2].x_m - p[0].x_m));
        let roll = ((p[2].x_m - p[3].x_m).abs() < tol && (p[3].y_m - p[2].y_m).abs() > tol)
            .then(|| (a_m_s2[3] - a_m_s2[2]) / (p[3].y_m - p[2].y_m));
        (pitch, roll)
    }

    /// Least-squares rigid-plane fit through all four sensors.
    #[inline]
    pub fn fit(&self, a_m_s2: &[f64; 4]) -> PlaneFit {
        let dot = |row: &[f64; 4]| row.iter().zip(a_m_s2).map(|(p, a)| p * a).sum::<f64>();
        let (h, p, r) = (dot(&self.pinv[0]), dot(&self.pinv[1]), dot(&self.pinv[2]));
        let mut res = [0.0; 4];
        for i in 0..4 {
            res[i] = a_m_s2[i] - (h + self.pos[i].x_m * p + self.pos[i].y_m * r);
        }
        let rms = (res.iter().map(|e| e * e).sum::<f64>() / 4.0).sqrt();
        PlaneFit { heave_m_s2: h, pitch_rad_s2: p, roll_rad_s2: r, residual_rms_m_s2: rms, residual_m_s2: res }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn xs120() -> FloorKinematics {
        let (l2, l3, b2, b3) = (0.10, 0.524, 0.70, 0.68);
        FloorKinematics::new([
            SensorXY { x_m: -l2, y_m: -b2 },
            SensorXY { x_m: -l2, y_m: b3 },
            SensorXY { x_m: l3, y_m: -b2 },
            SensorXY { x_m: l3, y_m: b3 },
        ])
        .unwrap()
    }

    fn rigid(k: &FloorKinematics, h: f64, p: f64, r: f64) -> [f64; 4] {
        let mut a = [0.0; 4];
        for i in 0..4 {
            a[i] = h + k.pos[i].x_m * p + k.pos[i].y_m * r;
        }
        a
    }

    #[test]
    fn pairs_and_fit_are_exact_for_a_rigid_cab() {
        let k = xs120();
        let a = rigid(&k, 0.3, -1.7, 0.45);
        let (p, r) = k.pairs(&a);
        assert!((p + 1.7).abs() < 1e-12 && (r - 0.45).abs() < 1e-12);
        let f = k.fit(&a);
        assert!((f.pitch_rad_s2 + 1.7).abs() < 1e-12 && (f.roll_rad_s2 - 0.45).abs() < 1e-12);
        let (p13, r34) = k.fallback_pairs(&a);
        assert!((p13.unwrap() + 1.7).abs() < 1e-12 && (r34.unwrap() - 0.45).abs() < 1e-12);
        assert!(f.residual_rms_m_s2 < 1e-12);
    }

    #[test]
    fn fit_flags_a_biased_sensor() {
        let k = xs120();
        let mut a = rigid(&k, 0.1, 0.2, -0.3);
        a[2] += 0.5;
        let f = k.fit(&a);
        // Four sensors, three unknowns: one residual degree of freedom, so a
        // bias shows as a residual of a quarter of it on every sensor.
        assert!((f.residual_rms_m_s2 - 0.125).abs() < 1e-12, "{f:?}");
    }

    #[test]
    fn misaligned_layout_is_refused() {
        let mut pos = [SensorXY { x_m: 0.0, y_m: 0.0 }; 4];
        pos[1].y_m = 1.0;
        pos[3] = SensorXY { x_m: 0.5, y_m: 0.9 };
        assert_eq!(FloorKinematics::new(pos), Err(KinematicsError::BadPitchPair { a: 2, b: 4 }));
    }
}
