//! Terminal output that never panics: stdout and stderr writes go through here, so a closed
//! pipe (`tdcim-client status | head -0`) ends the client quietly instead of a panic (exit 134),
//! and a failing stdout (full disk) is reported with exit code 1, never read as success.

use std::io::Write;

use crate::exit::{EXIT_FAILURE, EXIT_OK};

/// Writes `text` to stdout and flushes it. A broken pipe (the reader went away) exits at once
/// with 0: the command has been carried out, only its report was not read. Any other write
/// error exits with 1 and says so on stderr.
pub fn emit(text: &str) {
    let mut stdout = std::io::stdout().lock();
    if let Err(error) = stdout
        .write_all(text.as_bytes())
        .and_then(|()| stdout.flush())
    {
        if error.kind() == std::io::ErrorKind::BrokenPipe {
            std::process::exit(EXIT_OK);
        }
        warn(&format!("tdcim-client: cannot write to stdout: {error}\n"));
        std::process::exit(EXIT_FAILURE);
    }
}

/// Writes `text` to stderr; a failure to do so is ignored (there is nowhere left to say it).
pub fn warn(text: &str) {
    let mut stderr = std::io::stderr().lock();
    let _ = stderr.write_all(text.as_bytes());
    let _ = stderr.flush();
}

/// `println!` through [`emit`].
#[macro_export]
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::output::emit(&format!("{}\n", format_args!($($arg)*)))
    };
}

/// `print!` through [`emit`].
#[macro_export]
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::output::emit(&format!($($arg)*))
    };
}

/// `eprintln!` through [`warn`].
#[macro_export]
macro_rules! warnln {
    ($($arg:tt)*) => {
        $crate::output::warn(&format!("{}\n", format_args!($($arg)*)))
    };
}
