//! Validation and decoding of received frames: unknown IDs, wrong lengths,
//! bad CRCs and stale counters are counted by reason and rejected, never
//! applied. Allocation-free per frame after construction.

use super::dbc::Database;
use super::e2e::{CounterCheck, Reject};
use super::frame::Frame;

/// Largest number of signals a received message may have.
pub const MAX_SIGNALS: usize = 32;

/// An accepted, decoded frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decoded {
    /// Index into the database's messages.
    pub message: usize,
    pub values: [f64; MAX_SIGNALS],
    pub counter: u8,
}

/// Rejections by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RejectCounts {
    pub bad_crc: u64,
    pub stale_counter: u64,
    pub wrong_length: u64,
    pub unknown_id: u64,
}

impl RejectCounts {
    pub fn total(&self) -> u64 {
        self.bad_crc + self.stale_counter + self.wrong_length + self.unknown_id
    }

    pub fn add(&mut self, r: Reject) {
        match r {
            Reject::BadCrc => self.bad_crc += 1,
            Reject::StaleCounter => self.stale_counter += 1,
            Reject::WrongLength => self.wrong_length += 1,
            Reject::UnknownId => self.unknown_id += 1,
        }
    }
}

/// The receive-side filter.
pub struct InputDecoder {
    db: Database,
    /// The node this decoder receives for: its own messages are not inputs.
    node: String,
    checks: Vec<CounterCheck>,
    /// Rejected frames in a row, per message (CRC, counter, length).
    streaks: Vec<u32>,
    /// Messages sent by the rig controller (their streaks feed the rig watchdog).
    from_rig: Vec<bool>,
    /// Newest accepted frame of each message (what the bridge has applied).
    pub last: Vec<Option<Decoded>>,
    pub accepted: u64,
    pub rejected: RejectCounts,
}

impl InputDecoder {
    /// The bridge's decoder: receives everything not sent by `ROLLER_HIL`.
    pub fn new(db: Database) -> Self {
        Self::for_node(db, "ROLLER_HIL")
    }

    /// A decoder for `node` (the rig emulator receives as `RIG`).
    pub fn for_node(db: Database, node: &str) -> Self {
        let n = db.messages.len();
        let from_rig = db.messages.iter().map(|m| m.transmitter == "RIG").collect();
        Self {
            db,
            node: node.to_string(),
            checks: vec![CounterCheck::default(); n],
            streaks: vec![0; n],
            from_rig,
            last: vec![None; n],
            accepted: 0,
            rejected: RejectCounts::default(),
        }
    }

    /// Longest current run of rejected frames of any one message the rig sends.
    pub fn rig_error_streak(&self) -> u32 {
        self.streaks.iter().zip(&self.from_rig).filter(|(_, r)| **r).map(|(s, _)| *s).max().unwrap_or(0)
    }

    pub fn database(&self) -> &Database {
        &self.db
    }

    /// Lost frames detected from counter gaps, over all messages.
    pub fn lost_frames(&self) -> u64 {
        self.checks.iter().map(|c| c.lost).sum()
    }

    /// Checks one frame. Frames of messages that this bridge transmits are
    /// not inputs and count as unknown.
    pub fn accept(&mut self, f: &Frame) -> Result<Decoded, Reject> {
        let r = self.check(f);
        match &r {
            Ok(d) => {
                self.accepted += 1;
                self.last[d.message] = Some(*d);
                self.streaks[d.message] = 0;
            }
            Err(e) => {
                self.rejected.add(*e);
                if *e != Reject::UnknownId
                    && let Some((k, _)) = self.db.by_id(f.id, f.extended)
                {
                    self.streaks[k] = self.streaks[k].saturating_add(1);
                }
            }
        }
        r
    }

    fn check(&mut self, f: &Frame) -> Result<Decoded, Reject> {
        let (k, m) = self.db.by_id(f.id, f.extended).ok_or(Reject::UnknownId)?;
        if m.transmitter == self.node || m.signals.len() > MAX_SIGNALS {
            return Err(Reject::UnknownId);
        }
        if f.len as usize != m.dlc || f.fd != m.fd {
            return Err(Reject::WrongLength);
        }
        let counter = match m.e2e {
            Some(_) => self.checks[k].check(f.id, f.extended, f.payload())?,
            None => 0,
        };
        let mut values = [0.0; MAX_SIGNALS];
        m.decode(f.payload(), &mut values);
        Ok(Decoded { message: k, values, counter })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::dbc::EMBEDDED_DBC;

    #[test]
    fn rejects_each_kind_of_bad_frame_and_accepts_good_ones() {
        let db = Database::parse("d", EMBEDDED_DBC).unwrap();
        let hb = db.message("RIG_HEARTBEAT").unwrap().clone();
        let mut dec = InputDecoder::new(db);
        let vals = vec![0.0, 0.0, 2.0, 17.0];
        let (good, _) = hb.encode(&vals, 3);
        let d = dec.accept(&good).unwrap();
        assert_eq!((d.counter, d.values[2], d.values[3]), (3, 2.0, 17.0));
        assert_eq!(dec.accept(&good), Err(Reject::StaleCounter));
        let (mut bad, _) = hb.encode(&vals, 4);
        bad.data[2] ^= 0x40;
        assert_eq!(dec.accept(&bad), Err(Reject::BadCrc));
        let (mut short, _) = hb.encode(&vals, 5);
        short.len = 3;
        assert_eq!(dec.accept(&short), Err(Reject::WrongLength));
        assert_eq!(dec.accept(&Frame::new(0x7AB, false, false, &[0; 8])), Err(Reject::UnknownId));
        // Our own transmit IDs are not inputs.
        assert_eq!(dec.accept(&Frame::new(0x110, false, false, &[0; 8])), Err(Reject::UnknownId));
        assert_eq!(dec.rejected, RejectCounts { bad_crc: 1, stale_counter: 1, wrong_length: 1, unknown_id: 2 });
        assert_eq!(dec.rig_error_streak(), 3, "three rejected heartbeats in a row; unknown IDs do not count");
        assert_eq!(dec.accepted, 1);
        let (next, _) = hb.encode(&vals, 6);
        assert!(dec.accept(&next).is_ok(), "the stream continues after rejections");
        assert_eq!(dec.rig_error_streak(), 0);
    }
}
