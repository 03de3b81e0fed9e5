//! The SocketCAN transport (Linux `AF_CAN`, raw CAN FD socket), behind the
//! `socketcan` feature. One socket serves TX and RX, so the bridge does not
//! receive its own frames. Non-blocking sends; error frames are received.

use std::io::ErrorKind;
use std::time::Duration;

use socketcan::{CanAnyFrame, CanDataFrame, CanFdFrame, CanFdSocket, EmbeddedFrame, ExtendedId, Frame as _, Id, Socket, SocketOptions, StandardId};

use super::Frame;
use crate::io::bus::{Bus, BusError, RxItem};

/// A raw CAN FD socket on one interface.
pub struct SocketCanBus {
    iface: String,
    sock: CanFdSocket,
}

impl SocketCanBus {
    /// Opens `iface` (e.g. `vcan0`, `can0`).
    pub fn open(iface: &str) -> std::io::Result<Self> {
        let sock = CanFdSocket::open(iface)?;
        sock.set_error_filter_accept_all()?;
        sock.set_nonblocking(true)?;
        Ok(Self { iface: iface.to_string(), sock })
    }
}

fn map_err(e: std::io::Error) -> BusError {
    match e.raw_os_error() {
        Some(libc::ENOBUFS) | Some(libc::EAGAIN) => BusError::NoBuffers,
        Some(libc::ENETDOWN) | Some(libc::ENXIO) | Some(libc::ENODEV) => BusError::Down,
        _ if e.kind() == ErrorKind::WouldBlock => BusError::NoBuffers,
        _ => BusError::Io(e),
    }
}

impl Bus for SocketCanBus {
    fn send(&self, f: &Frame) -> Result<(), BusError> {
        let id: Id = if f.extended {
            ExtendedId::new(f.id).map(Id::Extended)
        } else {
            StandardId::new(f.id as u16).map(Id::Standard)
        }
        .ok_or(BusError::Invalid(*f))?;
        let r = if f.fd {
            let fr = CanFdFrame::new(id, f.payload()).ok_or(BusError::Invalid(*f))?;
            self.sock.write_frame(&fr)
        } else {
            let fr = CanDataFrame::new(id, f.payload()).ok_or(BusError::Invalid(*f))?;
            self.sock.write_frame(&fr)
        };
        r.map_err(map_err)
    }

    fn recv(&self, timeout: Duration) -> Result<Option<RxItem>, BusError> {
        match self.sock.read_frame_timeout(timeout) {
            Ok(CanAnyFrame::Normal(d)) => Ok(Some(RxItem::Frame(Frame::new(d.raw_id(), d.is_extended(), false, d.data())))),
            Ok(CanAnyFrame::Fd(d)) => Ok(Some(RxItem::Frame(Frame::new(d.raw_id(), d.is_extended(), true, d.data())))),
            Ok(CanAnyFrame::Error(e)) => Ok(Some(RxItem::Error { bus_off: e.error_bits() & libc::CAN_ERR_BUSOFF != 0 })),
            Ok(CanAnyFrame::Remote(_)) => Ok(None),
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::WouldBlock => Ok(None),
            Err(e) => Err(map_err(e)),
        }
    }

    fn name(&self) -> &str {
        &self.iface
    }
}
