//! The per-tick CSV record written by `simulate`.
//!
//! Floats are written in Rust's shortest round-trip form, so the file holds
//! the exact bits the model produced and a golden digest of it is meaningful.
//! Formatting appends to a caller-owned buffer; nothing here does I/O.

use std::fmt::Write as _;
use std::io::Write as _;

use crate::model::TickOutputs;

/// The required leading columns, exactly as the issue specifies them.
pub const REQUIRED_HEADER: &str = "t_s,seat_accel_m_s2,cab_pitch_accel_rad_s2,cab_roll_accel_rad_s2,floor1_accel_m_s2,floor2_accel_m_s2,floor3_accel_m_s2,floor4_accel_m_s2";

/// The full header: required columns, then rear-frame motion under each
/// mount (rig setpoints), soil forces and phases, tyre forces, exciter.
pub fn header() -> String {
    let mut h = String::from(REQUIRED_HEADER);
    for q in ["disp_m", "vel_m_s", "accel_m_s2"] {
        for i in 1..=4 {
            let _ = write!(h, ",rf_mount{i}_{q}");
        }
    }
    h.push_str(",drum_soil1_force_n,drum_soil2_force_n,drum_phase1,drum_phase2");
    h.push_str(",tyre1_force_n,tyre2_force_n,tyre1_hop,tyre2_hop,exciter_force_n");
    h
}

/// Decimal places needed to print `t = k·dt` exactly enough to be unique.
pub fn time_decimals(dt_s: f64) -> usize {
    let mut d = 0;
    while d < 9 && ((dt_s * 10f64.powi(d as i32)).round() - dt_s * 10f64.powi(d as i32)).abs() > 1e-9 {
        d += 1;
    }
    d
}

/// Appends `v` in Rust's `{:e}` layout (shortest round-trip digits,
/// `d.ddde<exp>`) at a fraction of std's cost (its float formatting was a
/// quarter of a `simulate` run). dragonbox writes that layout itself, with
/// `E` for `e` (`-1.25E-7`, `4.2E4`), so the text is copied and one byte
/// changed. It replaced zmij, whose digits cost ~20 % fewer instructions
/// but come as `[-]iii.fff` for exponents −5 ..= 15: moving them into this
/// layout cost twice zmij's own digits (callgrind, travel: the CSV thread
/// went from 12.0 k to 7.8 k instructions per row). Both are Schubfach-family, shortest and
/// correctly rounded; their digits agreed on 2·10^7 random doubles. The
/// text is std's except where the last of 17 digits is an exact tie:
/// these round half to even, std away from zero; both read back as the
/// same bits.
fn push_exp(buf: &mut Vec<u8>, digits: &mut dragonbox::Buffer, v: f64) {
    if v == 0.0 {
        // Frequent (a travel run's exciter force, the rest state at t = 0).
        buf.extend_from_slice(if v.is_sign_negative() { b"-0e0" } else { b"0e0" });
        return;
    }
    if !v.is_finite() {
        // NaN and ±inf are rare; std writes them (`NaN`, `inf`, `-inf`).
        push_fmt(buf, format_args!("{v:e}"));
        return;
    }
    let text = digits.format_finite(v).as_bytes();
    let mut out = [0u8; EXP_TEXT_MAX];
    // dragonbox's longest text is 24 bytes; the clamp keeps any in bounds.
    let len = text.len().min(EXP_TEXT_MAX);
    // Eight bytes at a time, each a fixed-length copy (a copy of the text's
    // own length is a `memcpy` call), then the last few.
    let words = len / 8;
    for i in 0..words {
        out[8 * i..8 * i + 8].copy_from_slice(&text[8 * i..8 * i + 8]);
    }
    out[8 * words..len].iter_mut().zip(&text[8 * words..len]).for_each(|(d, s)| *d = *s);
    // The marker is within the last five bytes: `E`, a sign, three digits.
    let from = len.saturating_sub(5);
    if let Some(e) = out[from..len].iter().rposition(|&c| c == b'E') {
        out[from + e] = b'e';
    }
    push_fixed(buf, &out, len);
}

/// Room for any `{:e}` text of a finite double: sign, 17 digits, dot,
/// `e`, exponent sign and three digits are 24 bytes.
const EXP_TEXT_MAX: usize = 32;

/// Appends `out[..m]`: one fixed-size copy into reserved room instead of
/// a `memcpy` call per value (a variable-length copy is one).
fn push_fixed(buf: &mut Vec<u8>, out: &[u8; EXP_TEXT_MAX], m: usize) {
    let m = m.min(EXP_TEXT_MAX);
    buf.reserve(EXP_TEXT_MAX);
    let len = buf.len();
    // SAFETY: `reserve` left room for EXP_TEXT_MAX bytes past `len`, so the
    // copy stays inside the allocation; the first `m` of them are `out`'s
    // initialised bytes, and only those become part of the vector.
    unsafe {
        std::ptr::copy_nonoverlapping(out.as_ptr(), buf.as_mut_ptr().add(len), EXP_TEXT_MAX);
        buf.set_len(len + m);
    }
}

/// Writes `v` in decimal at the start of `out` (room for 20 digits and a
/// sign); returns the length.
fn write_int(out: &mut [u8], v: i64) -> usize {
    let sign = usize::from(v < 0);
    out[0] = b'-';
    let mut n = v.unsigned_abs();
    let mut len = sign + 1;
    let mut rest = n / 10;
    while rest > 0 {
        rest /= 10;
        len += 1;
    }
    // Back to front, straight into `out` (no copy of a variable length).
    let mut at = len;
    loop {
        at -= 1;
        out[at] = b'0' + (n % 10) as u8;
        n /= 10;
        if n == 0 {
            break;
        }
    }
    len
}

/// Appends formatted text; writing to a `Vec` cannot fail.
fn push_fmt(buf: &mut Vec<u8>, args: std::fmt::Arguments) {
    if buf.write_fmt(args).is_err() {
        unreachable!("io::Write for Vec<u8> is infallible");
    }
}

/// Appends a decimal integer.
fn push_int(buf: &mut Vec<u8>, v: i64) {
    let mut out = [0u8; 21];
    let n = write_int(&mut out, v);
    buf.extend_from_slice(&out[..n]);
}

/// `10^k` for `k = 0 ..= 9` ([`time_decimals`]'s range), exact in both types.
const POW10: [u64; 10] = [1, 10, 100, 1_000, 10_000, 100_000, 1_000_000, 10_000_000, 100_000_000, 1_000_000_000];

/// Appends `v` with `decimals` places, exactly as `{:.*}` writes it. A tick
/// time `k·dt` at `time_decimals(dt)` places is within a rounding of an
/// integer number `n` of units of the last place, and then std's rounding
/// of `v`'s exact value is `n` too: `n` is written with integer arithmetic
/// (std's exact-precision formatting was a tenth of the CSV writer's
/// time). Anything else, or a negative or non-finite `v`, goes to std.
fn push_decimals(buf: &mut Vec<u8>, v: f64, decimals: usize) {
    let Some(&unit) = POW10.get(decimals) else {
        return push_fmt(buf, format_args!("{v:.decimals$}"));
    };
    let scaled = v * unit as f64;
    let n = scaled.round();
    // |scaled − n| < 1/4 and scaled < 2^50 (its rounding error ≤ 2^-3):
    // the exact v·10^decimals is within 3/8 of n, so it rounds to n.
    if !(v.is_sign_positive() && scaled < (1u64 << 50) as f64 && (scaled - n).abs() < 0.25) {
        return push_fmt(buf, format_args!("{v:.decimals$}"));
    }
    let n = n as u64;
    push_int(buf, (n / unit) as i64);
    if decimals > 0 {
        let mut frac = [b'0'; 10];
        frac[0] = b'.';
        let mut rest = n % unit;
        for d in frac[1..=decimals].iter_mut().rev() {
            *d = b'0' + (rest % 10) as u8;
            rest /= 10;
        }
        buf.extend_from_slice(&frac[..=decimals]);
    }
}

/// Appends one record (with newline) to `buf`: ASCII text.
pub fn push_row(buf: &mut Vec<u8>, o: &TickOutputs, t_decimals: usize) {
    let mut digits = dragonbox::Buffer::new();
    push_decimals(buf, o.t_s, t_decimals);
    let mut f = |buf: &mut Vec<u8>, v: f64| {
        buf.push(b',');
        push_exp(buf, &mut digits, v);
    };
    f(buf, o.seat_accel_m_s2);
    f(buf, o.cab_pitch_accel_rad_s2);
    f(buf, o.cab_roll_accel_rad_s2);
    for group in [&o.floor_accel_m_s2, &o.rf_mount_disp_m, &o.rf_mount_vel_m_s, &o.rf_mount_accel_m_s2] {
        group.iter().for_each(|&v| f(buf, v));
    }
    o.forces.drum_soil_n.iter().for_each(|&v| f(buf, v));
    for p in o.drum_phase {
        buf.push(b',');
        push_int(buf, i64::from(p.code()));
    }
    o.forces.tyre_n.iter().for_each(|&v| f(buf, v));
    for hop in o.tyre_hop {
        buf.extend_from_slice(if hop { b",1" } else { b",0" });
    }
    f(buf, o.forces.exciter_n);
    buf.push(b'\n');
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_starts_with_the_required_columns_and_rows_match_it() {
        let h = header();
        assert!(h.starts_with(REQUIRED_HEADER));
        let mut row = Vec::new();
        push_row(&mut row, &TickOutputs { t_s: 1.234, ..Default::default() }, 3);
        let row = String::from_utf8(row).unwrap();
        assert_eq!(row.trim_end().split(',').count(), h.split(',').count());
        assert!(row.starts_with("1.234,"));
        assert_eq!(time_decimals(1e-3), 3);
        assert_eq!(time_decimals(2.5e-4), 5);
    }

    /// `push_decimals` writes exactly what `{:.*}` writes: tick times at
    /// every rate `time_decimals` allows, their neighbours, and values that
    /// are not tick times (which std writes).
    #[test]
    fn tick_time_text_is_std_text() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut cases: Vec<(f64, usize)> = Vec::new();
        for dt in [1e-3, 2.5e-4, 5e-4, 1e-4, 0.01, 0.1, 1.0, 1.0 / 1024.0, 2e-5, 1e-9] {
            let d = time_decimals(dt);
            for _ in 0..20_000 {
                let k: u64 = rng.random_range(0..200_000_000);
                let t = k as f64 * dt;
                cases.extend([(t, d), (t.next_up(), d), (t.next_down(), d)]);
            }
        }
        for d in 0..=10 {
            cases.extend((0..5_000).map(|_| (rng.random_range(-1e6..1e6), d)));
            cases.extend([0.5, 1.5, 2.5, 0.125, 1e15, 1e16, 0.0, -0.0, f64::NAN, f64::INFINITY].map(|v| (v, d)));
        }
        let mut got = Vec::new();
        for (v, d) in cases {
            got.clear();
            push_decimals(&mut got, v, d);
            assert_eq!(std::str::from_utf8(&got).unwrap(), format!("{v:.d$}"), "{v:e} at {d} places");
        }
    }

    /// `push_exp` writes exactly what `{:e}` writes: random bit patterns
    /// (every exponent), values the model produces, powers of ten and
    /// their neighbours (where the exponent's digit count changes), zeros.
    #[test]
    fn exp_text_is_std_text() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut xs: Vec<f64> = (0..400_000).map(|_| f64::from_bits(rng.random::<u64>())).collect();
        xs.extend((0..400_000).map(|_| rng.random_range(-1e5..1e5) * libm::exp(rng.random_range(-30.0..5.0))));
        for e in -30..=30 {
            let p = 10f64.powi(e);
            xs.extend([p, -p, 1.5 * p, p.next_up(), p.next_down(), 123_456.789 * p]);
        }
        xs.extend([0.0, -0.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 5e-324, f64::MAX, f64::MIN_POSITIVE]);
        let mut digits = dragonbox::Buffer::new();
        let mut got = Vec::new();
        let mut ties = 0;
        let n = xs.len();
        for x in xs {
            got.clear();
            push_exp(&mut got, &mut digits, x);
            let got = std::str::from_utf8(&got).unwrap();
            let want = format!("{x:e}");
            // Where the 17th digit is an exact tie dragonbox rounds half to even
            // (as Python's repr) and std away from zero: both read back as
            // `x`, with as many digits. Everywhere else the text is std's.
            if got != want {
                assert_eq!(got.len(), want.len(), "{got} vs {want}");
                assert_eq!(got.parse::<f64>().map(f64::to_bits), Ok(x.to_bits()), "{got} vs {want}");
                ties += 1;
            }
        }
        assert!(ties * 1000 < n, "{ties} of {n} differ from std");
        let mut s = Vec::new();
        for v in [-1234567i64, -1, 0, 7, 10, 99, 100, i64::MAX, i64::MIN + 1] {
            s.clear();
            push_int(&mut s, v);
            assert_eq!(s, v.to_string().as_bytes());
        }
    }
}
