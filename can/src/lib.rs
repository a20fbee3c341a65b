//! CANopen (CiA 301) and CiA 402 codec for tdcim: frames, protocol encoders/decoders,
//! unit scaling, bus-load arithmetic and pure frame-in/frames-out state machines for
//! the CAN master ([`master::Master`]) and an emulated drive ([`emulator::DriveEmulator`]).
//!
//! Architecture invariant: this crate does no I/O. No sockets, no clock reads (time is a
//! `u64` nanosecond argument), no threads, no logging. The one exception is opt-in: with
//! feature `socketcan`, [`socket`] is the SocketCAN glue both ends of the bus use (open a
//! socket, set its options, read and write frames as this crate's [`CanFrame`]). The cyclic functions of the master
//! and the emulator do not allocate: they write into caller-provided [`frame::FrameSink`]s
//! and fixed-capacity state.

#![forbid(unsafe_code)]
#![deny(missing_docs)]
// Tests may unwrap: a panic there is a test failure, not a runtime fault.
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod busload;
pub mod cia402;
pub mod emcy;
pub mod emulator;
pub mod frame;
pub mod master;
pub mod nmt;
pub mod od;
pub mod pdo;
pub mod scaling;
pub mod sdo;
pub mod sim_bus;
#[cfg(feature = "socketcan")]
pub mod socket;
pub mod sync;

pub use frame::{CanFrame, Cob, FrameBuffer, FrameError, FrameSink, NodeId, SinkFull};
