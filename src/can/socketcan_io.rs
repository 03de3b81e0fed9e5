//! The SocketCAN transport (Linux `AF_CAN`, raw CAN FD socket), behind the
//! `socketcan` feature. One socket serves TX and RX, so the bridge does not
//! receive its own frames. Non-blocking sends; error frames are received.

use std::io::ErrorKind;
use std::os::fd::AsRawFd;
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

    /// One `sendmmsg` for the whole batch: a system call per tick instead
    /// of one per frame (it matters most where syscalls are expensive).
    fn send_batch(&self, frames: &[Frame]) -> (usize, Result<(), BusError>) {
        const MAX: usize = 32;
        let frames = &frames[..frames.len().min(MAX)];
        // SAFETY: canfd_frame, iovec and mmsghdr are plain C data; zeroed is a valid value.
        let mut raw: [libc::canfd_frame; MAX] = unsafe { std::mem::zeroed() };
        let mut iov: [libc::iovec; MAX] = unsafe { std::mem::zeroed() };
        let mut msgs: [libc::mmsghdr; MAX] = unsafe { std::mem::zeroed() };
        for (k, f) in frames.iter().enumerate() {
            let r = &mut raw[k];
            r.can_id = if f.extended { (f.id & libc::CAN_EFF_MASK) | libc::CAN_EFF_FLAG } else { f.id & libc::CAN_SFF_MASK };
            r.len = f.len;
            r.data[..f.len as usize].copy_from_slice(f.payload());
            // A classic frame is the first CAN_MTU bytes of the FD layout.
            iov[k].iov_base = (r as *mut libc::canfd_frame).cast();
            iov[k].iov_len = if f.fd { libc::CANFD_MTU } else { libc::CAN_MTU };
            msgs[k].msg_hdr.msg_iov = &mut iov[k];
            msgs[k].msg_hdr.msg_iovlen = 1;
        }
        // SAFETY: msgs[..n] point at live iovecs and frames on this stack frame.
        let n = unsafe { libc::sendmmsg(self.sock.as_raw_fd(), msgs.as_mut_ptr(), frames.len() as libc::c_uint, libc::MSG_DONTWAIT) };
        if n < 0 {
            return (0, Err(map_err(std::io::Error::last_os_error())));
        }
        let n = n as usize;
        if n < frames.len() {
            // The kernel stopped early; the next send reports why.
            return (n, Err(BusError::NoBuffers));
        }
        (n, Ok(()))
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
