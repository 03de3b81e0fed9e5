//! The `candump -L` log format, read and written (compatible with can-utils'
//! `candump -L`, `canplayer` and `log2asc`):
//!
//! ```text
//! (1436509052.249713) vcan0 110#0102030405060708
//! (1436509052.250001) vcan0 118##1<128 hex digits>      CAN FD, flags nibble
//! (1436509052.250100) vcan0 12345678#DEADBEEF           29-bit ID
//! ```
//!
//! Pure: lines in, frames out, and back.

use std::fmt::Write as _;

use super::frame::{FD_LENGTHS, Frame, MAX_DATA};

/// One logged frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LogEntry {
    /// Seconds and microseconds of the timestamp, kept apart so that no
    /// precision is lost in a float.
    pub ts_s: u64,
    pub ts_us: u32,
    pub iface: String,
    pub frame: Frame,
    /// CAN FD flags nibble (BRS = 1, ESI = 2).
    pub fd_flags: u8,
}

impl LogEntry {
    pub fn t_s(&self) -> f64 {
        self.ts_s as f64 + self.ts_us as f64 * 1e-6
    }
}

/// A line that is not a candump frame record.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("{file}:{line}: {message}")]
pub struct CandumpError {
    pub file: String,
    pub line: usize,
    pub message: String,
}

fn hex_nibble(c: u8) -> Option<u8> {
    (c as char).to_digit(16).map(|d| d as u8)
}

/// Parses one `candump -L` line.
pub fn parse_line(line: &str) -> Result<LogEntry, String> {
    let mut parts = line.split_whitespace();
    let ts = parts.next().ok_or("empty line")?;
    let ts =
        ts.strip_prefix('(').and_then(|t| t.strip_suffix(')')).ok_or("timestamp must look like (seconds.micros)")?;
    let (sec, frac) = ts.split_once('.').ok_or("timestamp must have a fractional part")?;
    let ts_s: u64 = sec.parse().map_err(|_| format!("bad timestamp seconds `{sec}`"))?;
    if frac.len() != 6 {
        return Err(format!("timestamp fraction `{frac}` must have 6 digits"));
    }
    let ts_us: u32 = frac.parse().map_err(|_| format!("bad timestamp fraction `{frac}`"))?;
    let iface = parts.next().ok_or("missing interface")?.to_string();
    let body = parts.next().ok_or("missing frame")?;
    if parts.next().is_some() {
        return Err("trailing text after the frame".into());
    }
    let (id_s, rest) = body.split_once('#').ok_or("frame must be ID#DATA")?;
    let (fd, flags, data_s) = match rest.strip_prefix('#') {
        Some(r) => {
            let f = r.bytes().next().and_then(hex_nibble).ok_or("CAN FD frame needs a flags digit after ##")?;
            (true, f, &r[1..])
        }
        None => (false, 0, rest),
    };
    if data_s.starts_with('R') {
        return Err("remote frames are not supported".into());
    }
    let extended = match id_s.len() {
        3 => false,
        8 => true,
        n => return Err(format!("identifier `{id_s}` has {n} hex digits; expected 3 or 8")),
    };
    let id = u32::from_str_radix(id_s, 16).map_err(|_| format!("bad identifier `{id_s}`"))?;
    if id_s.len() == 3 && id > 0x7FF {
        return Err(format!("standard identifier {id_s} exceeds 0x7FF"));
    }
    if id > 0x1FFF_FFFF {
        return Err(format!("identifier {id_s} exceeds 29 bits"));
    }
    let b = data_s.as_bytes();
    if b.len() % 2 != 0 {
        return Err("odd number of data hex digits".into());
    }
    let n = b.len() / 2;
    if n > MAX_DATA || (!fd && n > 8) || (fd && !FD_LENGTHS.contains(&n)) {
        return Err(format!("{n} data bytes is not a valid {} length", if fd { "CAN FD" } else { "CAN" }));
    }
    let mut data = [0u8; MAX_DATA];
    for k in 0..n {
        let (h, l) = (hex_nibble(b[2 * k]), hex_nibble(b[2 * k + 1]));
        data[k] = match (h, l) {
            (Some(h), Some(l)) => (h << 4) | l,
            // Bytes, not a str slice: a non-ASCII digit pair is not a char boundary.
            _ => return Err(format!("bad data byte `{}`", String::from_utf8_lossy(&b[2 * k..2 * k + 2]))),
        };
    }
    Ok(LogEntry { ts_s, ts_us, iface, frame: Frame { id, extended, fd, len: n as u8, data }, fd_flags: flags })
}

/// Parses a whole log; blank lines are skipped, any other bad line is an error.
pub fn parse(file: &str, text: &str) -> Result<Vec<LogEntry>, CandumpError> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| parse_line(l).map_err(|message| CandumpError { file: file.into(), line: i + 1, message }))
        .collect()
}

/// Formats one entry as a `candump -L` line (with newline) onto `out`.
pub fn format_line(out: &mut String, ts_s: u64, ts_us: u32, iface: &str, f: &Frame, fd_flags: u8) {
    let _ = write!(out, "({ts_s}.{ts_us:06}) {iface} ");
    if f.extended {
        let _ = write!(out, "{:08X}", f.id);
    } else {
        let _ = write!(out, "{:03X}", f.id);
    }
    out.push('#');
    if f.fd {
        let _ = write!(out, "#{:X}", fd_flags & 0x0F);
    }
    for b in f.payload() {
        let _ = write!(out, "{b:02X}");
    }
    out.push('\n');
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_classic_fd_and_extended() {
        let log = "(1436509052.249713) vcan0 044#2A366C2BBA\n\n(1436509052.250001) can1 118##1000102\n(1.000001) vcan0 12345678#\n";
        let e = parse("x.log", log).unwrap();
        assert_eq!(e.len(), 3);
        assert_eq!((e[0].frame.id, e[0].frame.payload()), (0x44, &[0x2A, 0x36, 0x6C, 0x2B, 0xBA][..]));
        assert!((e[0].t_s() - 1436509052.249713).abs() < 1e-6);
        assert!(e[1].frame.fd && e[1].fd_flags == 1 && e[1].frame.payload() == [0x00, 0x01, 0x02]);
        assert!(e[2].frame.extended && e[2].frame.id == 0x1234_5678 && e[2].frame.len == 0);
    }

    #[test]
    fn round_trips_through_the_writer() {
        let log = "(1436509052.249713) vcan0 044#2A366C2BBA\n(1436509052.250001) can1 118##1000102030405060708091011\n(1.000001) vcan0 12345678#DEADBEEF\n";
        let mut out = String::new();
        for e in parse("x.log", log).unwrap() {
            format_line(&mut out, e.ts_s, e.ts_us, &e.iface, &e.frame, e.fd_flags);
        }
        assert_eq!(out, log);
    }

    #[test]
    fn bad_lines_name_the_line() {
        for (line, want) in [
            ("vcan0 123#00", "timestamp"),
            ("(1.5) vcan0 123#00", "6 digits"),
            ("(1.000000) vcan0 1234#00", "3 or 8"),
            ("(1.000000) vcan0 123#0", "odd"),
            ("(1.000000) vcan0 123#000102030405060708", "9 data bytes"),
            ("(1.000000) vcan0 123#0G", "bad data byte"),
            ("(1.000000) vcan0 123##100010203040506070809", "CAN FD length"),
        ] {
            let e = parse("bad.log", &format!("(1.000000) vcan0 123#00\n{line}\n")).unwrap_err();
            assert_eq!(e.line, 2, "{line}");
            assert!(e.to_string().starts_with("bad.log:2: ") && e.message.contains(want), "{line}: {e}");
        }
    }

    #[test]
    fn a_non_ascii_data_digit_is_an_error_not_a_panic() {
        // Regression (fuzz: candump_line): the message sliced the text
        // inside a multi-byte character.
        let e = parse_line("(1.000000) vcan0 110#0\u{e9}0").unwrap_err();
        assert!(e.starts_with("bad data byte"), "{e}");
    }
}
