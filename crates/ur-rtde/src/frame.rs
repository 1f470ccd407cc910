//! Framing: cutting one package off the front of a byte stream.

use crate::error::{context, CodecError};

/// Size field (2) + type letter (1).
pub const HEADER_LEN: usize = 3;
/// The size field is a uint16.
pub const MAX_PACKAGE_LEN: usize = u16::MAX as usize;

/// One package's type letter and payload, borrowed from the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame<'a> {
    pub letter: u8,
    pub payload: &'a [u8],
    /// Bytes the package takes in the stream (header included).
    pub len: usize,
}

/// Cuts the first package off `buf`: `Ok(None)` while the package is still
/// incomplete (read more bytes), an error when the header itself is impossible.
pub fn split_frame(buf: &[u8]) -> Result<Option<Frame<'_>>, CodecError> {
    if buf.len() < HEADER_LEN {
        return Ok(None);
    }
    let size = u16::from_be_bytes([buf[0], buf[1]]);
    if (size as usize) < HEADER_LEN {
        return Err(CodecError::SizeTooSmall { size, context: context(&buf[..HEADER_LEN]) });
    }
    let len = size as usize;
    if buf.len() < len {
        return Ok(None);
    }
    Ok(Some(Frame { letter: buf[2], payload: &buf[HEADER_LEN..len], len }))
}
