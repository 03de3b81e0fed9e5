//! A bounded MCAP reader: the framing, decompression and record parsing
//! that every reader of recordings shares (`replay`, `run --inputs`,
//! `recover`). Bytes in, records and messages out; no file access.
//!
//! The mcap crate parses record bodies, but only after this module has
//! checked that the record fits the file, that every length-prefixed string
//! in it fits the record (the crate allocates a string's declared length
//! before reading it: fuzzing found 1.9-2.9 GB allocations from four
//! bytes), and that a chunk declares at most [`MAX_CHUNK_BYTES`]. Nothing a
//! file declares becomes an allocation larger than the file or that bound.

use std::collections::HashMap;

use mcap::records::{ChunkHeader, Record, op};

/// The magic at the start (and end) of an MCAP file.
pub const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// A chunk declaring more than this uncompressed is refused as damaged:
/// recorders write chunks of a few hundred KiB to a few MiB.
pub const MAX_CHUNK_BYTES: u64 = 64 << 20;

/// The record at `pos`: its opcode, body and the offset after it, when its
/// length fits the bytes.
pub fn record_at(bytes: &[u8], pos: usize) -> Option<(u8, &[u8], usize)> {
    let head = bytes.get(pos..pos.checked_add(9)?)?;
    let len = usize::try_from(u64::from_le_bytes(head[1..9].try_into().ok()?)).ok()?;
    let end = (pos + 9).checked_add(len)?;
    Some((head[0], bytes.get(pos + 9..end)?, end))
}

/// One field of a record body, as far as the string check needs it.
#[derive(Clone, Copy)]
enum Field {
    /// Fixed-size bytes.
    Skip(usize),
    /// u32 length + UTF-8.
    Str,
    /// u32 byte length of string → string entries.
    StrMap,
    /// u32 byte length of entries of this many bytes. mcap 0.26 reads
    /// whole entries while the bytes read are fewer than the length, so a
    /// length that is no multiple of the entry size reads past it, and the
    /// string after it was taken from the wrong bytes (fuzz: a 4 GB
    /// compression-name length in a CHUNK_INDEX, mcap_replay and mcap_inputs).
    Sized(usize),
}

/// The fields before a record's tail, up to its last string.
fn layout(op: u8) -> &'static [Field] {
    use Field::*;
    match op {
        op::HEADER => &[Str, Str],
        op::SCHEMA => &[Skip(2), Str, Str],
        op::CHANNEL => &[Skip(4), Str, Str, StrMap],
        op::CHUNK => &[Skip(28), Str],
        // The message index offsets map: u16 channel id → u64 offset.
        op::CHUNK_INDEX => &[Skip(32), Sized(10), Skip(8), Str],
        // Then the data length (u64) and, after the data, a CRC (u32): mcap
        // 0.26 slices `body[..len - 4]` after the header and panicked on a
        // record too short for it (fuzz: mcap_replay, mcap_inputs).
        op::ATTACHMENT => &[Skip(16), Str, Str, Skip(12)],
        op::ATTACHMENT_INDEX => &[Skip(40), Str, Str],
        op::METADATA => &[Str, StrMap],
        op::METADATA_INDEX => &[Skip(16), Str],
        _ => &[],
    }
}

fn u32_at(body: &[u8], at: usize) -> Result<usize, String> {
    let b = body.get(at..at + 4).ok_or("ends inside a length field")?;
    Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
}

/// The end of a string at `at` within `limit`.
fn string_end(body: &[u8], at: usize, limit: usize) -> Result<usize, String> {
    let n = u32_at(body, at)?;
    let end = (at + 4)
        .checked_add(n)
        .filter(|&e| e <= limit)
        .ok_or_else(|| format!("a string of {n} bytes overruns the record"))?;
    Ok(end)
}

/// Checks that every length-prefixed string and map of record `op` lies
/// within `body`.
pub fn strings_fit(op: u8, body: &[u8]) -> Result<(), String> {
    let mut at = 0usize;
    for f in layout(op) {
        at = match *f {
            Field::Skip(n) => at.checked_add(n).filter(|&e| e <= body.len()).ok_or("record too short")?,
            Field::Str => string_end(body, at, body.len())?,
            Field::Sized(entry) => {
                let n = u32_at(body, at)?;
                if n % entry != 0 {
                    return Err(format!("a map of {n} bytes holds no whole number of {entry}-byte entries"));
                }
                (at + 4).checked_add(n).filter(|&e| e <= body.len()).ok_or("a map overruns the record")?
            }
            Field::StrMap => {
                let n = u32_at(body, at)?;
                let end = (at + 4).checked_add(n).filter(|&e| e <= body.len()).ok_or("a map overruns the record")?;
                let mut p = at + 4;
                while p < end {
                    p = string_end(body, p, end)?;
                    p = string_end(body, p, end)?;
                }
                end
            }
        };
    }
    Ok(())
}

/// A record body, parsed once it is known to be bounded.
pub fn parse(op: u8, body: &[u8]) -> Result<Record<'_>, String> {
    strings_fit(op, body)?;
    mcap::read::parse_record(op, body).map_err(|e| e.to_string())
}

/// A chunk's records, decompressed here: the output is bounded by the
/// declared size (at most [`MAX_CHUNK_BYTES`]) and must match the chunk's
/// CRC before any record of it is trusted.
pub fn decompress(header: &ChunkHeader, data: &[u8]) -> Result<Vec<u8>, String> {
    let size = header.uncompressed_size;
    if size > MAX_CHUNK_BYTES {
        return Err(format!("declares {size} uncompressed bytes"));
    }
    let raw = match header.compression.as_str() {
        "" => data.to_vec(),
        "zstd" => zstd::bulk::decompress(data, size as usize).map_err(|e| format!("zstd: {e}"))?,
        "lz4" => {
            let mut out = Vec::new();
            let d = lz4::Decoder::new(data).map_err(|e| format!("lz4: {e}"))?;
            std::io::Read::read_to_end(&mut std::io::Read::take(d, size + 1), &mut out)
                .map_err(|e| format!("lz4: {e}"))?;
            out
        }
        other => return Err(format!("compression `{other}` is not supported")),
    };
    if raw.len() as u64 != size {
        return Err(format!("decompressed to {} bytes, declared {size}", raw.len()));
    }
    if header.uncompressed_crc != 0 && crc32fast::hash(&raw) != header.uncompressed_crc {
        return Err("CRC mismatch".into());
    }
    Ok(raw)
}

/// The records of a decompressed chunk, all or none.
pub fn chunk_records(raw: &[u8]) -> Result<Vec<Record<'_>>, String> {
    let mut out = Vec::new();
    let mut pos = 0;
    while pos < raw.len() {
        let (op, body, next) =
            record_at(raw, pos).ok_or_else(|| format!("record at byte {pos} of the chunk is cut"))?;
        out.push(parse(op, body).map_err(|e| format!("record at byte {pos} of the chunk: {e}"))?);
        pos = next;
    }
    Ok(out)
}

/// One message as [`each_message`] hands it over.
#[derive(Debug, Clone, Copy)]
pub struct MessageRef<'a> {
    pub topic: &'a str,
    pub message_encoding: &'a str,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: &'a [u8],
}

/// The channels seen so far: id → (topic, message encoding).
type Channels = HashMap<u16, (String, String)>;

/// Why a walk stopped: the callback's error, or damage at a byte offset.
#[derive(Debug, Clone, PartialEq)]
pub enum Stop {
    Callback(String),
    Damage(String),
}

fn deliver(
    rec: Record<'_>,
    channels: &mut Channels,
    n: &mut usize,
    each: &mut impl FnMut(usize, MessageRef<'_>) -> Result<(), String>,
) -> Result<(), Stop> {
    match rec {
        Record::Channel(c) => {
            channels.insert(c.id, (c.topic, c.message_encoding));
        }
        Record::Message { header, data } => {
            let (topic, enc) = channels
                .get(&header.channel_id)
                .ok_or_else(|| Stop::Damage(format!("message {n} names unknown channel {}", header.channel_id)))?;
            let m = MessageRef {
                topic,
                message_encoding: enc,
                log_time: header.log_time,
                publish_time: header.publish_time,
                data: &data,
            };
            each(*n, m).map_err(Stop::Callback)?;
            *n += 1;
        }
        _ => {}
    }
    Ok(())
}

/// Calls `each(k, message)` for every message of the MCAP `bytes`, in file
/// order, up to the data end. Returns the number of messages, or where and
/// why it stopped (the messages before it were delivered).
pub fn each_message(
    bytes: &[u8],
    mut each: impl FnMut(usize, MessageRef<'_>) -> Result<(), String>,
) -> Result<usize, Stop> {
    if !bytes.starts_with(MAGIC) {
        return Err(Stop::Damage("not an MCAP file (no magic bytes at the start)".into()));
    }
    let (mut channels, mut n, mut pos) = (Channels::new(), 0usize, MAGIC.len());
    while pos < bytes.len() {
        let Some((op, body, next)) = record_at(bytes, pos) else {
            return Err(Stop::Damage(format!("the record at byte {pos} is cut off (file of {} bytes)", bytes.len())));
        };
        let rec = parse(op, body).map_err(|e| Stop::Damage(format!("record at byte {pos}: {e}")))?;
        match rec {
            Record::DataEnd(_) | Record::Footer(_) => return Ok(n),
            Record::Chunk { header, data } => {
                let raw = decompress(&header, &data).map_err(|e| Stop::Damage(format!("chunk at byte {pos}: {e}")))?;
                for r in chunk_records(&raw).map_err(|e| Stop::Damage(format!("chunk at byte {pos}: {e}")))? {
                    deliver(r, &mut channels, &mut n, &mut each)?;
                }
            }
            other => deliver(other, &mut channels, &mut n, &mut each)?,
        }
        pos = next;
    }
    Err(Stop::Damage(format!("no data end: the file stops after {n} messages")))
}

/// The data of the first attachment called `name` among the records before
/// the data end, if any. A walk that meets damage first finds nothing: the
/// recorder writes its attachments ahead of every message.
pub fn attachment(bytes: &[u8], name: &str) -> Option<Vec<u8>> {
    let mut pos = MAGIC.len();
    if !bytes.starts_with(MAGIC) {
        return None;
    }
    while let Some((op, body, next)) = record_at(bytes, pos) {
        match parse(op, body).ok()? {
            Record::Attachment { header, data, .. } if header.name == name => return Some(data.into_owned()),
            Record::DataEnd(_) | Record::Footer(_) => return None,
            _ => {}
        }
        pos = next;
    }
    None
}

/// One framed record (opcode, length, body), for tests that build files by hand.
#[cfg(test)]
pub(crate) fn test_record(op: u8, body: &[u8]) -> Vec<u8> {
    let mut v = vec![op];
    v.extend_from_slice(&(body.len() as u64).to_le_bytes());
    v.extend_from_slice(body);
    v
}

#[cfg(test)]
mod tests {
    use super::test_record as record;
    use super::*;

    #[test]
    fn a_string_longer_than_its_record_is_refused_before_any_allocation() {
        // Regression (fuzz: mcap_inputs, mcap_recover): a header whose
        // profile string declares 0x6F6F6F6F bytes made the mcap crate
        // allocate 1.9 GB.
        let body = [0x6f, 0x6f, 0x6f, 0x6f, b'x'];
        assert!(strings_fit(op::HEADER, &body).unwrap_err().contains("overruns"));
        let mut file = MAGIC.to_vec();
        file.extend(record(op::HEADER, &body));
        assert!(matches!(each_message(&file, |_, _| Ok(())), Err(Stop::Damage(d)) if d.contains("byte 8")));
        // A channel's metadata map whose value runs past the map.
        let mut ch = vec![1, 0, 0, 0];
        for s in ["t", "json"] {
            ch.extend_from_slice(&(s.len() as u32).to_le_bytes());
            ch.extend_from_slice(s.as_bytes());
        }
        ch.extend_from_slice(&6u32.to_le_bytes());
        ch.extend_from_slice(&1u32.to_le_bytes());
        ch.push(b'k');
        ch.extend_from_slice(&100u32.to_le_bytes());
        assert!(strings_fit(op::CHANNEL, &ch).is_err());
    }

    #[test]
    fn an_attachment_too_short_for_its_crc_is_damage_not_a_panic() {
        // Regression (fuzz: mcap_replay, mcap_inputs): mcap 0.26 sliced
        // `body[header..len - 4]` and panicked when the record ended within
        // its data length field.
        let mut body = vec![0u8; 16];
        for s in ["a.toml", "text/plain"] {
            body.extend_from_slice(&(s.len() as u32).to_le_bytes());
            body.extend_from_slice(s.as_bytes());
        }
        body.extend_from_slice(&0u64.to_le_bytes());
        assert!(strings_fit(op::ATTACHMENT, &body).is_err(), "no room for the CRC");
        let mut file = MAGIC.to_vec();
        file.extend(record(op::ATTACHMENT, &body));
        assert!(matches!(each_message(&file, |_, _| Ok(())), Err(Stop::Damage(d)) if d.contains("byte 8")));
        body.extend_from_slice(&0u32.to_le_bytes());
        assert!(parse(op::ATTACHMENT, &body).is_ok(), "an empty attachment with its CRC is fine");
    }

    #[test]
    fn a_chunk_index_map_of_no_whole_entries_is_damage_not_a_4_gb_allocation() {
        // Regression (fuzz: mcap_replay, mcap_inputs): a 5-byte offsets map
        // passed the bound, mcap 0.26 read one 10-byte entry past it, and
        // the compression name's length came from the wrong bytes.
        let mut body = vec![0u8; 32];
        body.extend_from_slice(&5u32.to_le_bytes());
        body.extend_from_slice(&[1, 0, 0, 0, 0]);
        // As the map's bound reads on: index length, an empty name, 1 byte.
        body.extend_from_slice(&[0; 8 + 4 + 1]);
        // As mcap read on, one entry later: a name of 0xfc000000 bytes.
        body.extend_from_slice(&0xfc00_0000u32.to_le_bytes());
        body.extend_from_slice(&[0; 16]);
        let e = strings_fit(op::CHUNK_INDEX, &body).unwrap_err();
        assert!(e.contains("no whole number"), "{e}");
        let mut file = MAGIC.to_vec();
        file.extend(record(op::CHUNK_INDEX, &body));
        assert!(matches!(each_message(&file, |_, _| Ok(())), Err(Stop::Damage(d)) if d.contains("byte 8")));
    }

    #[test]
    fn a_chunk_declaring_more_than_the_bound_is_damage() {
        // Regression (fuzz: mcap_replay): the mcap crate reserved a chunk's
        // declared uncompressed size, 3.5e18 bytes.
        let header = ChunkHeader {
            message_start_time: 0,
            message_end_time: 0,
            uncompressed_size: u64::MAX / 4,
            uncompressed_crc: 0,
            compression: "zstd".into(),
            compressed_size: 4,
        };
        assert!(decompress(&header, b"1234").unwrap_err().contains("declares"));
    }
}
