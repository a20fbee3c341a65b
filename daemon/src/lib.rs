//! tdcimd, the real-time TDCIM daemon, as a library: configuration, the RT loop, the gateway
//! and the supervisor logic. The binary (`main.rs`) is the CLI and the supervisor thread; the
//! library form lets tests run the real loop for N cycles in one process.
//!
//! Threads: the RT thread ([`rt_loop`], SCHED_FIFO, memory locked) owns the plant ports
//! ([`backend`]) and the controller; the gateway thread ([`gateway`]) owns telemetry and the
//! client command server; the main thread supervises (signals, sd_notify, logs). They share
//! only the preallocated rings and atomics of [`ring`]. All `unsafe` lives in [`sys`].

pub mod backend;
pub mod can_backend;
pub mod clock;
pub mod config;
pub mod csv_output;
pub mod doctor;
pub mod gateway;
pub mod health;
pub mod loop_stats;
pub mod monitors;
pub mod motion;
pub mod realtime;
pub mod recorder;
pub mod ring;
pub mod rt_loop;
pub mod safety_config;
pub mod scenario;
pub mod sensing;
pub mod settings;
pub mod stream;
pub mod supervisor;
pub mod sys;
pub mod upload;
