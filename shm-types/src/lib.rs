//! Shared-memory ABI between tdcimd, tdcim-plant-sim and tdcim-client: the `#[repr(C)]` frames
//! exchanged over iceoryx2, their ABI version and the service names. No logic lives here.
//!
//! # Who writes what
//!
//! | type | service (pattern) | written by | read by |
//! |---|---|---|---|
//! | [`SensorFrame`] | [`SENSOR_SERVICE`] (pub/sub) | the plant (plant-sim, or a hardware bridge) | tdcimd's RT thread |
//! | [`CommandFrame`] | [`COMMAND_SERVICE`] (pub/sub) | tdcimd's RT thread | the plant |
//! | [`TelemetryFrame`] | [`TELEMETRY_SERVICE`] (pub/sub) | tdcimd's gateway thread (one record per RT cycle, drained from an in-process ring) | tdcim-client, recorders |
//! | [`ClientRequest`] | [`CONTROL_SERVICE`] (request-response, request) | tdcim-client | tdcimd's gateway thread |
//! | [`ClientResponse`] (with a [`StatusReport`]) | [`CONTROL_SERVICE`] (request-response, response) | tdcimd's gateway thread | tdcim-client |
//!
//! Every sample has exactly one writer: the whole frame is written into a loaned, not yet
//! published sample (`loan_uninit` → `write_payload` → `send`), so a reader never sees a torn
//! frame and producer- and consumer-written fields never share a cache line.
//!
//! # ABI rules
//!
//! - Every frame is `#[repr(C)]`, `Copy` and [`ZeroCopySend`](iceoryx2::prelude::ZeroCopySend),
//!   holds no pointer, reference, handle, `usize` or `bool`, and has explicit `_reserved*` padding
//!   fields so that it has no implicit holes (the layout tests check size == sum of field sizes).
//! - Every frame starts with a [`FrameHeader`] (magic, [`ABI_VERSION`], joint count) and has an
//!   explicit iceoryx2 `type_name` ending in `/v<ABI_VERSION>`.
//! - Any layout change bumps [`ABI_VERSION`] and every `type_name` suffix, and updates the literal
//!   numbers pinned in the layout tests. iceoryx2 itself compares only the type name, size and
//!   alignment.
//! - Enum-like fields (`mode`, `state`, `kind`, …) are `u32` with documented constants, never a
//!   Rust `enum`, so that a value written by a newer or broken peer cannot be undefined behaviour.
//! - Joint arrays have [`MAX_JOINTS`] entries; entries at and above the header's `n_joints` are
//!   unused and should be zero.
//! - Multi-byte values are in the host's native byte order: all peers run on the same host.
#![no_std]
#![forbid(unsafe_code)]

#[cfg(any(test, feature = "std"))]
extern crate std;

mod command;
mod control_channel;
#[cfg(feature = "std")]
mod domain;
mod header;
mod qos;
mod sensor;
mod service;
mod telemetry;
#[cfg(feature = "std")]
pub mod telemetry_csv;
mod text;

#[cfg(test)]
mod layout_tests;
#[cfg(test)]
mod tests;

pub use command::*;
pub use control_channel::*;
#[cfg(feature = "std")]
pub use domain::*;
pub use header::*;
pub use qos::*;
pub use sensor::*;
pub use service::*;
pub use telemetry::*;
pub use text::*;

/// Maximum number of joints a frame can carry.
///
/// Must equal `tdcim_control::MAX_JOINTS` (16). This crate deliberately does not depend on
/// tdcim-control (the ABI sits below everything); the daemon, which uses both, should assert the
/// equality at compile time.
pub const MAX_JOINTS: usize = 16;

/// Version of this ABI; bumped on every layout change, together with the `/vN` suffix of every
/// iceoryx2 `type_name`.
pub const ABI_VERSION: u16 = 3;

// Joint bitmasks (`joint_enable_mask`, `saturated_mask`) are `u32`.
const _: () = assert!(MAX_JOINTS <= 32);
