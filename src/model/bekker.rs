//! Bekker–Wong soft-soil contact forces for the rear tyres (MODEL.md §4.6)
//! and the drum halves (§4.7). Pure functions of depth and terrain.
//!
//! Real-time safe: no allocation, fixed 12-point quadrature.

use super::params::{BekkerSoil, Roll};
use super::quadrature::GaussLegendre;

/// Quadrature used by every Bekker integral.
pub type Gl12 = GaussLegendre<12>;

/// Below this length a contact part carries no force; it keeps `k_c/b`
/// finite as a contact patch closes.
const MIN_LENGTH_M: f64 = 1e-9;

/// Bekker pressure `kk·z^n` for `z > 0`, else 0.
///
/// `z^n` as `exp(n·ln z)`: libm's `pow` took two thirds of a travel tick,
/// and for sinkages of millimetres to decimetres and n ≈ 1 the relative
/// error of the identity is a few ulp (|n·ln z|·ε ≈ 5e-16).
#[inline]
fn pressure(soil: &BekkerSoil, kk: f64, z: f64) -> f64 {
    if z > 0.0 { kk * libm::exp(soil.n * libm::log(z)) } else { 0.0 }
}

/// Shear stress `τ = (c + p·tanφ)(1 − e^(−j/K))`.
#[inline]
fn shear(soil: &BekkerSoil, tan_phi: f64, p: f64, j: f64) -> f64 {
    (soil.cohesion_pa + p * tan_phi) * (1.0 - libm::exp(-j / soil.shear_modulus_m))
}

/// Soil force under one tyre, N (positive = supporting).
///
/// `z_g`: contact-node depth (positive down), `delta`: tyre deflection
/// `z_h − z_g`, `q`: terrain elevation (positive up, ramp applied) as a
/// function of the distance ahead of the contact centre.
#[inline]
pub fn tyre_force(
    gl: &Gl12,
    soil: &BekkerSoil,
    tyre: &Roll,
    z_g: f64,
    delta: f64,
    mut q: impl FnMut(f64) -> f64,
) -> f64 {
    let r = tyre.radius_m;
    let d = delta.clamp(0.0, 0.5 * r);
    let a = libm::sqrt(2.0 * r * d - d * d);
    let tan_phi = libm::tan(soil.friction_angle_rad);

    // Flat part: both halves of the flattened patch, 2·B·(k_c/b + k_φ)∫₀^a z^n.
    let mut f_flat = 0.0;
    if a > MIN_LENGTH_M {
        let b = tyre.width_m.min(2.0 * a);
        let kk = soil.k_c / b + soil.k_phi;
        f_flat = 2.0 * tyre.width_m * gl.integrate(0.0, a, |x| pressure(soil, kk, z_g + q(x)));
    }

    // Front arc from the patch edge to where the tyre leaves the soil.
    let s_e = (z_g + q(a)).max(0.0);
    let h = (r - d - s_e).clamp(0.0, r);
    let x_e = libm::sqrt(r * r - h * h).max(a);
    let l2 = x_e - a;
    let span = (1.15 * l2).min(0.999 * r - a);
    let mut f_arc = 0.0;
    if l2 > MIN_LENGTH_M && span > MIN_LENGTH_M {
        let b = tyre.width_m.min(l2);
        let kk = soil.k_c / b + soil.k_phi;
        let asin_e = libm::asin(x_e / r);
        let slip_r = r * tyre.slip;
        f_arc = tyre.width_m
            * gl.integrate(a, a + span, |x| {
                let root = libm::sqrt(r * r - x * x);
                let z = z_g + q(x) - ((r - d) - root).max(0.0);
                if z <= 0.0 {
                    return 0.0;
                }
                let p = pressure(soil, kk, z);
                let j = slip_r * (asin_e - libm::asin(x / r));
                p + shear(soil, tan_phi, p, j) * x / root
            });
    }
    f_flat + f_arc
}

/// Soil force under one drum half of width `B_d/2`, N.
///
/// `depth`: drum-half bottom depth `Z_j` (positive down); `q`: that half's
/// terrain elevation as a function of the distance ahead of the contact.
#[inline]
pub fn drum_half_force(
    gl: &Gl12,
    soil: &BekkerSoil,
    drum: &Roll,
    depth: f64,
    mut q: impl FnMut(f64) -> f64,
) -> f64 {
    let r = drum.radius_m;
    let half_w = 0.5 * drum.width_m;
    let sink0 = (depth + q(0.0)).clamp(0.0, r);
    let l0 = libm::sqrt(r * r - (r - sink0) * (r - sink0));
    if l0 <= MIN_LENGTH_M {
        return 0.0;
    }
    let end = (1.15 * l0).min(0.999 * r);
    let b = half_w.min(l0);
    let kk = soil.k_c / b + soil.k_phi;
    let tan_phi = libm::tan(soil.friction_angle_rad);
    let asin_l0 = libm::asin(l0 / r);
    let slip_r = r * drum.slip;
    half_w
        * gl.integrate(0.0, end, |x| {
            let root = libm::sqrt(r * r - x * x);
            let z = depth + q(x) - (r - root);
            if z <= 0.0 {
                return 0.0;
            }
            let p = pressure(soil, kk, z);
            let j = slip_r * (asin_l0 - libm::asin(x / r));
            p + shear(soil, tan_phi, p, j) * x / root
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn loam() -> BekkerSoil {
        BekkerSoil { n: 1.01, k_c: 60.0, k_phi: 5880e3, cohesion_pa: 3.1e3, friction_angle_rad: 29.8f64.to_radians(), shear_modulus_m: 0.025 }
    }
    fn tyre() -> Roll {
        Roll { radius_m: 0.8, width_m: 0.59, slip: 0.1 }
    }
    fn drum() -> Roll {
        Roll { radius_m: 0.76, width_m: 2.13, slip: 0.1 }
    }

    #[test]
    fn pressure_matches_pow() {
        let s = loam();
        for k in 1..2000 {
            let z = k as f64 * 1e-4;
            let want = 7e6 * z.powf(s.n);
            assert!((pressure(&s, 7e6, z) - want).abs() <= 16.0 * f64::EPSILON * want, "z = {z}");
        }
        assert_eq!(pressure(&s, 7e6, 0.0), 0.0);
        assert_eq!(pressure(&s, 7e6, -1e-3), 0.0);
    }

    #[test]
    fn no_contact_no_force() {
        let gl = Gl12::new();
        assert_eq!(drum_half_force(&gl, &loam(), &drum(), -0.01, |_| 0.0), 0.0);
        assert_eq!(tyre_force(&gl, &loam(), &tyre(), -0.01, 0.0, |_| 0.0), 0.0);
    }

    #[test]
    fn forces_grow_with_sinkage() {
        let gl = Gl12::new();
        let mut last = 0.0;
        for k in 1..40 {
            let z = k as f64 * 0.002;
            let f = drum_half_force(&gl, &loam(), &drum(), z, |_| 0.0);
            assert!(f > last, "drum at {z}");
            last = f;
        }
        let mut last = 0.0;
        for k in 1..40 {
            let z = k as f64 * 0.002;
            let f = tyre_force(&gl, &loam(), &tyre(), z, 0.02, |_| 0.0);
            assert!(f > last, "tyre at {z}");
            last = f;
        }
    }

    #[test]
    fn raised_terrain_equals_deeper_drum_on_flat() {
        let gl = Gl12::new();
        let a = drum_half_force(&gl, &loam(), &drum(), 0.03, |_| 0.01);
        let b = drum_half_force(&gl, &loam(), &drum(), 0.04, |_| 0.0);
        assert!((a - b).abs() < 1e-9 * b);
    }

    #[test]
    fn drum_pressure_term_matches_closed_form_for_linear_soil() {
        // n = 1, no shear: F = (B/2)·kk·∫(z0 − (r − √(r²−x²)))dx over [0, l0]
        // (the 1.15 extension lies beyond the contact and adds nothing).
        let gl = GaussLegendre::<12>::new();
        let soil = BekkerSoil { n: 1.0, k_c: 0.0, k_phi: 1e6, cohesion_pa: 0.0, friction_angle_rad: 0.0, shear_modulus_m: 0.025 };
        let dr = drum();
        let z0 = 0.02;
        let r = dr.radius_m;
        let l0 = (r * r - (r - z0) * (r - z0)).sqrt();
        let exact_integral = (z0 - r) * l0 + 0.5 * (l0 * (r * r - l0 * l0).sqrt() + r * r * (l0 / r).asin());
        let exact = 0.5 * dr.width_m * 1e6 * exact_integral;
        let got = drum_half_force(&gl, &soil, &dr, z0, |_| 0.0);
        // The integrand has a kink at l0 inside the span, so quadrature is not exact.
        assert!((got - exact).abs() < 0.02 * exact, "{got} vs {exact}");
    }
}
