//! The SocketCAN glue (feature `socketcan`): one nonblocking socket that speaks this crate's
//! [`CanFrame`]s, used by both ends of the bus (the daemon's CAN backend and the plant
//! simulator's emulated drives). The codec above stays I/O-free; this module is the only
//! place that opens a socket, sets its options and converts frames.
//!
//! Nothing here allocates per frame: receiving copies into an [`RxEvent`], sending converts
//! into a stack `socketcan` frame, and errors are codes ([`TxError`]) or the OS's
//! [`io::Error`] (a raw errno, no heap).

use std::io;
use std::time::Duration;

use socketcan::{CanSocket, EmbeddedFrame, Frame, ShouldRetry, Socket, SocketOptions, StandardId};

use crate::frame::CanFrame;

/// `CAN_ERR_TX_TIMEOUT`: TX timeout (by netdevice driver).
pub const CAN_ERR_TX_TIMEOUT: u32 = 0x001;
/// `CAN_ERR_LOSTARB`: lost arbitration.
pub const CAN_ERR_LOSTARB: u32 = 0x002;
/// `CAN_ERR_CRTL`: controller problem, details in data byte 1.
pub const CAN_ERR_CRTL: u32 = 0x004;
/// `CAN_ERR_PROT`: protocol violation.
pub const CAN_ERR_PROT: u32 = 0x008;
/// `CAN_ERR_TRX`: transceiver status.
pub const CAN_ERR_TRX: u32 = 0x010;
/// `CAN_ERR_ACK`: no acknowledgement on transmission.
pub const CAN_ERR_ACK: u32 = 0x020;
/// `CAN_ERR_BUSOFF`: bus off.
pub const CAN_ERR_BUSOFF: u32 = 0x040;
/// `CAN_ERR_BUSERROR`: bus error.
pub const CAN_ERR_BUSERROR: u32 = 0x080;
/// `CAN_ERR_RESTARTED`: the controller restarted.
pub const CAN_ERR_RESTARTED: u32 = 0x100;
/// `CAN_ERR_CNT`: TX and RX error counters in data bytes 6 and 7.
pub const CAN_ERR_CNT: u32 = 0x200;
/// Every error class above: TX timeout, lost arbitration, controller, protocol,
/// transceiver, ACK, bus-off, bus error, restarted, counters.
pub const CAN_ERR_ALL_CLASSES: u32 = CAN_ERR_TX_TIMEOUT
    | CAN_ERR_LOSTARB
    | CAN_ERR_CRTL
    | CAN_ERR_PROT
    | CAN_ERR_TRX
    | CAN_ERR_ACK
    | CAN_ERR_BUSOFF
    | CAN_ERR_BUSERROR
    | CAN_ERR_RESTARTED
    | CAN_ERR_CNT;
/// `CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE` in data byte 1 of a
/// [`CAN_ERR_CRTL`] error frame.
pub const CAN_ERR_CRTL_PASSIVE: u8 = 0x10 | 0x20;

/// One event read from the bus.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RxEvent {
    /// A standard-id data frame.
    Data(CanFrame),
    /// An error frame: its class bits (`CAN_ERR_*`) and data bytes.
    Error {
        /// Class bits of the CAN id (without `CAN_ERR_FLAG`).
        class_bits: u32,
        /// The eight data bytes (controller, protocol details, counters), zero-padded.
        data: [u8; 8],
    },
    /// A frame this crate does not use (remote, extended id, or a standard data frame that
    /// does not decode).
    Foreign,
}

/// Why a frame was not sent.
#[derive(Debug)]
pub enum TxError {
    /// The frame has no socketcan form (an id or length outside classic CAN).
    Unconvertible,
    /// The socket buffer is full (EAGAIN): the frame is dropped.
    WouldBlock,
    /// The device queue is full (ENOBUFS): frames are not leaving, a bus fault.
    NoBufs,
    /// Any other error.
    Io(io::Error),
}

impl core::fmt::Display for TxError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            TxError::Unconvertible => f.write_str("frame does not convert"),
            TxError::WouldBlock => f.write_str("socket buffer full (EAGAIN)"),
            TxError::NoBufs => f.write_str("transmit queue full (ENOBUFS)"),
            TxError::Io(error) => write!(f, "{error}"),
        }
    }
}

impl std::error::Error for TxError {}

/// The step of [`SocketLink::open`] that failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OpenStep {
    /// Opening the interface (`socket`, `bind`).
    Open,
    /// Subscribing to error frames (`CAN_RAW_ERR_FILTER`).
    ErrorFilter,
    /// `O_NONBLOCK`.
    Nonblocking,
}

impl OpenStep {
    /// What was attempted, for messages: "opening the CAN interface", "setting the
    /// error-frame mask", "setting nonblocking".
    pub fn what(self) -> &'static str {
        match self {
            OpenStep::Open => "opening the CAN interface",
            OpenStep::ErrorFilter => "setting the error-frame mask",
            OpenStep::Nonblocking => "setting nonblocking",
        }
    }
}

/// Why [`SocketLink::open`] failed: the step and the OS error.
#[derive(Debug)]
pub struct OpenError {
    /// What was attempted.
    pub step: OpenStep,
    /// The OS error.
    pub error: io::Error,
}

impl core::fmt::Display for OpenError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}: {}", self.step.what(), self.error)
    }
}

impl std::error::Error for OpenError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        Some(&self.error)
    }
}

/// A nonblocking socketcan socket: a real (v)can interface, or any fd carrying
/// `struct can_frame`s (one end of a Unix socketpair in tests).
pub struct SocketLink {
    socket: CanSocket,
}

impl SocketLink {
    /// Opens `iface` nonblocking, subscribed to the error classes `error_mask`
    /// (`CAN_ERR_*` bits).
    pub fn open(iface: &str, error_mask: u32) -> Result<SocketLink, OpenError> {
        let socket = CanSocket::open(iface).map_err(|error| OpenError {
            step: OpenStep::Open,
            error,
        })?;
        socket
            .set_error_filter(error_mask)
            .map_err(|error| OpenError {
                step: OpenStep::ErrorFilter,
                error,
            })?;
        SocketLink::from_socket(socket).map_err(|error| OpenError {
            step: OpenStep::Nonblocking,
            error,
        })
    }

    /// Wraps an already open socket (for example one end of a Unix socketpair, where CAN
    /// socket options do not apply), setting it nonblocking.
    pub fn from_socket(socket: CanSocket) -> io::Result<SocketLink> {
        socket.set_nonblocking(true)?;
        Ok(SocketLink { socket })
    }

    /// Reads one pending frame without blocking; `Ok(None)` when nothing is pending.
    #[inline]
    pub fn try_recv(&mut self) -> io::Result<Option<RxEvent>> {
        match self.socket.read_frame() {
            Ok(frame) => Ok(Some(rx_event(&frame))),
            Err(error) if error.should_retry() => Ok(None),
            Err(error) => Err(error),
        }
    }

    /// Waits up to `timeout` for one event; `Ok(None)` when none arrived.
    pub fn recv_timeout(&mut self, timeout: Duration) -> io::Result<Option<RxEvent>> {
        if let Some(event) = self.try_recv()? {
            return Ok(Some(event));
        }
        if timeout.is_zero() {
            return Ok(None);
        }
        match self.socket.read_frame_timeout(timeout) {
            Ok(frame) => Ok(Some(rx_event(&frame))),
            Err(error) if error.kind() == io::ErrorKind::TimedOut || error.should_retry() => {
                Ok(None)
            }
            Err(error) => Err(error),
        }
    }

    /// Sends one frame without blocking. ENOBUFS is [`TxError::NoBufs`] (never retried
    /// here), EAGAIN [`TxError::WouldBlock`].
    #[inline]
    pub fn send(&mut self, frame: &CanFrame) -> Result<(), TxError> {
        let Some(out) = to_socketcan(frame) else {
            return Err(TxError::Unconvertible);
        };
        match self.socket.write_frame(&out) {
            Ok(()) => Ok(()),
            Err(error) if error.raw_os_error() == Some(libc::ENOBUFS) => Err(TxError::NoBufs),
            Err(error) if error.should_retry() => Err(TxError::WouldBlock),
            Err(error) => Err(TxError::Io(error)),
        }
    }
}

/// Converts a socketcan frame into an [`RxEvent`].
pub fn rx_event(frame: &socketcan::CanFrame) -> RxEvent {
    match frame {
        socketcan::CanFrame::Data(data) if !data.is_extended() => {
            match CanFrame::new(data.raw_id() as u16, data.data()) {
                Ok(frame) => RxEvent::Data(frame),
                Err(_) => RxEvent::Foreign,
            }
        }
        socketcan::CanFrame::Error(error) => {
            let mut bytes = [0u8; 8];
            let payload = error.data();
            let n_bytes = payload.len().min(8);
            bytes[..n_bytes].copy_from_slice(&payload[..n_bytes]);
            RxEvent::Error {
                class_bits: error.error_bits(),
                data: bytes,
            }
        }
        _ => RxEvent::Foreign,
    }
}

/// Converts a codec frame into a socketcan data frame.
pub fn to_socketcan(frame: &CanFrame) -> Option<socketcan::CanFrame> {
    let id = StandardId::new(frame.id())?;
    socketcan::CanDataFrame::new(id, frame.payload()).map(socketcan::CanFrame::Data)
}

#[cfg(test)]
mod tests {
    use super::*;
    use socketcan::{CanErrorFrame, ExtendedId};

    #[test]
    fn frames_round_trip_through_socketcan() {
        let frame = CanFrame::new(0x181, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
        let out = to_socketcan(&frame).unwrap();
        assert_eq!(rx_event(&out), RxEvent::Data(frame));
        let empty = CanFrame::new(0x080, &[]).unwrap();
        assert_eq!(
            rx_event(&to_socketcan(&empty).unwrap()),
            RxEvent::Data(empty)
        );
    }

    #[test]
    fn extended_and_remote_frames_are_foreign() {
        let extended = socketcan::CanFrame::Data(
            socketcan::CanDataFrame::new(ExtendedId::new(0x601).unwrap(), &[0x40]).unwrap(),
        );
        assert_eq!(rx_event(&extended), RxEvent::Foreign);
        let remote = socketcan::CanFrame::Remote(
            socketcan::CanRemoteFrame::new_remote(StandardId::new(0x701).unwrap(), 1).unwrap(),
        );
        assert_eq!(rx_event(&remote), RxEvent::Foreign);
    }

    #[test]
    fn error_frames_carry_class_and_data() {
        let data = [0, CAN_ERR_CRTL_PASSIVE, 0, 0, 0, 0, 9, 10];
        let error =
            socketcan::CanFrame::Error(CanErrorFrame::new_error(CAN_ERR_CRTL, &data).unwrap());
        assert_eq!(
            rx_event(&error),
            RxEvent::Error {
                class_bits: CAN_ERR_CRTL,
                data,
            }
        );
    }

    #[test]
    fn the_error_classes_are_the_kernel_s() {
        // linux/can/error.h: CAN_ERR_TX_TIMEOUT 0x001 .. CAN_ERR_CNT 0x200.
        assert_eq!(CAN_ERR_ALL_CLASSES, 0x3FF);
        assert_eq!(CAN_ERR_BUSOFF, 0x040);
        assert_eq!(CAN_ERR_CRTL_PASSIVE, 0x30);
    }

    #[test]
    fn messages_are_stable() {
        let error = OpenError {
            step: OpenStep::ErrorFilter,
            error: io::Error::from_raw_os_error(libc::ENODEV),
        };
        assert!(
            error
                .to_string()
                .starts_with("setting the error-frame mask: No such device"),
            "{error}"
        );
        assert_eq!(TxError::Unconvertible.to_string(), "frame does not convert");
    }
}
