//! The tdcim-client library: everything that reads operator input, shared by the
//! `tdcim-client` binary, its tests and fuzzing — trajectory files (CSV/JSON) mapped by the
//! daemon's joint names and checked exactly as an upload is, streamed setpoints, bounded
//! reading, numeric option parsing, the generators, exit codes and panic-free output — and
//! the command channel to tdcimd ([`channel::Daemon`]), which the process tests use too.
#![forbid(unsafe_code)]

pub mod channel;
pub mod exit;
pub mod generate;
pub mod input;
pub mod options;
pub mod output;
pub mod trajfile;
