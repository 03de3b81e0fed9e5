//! `exp`, `ln` and `asin` over a batch of lanes, in two numerics the soil
//! kernel can run ([`Numerics`]), each written branch-free so that the
//! compiler turns a batch into vector code:
//!
//! - [`Msun`]: the FreeBSD msun algorithms that `libm` ports, operation for
//!   operation, so bit-identical to `libm` (the numerics of every recording
//!   made before the fused ones existed);
//! - [`Fused`]: the same reductions with fused multiply-adds and a
//!   division-free `exp` polynomial, within 1 ulp of `libm` (tested). A
//!   fused multiply-add rounds once on every CPU, in hardware or in
//!   software (`f64::mul_add` without FMA is the C library's correctly
//!   rounded `fma`), so the bits are the same on any x86-64.
//!
//! Why: the Bekker integrals take `z^n = exp(n·ln z)` and the shear
//! `1 − e^(−j/K)` at every Gauss node, and one scalar `libm` call per node
//! was half of a travel tick.
//!
//! The fast path covers the arguments the model produces; any lane outside
//! it (`exp` beyond the normal-result range, `ln` of a non-normal or
//! non-positive number, NaN) is recomputed with `libm` in both numerics.
//! Pure and allocation-free; no runtime CPU dispatch here (the caller's
//! kernel picks a build, and every build gives the same bits).

const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000); // 6.93147180369123816490e-1
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76); // 1.90821492927058770002e-10
const INV_LN2: f64 = f64::from_bits(0x3ff7_1547_652b_82fe); // 1.44269504088896338700
const P1: f64 = f64::from_bits(0x3fc5_5555_5555_553e); // 1.66666666666666019037e-1
const P2: f64 = f64::from_bits(0xbf66_c16c_16be_bd93); // -2.77777777770155933842e-3
const P3: f64 = f64::from_bits(0x3f11_566a_af25_de2c); // 6.61375632143793436117e-5
const P4: f64 = f64::from_bits(0xbebb_bd41_c5d2_6bf1); // -1.65339022054652515390e-6
const P5: f64 = f64::from_bits(0x3e66_3769_72be_a4d0); // 4.13813679705723846039e-8
const LG1: f64 = f64::from_bits(0x3fe5_5555_5555_5593); // 6.666666666666735130e-1
const LG2: f64 = f64::from_bits(0x3fd9_9999_9997_fa04); // 3.999999999940941908e-1
const LG3: f64 = f64::from_bits(0x3fd2_4924_9422_9359); // 2.857142874366239149e-1
const LG4: f64 = f64::from_bits(0x3fcc_71c5_1d8e_78af); // 2.222219843214978396e-1
const LG5: f64 = f64::from_bits(0x3fc7_4664_96cb_03de); // 1.818357216161805012e-1
const LG6: f64 = f64::from_bits(0x3fc3_9a09_d078_c69f); // 1.531383769920937332e-1
const LG7: f64 = f64::from_bits(0x3fc2_f112_df3e_5244); // 1.479819860511658591e-1

/// `exp`'s fast path: results are normal numbers and `k ≤ 1023`, so
/// `scalbn` is one multiply (msun's overflow edge is 709.78).
const EXP_MIN: f64 = f64::from_bits(0xc086_232b_dd7a_bcd2); // -708.39641853226410622
const EXP_MAX: f64 = f64::from_bits(0x4086_2800_0000_0000); // 709.0

/// `|x|` at msun's reduction edges: its tests on the high word of `|x|`,
/// `hx ≥ H` or `hx > H`, are `|x| ≥ from_bits(H << 32)` (or `(H + 1) << 32`)
/// on floats, which SSE2 compares two lanes at a time.
const FAR: f64 = f64::from_bits(0x3ff0_a2b2_0000_0000); // 1.5 ln 2
const NEAR: f64 = f64::from_bits(0x3fd6_2e43_0000_0000); // above 0.5 ln 2
const TINY: f64 = f64::from_bits(0x3e30_0001_0000_0000); // above 2^-28
/// `2^52 + 1023`: adding an integer `k` puts `k + 1023` in the low bits.
const SCALE_BIAS: f64 = f64::from_bits(0x4330_0000_0000_03ff); // 4503599627371519.0

/// `exp(x)` for `EXP_MIN ≤ x ≤ EXP_MAX`, operation for operation as msun's
/// `e_exp.c` (its three reductions folded into one with `k` selected),
/// everything in float lanes so that it vectorises.
#[inline(always)]
fn exp_lane(x: f64) -> f64 {
    let ax = x.abs();
    let half = if x < 0.0 { -0.5 } else { 0.5 };
    // Truncation toward zero, as C's cast. `batch` passes every argument,
    // NaN and those beyond ±709 included (their lanes are redone with
    // libm), so the saturating cast, not `to_int_unchecked`, which is
    // undefined behaviour for NaN and for values beyond `i32`.
    let k_far = (INV_LN2 * x + half) as i32 as f64;
    let kf = if ax >= FAR {
        k_far
    } else if ax >= NEAR {
        2.0 * half
    } else {
        0.0
    };
    let hi = x - kf * LN2_HI;
    let lo = kf * LN2_LO;
    let r = hi - lo;
    let rr = r * r;
    let c = r - rr * (P1 + rr * (P2 + rr * (P3 + rr * (P4 + rr * P5))));
    let y = 1.0 + (r * c / (2.0 - c) - lo + hi);
    // scalbn(y, k) for -1022 ≤ k ≤ 1023: one exact power-of-two multiply.
    let scaled = y * f64::from_bits((kf + SCALE_BIAS).to_bits() << 52);
    if ax >= TINY { scaled } else { 1.0 + x }
}

/// msun's `e_log.c` reduction of a positive normal finite `x`:
/// `x = 2^k·(1 + f)` with `√2/2 ≤ 1 + f < √2`, then `s = f/(2 + f)`.
struct LnReduced {
    dk: f64,
    f: f64,
    hfsq: f64,
    s: f64,
    z: f64,
    w: f64,
}

#[inline(always)]
fn ln_reduce(x: f64) -> LnReduced {
    let ui = x.to_bits();
    let hx = ((ui >> 32) as u32).wrapping_add(0x3ff0_0000 - 0x3fe6_a09e);
    let k = ((hx >> 20) as i32) - 0x3ff;
    let hx = (hx & 0x000f_ffff) + 0x3fe6_a09e;
    let m = f64::from_bits(((hx as u64) << 32) | (ui & 0xffff_ffff));
    let f = m - 1.0;
    let s = f / (2.0 + f);
    let z = s * s;
    LnReduced { dk: k as f64, f, hfsq: 0.5 * f * f, s, z, w: z * z }
}

/// `ln(x)` for a positive normal finite `x`, as msun's `e_log.c`.
#[inline(always)]
fn ln_lane(x: f64) -> f64 {
    let LnReduced { dk, f, hfsq, s, z, w } = ln_reduce(x);
    let t1 = w * (LG2 + w * (LG4 + w * LG6));
    let t2 = z * (LG1 + w * (LG3 + w * (LG5 + w * LG7)));
    let r = t2 + t1;
    s * (hfsq + r) + dk * LN2_LO - hfsq + f + dk * LN2_HI
}

/// Runs `lane` on every element, then `slow` (libm) on any element
/// outside the lane's range `lo ..= hi` (NaN included).
#[inline(always)]
fn batch<const N: usize>(
    x: &[f64; N],
    out: &mut [f64; N],
    lane: impl Fn(f64) -> f64,
    (lo, hi): (f64, f64),
    slow: fn(f64) -> f64,
) {
    // Whether any element is outside the range (NaN fails both compares),
    // as an integer OR, which reduces in vector lanes, where a `bool` AND
    // had become one scalar compare and branch per element.
    let mut outside = 0u64;
    for i in 0..N {
        // A lane outside its range computes a value that is thrown away
        // below (the lanes are plain float and wrapping integer arithmetic,
        // defined for any input), so no clamp on the way in.
        out[i] = lane(x[i]);
        outside |= u64::from(!((x[i] >= lo) & (x[i] <= hi)));
    }
    if outside == 0 {
        return;
    }
    for i in 0..N {
        if !(lo..=hi).contains(&x[i]) {
            out[i] = slow(x[i]);
        }
    }
}

/// The arguments each lane covers, inclusive.
const EXP_RANGE: (f64, f64) = (EXP_MIN, EXP_MAX);
const LN_RANGE: (f64, f64) = (f64::MIN_POSITIVE, f64::MAX);
/// `|x| < 0.5`.
const ASIN_RANGE: (f64, f64) = (-0.499_999_999_999_999_94, 0.499_999_999_999_999_94);

/// `out[i] = exp(x[i])`, bit for bit `libm::exp`. Inlined into a caller's
/// kernel (`bekker`'s integrands), which is built for baseline x86-64 and
/// for AVX2: the same IEEE operations on two or four lanes (FMA is not
/// enabled), so the same bits; the tests hold both builds to libm.
#[inline(always)]
pub fn exp<const N: usize>(x: &[f64; N], out: &mut [f64; N]) {
    // `contains` is false for NaN.
    batch(x, out, exp_lane, EXP_RANGE, libm::exp)
}

/// `out[i] = ln(x[i])`, bit for bit `libm::log`; see [`exp`].
#[inline(always)]
pub fn ln<const N: usize>(x: &[f64; N], out: &mut [f64; N]) {
    batch(x, out, ln_lane, LN_RANGE, libm::log)
}

const PS0: f64 = f64::from_bits(0x3fc5_5555_5555_5555); // 1.66666666666666657415e-1
const PS1: f64 = f64::from_bits(0xbfd4_d612_03eb_6f7d); // -3.25565818622400915405e-1
const PS2: f64 = f64::from_bits(0x3fc9_c155_0e88_4455); // 2.01212532134862925881e-1
const PS3: f64 = f64::from_bits(0xbfa4_8228_b568_8f3b); // -4.00555345006794114027e-2
const PS4: f64 = f64::from_bits(0x3f49_efe0_7501_b288); // 7.91534994289814532176e-4
const PS5: f64 = f64::from_bits(0x3f02_3de1_0dfd_f709); // 3.47933107596021167570e-5
const QS1: f64 = f64::from_bits(0xc003_3a27_1c8a_2d4b); // -2.40339491173441421878
const QS2: f64 = f64::from_bits(0x4000_2ae5_9c59_8ac8); // 2.02094576023350569471
const QS3: f64 = f64::from_bits(0xbfe6_066c_1b8d_0159); // -6.88283971605453293030e-1
const QS4: f64 = f64::from_bits(0x3fb3_b8c5_b12e_9282); // 7.70381505559019352791e-2
/// msun's `asin` returns `x` itself below `2^-26` (high word 0x3e500000).
const ASIN_TINY: f64 = f64::from_bits(0x3e50_0000_0000_0000);

/// `asin(x)` for `|x| < 0.5`, as msun's `e_asin.c` there: `x + x·R(x²)`.
#[inline(always)]
fn asin_lane(x: f64) -> f64 {
    let z = x * x;
    let p = z * (PS0 + z * (PS1 + z * (PS2 + z * (PS3 + z * (PS4 + z * PS5)))));
    let q = 1.0 + z * (QS1 + z * (QS2 + z * (QS3 + z * QS4)));
    let y = x + x * (p / q);
    if x.abs() < ASIN_TINY { x } else { y }
}

/// `asin(x)` of one argument, bit for bit `libm::asin`.
#[inline(always)]
pub fn asin1(x: f64) -> f64 {
    if x.abs() < 0.5 { asin_lane(x) } else { libm::asin(x) }
}

/// `out[i] = asin(x[i])`, bit for bit `libm::asin`: the contact arcs put
/// `x/r` below 0.5, and lanes at or beyond it take `libm`; see [`exp`].
#[inline(always)]
pub fn asin<const N: usize>(x: &[f64; N], out: &mut [f64; N]) {
    batch(x, out, asin_lane, ASIN_RANGE, libm::asin)
}

/// `1/k!` for `k = 2 ..= 13`, each the nearest double: `e^r`'s Taylor
/// coefficients. On `|r| ≤ ln2/2` the remainder after degree 13 is below
/// `5.9e-18·e^r` (0.05 ulp), so no fitted coefficients are needed.
const INV_FACT: [f64; 12] = [
    f64::from_bits(0x3fe0_0000_0000_0000),
    f64::from_bits(0x3fc5_5555_5555_5555),
    f64::from_bits(0x3fa5_5555_5555_5555),
    f64::from_bits(0x3f81_1111_1111_1111),
    f64::from_bits(0x3f56_c16c_16c1_6c17),
    f64::from_bits(0x3f2a_01a0_1a01_a01a),
    f64::from_bits(0x3efa_01a0_1a01_a01a),
    f64::from_bits(0x3ec7_1de3_a556_c734),
    f64::from_bits(0x3e92_7e4f_b778_9f5c),
    f64::from_bits(0x3e5a_e645_67f5_44e4),
    f64::from_bits(0x3e21_eed8_eff8_d898),
    f64::from_bits(0x3de6_1246_13a8_6d09),
];
/// `1.5·2^52`: `x + SHIFT` rounds `x` to the nearest integer (ties to even)
/// into the low mantissa bits, for `|x| < 2^51`.
const SHIFT: f64 = f64::from_bits(0x4338_0000_0000_0000);

/// `exp(x)` for `EXP_MIN ≤ x ≤ EXP_MAX` with fused multiply-adds and no
/// division: `k = round(x/ln2)`, `r = x − k·ln2` (Cody–Waite, exact high
/// part), `e^r` by Horner to degree 13, times `2^k`.
#[inline(always)]
fn exp_lane_fused(x: f64) -> f64 {
    let kd = x.mul_add(INV_LN2, SHIFT);
    let kf = kd - SHIFT;
    // LN2_HI has 32 trailing zero bits, so k·LN2_HI is exact and so is the
    // difference from x (Sterbenz): only the LN2_LO term rounds.
    let r = (-kf).mul_add(LN2_LO, (-kf).mul_add(LN2_HI, x));
    let mut p = INV_FACT[11];
    for c in INV_FACT[..11].iter().rev() {
        p = p.mul_add(r, *c);
    }
    let y = p.mul_add(r, 1.0).mul_add(r, 1.0);
    // kd's low bits hold k; (k + 1023) << 52 is 2^k for -1022 ≤ k ≤ 1023.
    y * f64::from_bits(kd.to_bits().wrapping_add(1023) << 52)
}

/// `ln(x)` for a positive normal finite `x`: msun's reduction and
/// polynomial (see [`ln_lane`]) with its products and sums fused.
#[inline(always)]
fn ln_lane_fused(x: f64) -> f64 {
    let LnReduced { dk, f, hfsq, s, z, w } = ln_reduce(x);
    let t1 = w * w.mul_add(w.mul_add(LG6, LG4), LG2);
    let t2 = z * w.mul_add(w.mul_add(w.mul_add(LG7, LG5), LG3), LG1);
    let lo = s.mul_add(hfsq + (t2 + t1), dk * LN2_LO);
    dk.mul_add(LN2_HI, (lo - hfsq) + f)
}

/// `asin(x)` for `|x| < 0.5`: msun's `x + x·P(x²)/Q(x²)` (see
/// [`asin_lane`]) with its products and sums fused.
#[inline(always)]
fn asin_lane_fused(x: f64) -> f64 {
    let z = x * x;
    let p = z * z.mul_add(z.mul_add(z.mul_add(z.mul_add(z.mul_add(PS5, PS4), PS3), PS2), PS1), PS0);
    let q = z.mul_add(z.mul_add(z.mul_add(z.mul_add(QS4, QS3), QS2), QS1), 1.0);
    x.mul_add(p / q, x)
}

/// Which [`Numerics`] a model runs, by name: what a recording stores and a
/// configuration may pin.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NumericsKind {
    /// [`Msun`]: libm's bits, the numerics of recordings made before
    /// [`Fused`] existed (they carry no name and replay in these).
    Msun,
    /// [`Fused`]: the default.
    #[default]
    Fused,
}

impl NumericsKind {
    /// Every name, as a configuration spells it.
    pub const NAMES: [&'static str; 2] = ["msun", "fused"];

    /// The name a recording and a configuration use.
    pub fn name(self) -> &'static str {
        match self {
            Self::Msun => "msun",
            Self::Fused => "fused",
        }
    }

    /// The numerics of `name` ([`NumericsKind::name`]).
    pub fn from_name(name: &str) -> Option<Self> {
        [Self::Msun, Self::Fused].into_iter().find(|k| k.name() == name)
    }
}

/// The arithmetic of the soil kernel: its `exp`, `ln`, `asin` and
/// `a·b + c`. A model runs one numerics for its whole life, and a
/// recording names it, so a re-run from the recording gives its bits.
pub trait Numerics: Copy + 'static {
    /// `out[i] = exp(x[i])`.
    fn exp<const N: usize>(x: &[f64; N], out: &mut [f64; N]);
    /// `out[i] = ln(x[i])`.
    fn ln<const N: usize>(x: &[f64; N], out: &mut [f64; N]);
    /// `out[i] = asin(x[i])`.
    fn asin<const N: usize>(x: &[f64; N], out: &mut [f64; N]);
    /// `asin(x)` of one argument.
    fn asin1(x: f64) -> f64;
    /// `a·b + c`: two roundings ([`Msun`]) or one ([`Fused`]).
    fn mul_add(a: f64, b: f64, c: f64) -> f64;
}

/// libm's bits: msun's algorithms operation for operation, products and
/// sums rounded separately.
#[derive(Debug, Clone, Copy)]
pub struct Msun;

/// Fused multiply-adds throughout and a division-free `exp`: each lane
/// within 1 ulp of libm (tests), one rounding per `a·b + c`.
#[derive(Debug, Clone, Copy)]
pub struct Fused;

impl Numerics for Msun {
    #[inline(always)]
    fn exp<const N: usize>(x: &[f64; N], out: &mut [f64; N]) {
        exp(x, out)
    }
    #[inline(always)]
    fn ln<const N: usize>(x: &[f64; N], out: &mut [f64; N]) {
        ln(x, out)
    }
    #[inline(always)]
    fn asin<const N: usize>(x: &[f64; N], out: &mut [f64; N]) {
        asin(x, out)
    }
    #[inline(always)]
    fn asin1(x: f64) -> f64 {
        asin1(x)
    }
    #[inline(always)]
    fn mul_add(a: f64, b: f64, c: f64) -> f64 {
        a * b + c
    }
}

impl Numerics for Fused {
    #[inline(always)]
    fn exp<const N: usize>(x: &[f64; N], out: &mut [f64; N]) {
        batch(x, out, exp_lane_fused, EXP_RANGE, libm::exp)
    }
    #[inline(always)]
    fn ln<const N: usize>(x: &[f64; N], out: &mut [f64; N]) {
        batch(x, out, ln_lane_fused, LN_RANGE, libm::log)
    }
    #[inline(always)]
    fn asin<const N: usize>(x: &[f64; N], out: &mut [f64; N]) {
        batch(x, out, asin_lane_fused, ASIN_RANGE, libm::asin)
    }
    #[inline(always)]
    fn asin1(x: f64) -> f64 {
        if x.abs() < 0.5 { asin_lane_fused(x) } else { libm::asin(x) }
    }
    #[inline(always)]
    fn mul_add(a: f64, b: f64, c: f64) -> f64 {
        a.mul_add(b, c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// The batches as the AVX2 kernels build them.
    #[cfg(target_arch = "x86_64")]
    mod avx2 {
        #[target_feature(enable = "avx2")]
        pub fn exp(x: &[f64; 12], out: &mut [f64; 12]) {
            super::exp(x, out)
        }
        #[target_feature(enable = "avx2")]
        pub fn ln(x: &[f64; 12], out: &mut [f64; 12]) {
            super::ln(x, out)
        }
        #[target_feature(enable = "avx2")]
        pub fn asin(x: &[f64; 12], out: &mut [f64; 12]) {
            super::asin(x, out)
        }
    }

    /// Holds both builds of a batch to `reference` (see [`check_build`]);
    /// the AVX2 one where the CPU has AVX2.
    fn check(name: &str, xs: &[f64], pad: f64, batch: fn(&[f64; 12], &mut [f64; 12]), reference: fn(f64) -> f64) {
        check_build(name, xs, pad, batch, reference);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY (each closure): the CPU has AVX2, tested just above.
            let avx2: fn(&[f64; 12], &mut [f64; 12]) = match name {
                "exp" => |x, o| unsafe { avx2::exp(x, o) },
                "ln" => |x, o| unsafe { avx2::ln(x, o) },
                _ => |x, o| unsafe { avx2::asin(x, o) },
            };
            check_build(name, xs, pad, avx2, reference);
        }
    }

    /// Holds `batch` to `reference` bit for bit on every `x` (batches of
    /// 12, the last padded with `pad`).
    fn check_build(name: &str, xs: &[f64], pad: f64, batch: fn(&[f64; 12], &mut [f64; 12]), reference: fn(f64) -> f64) {
        for chunk in xs.chunks(12) {
            let mut x = [pad; 12];
            x[..chunk.len()].copy_from_slice(chunk);
            let mut got = [0.0; 12];
            batch(&x, &mut got);
            for (a, b) in x.iter().zip(got) {
                let want = reference(*a);
                assert!(
                    want.to_bits() == b.to_bits() || (want.is_nan() && b.is_nan()),
                    "{name}({a:e}) = {b:e}, libm {want:e}"
                );
            }
        }
    }

    /// The fused batches as the AVX2 + FMA kernel builds them.
    #[cfg(target_arch = "x86_64")]
    mod avx2_fma {
        use super::super::{Fused, Numerics};
        #[target_feature(enable = "avx2,fma")]
        pub fn exp(x: &[f64; 12], out: &mut [f64; 12]) {
            Fused::exp(x, out)
        }
        #[target_feature(enable = "avx2,fma")]
        pub fn ln(x: &[f64; 12], out: &mut [f64; 12]) {
            Fused::ln(x, out)
        }
        #[target_feature(enable = "avx2,fma")]
        pub fn asin(x: &[f64; 12], out: &mut [f64; 12]) {
            Fused::asin(x, out)
        }
    }

    type Batch = fn(&[f64; 12], &mut [f64; 12]);

    /// How many doubles apart `a` and `b` are (both finite, same sign).
    fn ulps(a: f64, b: f64) -> u64 {
        (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs()
    }

    /// The largest distance from `reference`, in ulp, of the fused batch on
    /// `xs`, after holding its baseline build (software `fma` where the CPU
    /// has none: here the C library's) and its AVX2 + FMA build to the
    /// same bits.
    fn fused_max_ulps(name: &str, xs: &[f64], pad: f64, reference: fn(f64) -> f64) -> u64 {
        let baseline: Batch = match name {
            "exp" => |x, o| Fused::exp(x, o),
            "ln" => |x, o| Fused::ln(x, o),
            _ => |x, o| Fused::asin(x, o),
        };
        #[cfg(target_arch = "x86_64")]
        let wide: Option<Batch> =
            (std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")).then(|| {
                // SAFETY (each closure): the CPU has AVX2 and FMA, tested just above.
                let f: Batch = match name {
                    "exp" => |x, o| unsafe { avx2_fma::exp(x, o) },
                    "ln" => |x, o| unsafe { avx2_fma::ln(x, o) },
                    _ => |x, o| unsafe { avx2_fma::asin(x, o) },
                };
                f
            });
        #[cfg(not(target_arch = "x86_64"))]
        let wide: Option<Batch> = None;
        let mut worst = 0;
        for chunk in xs.chunks(12) {
            let mut x = [pad; 12];
            x[..chunk.len()].copy_from_slice(chunk);
            let (mut a, mut b) = ([0.0; 12], [0.0; 12]);
            baseline(&x, &mut a);
            if let Some(wide) = wide {
                wide(&x, &mut b);
                for i in 0..12 {
                    assert!(
                        a[i].to_bits() == b[i].to_bits() || (a[i].is_nan() && b[i].is_nan()),
                        "{name}({:e}) builds",
                        x[i]
                    );
                }
            }
            for i in 0..12 {
                let want = reference(x[i]);
                if want.is_nan() || a[i].is_nan() {
                    assert!(want.is_nan() && a[i].is_nan(), "{name}({:e}) = {:e}, libm {want:e}", x[i], a[i]);
                } else if want != a[i] {
                    assert_eq!(want.is_sign_negative(), a[i].is_sign_negative(), "{name}({:e})", x[i]);
                    worst = worst.max(ulps(want, a[i]));
                }
            }
        }
        worst
    }

    /// The fused numerics over the arguments the model produces and
    /// beyond: within 1 ulp of libm everywhere (libm itself is within
    /// 1 ulp of the true value), and bit-identical across builds.
    #[test]
    fn fused_lanes_are_within_one_ulp_of_libm_in_every_build() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut report = Vec::new();
        for (lo, hi) in [(-10.0, 0.0), (-50.0, 1.0), (-708.0, 709.0), (-1e-6, 1e-6)] {
            let mut xs: Vec<f64> = (0..1_000_000).map(|_| rng.random_range(lo..hi)).collect();
            xs.extend([0.0, -0.0, EXP_MIN, EXP_MAX, EXP_MIN.next_down(), 709.78, -745.2, f64::NAN, f64::INFINITY]);
            xs.extend([f64::NEG_INFINITY, 1e-300, -1e-300, 5e-324]);
            report.push(("exp", lo, hi, fused_max_ulps("exp", &xs, 0.0, libm::exp)));
        }
        let sinkages: Vec<f64> = (0..1_000_000).map(|_| libm::exp(rng.random_range(-14.0..0.7))).collect();
        report.push(("ln", 1e-6, 2.0, fused_max_ulps("ln", &sinkages, 1.0, libm::log)));
        let mut any: Vec<f64> =
            (0..1_000_000).map(|_| f64::from_bits(rng.random_range(1..0x7ff0_0000_0000_0000u64))).collect();
        any.extend([1.0, 0.0, -0.0, -1.0, 5e-324, f64::MIN_POSITIVE, f64::MAX, f64::INFINITY, f64::NAN]);
        any.extend([1.0f64.next_up(), 1.0f64.next_down(), std::f64::consts::SQRT_2]);
        report.push(("ln", 0.0, f64::MAX, fused_max_ulps("ln", &any, 1.0, libm::log)));
        let mut arcs: Vec<f64> = (0..1_000_000).map(|_| rng.random_range(-0.5..0.5)).collect();
        arcs.extend([0.0, -0.0, 0.5, -0.5, 0.975, 1.5, f64::NAN, ASIN_TINY, 1e-300, 5e-324]);
        report.push(("asin", -0.5, 0.5, fused_max_ulps("asin", &arcs, 0.0, libm::asin)));
        for (name, lo, hi, worst) in &report {
            eprintln!("fused {name} on [{lo:e}, {hi:e}]: at most {worst} ulp from libm");
            assert!(*worst <= 1, "fused {name} on [{lo:e}, {hi:e}]: {worst} ulp from libm");
        }
        assert_eq!(Fused::asin1(0.3).to_bits(), {
            let mut o = [0.0; 12];
            Fused::asin(&[0.3; 12], &mut o);
            o[0].to_bits()
        });
    }

    fn check_exp(xs: &[f64]) {
        check("exp", xs, 0.0, exp, libm::exp);
    }

    fn check_ln(xs: &[f64]) {
        check("ln", xs, 1.0, ln, libm::log);
    }

    /// The baseline (two-lane) build gives the bits the AVX2 build and
    /// libm give, where the test machine has AVX2 and the public functions
    /// take that build.
    #[test]
    fn the_baseline_build_equals_libm_too() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(10);
        for _ in 0..50_000 {
            let x: [f64; 12] = std::array::from_fn(|_| rng.random_range(-20.0..1.0));
            let (mut e, mut l, mut a) = ([0.0; 12], [0.0; 12], [0.0; 12]);
            batch(&x, &mut e, exp_lane, EXP_RANGE, libm::exp);
            let z = x.map(libm::exp);
            batch(&z, &mut l, ln_lane, LN_RANGE, libm::log);
            let s = x.map(|v| v / 40.0);
            batch(&s, &mut a, asin_lane, ASIN_RANGE, libm::asin);
            for i in 0..12 {
                assert_eq!(e[i].to_bits(), libm::exp(x[i]).to_bits(), "exp({})", x[i]);
                assert_eq!(l[i].to_bits(), libm::log(z[i]).to_bits(), "ln({})", z[i]);
                assert_eq!(a[i].to_bits(), libm::asin(s[i]).to_bits(), "asin({})", s[i]);
            }
        }
    }

    /// Edges of every branch msun takes, and the special values.
    #[test]
    fn exp_equals_libm_at_every_branch_edge() {
        let mut xs = vec![0.0, -0.0, 1.0, -1.0, f64::INFINITY, f64::NEG_INFINITY, f64::NAN, EXP_MIN, EXP_MAX];
        for edge_hi in [0x3ff0_a2b2u64, 0x3fd6_2e42, 0x3e30_0000, 0x4086_232b] {
            for d in -3i64..=3 {
                let b = ((edge_hi << 32) as i64 + d * 0x1_0000_0000 + d) as u64;
                xs.push(f64::from_bits(b));
                xs.push(-f64::from_bits(b));
            }
        }
        for x in [EXP_MIN, EXP_MAX, 709.78, 709.79, -745.2, -745.1, 710.0, -720.0, 1e-300, -1e-300, 5e-324] {
            xs.extend([x, x.next_up(), x.next_down()]);
        }
        check_exp(&xs);
    }

    /// Random arguments over the range the model uses (shear: −j/K in
    /// [−10, 0]; pressure: n·ln z down to −50) and beyond, a million each.
    #[test]
    fn exp_equals_libm_over_random_arguments() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for (lo, hi) in [(-10.0, 0.0), (-50.0, 1.0), (-708.0, 709.0), (-1e-6, 1e-6)] {
            let xs: Vec<f64> = (0..1_000_000).map(|_| rng.random_range(lo..hi)).collect();
            check_exp(&xs);
        }
    }

    #[test]
    fn asin_equals_libm_over_random_and_special_arguments() {
        assert_eq!(ASIN_RANGE, (-(0.5f64.next_down()), 0.5f64.next_down()), "|x| < 0.5");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut xs: Vec<f64> = (0..1_000_000).map(|_| rng.random_range(-1.0..1.0)).collect();
        xs.extend((0..200_000).map(|_| rng.random_range(-1e-7..1e-7)));
        xs.extend([0.0, -0.0, 0.5, -0.5, 1.0, -1.0, 1.5, f64::NAN, ASIN_TINY, -ASIN_TINY, 5e-324, 0.975]);
        xs.extend([0.5f64.next_down(), ASIN_TINY.next_down(), ASIN_TINY.next_up(), f64::MIN_POSITIVE]);
        check("asin", &xs, 0.0, asin, libm::asin);
        for x in xs {
            assert!(libm::asin(x).to_bits() == asin1(x).to_bits() || x.is_nan() || x.abs() > 1.0, "asin1({x:e})");
        }
    }

    #[test]
    fn ln_equals_libm_over_random_and_special_arguments() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        // Sinkages of micrometres to metres, then any positive double.
        let xs: Vec<f64> = (0..1_000_000).map(|_| libm::exp(rng.random_range(-14.0..0.7))).collect();
        check_ln(&xs);
        let xs: Vec<f64> =
            (0..1_000_000).map(|_| f64::from_bits(rng.random_range(1..0x7ff0_0000_0000_0000u64))).collect();
        check_ln(&xs);
        let mut xs = vec![1.0, 0.0, -0.0, -1.0, 5e-324, f64::MIN_POSITIVE, f64::MAX, f64::INFINITY, f64::NAN];
        xs.extend([f64::MIN_POSITIVE.next_down(), 1.0f64.next_up(), 1.0f64.next_down(), std::f64::consts::SQRT_2]);
        check_ln(&xs);
    }
}
