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
/// `d.ddde<exp>`) from `zmij`'s digits, at a fraction of std's cost (its
/// float formatting was a quarter of a `simulate` run). zmij (Schubfach)
/// gives ryu's digits at about half ryu's cost; its own tests compare the
/// two over 10^8 random bit patterns. The text is std's except where the
/// last of 17 digits is an exact tie: zmij rounds it half to even, std away
/// from zero; both read back as the same bits.
fn push_exp(buf: &mut Vec<u8>, digits: &mut zmij::Buffer, v: f64) {
    if !v.is_finite() || v == 0.0 {
        // NaN, ±inf and ±0 are rare; std writes them (`NaN`, `inf`, `-0e0`).
        push_fmt(buf, format_args!("{v:e}"));
        return;
    }
    let mut out = [0u8; EXP_TEXT_MAX];
    let m = exp_layout(digits.format_finite(v).as_bytes(), &mut out);
    push_fixed(buf, &out, m);
}

/// Room for any `{:e}` text of a finite double: sign, 17 digits, dot,
/// `e`, exponent sign and three digits are 24 bytes.
const EXP_TEXT_MAX: usize = 32;

/// Rewrites zmij's text into `{:e}` layout in `out`; returns its length.
/// zmij writes `[-]iii.fff` for decimal exponents −5 ..= 15 (`1200.0`,
/// `0.000012345`) and `[-]d[.ddd]e[+-]x` otherwise (`1.5e+300`), always
/// with the shortest digits, so no trailing zero after the first digit.
fn exp_layout(text: &[u8], out: &mut [u8; EXP_TEXT_MAX]) -> usize {
    let (mut m, t) = match text.split_first() {
        Some((b'-', rest)) => (1, rest),
        _ => (0, text),
    };
    out[0] = b'-';
    if let Some(e) = t.iter().position(|&c| c == b'e') {
        // Already `d[.ddd]`: copy it and the exponent, less any `+`.
        let exp = &t[e + 1..];
        let m = put(out, m, &t[..e + 1]);
        return put(out, m, exp.strip_prefix(b"+").unwrap_or(exp));
    }
    let dot = t.iter().position(|&c| c == b'.').unwrap_or(t.len());
    let (int, frac) = (&t[..dot], t.get(dot + 1..).unwrap_or_default());
    let frac = without_trailing_zeros(frac);
    // The significant digits are `int` then `frac` without the zeros at
    // either end; the exponent is where the first of them sits.
    let (first, rest, exp): (u8, [&[u8]; 2], i64) = match int {
        [b'0'] => {
            let lz = frac.iter().take_while(|&&c| c == b'0').count();
            match frac.get(lz) {
                Some(&d) => (d, [&[], &frac[lz + 1..]], -(lz as i64) - 1),
                None => (b'0', [&[], &[]], 0), // not reached: v ≠ 0
            }
        }
        [d, tail @ ..] if frac.is_empty() => (*d, [without_trailing_zeros(tail), &[]], int.len() as i64 - 1),
        [d, tail @ ..] => (*d, [tail, frac], int.len() as i64 - 1),
        [] => (b'0', [&[], &[]], 0), // not reached: zmij writes a digit before the dot
    };
    out[m] = first;
    m += 1;
    if !rest[0].is_empty() || !rest[1].is_empty() {
        out[m] = b'.';
        m = put(out, m + 1, rest[0]);
        m = put(out, m, rest[1]);
    }
    out[m] = b'e';
    m + 1 + write_int(&mut out[m + 1..], exp)
}

/// Copies `bytes` into `out` at `m`; returns the end. A plain loop: an
/// iterator chain or a variable-length `copy_from_slice` (a `memcpy`
/// call) costs more than these few bytes.
fn put(out: &mut [u8; EXP_TEXT_MAX], mut m: usize, bytes: &[u8]) -> usize {
    for &c in bytes {
        out[m] = c;
        m += 1;
    }
    m
}

fn without_trailing_zeros(digits: &[u8]) -> &[u8] {
    &digits[..digits.len() - digits.iter().rev().take_while(|&&c| c == b'0').count()]
}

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

/// Appends one record (with newline) to `buf`: ASCII text.
pub fn push_row(buf: &mut Vec<u8>, o: &TickOutputs, t_decimals: usize) {
    let mut digits = zmij::Buffer::new();
    push_fmt(buf, format_args!("{:.*}", t_decimals, o.t_s));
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

    /// `push_exp` writes exactly what `{:e}` writes: random bit patterns
    /// (every exponent), values the model produces, and the edges of
    /// zmij's decimal and scientific forms.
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
        let mut digits = zmij::Buffer::new();
        let mut got = Vec::new();
        let mut ties = 0;
        let n = xs.len();
        for x in xs {
            got.clear();
            push_exp(&mut got, &mut digits, x);
            let got = std::str::from_utf8(&got).unwrap();
            let want = format!("{x:e}");
            // Where the 17th digit is an exact tie zmij rounds half to even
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
