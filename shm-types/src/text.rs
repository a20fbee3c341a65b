//! Fixed-size UTF-8 text in frames: copy a `&str` into a byte buffer, truncating at a char
//! boundary, and read it back without trusting the peer.

/// Copies the longest prefix of `text` that fits into `dst` and ends at a `char` boundary, and
/// zeroes the rest of `dst`. Returns the number of bytes copied.
pub fn encode_str_truncated(dst: &mut [u8], text: &str) -> usize {
    let mut len = text.len().min(dst.len());
    while !text.is_char_boundary(len) {
        len -= 1;
    }
    let (used, rest) = dst.split_at_mut(len);
    used.copy_from_slice(&text.as_bytes()[..len]);
    rest.fill(0);
    len
}

/// Reads the text stored in `bytes[..len]`, as written by [`encode_str_truncated`].
///
/// The bytes come from another process, so nothing is trusted: `len` is clamped to the buffer,
/// and if the bytes are not valid UTF-8 only the valid prefix is returned.
pub fn decode_str(bytes: &[u8], len: u32) -> &str {
    let len = usize::try_from(len).map_or(bytes.len(), |len| len.min(bytes.len()));
    let bytes = &bytes[..len];
    match core::str::from_utf8(bytes) {
        Ok(text) => text,
        // The prefix up to `valid_up_to` is valid UTF-8 by definition, so this never falls back.
        Err(error) => core::str::from_utf8(&bytes[..error.valid_up_to()]).unwrap_or(""),
    }
}
