//! Bounded input: files and stdin are read through a byte bound (never more than the bound plus
//! one byte is buffered), decoded as UTF-8 text with a leading BOM stripped, refused with a
//! position when they hold invalid UTF-8 or binary control bytes, and echoed in messages only
//! as short excerpts.

use std::io::{BufRead, Read};
use std::path::Path;

use crate::exit::Failure;

/// Characters of a token shown in an error message; longer tokens are cut and end in `…`.
pub const EXCERPT_CHARS: usize = 40;

/// Longest line of a streamed setpoint source, bytes (a row of 33 numbers needs under 1 KiB).
pub const MAX_LINE_BYTES: usize = 64 * 1024;

/// `token` for an error message: at most [`EXCERPT_CHARS`] characters, then `…` if cut.
pub fn excerpt(token: &str) -> String {
    match token.char_indices().nth(EXCERPT_CHARS) {
        Some((cut, _)) => format!("{}…", &token[..cut]),
        None => token.to_string(),
    }
}

/// A message from a third-party parser (serde_json) with every long word cut to an excerpt,
/// so that a huge token in the input never reaches the terminal whole.
pub fn shorten_words(message: &str) -> String {
    let mut out = String::with_capacity(message.len().min(4 * EXCERPT_CHARS));
    for (idx, word) in message.split(' ').enumerate() {
        if idx > 0 {
            out.push(' ');
        }
        out.push_str(&excerpt(word));
    }
    out
}

/// Reads at most `max_bytes` bytes of `path`; a larger file (or an endless one such as
/// `/dev/zero`) is refused after reading `max_bytes + 1` bytes, with exit code 2.
pub fn read_file_bounded(path: &Path, max_bytes: usize, what: &str) -> Result<Vec<u8>, Failure> {
    let file = std::fs::File::open(path).map_err(|error| Failure {
        code: crate::exit::EXIT_FAILURE,
        message: format!("cannot read {}: {error}", path.display()),
    })?;
    read_bounded(file, max_bytes).map_err(|error| match error {
        BoundedReadError::TooLarge => Failure::rejected(format!(
            "{}: larger than {max_bytes} bytes, the bound for {what}; nothing was sent",
            path.display()
        )),
        BoundedReadError::Io(error) => Failure {
            code: crate::exit::EXIT_FAILURE,
            message: format!("cannot read {}: {error}", path.display()),
        },
    })
}

/// Why [`read_bounded`] stopped.
#[derive(Debug)]
pub enum BoundedReadError {
    /// More than the bound.
    TooLarge,
    /// The reader failed.
    Io(std::io::Error),
}

/// Reads `reader` to its end, at most `max_bytes` bytes.
pub fn read_bounded(reader: impl Read, max_bytes: usize) -> Result<Vec<u8>, BoundedReadError> {
    let mut bytes = Vec::new();
    let limit = u64::try_from(max_bytes)
        .unwrap_or(u64::MAX)
        .saturating_add(1);
    reader
        .take(limit)
        .read_to_end(&mut bytes)
        .map_err(BoundedReadError::Io)?;
    if bytes.len() > max_bytes {
        return Err(BoundedReadError::TooLarge);
    }
    Ok(bytes)
}

/// A problem with the bytes of a text input, with its position.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TextError {
    /// Line, from 1.
    pub line: usize,
    /// Column, from 1: characters for a control character, bytes for invalid UTF-8.
    pub column: usize,
    /// What is wrong.
    pub message: String,
}

impl std::fmt::Display for TextError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "line {}, column {}: {}",
            self.line, self.column, self.message
        )
    }
}

/// `bytes` as text: a leading UTF-8 byte order mark is stripped; invalid UTF-8 and control
/// characters other than tab, CR and LF (binary data) are refused with their line and column.
pub fn decode_text(bytes: &[u8]) -> Result<&str, TextError> {
    decode_without_bom(bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes))
}

/// Like [`decode_text`], but a BOM is refused like any other one inside the text.
fn decode_without_bom(bytes: &[u8]) -> Result<&str, TextError> {
    let text = match std::str::from_utf8(bytes) {
        Ok(text) => text,
        Err(error) => {
            let valid = &bytes[..error.valid_up_to()];
            let line = 1 + valid.iter().filter(|&&byte| byte == b'\n').count();
            let line_start = valid
                .iter()
                .rposition(|&byte| byte == b'\n')
                .map_or(0, |at| at + 1);
            let bad = bytes[error.valid_up_to()];
            return Err(TextError {
                line,
                column: error.valid_up_to() - line_start + 1,
                message: format!(
                    "byte 0x{bad:02X} is not UTF-8 text (binary data?); expected a CSV or JSON \
                     text file"
                ),
            });
        }
    };
    check_no_control(text)?;
    Ok(text)
}

/// Refuses control characters other than tab, CR and LF, and a byte order mark inside the
/// text (invisible in a terminal), with their position.
pub fn check_no_control(text: &str) -> Result<(), TextError> {
    for (line_idx, line) in text.split('\n').enumerate() {
        if let Some((column_idx, bad)) = line
            .chars()
            .enumerate()
            .find(|(_, c)| (c.is_control() && *c != '\t' && *c != '\r') || *c == '\u{FEFF}')
        {
            if bad == '\u{FEFF}' {
                return Err(TextError {
                    line: line_idx + 1,
                    column: column_idx + 1,
                    message: "byte order mark (U+FEFF) inside the text; only one at the very \
                              start is allowed"
                        .into(),
                });
            }
            return Err(TextError {
                line: line_idx + 1,
                column: column_idx + 1,
                message: format!(
                    "control character U+{:04X} (binary data?); expected a CSV or JSON text file",
                    bad as u32
                ),
            });
        }
    }
    Ok(())
}

/// Lines of a stream (stdin), each read through [`MAX_LINE_BYTES`]: a longer line, invalid
/// UTF-8 or a control character is an error naming the line, and nothing past the bound is
/// buffered.
pub struct BoundedLines<R> {
    reader: R,
    line_no: usize,
    buffer: Vec<u8>,
}

impl<R: BufRead> BoundedLines<R> {
    /// Wraps `reader`.
    pub fn new(reader: R) -> Self {
        BoundedLines {
            reader,
            line_no: 0,
            buffer: Vec::new(),
        }
    }

    /// The next line (without its `\n` / `\r\n`) and its number from 1, `None` at the end.
    pub fn next_line(&mut self) -> Result<Option<(usize, String)>, Failure> {
        self.buffer.clear();
        let limit = (MAX_LINE_BYTES + 1) as u64;
        let n = (&mut self.reader)
            .take(limit)
            .read_until(b'\n', &mut self.buffer)
            .map_err(|error| Failure {
                code: crate::exit::EXIT_FAILURE,
                message: format!("cannot read line {}: {error}", self.line_no + 1),
            })?;
        if n == 0 {
            return Ok(None);
        }
        self.line_no += 1;
        let line_no = self.line_no;
        if self.buffer.last() == Some(&b'\n') {
            self.buffer.pop();
        } else if self.buffer.len() > MAX_LINE_BYTES {
            return Err(Failure::rejected(format!(
                "line {line_no}: longer than {MAX_LINE_BYTES} bytes; a setpoint line is \
                 `t,<positions>[,<velocities>]`"
            )));
        }
        if self.buffer.last() == Some(&b'\r') {
            self.buffer.pop();
        }
        let text = if line_no == 1 {
            decode_text(&self.buffer)
        } else {
            decode_without_bom(&self.buffer)
        };
        let text = text.map_err(|error| {
            Failure::rejected(format!(
                "line {line_no}, column {}: {}",
                error.column, error.message
            ))
        })?;
        Ok(Some((line_no, text.to_string())))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn excerpt_cuts_long_tokens_at_a_char_boundary() {
        assert_eq!(excerpt("short"), "short");
        let long = "ü".repeat(100);
        let cut = excerpt(&long);
        assert_eq!(cut.chars().count(), EXCERPT_CHARS + 1);
        assert!(cut.ends_with('…'));
        assert_eq!(
            shorten_words(&format!("invalid type: string \"{}\"", "x".repeat(1000))),
            format!("invalid type: string \"{}…", "x".repeat(39))
        );
    }

    #[test]
    fn bom_is_stripped_and_binary_is_refused_with_a_position() {
        assert_eq!(decode_text(b"\xEF\xBB\xBFt,a\n"), Ok("t,a\n"));
        assert_eq!(
            decode_text(b"t,a\n0,1\n1,\xFF\n")
                .expect_err("refused")
                .to_string(),
            "line 3, column 3: byte 0xFF is not UTF-8 text (binary data?); expected a CSV or \
             JSON text file"
        );
        assert_eq!(
            decode_text(b"t,a\n0,\x001\n")
                .expect_err("refused")
                .to_string(),
            "line 2, column 3: control character U+0000 (binary data?); expected a CSV or JSON \
             text file"
        );
        // A BOM anywhere but at the start is a visible error, not an invisible one.
        assert_eq!(
            decode_text("t,a\n\u{FEFF}0,1\n".as_bytes())
                .expect_err("refused")
                .to_string(),
            "line 2, column 1: byte order mark (U+FEFF) inside the text; only one at the very \
             start is allowed"
        );
    }

    #[test]
    fn a_bounded_read_stops_one_byte_past_the_bound() {
        let endless = std::io::repeat(0);
        assert!(matches!(
            read_bounded(endless, 1000),
            Err(BoundedReadError::TooLarge)
        ));
        assert_eq!(read_bounded(&b"abc"[..], 3).expect("fits"), b"abc");
    }

    #[test]
    fn bounded_lines_refuse_an_endless_line() {
        let endless = std::io::BufReader::new(std::io::repeat(b'1'));
        let mut lines = BoundedLines::new(endless);
        let error = lines.next_line().expect_err("too long");
        assert_eq!(
            error.message,
            "line 1: longer than 65536 bytes; a setpoint line is `t,<positions>[,<velocities>]`"
        );
        let mut lines = BoundedLines::new(&b"\xEF\xBB\xBFt,a\r\n0,1\n\n1,2"[..]);
        assert_eq!(lines.next_line().expect("ok"), Some((1, "t,a".to_string())));
        assert_eq!(lines.next_line().expect("ok"), Some((2, "0,1".to_string())));
        assert_eq!(lines.next_line().expect("ok"), Some((3, String::new())));
        assert_eq!(lines.next_line().expect("ok"), Some((4, "1,2".to_string())));
        assert_eq!(lines.next_line().expect("ok"), None);
    }
}
