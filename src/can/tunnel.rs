//! CAN frames as bytes for a packet transport (the zenoh bus): a batch of
//! data frames and error reports in one payload. Pure: no I/O, no clock.
//!
//! Layout, all little-endian: a version byte (1), then records. A data
//! frame is `0x00, id: u32 (bit 31 set for a 29-bit ID), flags: u8 (bit 0
//! CAN FD), len: u8, data[len]`; an error report is `0x01, bus_off: u8`.
//! The DBC payload, counter and CRC included, is carried unchanged, so a
//! receiver validates it exactly as a frame from a CAN socket.

use super::Frame;
use super::frame::{FD_LENGTHS, MAX_DATA};

pub const VERSION: u8 = 1;
const KIND_FRAME: u8 = 0;
const KIND_ERROR: u8 = 1;
const EXTENDED_BIT: u32 = 1 << 31;

/// One record of a batch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Record {
    Frame(Frame),
    /// A controller error report; `bus_off` when it reports bus-off.
    Error {
        bus_off: bool,
    },
}

/// Why a payload is not a valid batch; `offset` is the byte where it broke.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TunnelError {
    #[error("empty payload")]
    Empty,
    #[error("unsupported version {0} (expected {VERSION})")]
    Version(u8),
    #[error("record at byte {offset}: {why}")]
    Record { offset: usize, why: &'static str },
}

/// Appends the batch header to an empty `out`.
pub fn begin(out: &mut Vec<u8>) {
    out.clear();
    out.push(VERSION);
}

/// Appends one data frame.
pub fn push_frame(out: &mut Vec<u8>, f: &Frame) {
    out.push(KIND_FRAME);
    let id = if f.extended { f.id | EXTENDED_BIT } else { f.id };
    out.extend_from_slice(&id.to_le_bytes());
    out.push(u8::from(f.fd));
    out.push(f.len);
    out.extend_from_slice(f.payload());
}

/// Appends one error report.
pub fn push_error(out: &mut Vec<u8>, bus_off: bool) {
    out.push(KIND_ERROR);
    out.push(u8::from(bus_off));
}

/// Decodes a batch, calling `each` per record in order. A malformed record
/// ends the batch with an error; the records before it were delivered.
pub fn decode(bytes: &[u8], mut each: impl FnMut(Record)) -> Result<usize, TunnelError> {
    let (&version, mut rest) = bytes.split_first().ok_or(TunnelError::Empty)?;
    if version != VERSION {
        return Err(TunnelError::Version(version));
    }
    let mut n = 0;
    while let Some((&kind, body)) = rest.split_first() {
        let offset = bytes.len() - rest.len();
        let bad = |why| TunnelError::Record { offset, why };
        match kind {
            KIND_FRAME => {
                if body.len() < 6 {
                    return Err(bad("truncated frame header"));
                }
                let raw = u32::from_le_bytes([body[0], body[1], body[2], body[3]]);
                let (fd, len) = (body[4], usize::from(body[5]));
                let extended = raw & EXTENDED_BIT != 0;
                let id = raw & !EXTENDED_BIT;
                if fd > 1 {
                    return Err(bad("unknown flag bits"));
                }
                if (extended && id > 0x1FFF_FFFF) || (!extended && id > 0x7FF) {
                    return Err(bad("identifier out of range"));
                }
                let len_ok = if fd == 1 { FD_LENGTHS.contains(&len) } else { len <= 8 };
                if !len_ok || len > MAX_DATA {
                    return Err(bad("invalid data length"));
                }
                let data = body.get(6..6 + len).ok_or_else(|| bad("truncated data"))?;
                each(Record::Frame(Frame::new(id, extended, fd == 1, data)));
                rest = &body[6 + len..];
            }
            KIND_ERROR => {
                let &flag = body.first().ok_or_else(|| bad("truncated error report"))?;
                if flag > 1 {
                    return Err(bad("bad bus-off flag"));
                }
                each(Record::Error { bus_off: flag == 1 });
                rest = &body[1..];
            }
            _ => return Err(bad("unknown record kind")),
        }
        n += 1;
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn batch(records: &[Record]) -> Vec<u8> {
        let mut out = Vec::new();
        begin(&mut out);
        for r in records {
            match r {
                Record::Frame(f) => push_frame(&mut out, f),
                Record::Error { bus_off } => push_error(&mut out, *bus_off),
            }
        }
        out
    }

    fn all(bytes: &[u8]) -> (Vec<Record>, Result<usize, TunnelError>) {
        let mut got = Vec::new();
        let r = decode(bytes, |x| got.push(x));
        (got, r)
    }

    #[test]
    fn classic_fd_extended_and_error_records_round_trip() {
        let recs = [
            Record::Frame(Frame::new(0x120, false, false, &[1, 2, 3, 4, 5, 6, 7, 8])),
            Record::Frame(Frame::new(0x1234_5678, true, false, &[])),
            Record::Frame(Frame::new(0x7FF, false, true, &[0xAB; 12])),
            Record::Error { bus_off: true },
            Record::Error { bus_off: false },
        ];
        let (got, n) = all(&batch(&recs));
        assert_eq!((got.as_slice(), n), (recs.as_slice(), Ok(5)));
    }

    #[test]
    fn malformed_batches_name_the_byte_and_keep_what_came_before() {
        let good = Frame::new(0x130, false, false, &[9; 8]);
        let mut b = batch(&[Record::Frame(good)]);
        let at = b.len();
        b.extend_from_slice(&[0, 0x30, 0x01, 0, 0, 0, 9]);
        let (got, r) = all(&b);
        assert_eq!(got, [Record::Frame(good)]);
        assert_eq!(r, Err(TunnelError::Record { offset: at, why: "invalid data length" }));
        assert_eq!(all(&[]).1, Err(TunnelError::Empty));
        assert_eq!(all(&[2, 1, 0]).1, Err(TunnelError::Version(2)));
        assert_eq!(all(&[1, 7]).1, Err(TunnelError::Record { offset: 1, why: "unknown record kind" }));
        assert_eq!(
            all(&[1, 0, 0x00, 0x08, 0, 0, 0, 0]).1,
            Err(TunnelError::Record { offset: 1, why: "identifier out of range" })
        );
        assert_eq!(
            all(&[1, 0, 1, 0, 0, 0, 0, 4, 1, 2]).1,
            Err(TunnelError::Record { offset: 1, why: "truncated data" })
        );
    }

    proptest! {
        /// Any valid frame sequence survives the trip; any byte string
        /// decodes or errors without panicking.
        #[test]
        fn frames_round_trip_and_garbage_never_panics(
            frames in proptest::collection::vec((0u32..0x800, any::<bool>(), proptest::collection::vec(any::<u8>(), 0..=8)), 0..20),
            garbage in proptest::collection::vec(any::<u8>(), 0..64),
        ) {
            let recs: Vec<Record> = frames.iter().map(|(id, ext, d)| Record::Frame(Frame::new(if *ext { id << 18 } else { *id }, *ext, false, d))).collect();
            let (got, n) = all(&batch(&recs));
            prop_assert_eq!(n, Ok(recs.len()));
            prop_assert_eq!(got, recs);
            let _ = all(&garbage);
        }
    }
}
