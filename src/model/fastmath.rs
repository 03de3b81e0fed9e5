//! `exp` and `ln` over a batch of lanes, bit-identical to `libm` (the
//! FreeBSD msun algorithms that `libm` ports), written branch-free so that
//! the compiler turns a batch into SSE2 vector code: baseline x86-64, no
//! runtime CPU dispatch, no FMA, so every x86-64 gives the same bits.
//!
//! Why: the Bekker integrals take `z^n = exp(n·ln z)` and the shear
//! `1 − e^(−j/K)` at every Gauss node, and one scalar `libm` call per node
//! was half of a travel tick. Being bit-identical (not merely close), the
//! change leaves every output and golden digest as it was.
//!
//! The fast path covers the arguments the model produces; any lane outside
//! it (`exp` beyond the normal-result range, `ln` of a non-normal or
//! non-positive number, NaN) is recomputed with `libm`, so the result is
//! `libm`'s for every input. Pure and allocation-free.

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
    // SAFETY: |x| ≤ 709 (the caller clamps), so |x/ln2| + 0.5 < 1024
    // fits an i32; the conversion truncates toward zero as C's cast does.
    let k_far = unsafe { (INV_LN2 * x + half).to_int_unchecked::<i32>() } as f64;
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

/// `ln(x)` for a positive normal finite `x`, as msun's `e_log.c`.
#[inline(always)]
fn ln_lane(x: f64) -> f64 {
    let ui = x.to_bits();
    let hx = ((ui >> 32) as u32).wrapping_add(0x3ff0_0000 - 0x3fe6_a09e);
    let k = ((hx >> 20) as i32) - 0x3ff;
    let hx = (hx & 0x000f_ffff) + 0x3fe6_a09e;
    let m = f64::from_bits(((hx as u64) << 32) | (ui & 0xffff_ffff));
    let f = m - 1.0;
    let hfsq = 0.5 * f * f;
    let s = f / (2.0 + f);
    let z = s * s;
    let w = z * z;
    let t1 = w * (LG2 + w * (LG4 + w * LG6));
    let t2 = z * (LG1 + w * (LG3 + w * (LG5 + w * LG7)));
    let r = t2 + t1;
    let dk = k as f64;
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
    // Outside the range iff `x − clamp(x)` is not ±0 (two distinct doubles
    // never subtract to 0; NaN stays NaN): its bits without the sign,
    // OR-ed over the batch. An integer OR reduces in vector lanes, where
    // a `bool` AND had become one scalar compare and branch per element.
    let mut outside = 0u64;
    for i in 0..N {
        out[i] = lane(x[i]);
        outside |= (x[i] - x[i].clamp(lo, hi)).to_bits() << 1;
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
    batch(x, out, |v: f64| exp_lane(v.clamp(EXP_MIN, EXP_MAX)), EXP_RANGE, libm::exp)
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
            batch(&x, &mut e, |v: f64| exp_lane(v.clamp(EXP_MIN, EXP_MAX)), EXP_RANGE, libm::exp);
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
