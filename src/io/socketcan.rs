//! The SocketCAN transport (Linux `AF_CAN`, raw CAN FD socket), behind the
//! `socketcan` feature. One socket serves TX and RX, so the bridge does not
//! receive its own frames. Non-blocking sends; error frames are received.

use std::io::ErrorKind;
use std::os::fd::AsRawFd;
use std::time::Duration;

use socketcan::{
    CanAnyFrame, CanDataFrame, CanFdFrame, CanFdSocket, EmbeddedFrame, ExtendedId, Frame as _, Id, Socket,
    SocketOptions, StandardId,
};

use super::bus::{Bus, BusError, RxItem};
use crate::can::Frame;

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
            r.can_id =
                if f.extended { (f.id & libc::CAN_EFF_MASK) | libc::CAN_EFF_FLAG } else { f.id & libc::CAN_SFF_MASK };
            r.len = f.len;
            r.data[..f.len as usize].copy_from_slice(f.payload());
            // A classic frame is the first CAN_MTU bytes of the FD layout.
            iov[k].iov_base = (r as *mut libc::canfd_frame).cast();
            iov[k].iov_len = if f.fd { libc::CANFD_MTU } else { libc::CAN_MTU };
            msgs[k].msg_hdr.msg_iov = &mut iov[k];
            msgs[k].msg_hdr.msg_iovlen = 1;
        }
        // SAFETY: msgs[..n] point at live iovecs and frames on this stack frame.
        let n = unsafe {
            libc::sendmmsg(self.sock.as_raw_fd(), msgs.as_mut_ptr(), frames.len() as libc::c_uint, libc::MSG_DONTWAIT)
        };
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

    /// `poll` for the first frame, then one `recvmmsg` for everything queued.
    fn recv_batch(&self, timeout: Duration, out: &mut [RxItem]) -> Result<usize, BusError> {
        const MAX: usize = 32;
        let want = out.len().min(MAX);
        if want == 0 {
            return Ok(0);
        }
        // A zero timeout is a plain non-blocking receive: no poll needed.
        if !timeout.is_zero() {
            let mut pfd = libc::pollfd { fd: self.sock.as_raw_fd(), events: libc::POLLIN, revents: 0 };
            // SAFETY: one live pollfd.
            let r = unsafe { libc::poll(&mut pfd, 1, timeout.as_millis().min(i32::MAX as u128) as i32) };
            if r < 0 {
                let e = std::io::Error::last_os_error();
                return if e.kind() == ErrorKind::Interrupted { Ok(0) } else { Err(map_err(e)) };
            }
            if r == 0 {
                return Ok(0);
            }
            if pfd.revents & (libc::POLLERR | libc::POLLHUP | libc::POLLNVAL) != 0 && pfd.revents & libc::POLLIN == 0 {
                return Err(BusError::Down);
            }
        }
        // SAFETY: canfd_frame, iovec and mmsghdr are plain C data; zeroed is a valid value.
        let mut raw: [libc::canfd_frame; MAX] = unsafe { std::mem::zeroed() };
        let mut iov: [libc::iovec; MAX] = unsafe { std::mem::zeroed() };
        let mut msgs: [libc::mmsghdr; MAX] = unsafe { std::mem::zeroed() };
        for k in 0..want {
            iov[k].iov_base = (&mut raw[k] as *mut libc::canfd_frame).cast();
            iov[k].iov_len = libc::CANFD_MTU;
            msgs[k].msg_hdr.msg_iov = &mut iov[k];
            msgs[k].msg_hdr.msg_iovlen = 1;
        }
        // SAFETY: msgs[..want] point at live iovecs and frames on this stack frame.
        let n = unsafe {
            libc::recvmmsg(
                self.sock.as_raw_fd(),
                msgs.as_mut_ptr(),
                want as libc::c_uint,
                libc::MSG_DONTWAIT,
                std::ptr::null_mut(),
            )
        };
        if n < 0 {
            let e = std::io::Error::last_os_error();
            return if e.kind() == ErrorKind::WouldBlock || e.kind() == ErrorKind::Interrupted {
                Ok(0)
            } else {
                Err(map_err(e))
            };
        }
        let mut got = 0;
        for k in 0..n as usize {
            let f = &raw[k];
            let id = f.can_id;
            let item = if id & libc::CAN_ERR_FLAG != 0 {
                // The error class is in the identifier (linux/can/error.h).
                RxItem::Error { bus_off: id & libc::CAN_ERR_BUSOFF != 0 }
            } else if id & libc::CAN_RTR_FLAG != 0 {
                continue;
            } else {
                let extended = id & libc::CAN_EFF_FLAG != 0;
                let raw_id = if extended { id & libc::CAN_EFF_MASK } else { id & libc::CAN_SFF_MASK };
                let fd = msgs[k].msg_len as usize == libc::CANFD_MTU;
                let len = (f.len as usize).min(if fd { 64 } else { 8 });
                RxItem::Frame(Frame::new(raw_id, extended, fd, &f.data[..len]))
            };
            out[got] = item;
            got += 1;
        }
        Ok(got)
    }

    fn recv(&self, timeout: Duration) -> Result<Option<RxItem>, BusError> {
        match self.sock.read_frame_timeout(timeout) {
            Ok(CanAnyFrame::Normal(d)) => {
                Ok(Some(RxItem::Frame(Frame::new(d.raw_id(), d.is_extended(), false, d.data()))))
            }
            Ok(CanAnyFrame::Fd(d)) => Ok(Some(RxItem::Frame(Frame::new(d.raw_id(), d.is_extended(), true, d.data())))),
            Ok(CanAnyFrame::Error(e)) => {
                Ok(Some(RxItem::Error { bus_off: e.error_bits() & libc::CAN_ERR_BUSOFF != 0 }))
            }
            Ok(CanAnyFrame::Remote(_)) => Ok(None),
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::WouldBlock => Ok(None),
            Err(e) => Err(map_err(e)),
        }
    }

    /// A raw error frame (`CAN_ERR_FLAG | CAN_ERR_BUSOFF`, 8 bytes), as a
    /// controller emits it; on vcan every receiver with an error filter sees it.
    fn send_bus_off(&self) -> Result<(), BusError> {
        // SAFETY: can_frame is plain C data; zeroed is a valid value.
        let mut f: libc::can_frame = unsafe { std::mem::zeroed() };
        f.can_id = libc::CAN_ERR_FLAG | libc::CAN_ERR_BUSOFF;
        f.can_dlc = 8;
        // SAFETY: writes one live, fully initialised can_frame from this stack frame.
        let n = unsafe { libc::write(self.sock.as_raw_fd(), (&f as *const libc::can_frame).cast(), libc::CAN_MTU) };
        if n < 0 { Err(map_err(std::io::Error::last_os_error())) } else { Ok(()) }
    }

    fn name(&self) -> &str {
        &self.iface
    }
}
