//! Exit codes and the error type that carries them: 0 success, 1 other failure (a busy daemon,
//! or a valid request refused in the daemon's current state: start while running, reset
//! without a fault), 2 rejected input (by the client's own checks or by the daemon: the input
//! itself is wrong, whatever the state), 3 daemon unreachable (no daemon serves the instance).

use std::fmt;

/// Exit code: success.
pub const EXIT_OK: i32 = 0;
/// Exit code: any other failure (I/O, internal, busy, refused in the daemon's state).
pub const EXIT_FAILURE: i32 = 1;
/// Exit code: the input was rejected (bad file, bad arguments, daemon said no).
pub const EXIT_REJECTED: i32 = 2;
/// Exit code: the daemon could not be reached.
pub const EXIT_UNREACHABLE: i32 = 3;

/// An error with a specific exit code.
#[derive(Debug)]
pub struct Failure {
    /// Exit code.
    pub code: i32,
    /// What happened and what to do next.
    pub message: String,
}

impl Failure {
    /// Exit code 2.
    pub fn rejected(message: impl Into<String>) -> Failure {
        Failure {
            code: EXIT_REJECTED,
            message: message.into(),
        }
    }

    /// Exit code 1: this user may not use the daemon's shared memory.
    pub fn permission_denied(root_path: &str) -> Failure {
        let hint = if root_path.starts_with("/run/tdcim") {
            String::new()
        } else {
            format!(
                "; on this machine the shared-memory directory is {root_path}, owned by \
                 another user: run as that user, or install tdcim (/etc/tdcim/iceoryx2.toml)"
            )
        };
        Failure {
            code: EXIT_FAILURE,
            message: format!(
                "permission denied: join group tdcim (sudo usermod -aG tdcim $USER, then log in \
                 again){hint}"
            ),
        }
    }

    /// Exit code 3.
    pub fn unreachable(message: impl Into<String>) -> Failure {
        Failure {
            code: EXIT_UNREACHABLE,
            message: message.into(),
        }
    }
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Failure {}

/// An exit-code-2 error.
pub fn fail_rejected(message: impl Into<String>) -> anyhow::Error {
    Failure::rejected(message).into()
}

/// An exit-code-1 error for a daemon that runs but cannot serve this client now (client
/// slots full, no answer in time while its server is up, `REJECT_BUSY`): the message says
/// "busy", never "not running".
pub fn fail_busy(message: impl Into<String>) -> anyhow::Error {
    Failure {
        code: EXIT_FAILURE,
        message: message.into(),
    }
    .into()
}

/// An exit-code-1 error for a valid request the daemon refuses in its current state
/// (`REJECT_INVALID_STATE`) or cannot serve (`REJECT_INTERNAL`): retrying later, in another
/// state, may succeed; the input itself was not wrong.
pub fn fail_refused(message: impl Into<String>) -> anyhow::Error {
    Failure {
        code: EXIT_FAILURE,
        message: message.into(),
    }
    .into()
}

/// An exit-code-3 error.
pub fn fail_unreachable(message: impl Into<String>) -> anyhow::Error {
    Failure::unreachable(message).into()
}

/// The exit code for an error: its [`Failure`] code anywhere in the chain, else 1.
pub fn exit_code_of(error: &anyhow::Error) -> i32 {
    error
        .chain()
        .find_map(|cause| cause.downcast_ref::<Failure>().map(|failure| failure.code))
        .unwrap_or(EXIT_FAILURE)
}
