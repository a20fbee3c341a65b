//! The termination-signal setup shared by the tdcim processes (`tdcimd`, `tdcim-plant-sim
//! serve`): SIGTERM and SIGINT are blocked in the calling thread, so every thread it spawns
//! afterwards inherits the mask and none is interrupted, and they are read, without
//! blocking, from a signalfd by the thread that polls [`Termination::pending`]. No handler
//! runs asynchronously, so the real-time threads are never entered by a signal.
//!
//! ```no_run
//! let mut termination = tdcim_signals::Termination::install()?; // before any thread
//! // ... spawn threads, then in the supervising loop:
//! if let Some(signal) = termination.pending() {
//!     eprintln!("{}: exiting", signal.name());
//! }
//! # Ok::<(), tdcim_signals::SetupError>(())
//! ```

#![forbid(unsafe_code)]

use nix::errno::Errno;
use nix::sys::signal::{SigSet, Signal};
use nix::sys::signalfd::{SfdFlags, SignalFd};

/// A termination request that arrived.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TerminationSignal {
    /// SIGINT (Ctrl-C).
    Interrupt,
    /// SIGTERM (systemd, `kill`).
    Terminate,
}

impl TerminationSignal {
    /// The signal's name: "SIGINT" or "SIGTERM".
    pub fn name(self) -> &'static str {
        match self {
            TerminationSignal::Interrupt => "SIGINT",
            TerminationSignal::Terminate => "SIGTERM",
        }
    }
}

/// Why the signal setup failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SetupError {
    /// `pthread_sigmask` refused.
    Block(Errno),
    /// `signalfd` refused.
    SignalFd(Errno),
}

impl core::fmt::Display for SetupError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SetupError::Block(_) => f.write_str("blocking SIGTERM/SIGINT"),
            SetupError::SignalFd(_) => f.write_str("creating a signalfd"),
        }
    }
}

impl std::error::Error for SetupError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            SetupError::Block(errno) | SetupError::SignalFd(errno) => Some(errno),
        }
    }
}

/// SIGTERM and SIGINT, blocked and readable from a nonblocking signalfd.
pub struct Termination {
    fd: SignalFd,
}

impl Termination {
    /// Blocks SIGTERM and SIGINT in the calling thread and opens a nonblocking signalfd for
    /// them. Call it first in `main`, before any thread is spawned: threads inherit the mask.
    pub fn install() -> Result<Termination, SetupError> {
        let mut signals = SigSet::empty();
        signals.add(Signal::SIGTERM);
        signals.add(Signal::SIGINT);
        signals.thread_block().map_err(SetupError::Block)?;
        let fd =
            SignalFd::with_flags(&signals, SfdFlags::SFD_NONBLOCK).map_err(SetupError::SignalFd)?;
        Ok(Termination { fd })
    }

    /// The next pending termination signal, without blocking; `None` when none is pending
    /// (or the signalfd cannot be read).
    pub fn pending(&mut self) -> Option<TerminationSignal> {
        let info = self.fd.read_signal().ok()??;
        Some(if info.ssi_signo == Signal::SIGINT as u32 {
            TerminationSignal::Interrupt
        } else {
            TerminationSignal::Terminate
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One test (the mask is per thread, the pending set per process): a signal raised at
    /// this thread after `install` is read from the signalfd, named, and then gone.
    #[test]
    fn raised_signals_are_read_once_and_named() {
        let Ok(mut termination) = Termination::install() else {
            panic!("the signal setup failed");
        };
        assert_eq!(termination.pending(), None);
        // Blocked, so raising it queues it instead of ending the test process.
        assert_eq!(nix::sys::signal::raise(Signal::SIGTERM), Ok(()));
        assert_eq!(termination.pending(), Some(TerminationSignal::Terminate));
        assert_eq!(termination.pending(), None);
        assert_eq!(nix::sys::signal::raise(Signal::SIGINT), Ok(()));
        assert_eq!(termination.pending(), Some(TerminationSignal::Interrupt));
        assert_eq!(TerminationSignal::Interrupt.name(), "SIGINT");
        assert_eq!(TerminationSignal::Terminate.name(), "SIGTERM");
    }

    #[test]
    fn messages_are_stable() {
        let error = SetupError::SignalFd(Errno::EMFILE);
        assert_eq!(error.to_string(), "creating a signalfd");
        assert_eq!(
            SetupError::Block(Errno::EINVAL).to_string(),
            "blocking SIGTERM/SIGINT"
        );
        assert!(std::error::Error::source(&error).is_some());
    }
}
