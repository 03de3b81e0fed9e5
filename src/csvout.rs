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
    let text = digits.format_finite(v).as_bytes();
    let (sign, unsigned) = match text.split_first() {
        Some((b'-', rest)) => (1, rest),
        _ => (0, text),
    };
    // One pass over zmij's text, a plain decimal `iii.fff` or scientific
    // `d[.ddd]e[+-]xx`: its significant digits, where the dot was, and the
    // written exponent (0 for a plain decimal).
    let mut d = [0u8; 32];
    let (mut n, mut dot, mut exp10, mut exp_sign, mut in_exp) = (0, unsigned.len(), 0i64, 1i64, false);
    for (i, &c) in unsigned.iter().enumerate() {
        match c {
            b'.' => dot = i,
            b'e' => {
                in_exp = true;
                dot = dot.min(i);
            }
            b'-' => exp_sign = -1,
            b'+' => {}
            _ if in_exp => exp10 = 10 * exp10 + i64::from(c - b'0'),
            _ => {
                d[n] = c;
                n += 1;
            }
        }
    }
    let lead = d[..n].iter().take_while(|&&c| c == b'0').count();
    let end = n - d[..n].iter().rev().take_while(|&&c| c == b'0').count();
    let mut out = [0u8; 64];
    out[0] = b'-';
    let mut m = sign;
    out[m] = d[lead];
    m += 1;
    if end > lead + 1 {
        out[m] = b'.';
        m += 1;
        out[m..m + end - lead - 1].copy_from_slice(&d[lead + 1..end]);
        m += end - lead - 1;
    }
    out[m] = b'e';
    m += 1;
    m += write_int(&mut out[m..], exp_sign * exp10 + dot as i64 - 1 - lead as i64);
    buf.extend_from_slice(&out[..m]);
}

/// Writes `v` in decimal at the start of `out` (room for 20 digits and a
/// sign); returns the length.
fn write_int(out: &mut [u8], v: i64) -> usize {
    let mut digits = [0u8; 20];
    let mut n = v.unsigned_abs();
    let mut at = digits.len();
    loop {
        at -= 1;
        digits[at] = b'0' + (n % 10) as u8;
        n /= 10;
        if n == 0 {
            break;
        }
    }
    let sign = usize::from(v < 0);
    out[0] = b'-';
    out[sign..sign + digits.len() - at].copy_from_slice(&digits[at..]);
    sign + digits.len() - at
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
