//! The CAN database: `dbc/roller_hil.dbc` parsed with `can-dbc`, validated,
//! and turned into a table-driven codec for any message: Intel and Motorola
//! byte order, signed and unsigned, factor and offset, any bit position.
//! Out-of-range values are clamped, counted and flagged, never wrapped.
//!
//! Pure: text in, bytes and numbers out; encoding and decoding allocate
//! nothing.

use can_dbc::{ByteOrder, Dbc, MessageId, NumericValue, ValueType};

use super::e2e;
use super::frame::{FD_LENGTHS, Frame};

/// Why a database was refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DbcError {
    #[error("{file}: DBC syntax: {message}")]
    Syntax { file: String, message: String },
    #[error("{file}: message {message} (0x{id:X}): signals {a} and {b} overlap at bit {bit}")]
    Overlap { file: String, message: String, id: u32, a: String, b: String, bit: u32 },
    #[error("{file}: message {message} (0x{id:X}): signal {signal} reaches bit {bit}, beyond the DLC of {dlc} bytes")]
    BeyondDlc { file: String, message: String, id: u32, signal: String, bit: u32, dlc: u64 },
    #[error("{file}: messages {a} and {b} share ID 0x{id:X}")]
    DuplicateId { file: String, a: String, b: String, id: u32 },
    #[error("{file}: message {message}: {why}")]
    BadMessage { file: String, message: String, why: String },
    #[error("{file}: message {message}, signal {signal}: {why}")]
    BadSignal { file: String, message: String, signal: String, why: String },
}

/// One signal, with its bit layout resolved.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalDef {
    pub name: String,
    pub unit: String,
    pub size: u32,
    pub signed: bool,
    pub big_endian: bool,
    pub start_bit: u32,
    pub factor: f64,
    pub offset: f64,
    /// Physical range from the DBC.
    pub min: f64,
    pub max: f64,
    /// Raw code meaning "signal not available" (a `VAL_` entry named
    /// `SNA`): decodes to NaN, and NaN encodes to it.
    pub sna_raw: Option<i64>,
    /// Frame bit index (byte·8 + bit) of each value bit, LSB first.
    bits: Vec<u16>,
    /// The same layout as runs of value bits inside one byte, so packing
    /// works a byte at a time rather than a bit at a time.
    segments: Vec<Segment>,
    /// The same layout as one field of an 8-byte window, where it is one
    /// (any signal of up to 57 bits): packing is then one read-modify-write.
    window: Option<Window>,
}

/// A signal whose value bits are the contiguous bits `shift ..` of the
/// 64-bit word that frame bytes `byte .. byte + 8` form, little-endian for
/// an Intel signal and big-endian for a Motorola one (whose bits run down
/// a byte and on to the top of the next: up the big-endian word).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Window {
    byte: u8,
    shift: u8,
    big_endian: bool,
    /// The value bits, before the shift.
    mask: u64,
}

impl Window {
    /// The window's word from its eight bytes, in the signal's byte order.
    #[inline]
    fn load(self, bytes: &[u8; 8]) -> u64 {
        if self.big_endian { u64::from_be_bytes(*bytes) } else { u64::from_le_bytes(*bytes) }
    }

    /// [`Window::load`] reversed.
    #[inline]
    fn store(self, bytes: &mut [u8; 8], word: u64) {
        *bytes = if self.big_endian { word.to_be_bytes() } else { word.to_le_bytes() };
    }
}

/// The [`Window`] of a signal whose value bits (LSB first) sit at frame
/// bits `bits`: the lowest window start at which they are contiguous.
fn window_of(bits: &[u16], big_endian: bool) -> Option<Window> {
    let n = bits.len() as u32;
    if n == 0 || n > 57 {
        return None;
    }
    (0..=56u16).find_map(|byte| {
        let at = |p: u16| {
            let (j, k) = (u32::from(p / 8), u32::from(p % 8));
            let j = j.checked_sub(u32::from(byte)).filter(|&j| j < 8)?;
            Some(if big_endian { 8 * (7 - j) + k } else { 8 * j + k })
        };
        let shift = at(bits[0])?;
        let contiguous = bits.iter().zip(shift..).all(|(&p, w)| at(p) == Some(w));
        let mask = (1u64 << n) - 1;
        contiguous.then_some(Window { byte: byte as u8, shift: shift as u8, big_endian, mask })
    })
}

/// `x.round()` (half away from zero) without the libm call that baseline
/// x86-64 (no SSE4.1 `roundsd`) makes of it, once per signal per frame:
/// truncation through `i64` and the exact fractional part. Beyond 2^52
/// every double is an integer; NaN and infinities return as they are.
#[inline]
fn round_half_away(x: f64) -> f64 {
    if !(x.abs() < 4_503_599_627_370_496.0) {
        return x;
    }
    let t = x as i64 as f64;
    // Exact: below 2^52 a double's fractional part is a double.
    let frac = x - t;
    // Without branches: a measured value's fraction is random, and the
    // branches on it were mispredicted about every other signal (encoding
    // ALL_OUTPUTS_FD's 24 signals: 283-294 ns with them, 219-237 ns
    // without, the same run). Exact: t is an integer below 2^52, and
    // t + 0 keeps t's sign (t is never −0).
    t + f64::from(u8::from(frac >= 0.5)) - f64::from(u8::from(frac <= -0.5))
}

/// `nbits` value bits starting at value bit `value_shift`, stored in `byte`
/// from bit `bit_lo` upward.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment {
    byte: u8,
    bit_lo: u8,
    nbits: u8,
    value_shift: u8,
}

fn segments_of(bits: &[u16]) -> Vec<Segment> {
    let mut out: Vec<Segment> = Vec::new();
    for (i, &b) in bits.iter().enumerate() {
        let (byte, bit) = ((b / 8) as u8, (b % 8) as u8);
        match out.last_mut() {
            Some(s)
                if s.byte == byte && s.bit_lo + s.nbits == bit && s.value_shift as usize + s.nbits as usize == i =>
            {
                s.nbits += 1
            }
            _ => out.push(Segment { byte, bit_lo: bit, nbits: 1, value_shift: i as u8 }),
        }
    }
    out
}

impl SignalDef {
    fn raw_range(&self) -> (i64, i64) {
        if self.signed {
            (-(1i64 << (self.size - 1)), (1i64 << (self.size - 1)) - 1)
        } else if self.size == 64 {
            (0, i64::MAX)
        } else {
            (0, (1i64 << self.size) - 1)
        }
    }

    /// Physical value to raw, clamped to the DBC range and the raw range.
    /// Returns the raw value and whether it had to be clamped.
    pub fn to_raw(&self, physical: f64) -> (i64, bool) {
        Packer::new(0, self).to_raw(physical)
    }

    /// The lowest and highest physical values a finite value encodes to.
    /// A reading there is a saturated sensor, not a measurement.
    pub fn full_scale(&self) -> (f64, f64) {
        let a = self.to_physical(self.to_raw(f64::MIN).0);
        let b = self.to_physical(self.to_raw(f64::MAX).0);
        (a.min(b), a.max(b))
    }

    pub fn to_physical(&self, raw: i64) -> f64 {
        raw as f64 * self.factor + self.offset
    }

    /// One least significant bit in physical units.
    pub fn lsb(&self) -> f64 {
        self.factor.abs()
    }

    #[inline]
    fn put(&self, data: &mut [u8], raw: i64) {
        let u = raw as u64;
        if let Some(w) = self.window
            && let Some(c) = data.get_mut(w.byte as usize..).and_then(|d| d.first_chunk_mut::<8>())
        {
            let word = (w.load(c) & !(w.mask << w.shift)) | ((u & w.mask) << w.shift);
            w.store(c, word);
            return;
        }
        for s in &self.segments {
            let mask = ((1u16 << s.nbits) - 1) as u8;
            let v = ((u >> s.value_shift) as u8) & mask;
            let d = &mut data[s.byte as usize];
            *d = (*d & !(mask << s.bit_lo)) | (v << s.bit_lo);
        }
    }

    #[inline]
    fn get(&self, data: &[u8]) -> i64 {
        let mut u = 0u64;
        if let Some(w) = self.window
            && let Some(c) = data.get(w.byte as usize..).and_then(|d| d.first_chunk::<8>())
        {
            u = (w.load(c) >> w.shift) & w.mask;
        } else {
            for s in &self.segments {
                let mask = ((1u16 << s.nbits) - 1) as u8;
                u |= u64::from((data[s.byte as usize] >> s.bit_lo) & mask) << s.value_shift;
            }
        }
        if self.signed && self.size < 64 && (u >> (self.size - 1)) & 1 == 1 {
            (u | (!0u64 << self.size)) as i64
        } else {
            u as i64
        }
    }
}

/// What encoding one signal takes on the per-tick path, copied out of its
/// [`SignalDef`] when the database is parsed: the bounds in the form the
/// clamps compare with, and where its bits go. Why: a message's packers sit
/// together in a few cache lines, where its `SignalDef`s (names, bit
/// lists, segments) spread over many, and the raw range is not rebuilt
/// from the signal's size at every value.
#[derive(Debug, Clone, PartialEq)]
struct Packer {
    /// The signal's index in its message (and in the values encoded).
    index: usize,
    factor: f64,
    offset: f64,
    /// The DBC's physical range; it clamps only when `min < max`.
    min: f64,
    max: f64,
    /// What a non-finite value without an SNA code becomes: 0 clamped to
    /// the range, or 0 when the range is empty or reversed.
    non_finite: f64,
    /// The raw range of the signal's size and sign, and as doubles.
    raw_lo: i64,
    raw_hi: i64,
    raw_lo_f: f64,
    raw_hi_f: f64,
    sna_raw: Option<i64>,
    place: Option<Place>,
}

/// A windowed signal's place in the payload read as a bit stream of eight
/// 64-bit words: little-endian words for an Intel signal, counted up from
/// bit 0 of byte 0; big-endian words for a Motorola one, counted down from
/// bit 7 of byte 0. A field of up to 57 bits is contiguous in its stream
/// and touches one word or two.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Place {
    big_endian: bool,
    /// The word holding the field's least significant bit.
    word: u8,
    /// That bit's position in the word, from its least significant bit.
    shift: u8,
    mask: u64,
}

impl Place {
    fn of(w: Window) -> Self {
        let n = w.mask.count_ones() as usize;
        let (word, shift) = if w.big_endian {
            // Window bit k is stream bit 8·byte + 63 − k, counted from the top.
            let e = 8 * w.byte as usize + 63 - w.shift as usize;
            (e / 64, 63 - e % 64)
        } else {
            let a = 8 * w.byte as usize + w.shift as usize;
            (a / 64, a % 64)
        };
        debug_assert!(n <= 57 && word < 8);
        Self { big_endian: w.big_endian, word: word as u8, shift: shift as u8, mask: w.mask }
    }

    /// Ors `raw`'s field into the stream words `[little-endian, big-endian]`.
    #[inline]
    fn or_into(self, words: &mut [[u64; 8]; 2], raw: i64) {
        let v = raw as u64 & self.mask;
        let (w, s) = (self.word as usize, u32::from(self.shift));
        let words = &mut words[usize::from(self.big_endian)];
        words[w] |= v << s;
        // The bits beyond the word: the next word up the stream, which is
        // the next one for little-endian words and the one before for
        // big-endian ones (their stream runs from the top down).
        let spill = if s == 0 { 0 } else { v >> (64 - s) };
        let next = if self.big_endian { w.wrapping_sub(1) } else { w + 1 };
        if spill != 0
            && let Some(x) = words.get_mut(next)
        {
            *x |= spill;
        }
    }
}

impl Packer {
    fn new(index: usize, s: &SignalDef) -> Self {
        let (raw_lo, raw_hi) = s.raw_range();
        // `clamp` requires min ≤ max (it panics otherwise, and on NaN).
        let non_finite = if s.min <= s.max { 0.0_f64.clamp(s.min, s.max) } else { 0.0 };
        Self {
            index,
            factor: s.factor,
            offset: s.offset,
            min: s.min,
            max: s.max,
            non_finite,
            raw_lo,
            raw_hi,
            raw_lo_f: raw_lo as f64,
            raw_hi_f: raw_hi as f64,
            sna_raw: s.sna_raw,
            place: s.window.map(Place::of),
        }
    }

    /// [`SignalDef::to_raw`].
    #[inline(always)]
    fn to_raw(&self, physical: f64) -> (i64, bool) {
        let mut clamped = false;
        let mut v = physical;
        if !v.is_finite() {
            if let Some(sna) = self.sna_raw {
                return (sna, false);
            }
            v = self.non_finite;
            clamped = true;
        }
        if self.min < self.max && (v < self.min || v > self.max) {
            v = v.clamp(self.min, self.max);
            clamped = true;
        }
        let raw = round_half_away((v - self.offset) / self.factor);
        let (lo, hi) = (self.raw_lo, self.raw_hi);
        let (raw, clamped) = if raw < self.raw_lo_f || raw > self.raw_hi_f {
            (raw.clamp(self.raw_lo_f, self.raw_hi_f) as i64, true)
        } else {
            (raw as i64, clamped)
        };
        // A finite value must never leave as "signal not available": the
        // SNA code usually sits at the end of the range that a saturated
        // value clamps to (−32768 for a ±32.767 signal), and the receiver
        // would count a saturated sensor as an invalid one.
        match self.sna_raw {
            Some(sna) if raw == sna => {
                let toward_v = if v >= raw as f64 * self.factor + self.offset { sna + 1 } else { sna - 1 };
                let step = if toward_v < lo || toward_v > hi { 2 * sna - toward_v } else { toward_v };
                (step, true)
            }
            _ => (raw, clamped),
        }
    }
}

/// One message.
#[derive(Debug, Clone, PartialEq)]
pub struct MessageDef {
    pub name: String,
    pub id: u32,
    pub extended: bool,
    pub fd: bool,
    pub dlc: usize,
    pub transmitter: String,
    pub cycle_ms: Option<u32>,
    pub signals: Vec<SignalDef>,
    /// Index of the CRC and counter signals, when the message is E2E-protected.
    pub e2e: Option<(usize, usize)>,
    /// The signals `encode` packs (all but the CRC and counter), built
    /// from `signals` by [`Database::parse`].
    packers: Vec<Packer>,
}

impl MessageDef {
    pub fn signal_index(&self, name: &str) -> Option<usize> {
        self.signals.iter().position(|s| s.name == name)
    }

    /// Encodes `values` (one per signal, DBC order; the CRC and counter
    /// slots are ignored) into a frame, protecting it when E2E applies.
    /// Returns the frame and a bit mask of the signals that were clamped.
    /// Real-time safe.
    pub fn encode(&self, values: &[f64], counter: u8) -> (Frame, u64) {
        let mut f = Frame::new(self.id, self.extended, self.fd, &[]);
        f.len = self.dlc as u8;
        let mut clamped = 0u64;
        // The fields are or-ed into whole words and the words laid into the
        // payload once: or-ed into the bytes, each signal's eight-byte
        // read-modify-write overlapped the one before at another offset,
        // which the CPU cannot forward from its store buffer (ALL_OUTPUTS_FD
        // then cost 14 ns a signal). No two signals overlap (`parse`).
        let mut words = [[0u64; 8]; 2];
        for p in &self.packers {
            let (raw, c) = p.to_raw(values.get(p.index).copied().unwrap_or(0.0));
            clamped |= u64::from(c) << p.index.min(63);
            match p.place {
                Some(place) => place.or_into(&mut words, raw),
                None => self.signals[p.index].put(&mut f.data, raw),
            }
        }
        let stream = words[0].iter().zip(&words[1]);
        for (chunk, (le, be)) in f.data.chunks_exact_mut(8).zip(stream).take(self.dlc.div_ceil(8)) {
            if let Ok(c) = <&mut [u8; 8]>::try_from(chunk) {
                *c = (u64::from_le_bytes(*c) | le | u64::from_le_bytes(be.to_be_bytes())).to_le_bytes();
            }
        }
        if self.e2e.is_some() {
            e2e::protect(self.id, self.extended, counter, &mut f.data[..self.dlc]);
        }
        (f, clamped)
    }

    /// Decodes every signal of `payload` into `out` (physical values).
    /// Real-time safe. The caller checks the length first.
    pub fn decode(&self, payload: &[u8], out: &mut [f64]) {
        for (s, o) in self.signals.iter().zip(out.iter_mut()) {
            let raw = s.get(payload);
            *o = if s.sna_raw == Some(raw) { f64::NAN } else { s.to_physical(raw) };
        }
    }

    /// Raw value of one signal.
    pub fn raw(&self, payload: &[u8], signal: usize) -> i64 {
        self.signals[signal].get(payload)
    }
}

/// The validated database.
#[derive(Debug, Clone, PartialEq)]
pub struct Database {
    pub origin: String,
    pub nodes: Vec<String>,
    pub messages: Vec<MessageDef>,
}

fn numeric(v: &NumericValue) -> f64 {
    match *v {
        NumericValue::Uint(u) => u as f64,
        NumericValue::Int(i) => i as f64,
        NumericValue::Double(d) => d,
    }
}

/// Frame bit positions of a signal, LSB first.
fn bit_positions(start: u32, size: u32, big_endian: bool) -> Vec<u32> {
    if !big_endian {
        return (start..start + size).collect();
    }
    // Motorola: start is the MSB in the DBC's sawtooth numbering; walk
    // towards the LSB: down within a byte, then to bit 7 of the next byte.
    let mut msb_first = Vec::with_capacity(size as usize);
    let mut pos = start as i64;
    for _ in 0..size {
        msb_first.push(pos as u32);
        pos = if pos % 8 == 0 { pos + 15 } else { pos - 1 };
    }
    msb_first.reverse();
    msb_first
}

impl Database {
    /// Parses and validates DBC text. Overlapping signals, signals beyond
    /// the DLC, duplicate IDs and unusable signals are errors naming the
    /// message and signal.
    // Long by design: every check a DBC gets before the codec trusts it
    // (IDs, lengths, layouts, overlaps, E2E signals), in one pass.
    pub fn parse(file: &str, text: &str) -> Result<Self, DbcError> {
        let dbc = Dbc::try_from(text).map_err(|e| DbcError::Syntax { file: file.into(), message: e.to_string() })?;
        let cycle = |id: MessageId| match dbc.message_attribute(id, "GenMsgCycleTime") {
            Some(can_dbc::AttributeValue::Uint(v)) => Some(*v as u32),
            Some(can_dbc::AttributeValue::Int(v)) => Some(*v as u32),
            Some(can_dbc::AttributeValue::Double(v)) => Some(*v as u32),
            _ => None,
        };
        let is_fd = |id: MessageId| {
            matches!(
                dbc.message_attribute(id, "VFrameFormat"),
                Some(can_dbc::AttributeValue::Uint(14 | 15)) | Some(can_dbc::AttributeValue::Int(14 | 15))
            ) || matches!(dbc.message_attribute(id, "VFrameFormat"), Some(can_dbc::AttributeValue::Double(v)) if *v >= 14.0)
        };
        let mut messages: Vec<MessageDef> = Vec::new();
        for m in &dbc.messages {
            let (id, extended) = match m.id {
                MessageId::Standard(i) => (u32::from(i), false),
                MessageId::Extended(i) => (i, true),
            };
            let bad = |why: String| DbcError::BadMessage { file: file.into(), message: m.name.clone(), why };
            if !extended && id > 0x7FF {
                return Err(bad(format!("standard ID 0x{id:X} exceeds 11 bits")));
            }
            if let Some(other) = messages.iter().find(|o| o.id == id && o.extended == extended) {
                return Err(DbcError::DuplicateId { file: file.into(), a: other.name.clone(), b: m.name.clone(), id });
            }
            let dlc = m.size as usize;
            let fd = is_fd(m.id) || dlc > 8;
            if (!fd && dlc > 8) || (fd && !FD_LENGTHS.contains(&dlc)) {
                return Err(bad(format!("length {dlc} is not a valid {} length", if fd { "CAN FD" } else { "CAN" })));
            }
            let mut used: Vec<Option<usize>> = vec![None; dlc * 8];
            let mut signals = Vec::with_capacity(m.signals.len());
            for (k, s) in m.signals.iter().enumerate() {
                let bads = |why: String| DbcError::BadSignal {
                    file: file.into(),
                    message: m.name.clone(),
                    signal: s.name.clone(),
                    why,
                };
                let size = s.size as u32;
                if size == 0 || size > 64 {
                    return Err(bads(format!("size {size} bits is outside 1..=64")));
                }
                if s.factor == 0.0 || !s.factor.is_finite() || !s.offset.is_finite() {
                    return Err(bads(format!("factor {} / offset {} cannot encode values", s.factor, s.offset)));
                }
                let big = s.byte_order == ByteOrder::BigEndian;
                let pos = bit_positions(s.start_bit as u32, size, big);
                for &b in &pos {
                    if b as usize >= dlc * 8 {
                        return Err(DbcError::BeyondDlc {
                            file: file.into(),
                            message: m.name.clone(),
                            id,
                            signal: s.name.clone(),
                            bit: b,
                            dlc: m.size,
                        });
                    }
                    if let Some(j) = used[b as usize] {
                        return Err(DbcError::Overlap {
                            file: file.into(),
                            message: m.name.clone(),
                            id,
                            a: m.signals[j].name.clone(),
                            b: s.name.clone(),
                            bit: b,
                        });
                    }
                    used[b as usize] = Some(k);
                }
                let bits: Vec<u16> = pos.iter().map(|&b| b as u16).collect();
                signals.push(SignalDef {
                    name: s.name.clone(),
                    unit: s.unit.clone(),
                    size,
                    signed: s.value_type == ValueType::Signed,
                    big_endian: big,
                    start_bit: s.start_bit as u32,
                    factor: s.factor,
                    offset: s.offset,
                    min: numeric(&s.min),
                    max: numeric(&s.max),
                    sna_raw: dbc
                        .value_descriptions_for_signal(m.id, &s.name)
                        .and_then(|v| v.iter().find(|d| d.description == "SNA"))
                        .map(|d| d.id),
                    segments: segments_of(&bits),
                    window: window_of(&bits, big),
                    bits,
                });
            }
            let crc = signals.iter().position(|s| s.name == format!("{}_CRC", m.name));
            let ctr = signals.iter().position(|s| s.name == format!("{}_Counter", m.name));
            let e2e = match (crc, ctr) {
                (Some(c), Some(n)) => {
                    let (cs, ns) = (&signals[c], &signals[n]);
                    if cs.bits != (0..8).collect::<Vec<u16>>() || ns.bits != (8..12).collect::<Vec<u16>>() {
                        return Err(bad(
                            "E2E signals must be the CRC in byte 0 and the counter in the low nibble of byte 1".into(),
                        ));
                    }
                    Some((c, n))
                }
                (None, None) => None,
                _ => return Err(bad("has only one of the _CRC and _Counter signals".into())),
            };
            messages.push(MessageDef {
                name: m.name.clone(),
                id,
                extended,
                fd,
                dlc,
                transmitter: m.transmitter.clone().unwrap_or_default(),
                cycle_ms: cycle(m.id),
                packers: (signals.iter().enumerate())
                    .filter(|(k, _)| e2e.is_none_or(|(c, n)| *k != c && *k != n))
                    .map(|(k, s)| Packer::new(k, s))
                    .collect(),
                signals,
                e2e,
            });
        }
        let nodes = dbc.nodes.iter().map(|n| n.0.clone()).collect();
        Ok(Database { origin: file.to_string(), nodes, messages })
    }

    pub fn message(&self, name: &str) -> Option<&MessageDef> {
        self.messages.iter().find(|m| m.name == name)
    }

    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.messages.iter().position(|m| m.name == name)
    }

    pub fn by_id(&self, id: u32, extended: bool) -> Option<(usize, &MessageDef)> {
        self.messages.iter().enumerate().find(|(_, m)| m.id == id && m.extended == extended)
    }
}

/// `dbc/roller_hil.dbc`, compiled in.
pub const EMBEDDED_DBC: &str = include_str!("../../dbc/roller_hil.dbc");

#[cfg(test)]
mod tests {
    use super::*;

    fn db() -> Database {
        Database::parse("roller_hil.dbc", EMBEDDED_DBC).unwrap()
    }

    #[test]
    fn embedded_database_is_valid_and_complete() {
        let d = db();
        assert_eq!(d.nodes, ["ROLLER_HIL", "RIG", "SENSORS"]);
        for m in [
            "SEAT_ACCEL",
            "CAB_ANGULAR_ACCEL",
            "CAB_FLOOR_ACCEL_A",
            "CAB_FLOOR_ACCEL_B",
            "ALL_OUTPUTS_FD",
            "BRIDGE_STATUS",
            "RIG_HEARTBEAT",
            "RIG_SETPOINT_1",
            "RIG_SETPOINT_4",
            "RIG_FEEDBACK_1",
            "RIG_FEEDBACK_4",
        ] {
            let msg = d.message(m).unwrap_or_else(|| panic!("{m}"));
            assert!(msg.e2e.is_some(), "{m} is E2E-protected");
        }
        assert!(d.message("ALL_OUTPUTS_FD").unwrap().fd);
        assert_eq!(d.message("SEAT_ACCEL").unwrap().cycle_ms, Some(1));
        assert!(d.messages.iter().any(|m| m.signals.iter().any(|s| s.big_endian)));
        assert!(d.messages.iter().any(|m| m.signals.iter().any(|s| s.signed)));
    }

    #[test]
    fn intel_and_motorola_round_trip_within_one_lsb() {
        let d = db();
        for m in &d.messages {
            let vals: Vec<f64> = m
                .signals
                .iter()
                .enumerate()
                .map(|(k, s)| s.min + (s.max - s.min) * ((k as f64 * 0.37).fract()))
                .collect();
            let (f, clamped) = m.encode(&vals, 5);
            assert_eq!(clamped, 0, "{}", m.name);
            let mut back = vec![0.0; m.signals.len()];
            m.decode(f.payload(), &mut back);
            for (k, s) in m.signals.iter().enumerate() {
                if m.e2e.is_some_and(|(c, n)| k == c || k == n) {
                    continue;
                }
                assert!(
                    (back[k] - vals[k]).abs() <= 0.5 * s.lsb() + 1e-9,
                    "{}.{}: {} vs {}",
                    m.name,
                    s.name,
                    back[k],
                    vals[k]
                );
            }
            let mut rx = super::super::e2e::CounterCheck::default();
            assert_eq!(rx.check(m.id, m.extended, f.payload()), Ok(5));
        }
    }

    #[test]
    fn byte_segments_and_windows_pack_exactly_like_single_bits() {
        // Every size and start, both byte orders, in a classic and an FD
        // payload: segment packing and, where the signal has one, window
        // packing equal the bit-by-bit definition, and so do their reads.
        let mut windows = 0;
        for len in [8usize, 64] {
            for big in [false, true] {
                for size in (1..=33u32).chain([48, 56, 57, 58, 64]) {
                    for start in 0..8 * len as u32 {
                        let pos = bit_positions(start, size, big);
                        if pos.iter().any(|&b| b >= 8 * len as u32) {
                            continue;
                        }
                        let bits: Vec<u16> = pos.iter().map(|&b| b as u16).collect();
                        let mut s = SignalDef {
                            name: "s".into(),
                            unit: String::new(),
                            size,
                            signed: false,
                            big_endian: big,
                            start_bit: start,
                            factor: 1.0,
                            offset: 0.0,
                            min: 0.0,
                            max: 0.0,
                            sna_raw: None,
                            segments: segments_of(&bits),
                            window: window_of(&bits, big),
                            bits: bits.clone(),
                        };
                        assert_eq!(s.window.is_some(), size <= 57, "start {start} size {size} big {big}");
                        windows += usize::from(s.window.is_some());
                        let raw = (0x9E37_79B9_7F4A_7C15u64 & if size == 64 { !0 } else { (1u64 << size) - 1 }) as i64;
                        let mut want = vec![0xC3u8; len];
                        for (i, &p) in bits.iter().enumerate() {
                            let (byte, bit) = ((p / 8) as usize, p % 8);
                            if (raw >> i) & 1 == 1 { want[byte] |= 1 << bit } else { want[byte] &= !(1 << bit) }
                        }
                        for path in ["window", "segments"] {
                            let mut a = vec![0xC3u8; len];
                            s.put(&mut a, raw);
                            assert_eq!(a, want, "{path}: start {start} size {size} big {big} len {len}");
                            assert_eq!(s.get(&a), raw, "{path}: start {start} size {size} big {big} len {len}");
                            s.window = None;
                        }
                    }
                }
            }
        }
        assert!(windows > 10_000, "{windows} layouts had a window");
    }

    /// `round_half_away` is `f64::round`, ties and edges included.
    #[test]
    fn the_inline_round_is_round_bit_for_bit() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut xs = vec![0.0, -0.0, 0.5, -0.5, 1.5, -1.5, 2.5, 0.49999999999999994, -0.49999999999999994];
        xs.extend([4_503_599_627_370_495.5, -4_503_599_627_370_495.5, 4_503_599_627_370_496.0, 1e300, -1e300]);
        xs.extend([f64::INFINITY, f64::NEG_INFINITY, f64::NAN, 5e-324, f64::MAX, 9.223_372_036_854_776e18]);
        xs.extend((0..200_000).map(|_| rng.random_range(-70_000.0..70_000.0)));
        xs.extend((0..200_000).map(|_| (rng.random_range(-1_000_000i64..1_000_000) as f64) * 0.5));
        xs.extend((0..100_000).map(|_| f64::from_bits(rng.random_range(0..u64::MAX))));
        for x in xs {
            let (a, b) = (round_half_away(x), x.round());
            // ±0 differ in sign only (−0.3 → +0 here); the caller casts to an integer.
            assert!(a == b || (a.is_nan() && b.is_nan()), "round({x:e}) = {a:e}, not {b:e}");
        }
    }

    #[test]
    fn motorola_layout_matches_the_dbc_convention() {
        // CabPitchAccel: start bit 23 (MSB = byte 2 bit 7), 16 bits, big-endian:
        // the raw value sits in bytes 2..4, high byte first.
        let d = db();
        let m = d.message("CAB_ANGULAR_ACCEL").unwrap();
        let k = m.signal_index("CabPitchAccel").unwrap();
        let mut vals = vec![0.0; m.signals.len()];
        vals[k] = 0.258; // raw 258 = 0x0102
        let (f, _) = m.encode(&vals, 0);
        assert_eq!(&f.data[2..4], &[0x01, 0x02]);
        let s = d.message("SEAT_ACCEL").unwrap();
        let mut v = vec![0.0; s.signals.len()];
        v[s.signal_index("SeatAccel").unwrap()] = -0.002; // raw -2 = 0xFFFE, little-endian
        let (f, _) = s.encode(&v, 0);
        assert_eq!(&f.data[2..4], &[0xFE, 0xFF]);
    }

    #[test]
    fn out_of_range_is_clamped_and_flagged_never_wrapped() {
        let d = db();
        let m = d.message("SEAT_ACCEL").unwrap();
        let k = m.signal_index("SeatAccel").unwrap();
        let mut v = vec![0.0; m.signals.len()];
        v[k] = 100.0;
        let (f, clamped) = m.encode(&v, 0);
        assert_eq!(clamped, 1 << k);
        let mut back = vec![0.0; m.signals.len()];
        m.decode(f.payload(), &mut back);
        assert_eq!(back[k], 32.767);
        v[k] = f64::NAN;
        let (f, clamped) = m.encode(&v, 0);
        assert_eq!(clamped, 1 << k);
        m.decode(f.payload(), &mut back);
        assert_eq!(back[k], 0.0);
    }

    /// Signal by signal through `SignalDef::put`, the bytes read-modify-
    /// written one window at a time: what `encode` packs in words.
    fn encode_signal_by_signal(m: &MessageDef, values: &[f64], counter: u8) -> (Frame, u64) {
        let mut f = Frame::new(m.id, m.extended, m.fd, &[]);
        f.len = m.dlc as u8;
        let mut clamped = 0u64;
        for (k, s) in m.signals.iter().enumerate() {
            if m.e2e.is_some_and(|(c, n)| k == c || k == n) {
                continue;
            }
            let (raw, c) = s.to_raw(values[k]);
            clamped |= u64::from(c) << k.min(63);
            s.put(&mut f.data, raw);
        }
        if m.e2e.is_some() {
            e2e::protect(m.id, m.extended, counter, &mut f.data[..m.dlc]);
        }
        (f, clamped)
    }

    #[test]
    fn word_packing_encodes_every_layout_as_signal_by_signal_packing() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let base = "VERSION \"\"\nNS_ :\nBS_:\nBU_: A\n";
        let (mut layouts, mut spilled) = (0, 0);
        for _ in 0..600 {
            let dlc = if rng.random_bool(0.5) { 8 } else { 64 };
            let mut used = vec![false; dlc * 8];
            let mut text = format!("BO_ 16 M: {dlc} A\n");
            for i in 0..rng.random_range(1..40) {
                let (size, big) = (rng.random_range(1..=64u32), rng.random_bool(0.5));
                let start = rng.random_range(0..dlc as u32 * 8);
                let pos = bit_positions(start, size, big);
                if pos.iter().any(|&b| b as usize >= dlc * 8 || used[b as usize]) {
                    continue;
                }
                pos.iter().for_each(|&b| used[b as usize] = true);
                // Fields that cross a 64-bit word of their stream.
                spilled += usize::from(pos.iter().any(|&b| b / 64 != pos[0] / 64));
                let (factor, offset) = (rng.random_range(0.001..3.0), rng.random_range(-50.0..50.0));
                let (min, max) = (rng.random_range(-1e4..0.0), rng.random_range(-10.0..1e4));
                let (order, sign) = (if big { 0 } else { 1 }, if rng.random_bool(0.5) { '-' } else { '+' });
                text += &format!(" SG_ S{i} : {start}|{size}@{order}{sign} ({factor},{offset}) [{min}|{max}] \"\" A\n");
            }
            let db = Database::parse("t.dbc", &format!("{base}\n{text}")).unwrap();
            let m = &db.messages[0];
            for _ in 0..20 {
                let v: Vec<f64> = (m.signals.iter())
                    .map(|s| match rng.random_range(0..8) {
                        0 => [f64::NAN, f64::INFINITY, -1e300, 1e300][rng.random_range(0..4)],
                        1 => rng.random_range(-1e6..1e6),
                        _ => rng.random_range(s.min..=s.max.max(s.min)),
                    })
                    .collect();
                let (got, want) = (m.encode(&v, 3), encode_signal_by_signal(m, &v, 3));
                assert_eq!(got, want, "{text}values {v:?}");
            }
            layouts += 1;
        }
        assert!(layouts == 600 && spilled > 500, "{layouts} layouts, {spilled} fields crossing a word");
    }

    #[test]
    fn word_packing_encodes_the_embedded_messages_as_signal_by_signal_packing() {
        let d = db();
        for m in &d.messages {
            for k in 0..64 {
                let v: Vec<f64> = (m.signals.iter().enumerate())
                    .map(|(j, s)| s.min + (s.max - s.min) * ((k as f64 * 0.37 + j as f64 * 0.11).fract() * 1.2 - 0.1))
                    .collect();
                assert_eq!(m.encode(&v, k as u8 % 16), encode_signal_by_signal(m, &v, k as u8 % 16), "{}", m.name);
            }
        }
    }

    /// Regression: `f64::clamp` panics when its bounds are reversed, and a
    /// non-finite value for a signal without an SNA code was clamped to
    /// the DBC range, which a DBC may well write backwards.
    #[test]
    fn a_non_finite_value_for_a_reversed_range_encodes_without_a_panic() {
        let text = "VERSION \"\"\nNS_ :\nBS_:\nBU_: A\n\nBO_ 16 M: 8 A\n SG_ X : 0|16@1- (0.5,0) [5|-5] \"\" A\n";
        let db = Database::parse("t.dbc", text).unwrap();
        let m = &db.messages[0];
        for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let (f, clamped) = m.encode(&[v], 0);
            assert_eq!((f.payload()[..2].to_vec(), clamped), (vec![0, 0], 1), "{v}");
        }
        assert_eq!(m.encode(&[7.0], 0).0.payload()[..2], [14, 0], "no range: not clamped");
    }

    #[test]
    fn validation_names_message_and_signal() {
        let base = "VERSION \"\"\nNS_ :\nBS_:\nBU_: A\n";
        let cases = [
            (
                "BO_ 16 M: 8 A\n SG_ X : 0|16@1+ (1,0) [0|0] \"\" A\n SG_ Y : 8|8@1+ (1,0) [0|0] \"\" A\n",
                "message M (0x10): signals X and Y overlap at bit 8",
            ),
            (
                "BO_ 16 M: 2 A\n SG_ X : 8|16@1+ (1,0) [0|0] \"\" A\n",
                "signal X reaches bit 16, beyond the DLC of 2 bytes",
            ),
            (
                "BO_ 16 M: 8 A\n SG_ X : 0|8@1+ (1,0) [0|0] \"\" A\n\nBO_ 16 N: 8 A\n SG_ Y : 0|8@1+ (1,0) [0|0] \"\" A\n",
                "messages M and N share ID 0x10",
            ),
            ("BO_ 16 M: 8 A\n SG_ X : 0|8@1+ (0,0) [0|0] \"\" A\n", "message M, signal X: factor 0"),
            ("BO_ 16 M: 1 A\n SG_ X : 7|2@0+ (1,0) [0|0] \"\" A\n", ""),
        ];
        for (msgs, want) in cases {
            let r = Database::parse("t.dbc", &format!("{base}\n{msgs}"));
            if want.is_empty() {
                assert!(r.is_ok(), "{r:?}");
            } else {
                let e = r.unwrap_err().to_string();
                assert!(e.starts_with("t.dbc: ") && e.contains(want), "{e}");
            }
        }
    }
}

#[cfg(test)]
mod sna_tests {
    use super::*;

    #[test]
    fn sna_codes_decode_to_nan_and_nan_encodes_to_them() {
        let db = Database::parse("d", EMBEDDED_DBC).unwrap();
        let m = db.message("RIG_FLOOR_ACCEL_A").unwrap();
        let k = m.signal_index("RigFloor1Accel").unwrap();
        assert_eq!(m.signals[k].sna_raw, Some(-32768));
        let mut v = vec![0.0; m.signals.len()];
        v[k] = f64::NAN;
        v[k + 1] = 1.5;
        let (f, clamped) = m.encode(&v, 0);
        assert_eq!(clamped, 0, "SNA is a valid code, not a clamp");
        let mut out = vec![0.0; m.signals.len()];
        m.decode(f.payload(), &mut out);
        assert!(out[k].is_nan() && (out[k + 1] - 1.5).abs() < 1e-9);
        // Without an SNA entry, NaN is still clamped and flagged.
        let s = db.message("SEAT_ACCEL").unwrap();
        let (_, c) = s.encode(&[0.0, 0.0, f64::NAN, 0.0], 0);
        assert_ne!(c, 0);
    }

    /// CI: a stalled emulator's cab saw −40 m/s² on a floor sensor, which
    /// clamped to the range minimum, −32768, the SNA code: the bridge read a
    /// saturated sensor as NaN and faulted FEEDBACK_INVALID instead of the
    /// injected HEARTBEAT_LOST.
    #[test]
    fn full_scale_is_what_a_saturated_value_decodes_to() {
        let db = Database::parse("d", EMBEDDED_DBC).unwrap();
        let rig = &db.message("RIG_FLOOR_ACCEL_B").unwrap().signals[3];
        assert_eq!(rig.name, "RigFloor4Accel");
        let (lo, hi) = rig.full_scale();
        assert!((lo + 65.534).abs() < 1e-9 && (hi - 65.534).abs() < 1e-9, "SNA end excluded: {lo} {hi}");
        let meas = &db.message("MEAS_FLOOR_ACCEL_A").unwrap().signals[2];
        assert!((meas.full_scale().0 + 32.768).abs() < 1e-9, "no SNA: the whole range");
    }

    #[test]
    fn a_saturated_value_never_encodes_as_sna() {
        let db = Database::parse("d", EMBEDDED_DBC).unwrap();
        let m = db.message("RIG_FLOOR_ACCEL_B").unwrap();
        let k = m.signal_index("RigFloor4Accel").unwrap();
        let mut out = vec![0.0; m.signals.len()];
        for (sent, want) in [
            (-80.0, -65.534),
            (-65.536, -65.534),
            (-65.5361, -65.534),
            (f64::NEG_INFINITY, f64::NAN),
            (80.0, 65.534),
            (-65.532, -65.532),
        ] {
            let mut v = vec![0.0; m.signals.len()];
            v[k] = sent;
            let (f, clamped) = m.encode(&v, 0);
            m.decode(f.payload(), &mut out);
            if want.is_nan() {
                assert!(out[k].is_nan(), "{sent}: non-finite is SNA");
            } else {
                assert!((out[k] - want).abs() < 1e-9, "{sent} decoded as {}", out[k]);
                assert_eq!(clamped != 0, sent != want, "{sent}: flagged as clamped");
            }
        }
    }
}
