//! End-to-end protection, in the style of AUTOSAR E2E profiles, as the DBC
//! comment specifies: CRC-8/SAE-J1850 in byte 0 and a 4-bit alive counter in
//! the low nibble of byte 1.
//!
//! The CRC (poly 0x1D, init 0xFF, xor-out 0xFF, not reflected) runs over the
//! identifier, two bytes low byte first for an 11-bit ID and four bytes for
//! a 29-bit ID, then over every data byte except byte 0, in order. Pure.

const POLY: u8 = 0x1D;

const TABLE: [u8; 256] = {
    let mut t = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u8;
        let mut b = 0;
        while b < 8 {
            c = if c & 0x80 != 0 { (c << 1) ^ POLY } else { c << 1 };
            b += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
};

/// CRC-8/SAE-J1850 of `bytes` (check value of "123456789" is 0x4B).
pub fn crc8_j1850(bytes: &[u8]) -> u8 {
    crc_update(0xFF, bytes) ^ 0xFF
}

#[inline]
fn crc_update(mut crc: u8, bytes: &[u8]) -> u8 {
    for &b in bytes {
        crc = TABLE[(crc ^ b) as usize];
    }
    crc
}

/// The protection CRC of a frame's payload (byte 0 excluded).
pub fn frame_crc(id: u32, extended: bool, payload: &[u8]) -> u8 {
    let idb = id.to_le_bytes();
    let n = if extended { 4 } else { 2 };
    let crc = crc_update(0xFF, &idb[..n]);
    crc_update(crc, payload.get(1..).unwrap_or(&[])) ^ 0xFF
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
