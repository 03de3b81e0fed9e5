//! A fixed-size CAN / CAN FD frame: `Copy`, no heap, so it can travel
//! through the real-time queues.

/// Maximum payload of a CAN FD frame.
pub const MAX_DATA: usize = 64;

/// One CAN or CAN FD data frame.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    /// 11- or 29-bit identifier (without flag bits).
    pub id: u32,
    pub extended: bool,
    /// Sent as CAN FD.
    pub fd: bool,
    pub len: u8,
    pub data: [u8; MAX_DATA],
}

impl Frame {
    pub fn new(id: u32, extended: bool, fd: bool, payload: &[u8]) -> Self {
        let mut data = [0u8; MAX_DATA];
        let len = payload.len().min(MAX_DATA);
        data[..len].copy_from_slice(&payload[..len]);
        Self { id, extended, fd, len: len as u8, data }
    }

    pub fn payload(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }
}

impl std::fmt::Debug for Frame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:03X}{}[", self.id, if self.fd { "##" } else { "#" })?;
        for b in self.payload() {
            write!(f, "{b:02X}")?;
        }
        write!(f, "]")
    }
}

/// Valid CAN FD payload lengths.
pub const FD_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];
