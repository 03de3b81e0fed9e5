//! Bekker–Wong soft-soil contact forces for the rear tyres (MODEL.md §4.6)
//! and the drum halves (§4.7). Pure functions of depth and terrain.
//!
//! Real-time safe: no allocation, fixed 12-point quadrature. The contact
//! parts of one evaluation are one batch ([`Contacts`]): terrain at every
//! node, then `fastmath`'s `ln`, `exp` and `asin` as vector lanes over all
//! parts, stage by stage, in the model's [`Numerics`] (`M`: its `exp`,
//! `ln`, `asin` and whether `a·b + c` is fused). Everything here is inlined
//! into the model's soil kernel, which `dynamics` builds per numerics for
//! baseline x86-64 and for AVX2; both builds give the same bits (in
//! `Msun`, those the scalar libm code gave). Use `f64::sqrt` here, not
//! `libm::sqrt`: libm's is a legacy-SSE `sqrtsd` in inline assembly, and
//! inside the AVX2 build it cost a third of the tick (the same bits, both
//! being IEEE's correctly rounded root). Nothing here reads the terrain
//! table itself: a [`Surface`] does.

use super::fastmath::Numerics;
use super::params::{BekkerSoil, Roll};
use super::quadrature::GaussLegendre;

/// The 12-point rule every Bekker integral uses, and whether this CPU
/// runs the integrands' AVX2 build, and its FMA one (asked once, here,
/// not per integral).
#[derive(Debug, Clone, Copy)]
pub struct Gl12 {
    rule: GaussLegendre<12>,
    avx2: bool,
    fma: bool,
}

impl Gl12 {
    pub fn new() -> Self {
        #[cfg(target_arch = "x86_64")]
        let (avx2, fma) = (std::arch::is_x86_feature_detected!("avx2"), std::arch::is_x86_feature_detected!("fma"));
        #[cfg(not(target_arch = "x86_64"))]
        let (avx2, fma) = (false, false);
        Self { rule: GaussLegendre::new(), avx2, fma }
    }
}

impl Gl12 {
    /// Whether this CPU runs the AVX2 build of the soil kernel.
    pub fn avx2(&self) -> bool {
        self.avx2
    }

    /// Whether this CPU has hardware FMA for the fused AVX2 build.
    pub fn fma(&self) -> bool {
        self.fma
    }
}

impl Default for Gl12 {
    fn default() -> Self {
        Self::new()
    }
}

/// Below this length a contact part carries no force; it keeps `k_c/b`
/// finite as a contact patch closes.
const MIN_LENGTH_M: f64 = 1e-9;

/// Gauss nodes per integral (MODEL.md §4.6–4.7).
pub const NODES: usize = 12;
const N: usize = NODES;

/// The terrain under a contact part: its elevation (ramp applied, positive
/// up) at a distance `x` ahead of the contact centre, at one point or at
/// all Gauss nodes of a part at once. A closure is a surface.
pub trait Surface {
    fn at(&mut self, x: f64) -> f64;

    /// [`Surface::at`] at every node; a terrain table overrides it to
    /// look all of them up as one batch.
    #[inline(always)]
    fn at_nodes(&mut self, x: &[f64; NODES], out: &mut [f64; NODES]) {
        for k in 0..NODES {
            out[k] = self.at(x[k]);
        }
    }
}

impl<F: FnMut(f64) -> f64> Surface for F {
    #[inline(always)]
    fn at(&mut self, x: f64) -> f64 {
        self(x)
    }
}

/// Bekker pressure `kk·z^n` for `z > 0`, else 0.
///
/// `z^n` as `exp(n·ln z)`: libm's `pow` took two thirds of a travel tick,
/// and for sinkages of millimetres to decimetres and n ≈ 1 the relative
/// error of the identity is a few ulp (|n·ln z|·ε ≈ 5e-16).
#[cfg(test)]
fn pressure(soil: &BekkerSoil, kk: f64, z: f64) -> f64 {
    if z > 0.0 { kk * libm::exp(soil.n * libm::log(z)) } else { 0.0 }
}

/// Shear displacement `j = r·s·max(0, asin(x_e/r) − asin(x/r))` at `x` on
/// an arc whose contact ends at `asin_edge = asin(x_e/r)` (MODEL.md §4.6,
/// §4.7). Beyond the edge (the 1.15 widening, or terrain rising above the
/// circle) the soil has not been sheared backwards, so `j` is clamped at 0
/// and `τ ≥ 0`; unclamped, `τ` went negative there.
#[cfg(test)]
fn shear_displacement(slip_r: f64, asin_edge: f64, x: f64, r: f64) -> f64 {
    slip_r * (asin_edge - libm::asin(x / r)).max(0.0)
}

/// The Gauss nodes of `[a, b]` and the half-width `h`, as
/// `GaussLegendre::integrate` places them.
#[inline(always)]
fn nodes<M: Numerics>(gl: &Gl12, a: f64, b: f64) -> ([f64; N], f64) {
    let h = 0.5 * (b - a);
    let m = 0.5 * (a + b);
    (std::array::from_fn(|k| M::mul_add(h, gl.rule.nodes[k], m)), h)
}

/// `Σ w_k·v_k·h` in node order, as `GaussLegendre::integrate` sums.
#[inline(always)]
fn weighted_sum<M: Numerics>(gl: &Gl12, v: &[f64; N], h: f64) -> f64 {
    let mut acc = 0.0;
    for k in 0..N {
        acc = M::mul_add(gl.rule.weights[k], v[k], acc);
    }
    acc * h
}

/// One contact part's pressure integral `scale·∫ kk·z^n dx`: its nodes'
/// penetrations `z` (≤ 0: out of the soil, no force), half-width `h`, the
/// soil's exponent `n` and the force per unit integral (the width).
#[derive(Debug, Clone, Copy, Default)]
struct PressurePart {
    z: [f64; N],
    h: f64,
    kk: f64,
    n: f64,
    scale: f64,
}

/// The shear term `∫ τ·x/√(r²−x²) dx` of a contact arc of a roll of
/// radius `r`: its nodes `x`, `root = √(r²−x²)`, where the contact ends
/// (`asin_edge = asin(x_e/r)`), the slip radius `r·s` and the soil's shear
/// constants.
#[derive(Debug, Clone, Copy)]
struct ArcPart {
    x: [f64; N],
    root: [f64; N],
    r: f64,
    asin_edge: f64,
    slip_r: f64,
    tan_phi: f64,
    cohesion_pa: f64,
    shear_modulus_m: f64,
}

impl Default for ArcPart {
    fn default() -> Self {
        // An absent arc: finite nodes, all masked by their `z = 0`.
        Self {
            x: [0.0; N],
            root: [1.0; N],
            r: 1.0,
            asin_edge: 0.0,
            slip_r: 0.0,
            tan_phi: 0.0,
            cohesion_pa: 0.0,
            shear_modulus_m: 1.0,
        }
    }
}

/// `P` contact parts integrated as one batch, so that the `ln`, `exp` and
/// `asin` of all their nodes are in flight together rather than one
/// 12-node integral after another. The last `A` parts are arcs (pressure
/// and shear); the first `P − A` are flat (pressure only). An unset part
/// integrates to exactly 0.
///
/// Each node goes through the same IEEE operations as a lone integral
/// would, so the batch changes no bit; it only changes what overlaps.
#[derive(Debug, Clone, Copy)]
pub struct Contacts<const P: usize, const A: usize> {
    pressure: [PressurePart; P],
    arc: [ArcPart; A],
}

/// `T` tyres on Bekker soil for [`Contacts::set_rolls`]: the soil and
/// `tan` of its friction angle, the tyre, each contact node's depth `z_g`
/// (positive down), deflection `δ = z_h − z_g`, and terrain `q` (elevation,
/// positive up, ramp applied, as a function of the distance ahead of the
/// contact centre).
pub struct Tyres<'a, S, const T: usize> {
    pub soil: (&'a BekkerSoil, f64),
    pub roll: &'a Roll,
    pub z_g: [f64; T],
    pub delta: [f64; T],
    pub q: [S; T],
}

/// `D` drum halves of width `B_d/2` on Bekker soil for
/// [`Contacts::set_rolls`]: the soil and `tan φ`, the drum, each half's
/// bottom depth `Z_j` (positive down) and terrain `q`. With `D = 0` the
/// soil and drum are not read.
pub struct DrumHalves<'a, S, const D: usize> {
    pub soil: (&'a BekkerSoil, f64),
    pub roll: &'a Roll,
    pub depth: [f64; D],
    pub q: [S; D],
}

impl<const P: usize, const A: usize> Default for Contacts<P, A> {
    fn default() -> Self {
        Self { pressure: [PressurePart::default(); P], arc: [ArcPart::default(); A] }
    }
}

impl<const P: usize, const A: usize> Contacts<P, A> {
    const FLAT: usize = P - A;

    /// Sets the parts of `T` tyres (MODEL.md §4.6: flat parts `0..T`, arcs
    /// `0..T`) and of `D` drum halves (§4.7: arcs `T..T + D`): every part,
    /// so `T = P − A` and `T + D = A`.
    ///
    /// Stage by stage across parts, not part after part: each part's setup
    /// is a serial chain (a terrain read, a root, the extent, the nodes'
    /// terrain), longer than the reorder window, so one part after another
    /// ran their chains one after another. Staged, the chains of all parts
    /// are in flight together. Each part's values come from the same
    /// operations in the same order as a part set alone, so the same bits.
    #[inline(always)]
    pub fn set_rolls<M: Numerics, ST: Surface, SD: Surface, const T: usize, const D: usize>(
        &mut self,
        gl: &Gl12,
        mut tyres: Tyres<'_, ST, T>,
        mut drums: DrumHalves<'_, SD, D>,
    ) {
        debug_assert!(T + D == A && T == Self::FLAT);
        let (r, rd) = (tyres.roll.radius_m, drums.roll.radius_m);
        // Tyre patch half-lengths `a` from the deflections.
        let (mut d, mut a) = ([0.0; T], [0.0; T]);
        for j in 0..T {
            d[j] = tyres.delta[j].clamp(0.0, 0.5 * r);
            a[j] = (2.0 * r * d[j] - d[j] * d[j]).sqrt();
        }
        // The terrain at the head of every chain: each tyre patch's front
        // edge, each drum half's contact centre.
        let (mut q_edge, mut q_centre) = ([0.0; T], [0.0; D]);
        for j in 0..T {
            q_edge[j] = tyres.q[j].at(a[j]);
        }
        for j in 0..D {
            q_centre[j] = drums.q[j].at(0.0);
        }
        // Tyre arcs: from the patch edge to where the tyre leaves the soil.
        let (mut x_e, mut l2, mut span) = ([0.0; T], [0.0; T], [0.0; T]);
        for j in 0..T {
            let s_e = (tyres.z_g[j] + q_edge[j]).max(0.0);
            let h = (r - d[j] - s_e).clamp(0.0, r);
            x_e[j] = (r * r - h * h).sqrt().max(a[j]);
            l2[j] = x_e[j] - a[j];
            span[j] = (1.15 * l2[j]).min(0.999 * r - a[j]);
        }
        // Drum halves: contact length from the sinkage at x = 0.
        let mut l0 = [0.0; D];
        for j in 0..D {
            let sink0 = (drums.depth[j] + q_centre[j]).clamp(0.0, rd);
            l0[j] = (rd * rd - (rd - sink0) * (rd - sink0)).sqrt();
        }
        for j in 0..T {
            self.set_flat::<M, _, T>(j, gl, &mut tyres, a[j]);
            self.set_tyre_arc::<M, _, T>(j, gl, &mut tyres, (d[j], a[j]), (x_e[j], l2[j], span[j]));
        }
        for j in 0..D {
            self.set_drum_half::<M, _, D>(T + j, gl, &mut drums, j, l0[j]);
        }
    }

    /// Tyre `j`'s flat part: both halves of the flattened patch of
    /// half-length `a`, `2·B·(k_c/b + k_φ)∫₀^a z^n`.
    #[inline(always)]
    fn set_flat<M: Numerics, S: Surface, const T: usize>(
        &mut self,
        j: usize,
        gl: &Gl12,
        tyres: &mut Tyres<'_, S, T>,
        a: f64,
    ) {
        self.pressure[j] = PressurePart::default();
        if a > MIN_LENGTH_M {
            let (soil, tyre) = (tyres.soil.0, tyres.roll);
            let b = tyre.width_m.min(2.0 * a);
            let (x, h) = nodes::<M>(gl, 0.0, a);
            let mut z = [0.0; N];
            tyres.q[j].at_nodes(&x, &mut z);
            let z_g = tyres.z_g[j];
            let z = z.map(|q| z_g + q);
            let kk = soil.k_c / b + soil.k_phi;
            self.pressure[j] = PressurePart { z, h, kk, n: soil.n, scale: 2.0 * tyre.width_m };
        }
    }

    /// Tyre `j`'s front arc (arc `j`), from the patch edge `a` over `span`
    /// (`x_e`: where the tyre leaves the soil, `l2 = x_e − a`).
    #[inline(always)]
    fn set_tyre_arc<M: Numerics, S: Surface, const T: usize>(
        &mut self,
        j: usize,
        gl: &Gl12,
        tyres: &mut Tyres<'_, S, T>,
        (d, a): (f64, f64),
        (x_e, l2, span): (f64, f64, f64),
    ) {
        let p = Self::FLAT + j;
        self.pressure[p] = PressurePart::default();
        self.arc[j] = ArcPart::default();
        if l2 > MIN_LENGTH_M && span > MIN_LENGTH_M {
            let ((soil, tan_phi), tyre) = (tyres.soil, tyres.roll);
            let r = tyre.radius_m;
            let b = tyre.width_m.min(l2);
            let (x, h) = nodes::<M>(gl, a, a + span);
            let root = x.map(|x| M::mul_add(-x, x, r * r).sqrt());
            let mut z = [0.0; N];
            tyres.q[j].at_nodes(&x, &mut z);
            let z_g = tyres.z_g[j];
            for k in 0..N {
                z[k] = z_g + z[k] - ((r - d) - root[k]).max(0.0);
            }
            let kk = soil.k_c / b + soil.k_phi;
            self.pressure[p] = PressurePart { z, h, kk, n: soil.n, scale: tyre.width_m };
            self.arc[j] = ArcPart::of(soil, tan_phi, r, M::asin1(x_e / r), r * tyre.slip, x, root);
        }
    }

    /// Drum half `j` as arc `arc`, of width `B_d/2` and contact length
    /// `l0` (MODEL.md §4.7).
    #[inline(always)]
    fn set_drum_half<M: Numerics, S: Surface, const D: usize>(
        &mut self,
        arc: usize,
        gl: &Gl12,
        drums: &mut DrumHalves<'_, S, D>,
        j: usize,
        l0: f64,
    ) {
        let p = Self::FLAT + arc;
        self.pressure[p] = PressurePart::default();
        self.arc[arc] = ArcPart::default();
        if l0 <= MIN_LENGTH_M {
            return;
        }
        let ((soil, tan_phi), drum) = (drums.soil, drums.roll);
        let r = drum.radius_m;
        let half_w = 0.5 * drum.width_m;
        let end = (1.15 * l0).min(0.999 * r);
        let b = half_w.min(l0);
        let (x, h) = nodes::<M>(gl, 0.0, end);
        let root = x.map(|x| M::mul_add(-x, x, r * r).sqrt());
        let mut z = [0.0; N];
        drums.q[j].at_nodes(&x, &mut z);
        let depth = drums.depth[j];
        for k in 0..N {
            z[k] = depth + z[k] - (r - root[k]);
        }
        let kk = soil.k_c / b + soil.k_phi;
        self.pressure[p] = PressurePart { z, h, kk, n: soil.n, scale: half_w };
        self.arc[arc] = ArcPart::of(soil, tan_phi, r, M::asin1(l0 / r), r * drum.slip, x, root);
    }

    /// The force of every part, N: `scale·∫ (p + τ·x/√(r²−x²)) dx`, the
    /// shear term on arcs only. Stage by stage over all parts: `ln`, `exp`
    /// for `z^n = exp(n·ln z)`, then `asin` and `exp` for the shear.
    #[inline(always)]
    pub fn integrate<M: Numerics>(&self, gl: &Gl12) -> [f64; P] {
        let mut v = [[0.0; N]; P];
        let mut u = [[0.0; N]; P];
        for (i, part) in self.pressure.iter().enumerate() {
            // ln 1 = 0 stands in for nodes out of the soil; they are masked below.
            u[i] = part.z.map(|z| if z > 0.0 { z } else { 1.0 });
        }
        for i in 0..P {
            M::ln(&u[i], &mut v[i]);
        }
        for (i, part) in self.pressure.iter().enumerate() {
            u[i] = v[i].map(|l| part.n * l);
        }
        for i in 0..P {
            M::exp(&u[i], &mut v[i]);
        }
        for (i, part) in self.pressure.iter().enumerate() {
            for k in 0..N {
                // Bekker pressure kk·z^n for z > 0, else 0. The product
                // first, then a select: so the lanes stay one vector blend
                // instead of a branch per node.
                let p = part.kk * v[i][k];
                v[i][k] = if part.z[k] > 0.0 { p } else { 0.0 };
            }
        }
        self.add_shear::<M>(&mut v);
        std::array::from_fn(|i| self.pressure[i].scale * weighted_sum::<M>(gl, &v[i], self.pressure[i].h))
    }

    /// Turns the arcs' pressures `v` into `p + τ·x/√(r²−x²)`.
    #[inline(always)]
    fn add_shear<M: Numerics>(&self, v: &mut [[f64; N]; P]) {
        let mut t = [[0.0; N]; A];
        let mut e = [[0.0; N]; A];
        for (a, arc) in self.arc.iter().enumerate() {
            t[a] = arc.x.map(|x| x / arc.r);
        }
        for a in 0..A {
            M::asin(&t[a], &mut e[a]);
        }
        for (a, arc) in self.arc.iter().enumerate() {
            // j = r·s·max(0, asin(x_e/r) − asin(x/r)), as `shear_displacement`.
            t[a] = e[a].map(|s| -(arc.slip_r * (arc.asin_edge - s).max(0.0)) / arc.shear_modulus_m);
        }
        for a in 0..A {
            M::exp(&t[a], &mut e[a]);
        }
        for a in each::<A>() {
            let arc = &self.arc[a];
            let (p, z) = (&mut v[Self::FLAT + a], &self.pressure[Self::FLAT + a].z);
            for k in 0..N {
                // τ = (c + p·tanφ)(1 − e^(−j/K)).
                let tau = M::mul_add(p[k], arc.tan_phi, arc.cohesion_pa) * (1.0 - e[a][k]);
                // Computed on every lane (`root` > 0 on every node, so it
                // is finite), then selected, as above.
                let with_shear = p[k] + tau * arc.x[k] / arc.root[k];
                p[k] = if z[k] > 0.0 { with_shear } else { 0.0 };
            }
        }
    }
}

/// `0..K`, with `K` hidden from the optimiser, for the shear loop over
/// arcs. Unrolled across arcs, LLVM's SLP vectoriser put the same node of
/// two or four arcs into one vector, gathered element by element, rather
/// than four nodes of one arc, which are one load. A loop it cannot unroll
/// keeps each vector within an arc. Only the grouping of lanes changes,
/// not the operations, so the bits are the same. The other part loops
/// measured as fast or faster unrolled (callgrind), so they stay plain.
#[inline(always)]
fn each<const K: usize>() -> std::ops::Range<usize> {
    0..std::hint::black_box(K)
}

impl ArcPart {
    #[inline(always)]
    fn of(soil: &BekkerSoil, tan_phi: f64, r: f64, asin_edge: f64, slip_r: f64, x: [f64; N], root: [f64; N]) -> Self {
        let (cohesion_pa, shear_modulus_m) = (soil.cohesion_pa, soil.shear_modulus_m);
        Self { x, root, r, asin_edge, slip_r, tan_phi, cohesion_pa, shear_modulus_m }
    }
}

/// Soil force under one tyre, N (positive = supporting): [`Contacts::set_rolls`]
/// with that tyre alone.
#[inline(always)]
pub fn tyre_force<M: Numerics>(
    gl: &Gl12,
    soil: &BekkerSoil,
    tan_phi: f64,
    tyre: &Roll,
    z_g: f64,
    delta: f64,
    q: impl Surface,
) -> f64 {
    let mut c = Contacts::<2, 1>::default();
    let tyres = Tyres { soil: (soil, tan_phi), roll: tyre, z_g: [z_g], delta: [delta], q: [q] };
    let none = DrumHalves::<fn(f64) -> f64, 0> { soil: (soil, tan_phi), roll: tyre, depth: [], q: [] };
    c.set_rolls::<M, _, _, 1, 0>(gl, tyres, none);
    let [flat, arc] = c.integrate::<M>(gl);
    flat + arc
}

/// Soil force under one drum half of width `B_d/2`, N: [`Contacts::set_rolls`]
/// with that half alone.
#[inline(always)]
pub fn drum_half_force<M: Numerics>(
    gl: &Gl12,
    soil: &BekkerSoil,
    tan_phi: f64,
    drum: &Roll,
    depth: f64,
    q: impl Surface,
) -> f64 {
    let mut c = Contacts::<1, 1>::default();
    let none = Tyres::<fn(f64) -> f64, 0> { soil: (soil, tan_phi), roll: drum, z_g: [], delta: [], q: [] };
    let drums = DrumHalves { soil: (soil, tan_phi), roll: drum, depth: [depth], q: [q] };
    c.set_rolls::<M, _, _, 0, 1>(gl, none, drums);
    c.integrate::<M>(gl)[0]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::fastmath::Msun;

    fn tan_phi(soil: &BekkerSoil) -> f64 {
        libm::tan(soil.friction_angle_rad)
    }

    pub(crate) fn loam() -> BekkerSoil {
        BekkerSoil {
            n: 1.01,
            k_c: 60.0,
            k_phi: 5880e3,
            cohesion_pa: 3.1e3,
            friction_angle_rad: 29.8f64.to_radians(),
            shear_modulus_m: 0.025,
        }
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
        assert_eq!(drum_half_force::<Msun>(&gl, &loam(), tan_phi(&loam()), &drum(), -0.01, |_| 0.0), 0.0);
        assert_eq!(tyre_force::<Msun>(&gl, &loam(), tan_phi(&loam()), &tyre(), -0.01, 0.0, |_| 0.0), 0.0);
    }

    #[test]
    fn forces_grow_with_sinkage() {
        let gl = Gl12::new();
        let mut last = 0.0;
        for k in 1..40 {
            let z = k as f64 * 0.002;
            let f = drum_half_force::<Msun>(&gl, &loam(), tan_phi(&loam()), &drum(), z, |_| 0.0);
            assert!(f > last, "drum at {z}");
            last = f;
        }
        let mut last = 0.0;
        for k in 1..40 {
            let z = k as f64 * 0.002;
            let f = tyre_force::<Msun>(&gl, &loam(), tan_phi(&loam()), &tyre(), z, 0.02, |_| 0.0);
            assert!(f > last, "tyre at {z}");
            last = f;
        }
    }

    #[test]
    fn shear_displacement_is_zero_beyond_the_contact_edge() {
        let r = 0.76;
        let asin_edge = libm::asin(0.1 / r);
        assert_eq!(shear_displacement(0.076, asin_edge, 0.115, r), 0.0);
        assert!(shear_displacement(0.076, asin_edge, 0.05, r) > 0.0);
        assert_eq!(shear_displacement(0.076, asin_edge, 0.1, r), 0.0);
    }

    /// Only the shear term of the drum integral: p ≈ 0 (k_φ tiny) and a
    /// large cohesion, so any negative τ beyond `l0` shows as a force below
    /// the contact-only integral. Terrain rising ahead puts `z_x > 0` at
    /// nodes with `x > l0`.
    fn shear_only_soil() -> BekkerSoil {
        BekkerSoil { n: 1.0, k_c: 0.0, k_phi: 1e-9, cohesion_pa: 1e4, friction_angle_rad: 0.0, shear_modulus_m: 0.025 }
    }

    /// The shear-only integral `∫ τ·x/√(r²−x²) dx` over `[from, to]` with
    /// `j` clamped as MODEL.md §4.6/§4.7 say, written out independently of
    /// the code under test. `z(x)` is the penetration at `x`.
    fn clamped_shear_integral(
        gl: &Gl12,
        r: f64,
        slip: f64,
        edge: f64,
        from: f64,
        to: f64,
        z: impl Fn(f64) -> f64,
    ) -> f64 {
        let soil = shear_only_soil();
        let kk = soil.k_c / 1.0 + soil.k_phi;
        gl.rule.integrate(from, to, |x| {
            if z(x) <= 0.0 {
                return 0.0;
            }
            let p = kk * z(x);
            let j = (r * slip * ((edge / r).asin() - (x / r).asin())).max(0.0);
            p + soil.cohesion_pa * (1.0 - (-j / soil.shear_modulus_m).exp()) * x / (r * r - x * x).sqrt()
        })
    }

    #[test]
    fn drum_shear_beyond_l0_on_rising_terrain_is_never_negative() {
        let gl = Gl12::new();
        let dr = drum();
        let r = dr.radius_m;
        // Terrain rising 0.3 m per m ahead of the contact centre puts the
        // surface above the circle beyond l0, so z_x > 0 at x > l0.
        let rising = |x: f64| 0.3 * x;
        let depth = 0.01;
        let z = |x: f64| depth + rising(x) - (r - (r * r - x * x).sqrt());
        let l0 = (r * r - (r - depth) * (r - depth)).sqrt();
        assert!(z(1.1 * l0) > 0.0, "a node beyond l0 is in the soil");
        let end = (1.15 * l0).min(0.999 * r);
        // b = min(B/2, l0) = l0 enters k_c/b; k_c = 0 here, so kk = k_φ.
        let want = 0.5 * dr.width_m * clamped_shear_integral(&gl, r, dr.slip, l0, 0.0, end, z);
        let got = drum_half_force::<Msun>(&gl, &shear_only_soil(), tan_phi(&shear_only_soil()), &dr, depth, rising);
        assert!((got - want).abs() <= 1e-9 * want, "{got} vs {want} N: τ beyond l0 is not clamped at 0");
    }

    #[test]
    fn tyre_shear_beyond_the_arc_edge_on_rising_terrain_is_never_negative() {
        let gl = Gl12::new();
        let ty = tyre();
        let r = ty.radius_m;
        // δ = 0: no flat patch, the arc starts at the contact centre; a steep
        // rise makes z_x > 0 beyond x_e, in the 1.15 widening.
        let z_g = 0.005;
        let rising = |x: f64| 0.4 * x;
        let z = |x: f64| z_g + rising(x) - (r - (r * r - x * x).sqrt()).max(0.0);
        let h = r - z_g;
        let x_e = (r * r - h * h).sqrt();
        assert!(z(1.1 * x_e) > 0.0, "a node beyond x_e is in the soil");
        let span = (1.15 * x_e).min(0.999 * r);
        let want = ty.width_m * clamped_shear_integral(&gl, r, ty.slip, x_e, 0.0, span, z);
        let got = tyre_force::<Msun>(&gl, &shear_only_soil(), tan_phi(&shear_only_soil()), &ty, z_g, 0.0, rising);
        assert!((got - want).abs() <= 1e-9 * want, "{got} vs {want} N: τ beyond x_e is not clamped at 0");
    }

    #[test]
    fn raised_terrain_equals_deeper_drum_on_flat() {
        let gl = Gl12::new();
        let a = drum_half_force::<Msun>(&gl, &loam(), tan_phi(&loam()), &drum(), 0.03, |_| 0.01);
        let b = drum_half_force::<Msun>(&gl, &loam(), tan_phi(&loam()), &drum(), 0.04, |_| 0.0);
        assert!((a - b).abs() < 1e-9 * b);
    }

    #[test]
    fn drum_pressure_term_matches_closed_form_for_linear_soil() {
        // n = 1, no shear: F = (B/2)·kk·∫(z0 − (r − √(r²−x²)))dx over [0, l0]
        // (the 1.15 extension lies beyond the contact and adds nothing).
        let gl = Gl12::new();
        let soil = BekkerSoil {
            n: 1.0,
            k_c: 0.0,
            k_phi: 1e6,
            cohesion_pa: 0.0,
            friction_angle_rad: 0.0,
            shear_modulus_m: 0.025,
        };
        let dr = drum();
        let z0 = 0.02;
        let r = dr.radius_m;
        let l0 = (r * r - (r - z0) * (r - z0)).sqrt();
        let exact_integral = (z0 - r) * l0 + 0.5 * (l0 * (r * r - l0 * l0).sqrt() + r * r * (l0 / r).asin());
        let exact = 0.5 * dr.width_m * 1e6 * exact_integral;
        let got = drum_half_force::<Msun>(&gl, &soil, tan_phi(&soil), &dr, z0, |_| 0.0);
        // The integrand has a kink at l0 inside the span, so quadrature is not exact.
        assert!((got - exact).abs() < 0.02 * exact, "{got} vs {exact}");
    }
}
