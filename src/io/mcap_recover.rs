//! Recovery of a damaged MCAP: every intact record of a truncated or
//! corrupted recording into a new, finished file.
//!
//! It walks the top-level records itself instead of streaming messages, so
//! a chunk that fails to decompress or to parse costs only its own
//! messages: the walk skips it, and after broken framing it resynchronises
//! on the next intact chunk. Nothing beyond the damage is given up.

use mcap::Attachment;
use mcap::records::{Record, op};
use std::collections::HashMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use super::mcap_read::{MAGIC, chunk_records, decompress, parse as parse_record, record_at};
use super::mcap_rec::{McapError, write_options};

/// What `recover` salvaged, and what it could not.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Recovered {
    pub messages: u64,
    pub attachments: u64,
    /// Chunks that failed to decompress or parse (their messages are lost).
    pub lost_chunks: u64,
    /// Messages whose channel was defined in a lost chunk.
    pub orphaned_messages: u64,
    /// Bytes passed over to find the next intact chunk after broken framing.
    pub skipped_bytes: u64,
    /// Where the walk ended early, and why (a truncated tail, say).
    pub stopped_by: Option<String>,
    /// The first damage found, for the report.
    pub first_damage: Option<String>,
}

/// The output and the schemas and channels seen so far: input id → the
/// output's id.
///
/// The writer assigns the output's ids itself (`add_schema`,
/// `add_channel`): handing it the input's ids made it panic when a damaged
/// file defined one schema id twice with different content (fuzz:
/// mcap_recover; an `expect` in mcap 0.26's `Writer::write`). The first
/// definition of an id wins, as a reader that met it first would read it.
struct Salvage<W: std::io::Write + std::io::Seek> {
    w: mcap::Writer<W>,
    schemas: HashMap<u16, u16>,
    channels: HashMap<u16, u16>,
    r: Recovered,
}

impl<W: std::io::Write + std::io::Seek> Salvage<W> {
    /// Keeps a schema, channel, message or attachment; other records are index data.
    fn record(&mut self, rec: Record<'_>) -> Result<(), mcap::McapError> {
        match rec {
            Record::Schema { header, data } if !self.schemas.contains_key(&header.id) => {
                let out = self.w.add_schema(&header.name, &header.encoding, &data)?;
                self.schemas.insert(header.id, out);
            }
            Record::Channel(c) if !self.channels.contains_key(&c.id) => {
                // A channel whose schema was lost keeps its messages, schemaless.
                let schema = self.schemas.get(&c.schema_id).copied().unwrap_or(0);
                let out = self.w.add_channel(schema, &c.topic, &c.message_encoding, &c.metadata)?;
                self.channels.insert(c.id, out);
            }
            Record::Message { header, data } => match self.channels.get(&header.channel_id) {
                Some(&channel_id) => {
                    let h = mcap::records::MessageHeader { channel_id, ..header };
                    self.w.write_to_known_channel(&h, &data)?;
                    self.r.messages += 1;
                }
                None => self.r.orphaned_messages += 1,
            },
            Record::Attachment { header, data, .. } => {
                self.w.attach(&Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })?;
                self.r.attachments += 1;
            }
            _ => {}
        }
        Ok(())
    }

    /// Every record of one chunk, or none (see [`chunk_records`]).
    fn chunk(&mut self, at: usize, header: &mcap::records::ChunkHeader, data: &[u8]) -> Result<(), McapError> {
        let raw = match decompress(header, data) {
            Ok(raw) => raw,
            Err(why) => {
                self.lost(at, &why);
                return Ok(());
            }
        };
        match chunk_records(&raw) {
            Ok(records) => {
                for rec in records {
                    self.record(rec).map_err(|e| McapError { path: "output".into(), message: e.to_string() })?;
                }
            }
            Err(e) => self.lost(at, &e),
        }
        Ok(())
    }

    fn lost(&mut self, at: usize, why: &dyn std::fmt::Display) {
        self.r.lost_chunks += 1;
        if self.r.first_damage.is_none() {
            self.r.first_damage = Some(format!("chunk at byte {at}: {why}"));
        }
    }
}

/// Whether an intact chunk starts at `pos`: it frames, parses and every
/// record of it decompresses and parses.
fn intact_chunk_at(bytes: &[u8], pos: usize) -> bool {
    let Some((op::CHUNK, body, _)) = record_at(bytes, pos) else { return false };
    let Ok(Record::Chunk { header, data }) = parse_record(op::CHUNK, body) else { return false };
    decompress(&header, &data).is_ok_and(|raw| chunk_records(&raw).is_ok())
}

/// Copies every intact record of `input` into a finished `output`.
pub fn recover(input: &Path, output: &Path) -> Result<Recovered, McapError> {
    let iname = input.display().to_string();
    let oname = output.display().to_string();
    let bytes = std::fs::read(input).map_err(|e| McapError { path: iname.clone(), message: e.to_string() })?;
    let file = File::create(output).map_err(|e| McapError { path: oname.clone(), message: e.to_string() })?;
    recover_bytes(&iname, &bytes, &oname, BufWriter::new(file))
}

/// [`recover`] of a recording in memory into `out` (named `oname`).
pub fn recover_bytes<W: std::io::Write + std::io::Seek>(
    iname: &str,
    bytes: &[u8],
    oname: &str,
    out: W,
) -> Result<Recovered, McapError> {
    let oerr = |e: &dyn std::fmt::Display| McapError { path: oname.to_string(), message: e.to_string() };
    let w = write_options().create(out).map_err(|e| oerr(&e))?;
    let mut s = Salvage { w, schemas: HashMap::new(), channels: HashMap::new(), r: Recovered::default() };
    if !bytes.starts_with(MAGIC) {
        s.r.stopped_by = Some(format!("{iname}: not an MCAP file (no magic bytes at the start)"));
    } else {
        walk(bytes, iname, &mut s).map_err(|e| McapError { path: oname.to_string(), message: e.message })?;
    }
    s.w.finish().map_err(|e| oerr(&e))?;
    Ok(s.r)
}

/// The top-level walk, from after the magic to the data end.
fn walk<W: std::io::Write + std::io::Seek>(bytes: &[u8], iname: &str, s: &mut Salvage<W>) -> Result<(), McapError> {
    let mut pos = MAGIC.len();
    while pos < bytes.len() {
        let parsed = record_at(bytes, pos).map(|(op, body, next)| (parse_record(op, body), next));
        match parsed {
            Some((Ok(Record::Chunk { header, data }), next)) => {
                s.chunk(pos, &header, &data)?;
                pos = next;
            }
            Some((Ok(Record::DataEnd(_) | Record::Footer(_)), _)) => return Ok(()),
            Some((Ok(rec), next)) => {
                s.record(rec).map_err(|e| McapError { path: "output".into(), message: e.to_string() })?;
                pos = next;
            }
            Some((Err(_), _)) | None => {
                let Some(found) = (pos + 1..bytes.len()).find(|&i| bytes[i] == op::CHUNK && intact_chunk_at(bytes, i))
                else {
                    s.r.stopped_by =
                        Some(format!("{iname}: at byte {pos} of {}: no intact record after it", bytes.len()));
                    return Ok(());
                };
                if s.r.first_damage.is_none() {
                    s.r.first_damage = Some(format!("broken record at byte {pos}"));
                }
                s.r.skipped_bytes += (found - pos) as u64;
                pos = found;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use mcap::{Channel, Compression, Message, Schema, WriteOptions};

    use super::*;
    use crate::io::mcap_read::test_record as record;

    fn string(v: &mut Vec<u8>, s: &[u8]) {
        v.extend_from_slice(&(s.len() as u32).to_le_bytes());
        v.extend_from_slice(s);
    }

    #[test]
    fn a_schema_id_defined_twice_with_different_content_keeps_the_first() {
        // Regression (fuzz: mcap_recover): the mcap writer, handed the
        // input's ids, panicked on an `expect` for the second definition.
        let mut file = MAGIC.to_vec();
        let mut header = Vec::new();
        string(&mut header, b"");
        string(&mut header, b"test");
        file.extend(record(op::HEADER, &header));
        for content in [&b"{}"[..], b"{\"type\":\"object\"}"] {
            let mut schema = 1u16.to_le_bytes().to_vec();
            string(&mut schema, b"s");
            string(&mut schema, b"jsonschema");
            string(&mut schema, content);
            file.extend(record(op::SCHEMA, &schema));
        }
        let mut channel = [1u16.to_le_bytes(), 1u16.to_le_bytes()].concat();
        string(&mut channel, b"/t");
        string(&mut channel, b"json");
        channel.extend_from_slice(&0u32.to_le_bytes());
        file.extend(record(op::CHANNEL, &channel));
        let mut message =
            [&1u16.to_le_bytes()[..], &7u32.to_le_bytes(), &5u64.to_le_bytes(), &5u64.to_le_bytes()].concat();
        message.extend_from_slice(b"{\"seq\":1}");
        file.extend(record(op::MESSAGE, &message));
        file.extend(record(op::DATA_END, &0u32.to_le_bytes()));
        let r = recover_bytes("schema-twice", &file);
        assert_eq!((r.messages, r.orphaned_messages, r.stopped_by), (1, 0, None));
    }

    /// An MCAP of `n` messages on one channel in small chunks, and the
    /// byte offsets of its top-level chunks.
    fn recording(n: u32) -> (Vec<u8>, Vec<usize>) {
        let mut buf = std::io::Cursor::new(Vec::new());
        let mut w =
            WriteOptions::new().compression(Some(Compression::Zstd)).chunk_size(Some(2048)).create(&mut buf).unwrap();
        let schema =
            Arc::new(Schema { id: 1, name: "s".into(), encoding: "jsonschema".into(), data: b"{}".to_vec().into() });
        let channel = Arc::new(Channel {
            id: 1,
            topic: "/t".into(),
            schema: Some(schema),
            message_encoding: "json".into(),
            metadata: Default::default(),
        });
        for k in 0..n {
            let data = format!("{{\"seq\":{k},\"pad\":\"{}\"}}", "x".repeat((k % 7) as usize * 9));
            let m = Message {
                channel: Arc::clone(&channel),
                sequence: k,
                log_time: k.into(),
                publish_time: k.into(),
                data: data.into_bytes().into(),
            };
            w.write(&m).unwrap();
        }
        w.finish().unwrap();
        drop(w);
        let bytes = buf.into_inner();
        let mut chunks = Vec::new();
        let mut pos = MAGIC.len();
        while let Some((op, _, next)) = record_at(&bytes, pos) {
            if op == op::CHUNK {
                chunks.push(pos);
            }
            pos = next;
        }
        (bytes, chunks)
    }

    fn messages_in_chunk(bytes: &[u8], at: usize) -> u64 {
        let (_, body, _) = record_at(bytes, at).unwrap();
        let Ok(Record::Chunk { header, data }) = parse_record(op::CHUNK, body) else { panic!("a chunk") };
        let raw = decompress(&header, &data).unwrap();
        chunk_records(&raw).unwrap().iter().filter(|r| matches!(r, Record::Message { .. })).count() as u64
    }

    fn recover_bytes(name: &str, bytes: &[u8]) -> Recovered {
        let dir = std::env::temp_dir().join(format!("roller-hil-recover-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("in.mcap"), bytes).unwrap();
        recover(&dir.join("in.mcap"), &dir.join("out.mcap")).unwrap()
    }

    #[test]
    fn an_intact_file_is_recovered_whole() {
        let (bytes, chunks) = recording(3000);
        assert!(chunks.len() > 5, "small chunks: {}", chunks.len());
        let r = recover_bytes("intact", &bytes);
        assert_eq!((r.messages, r.lost_chunks, r.skipped_bytes, r.stopped_by), (3000, 0, 0, None));
    }

    /// `recover` used to stop at the first chunk that failed to decompress
    /// and drop everything after it (1547 of 8001 messages kept).
    #[test]
    fn a_corrupted_chunk_costs_only_its_own_messages() {
        let (mut bytes, chunks) = recording(3000);
        let victim = chunks[2];
        let lost = messages_in_chunk(&bytes, victim);
        let (_, body, _) = record_at(&bytes, victim).unwrap();
        let mid = victim + 9 + body.len() / 2;
        bytes[mid] ^= 0xFF;
        bytes[mid + 1] ^= 0x5A;
        let r = recover_bytes("chunk", &bytes);
        assert_eq!(r.lost_chunks, 1, "{r:?}");
        assert_eq!(r.messages, 3000 - lost, "{r:?}");
    }

    #[test]
    fn broken_framing_resynchronises_on_the_next_intact_chunk() {
        let (mut bytes, chunks) = recording(3000);
        let victim = chunks[3];
        let lost = messages_in_chunk(&bytes, victim);
        // A record length beyond the end of the file: the framing is gone.
        bytes[victim + 1..victim + 9].copy_from_slice(&u64::MAX.to_le_bytes());
        let r = recover_bytes("framing", &bytes);
        assert_eq!(r.messages, 3000 - lost, "{r:?}");
        assert_eq!(r.skipped_bytes as usize, chunks[4] - victim, "{r:?}");
        assert!(r.first_damage.as_deref().is_some_and(|d| d.contains(&victim.to_string())), "{r:?}");
    }

    #[test]
    fn a_truncated_tail_keeps_every_complete_chunk_and_says_where_it_stopped() {
        let (bytes, chunks) = recording(3000);
        let cut = chunks[5] + 20;
        let kept: u64 = chunks[..5].iter().map(|&c| messages_in_chunk(&bytes, c)).sum();
        let r = recover_bytes("cut", &bytes[..cut]);
        assert_eq!(r.messages, kept, "{r:?}");
        assert!(r.stopped_by.as_deref().is_some_and(|s| s.contains("no intact record")), "{r:?}");
    }

    #[test]
    fn a_file_without_magic_is_named_not_an_mcap() {
        let r = recover_bytes("junk", b"not an mcap at all");
        assert_eq!(r.messages, 0);
        assert!(r.stopped_by.as_deref().is_some_and(|s| s.contains("not an MCAP file")), "{r:?}");
    }

    /// A damaged chunk can decompress to records with garbage lengths; the
    /// mcap reader reserved such a length and the process aborted
    /// ("memory allocation of 3761129323310036281 bytes failed").
    #[test]
    fn a_garbage_record_length_inside_a_chunk_is_refused_without_allocating_it() {
        // One record inside the chunk: a message opcode with a length of 2^60.
        let mut inner = vec![op::MESSAGE];
        inner.extend_from_slice(&(1u64 << 60).to_le_bytes());
        inner.extend_from_slice(&[0u8; 32]);
        let compressed = zstd::bulk::compress(&inner, 3).unwrap();
        let mut body = Vec::new();
        body.extend_from_slice(&0u64.to_le_bytes()); // message start time
        body.extend_from_slice(&0u64.to_le_bytes()); // message end time
        body.extend_from_slice(&(inner.len() as u64).to_le_bytes());
        body.extend_from_slice(&crc32fast::hash(&inner).to_le_bytes());
        body.extend_from_slice(&4u32.to_le_bytes());
        body.extend_from_slice(b"zstd");
        body.extend_from_slice(&(compressed.len() as u64).to_le_bytes());
        body.extend_from_slice(&compressed);
        let (good, _) = recording(10);
        // The good recording's header record, then the bad chunk, then the rest.
        let (_, _, after_header) = record_at(&good, MAGIC.len()).unwrap();
        let mut bytes = good[..after_header].to_vec();
        bytes.push(op::CHUNK);
        bytes.extend_from_slice(&(body.len() as u64).to_le_bytes());
        bytes.extend_from_slice(&body);
        bytes.extend_from_slice(&good[after_header..]);
        let r = recover_bytes("garbage-length", &bytes);
        assert_eq!((r.lost_chunks, r.messages), (1, 10), "{r:?}");
    }
}
