//! End-to-end protection, in the style of AUTOSAR E2E profiles, as the DBC
//! comment specifies: CRC-8/SAE-J1850 in byte 0 and a 4-bit alive counter in
//! the low nibble of byte 1.
//!
//! The CRC (poly 0x1D, init 0xFF, xor-out 0xFF, not reflected) runs over the
//! identifier, two bytes low byte first for an 11-bit ID and four bytes for
//! a 29-bit ID, then over every data byte except byte 0, in order. Pure.

/// CRC-8/SAE-J1850 from the `crc` crate's catalogue, sliced by 16: sixteen
/// 256-byte tables, so that a 64-byte FD payload is four chains of table
/// reads rather than one chain of 63 (a byte-at-a-time table was a sixth
/// of encoding a tick's frames).
use super::frame::MAX_DATA;

const J1850: crc::Crc<u8, crc::Table<16>> = crc::Crc::<u8, crc::Table<16>>::new(&crc::CRC_8_SAE_J1850);

/// CRC-8/SAE-J1850 of `bytes` (check value of "123456789" is 0x4B).
pub fn crc8_j1850(bytes: &[u8]) -> u8 {
    J1850.checksum(bytes)
}

/// The protection CRC of a frame's payload (byte 0 excluded).
///
/// The identifier and the data go through the table as one run: fed in two
/// parts, the data's last `(len − 1) mod 16` bytes (15 of a 64-byte FD
/// payload) went one table read at a time, a chain as long as the sliced
/// part.
pub fn frame_crc(id: u32, extended: bool, payload: &[u8]) -> u8 {
    let idb = id.to_le_bytes();
    let n = if extended { 4 } else { 2 };
    let data = payload.get(1..).unwrap_or(&[]);
    let mut run = [0u8; 4 + MAX_DATA];
    match run.get_mut(n..n + data.len()) {
        Some(tail) => {
            tail.copy_from_slice(data);
            run[..n].copy_from_slice(&idb[..n]);
            J1850.checksum(&run[..n + data.len()])
        }
        None => {
            let mut d = J1850.digest();
            d.update(&idb[..n]);
            d.update(data);
            d.finalize()
        }
    }
}

/// Writes the counter and then the CRC into `payload` (at least 2 bytes).
pub fn protect(id: u32, extended: bool, counter: u8, payload: &mut [u8]) {
    if payload.len() < 2 {
        return;
    }
    payload[1] = (payload[1] & 0xF0) | (counter & 0x0F);
    payload[0] = frame_crc(id, extended, payload);
}

/// Why a received frame was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Reject {
    BadCrc,
    /// Same counter as the last accepted frame: a repeated or frozen sender.
    StaleCounter,
    WrongLength,
    UnknownId,
}

/// Receiver-side check of one message stream.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CounterCheck {
    last: Option<u8>,
    /// Frames accepted after a gap (lost frames in between), and the total lost.
    pub gaps: u64,
    pub lost: u64,
}

impl CounterCheck {
    /// Verifies CRC and counter; on success records the counter.
    pub fn check(&mut self, id: u32, extended: bool, payload: &[u8]) -> Result<u8, Reject> {
        if payload.len() < 2 {
            return Err(Reject::WrongLength);
        }
        if frame_crc(id, extended, payload) != payload[0] {
            return Err(Reject::BadCrc);
        }
        let c = payload[1] & 0x0F;
        if let Some(last) = self.last {
            let delta = c.wrapping_sub(last) & 0x0F;
            if delta == 0 {
                return Err(Reject::StaleCounter);
            }
            if delta > 1 {
                self.gaps += 1;
                self.lost += u64::from(delta - 1);
            }
        }
        self.last = Some(c);
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc8_sae_j1850_check_value() {
        assert_eq!(crc8_j1850(b"123456789"), 0x4B);
        assert_eq!(crc8_j1850(&[0x00, 0x00, 0x00, 0x00]), 0x59);
        assert_eq!(crc8_j1850(&[0xF2, 0x01, 0x83]), 0x37);
    }

    /// The sliced CRC against the definition, a bit at a time (poly 0x1D,
    /// init 0xFF, xor-out 0xFF, not reflected), at every length a classic
    /// or FD payload has and between.
    #[test]
    fn the_sliced_crc_is_the_bitwise_definition() {
        use rand::{RngExt, SeedableRng};
        let bitwise = |bytes: &[u8]| {
            let mut c = 0xFFu8;
            for &b in bytes {
                c ^= b;
                for _ in 0..8 {
                    c = if c & 0x80 != 0 { (c << 1) ^ 0x1D } else { c << 1 };
                }
            }
            c ^ 0xFF
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        for len in 0..=80 {
            for _ in 0..50 {
                let bytes: Vec<u8> = (0..len).map(|_| rng.random_range(0..=255u8)).collect();
                assert_eq!(crc8_j1850(&bytes), bitwise(&bytes), "{bytes:02x?}");
                let id = rng.random_range(0..0x2000_0000u32);
                let mut with_id = id.to_le_bytes()[..4].to_vec();
                with_id.extend(bytes.get(1..).unwrap_or(&[]));
                assert_eq!(frame_crc(id, true, &bytes), bitwise(&with_id));
            }
        }
    }

    #[test]
    fn frame_crc_covers_id_low_byte_first_then_data_after_byte_0() {
        let payload = [0u8, 0x05, 0xAA, 0xBB];
        let want = crc8_j1850(&[0x10, 0x01, 0x05, 0xAA, 0xBB]);
        assert_eq!(frame_crc(0x110, false, &payload), want);
        let want_ext = crc8_j1850(&[0x10, 0x01, 0x00, 0x00, 0x05, 0xAA, 0xBB]);
        assert_eq!(frame_crc(0x110, true, &payload), want_ext);
    }

    #[test]
    fn protected_frames_verify_and_corruption_is_caught() {
        let mut rx = CounterCheck::default();
        for k in 0..40u8 {
            let mut p = [0u8, 0x30, k, 0x55, 0, 0, 0, 0];
            protect(0x120, false, k, &mut p);
            assert_eq!(p[1] & 0xF0, 0x30, "high nibble of byte 1 is kept");
            assert_eq!(rx.check(0x120, false, &p), Ok(k & 0x0F));
            let mut bad = p;
            bad[3] ^= 0x01;
            assert_eq!(CounterCheck::default().check(0x120, false, &bad), Err(Reject::BadCrc));
        }
        // The last counter was 39 mod 16 = 7. A repeat is stale; a jump is
        // accepted but counted.
        let mut p = [0u8; 8];
        protect(0x120, false, 8, &mut p);
        assert_eq!(rx.check(0x120, false, &p), Ok(8));
        assert_eq!(rx.check(0x120, false, &p), Err(Reject::StaleCounter));
        protect(0x120, false, 11, &mut p);
        assert_eq!(rx.check(0x120, false, &p), Ok(11));
        assert_eq!((rx.gaps, rx.lost), (1, 2));
        for (bytes, crc) in
            [(&[0x0Fu8, 0xAA, 0x00, 0x55][..], 0x79), (&[0x92, 0x6B, 0x55][..], 0x8C), (&[0xFF; 4][..], 0x74)]
        {
            assert_eq!(crc8_j1850(bytes), crc, "AUTOSAR example {bytes:02X?}");
        }
    }
}
