//! The fuzz targets' bodies (`fuzz/`), one function per parser: each feeds
//! arbitrary bytes to a parser and checks what must hold for any input.
//! Here rather than in `fuzz/` so that `tests/fuzz_regressions.rs` replays
//! every kept crash input on the stable toolchain. Not an API.

/// CAN input validation and decode: any sequence of frames is accepted (E2E checked) or rejected with a reason, RIG_COMMAND frames included.
pub fn can_inputs(data: &[u8]) {
    use crate::can::{Frame, dbc::Database, inputs::InputDecoder};
    thread_local! {
        static IN: std::cell::RefCell<InputDecoder> = std::cell::RefCell::new(InputDecoder::new(
            Database::parse("roller_hil.dbc", crate::can::dbc::EMBEDDED_DBC).expect("embedded DBC"),
        ));
    }
    // Frames of 4 header bytes (id, flags) and up to 64 data bytes, back to back.
    let mut rest = data;
    IN.with(|inputs| {
        let mut inputs = inputs.borrow_mut();
        while rest.len() >= 5 {
            let id = u32::from_le_bytes([rest[0], rest[1], rest[2], rest[3] & 0x1f]);
            let (extended, fd) = (rest[3] & 0x80 != 0, rest[3] & 0x40 != 0);
            let n = usize::from(rest[4] % 65).min(rest.len() - 5);
            let id = if extended { id } else { id & 0x7ff };
            let _ = inputs.accept(&Frame::new(id, extended, fd, &rest[5..5 + n]));
            rest = &rest[5 + n..];
        }
    });
}

/// A `candump -L` log, line by line and whole.
pub fn candump_line(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        for line in text.lines() {
            let _ = crate::can::candump::parse_line(line);
        }
        let _ = crate::replay::from_candump("fuzz.log", text);
    }
}

/// An OpenCRG road (text and binary formats), then its two tracks.
pub fn crg(data: &[u8]) {
    if let Ok(road) = crate::config::crg::parse("fuzz.crg", data) {
        let _ = road.terrain("fuzz.crg", -0.8, 0.8);
    }
}

/// The named-column CSV record (`analyze`, `compare`, `replay FILE.csv`, drive targets).
pub fn csv_record(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data)
        && let Ok(rec) = crate::record::Record::from_csv("fuzz.csv", text)
    {
        let db =
            crate::can::dbc::Database::parse("roller_hil.dbc", crate::can::dbc::EMBEDDED_DBC).expect("embedded DBC");
        let _ = crate::replay::from_measured_csv(&rec, &db);
        let _ = rec.window(0.5, Some(1.0));
    }
}

/// The DBC loader: any text is a database or an error naming the line.
pub fn dbc(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data)
        && let Ok(db) = crate::can::dbc::Database::parse("fuzz.dbc", text)
    {
        // A loaded database encodes and decodes every message without a panic.
        let mut out = [0.0; 64];
        for m in &db.messages {
            let values = vec![1.0; m.signals.len()];
            let (f, _) = m.encode(&values, 3);
            m.decode(&f.data[..usize::from(f.len)], &mut out[..m.signals.len().min(64)]);
        }
    }
}

/// `run --inputs FILE.mcap`: the loop's input log, or the raw ingest samples of older recordings,
/// and the numerics the recording names.
pub fn mcap_inputs(data: &[u8]) {
    thread_local! {
        static DB: crate::can::dbc::Database =
            crate::can::dbc::Database::parse("roller_hil.dbc", crate::can::dbc::EMBEDDED_DBC).expect("embedded DBC");
    }
    DB.with(|db| {
        let _ = crate::io::mcap_rec::read_replay_bytes("fuzz.mcap", data, db);
    });
    let _ = crate::io::mcap_rec::read_ingest_bytes("fuzz.mcap", data);
    let _ = crate::io::mcap_rec::read_numerics_bytes("fuzz.mcap", data);
}

/// `recover`: whatever it salvages must be a complete, readable MCAP.
pub fn mcap_recover(data: &[u8]) {
    let mut out = std::io::Cursor::new(Vec::new());
    if crate::io::mcap_recover::recover_bytes("fuzz.mcap", data, "out.mcap", &mut out).is_ok() {
        let bytes = out.into_inner();
        let stream = mcap::MessageStream::new(&bytes).expect("recover wrote an MCAP that does not open");
        for m in stream {
            m.expect("recover wrote a message that does not read back");
        }
    }
}

/// `replay FILE.mcap`: a recording as events.
pub fn mcap_replay(data: &[u8]) {
    let _ = crate::replay::from_mcap("fuzz.mcap", data);
}

/// A measured road as CSV (`--terrain-file x.csv`).
pub fn terrain_csv(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data)
        && let Ok(t) = crate::model::terrain::Terrain::from_csv("fuzz.csv", text)
    {
        let _ = t.grid_span(0.0, 10.0);
    }
}

/// A launch file.
pub fn toml_launch(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = crate::config::launch::parse_launch(std::path::Path::new("fuzz/launch.toml"), text);
    }
}

/// The calibration file, published figures and comparison tolerances.
pub fn toml_other(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = crate::config::calibration::parse_calibration(std::path::Path::new("fuzz/cal.toml"), text);
        let _ = crate::config::paper::parse_paper("fuzz-paper.toml", text, "travel");
        let _ = crate::config::tolerances::parse_tolerances("fuzz-tol.toml", text);
    }
}

/// A rig description (`rig/xs120.toml`), and a scenario on it.
pub fn toml_rig(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = crate::config::rig::parse_rig("fuzz-rig.toml", text);
    }
}

/// A scenario file on the embedded rig and terrain classes.
pub fn toml_scenario(data: &[u8]) {
    use crate::config::rig;
    thread_local! {
        static BASE: (crate::model::Params, rig::TerrainCatalog) = (
            rig::parse_rig("xs120.toml", rig::EMBEDDED_RIG).expect("embedded rig"),
            rig::parse_terrain("terrain.toml", rig::EMBEDDED_TERRAIN).expect("embedded terrain"),
        );
    }
    if let Ok(text) = std::str::from_utf8(data) {
        BASE.with(|(p, c)| {
            let _ = rig::parse_scenario("fuzz-scenario.toml", text, p, c);
        });
    }
}

/// A shaker rig description (`rig/shaker-4post.toml`).
pub fn toml_shaker(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = crate::config::shaker::parse_shaker("fuzz-shaker.toml", text);
    }
}

/// The terrain classes (`rig/terrain.toml`).
pub fn toml_terrain(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = crate::config::rig::parse_terrain("fuzz-terrain.toml", text);
    }
}

/// The CAN-over-zenoh batch layout.
pub fn tunnel(data: &[u8]) {
    let mut frames = 0usize;
    let _ = crate::can::tunnel::decode(data, |_| frames += 1);
}

/// Scalar samples (JSON and binary) and rig commands as zenoh carries them.
pub fn zenoh_payload(data: &[u8]) {
    use crate::io::zenoh_wire::{decode_scalar, encode_scalar_binary, parse_command};
    if let Ok((seq, t_s, v)) = decode_scalar(data) {
        // What decodes re-encodes to a sample that decodes the same.
        assert_eq!(decode_scalar(&encode_scalar_binary(seq, t_s, v)), Ok((seq, t_s, v)));
    }
    let _ = parse_command(None, Some(data));
    if let Ok(p) = std::str::from_utf8(data) {
        let _ = parse_command(Some(p), None);
        let _ = crate::rig::emulator::parse_fault(p);
    }
}
