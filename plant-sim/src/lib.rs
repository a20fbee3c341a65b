//! Plant side of tdcim: rigid-body models of the paper's arms, friction (viscous, Coulomb,
//! Karnopp stick-slip, Stribeck), sensor models, scenario files, and the offline closed-loop
//! simulator with its TDC-vs-TDCIM comparison and `Mbar` tuner.
//!
//! Nothing here reads a clock or sleeps: simulated time advances only through
//! [`plant::Plant::advance`], so every run is deterministic.
#![forbid(unsafe_code)]
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod can_drives;
pub mod drive;
pub mod dynamics;
pub mod friction;
pub mod inject;
pub mod offline;
pub mod plant;
pub mod scenario;
pub mod sensor;
