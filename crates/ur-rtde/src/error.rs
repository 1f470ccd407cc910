//! Codec errors. Each names what was wrong and quotes the bytes around it.

/// Why bytes could not be decoded, or a package not encoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CodecError {
    /// The size field is below the 3-byte header.
    #[error("package size {size} is below the 3-byte header (bytes {context})")]
    SizeTooSmall { size: u16, context: String },
    /// A type letter that RTDE v2 does not define.
    #[error("unknown package type 0x{letter:02x} (bytes {context})")]
    UnknownType { letter: u8, context: String },
    /// A payload that does not have the layout of its package type.
    #[error("{package}: {what} (payload {context})")]
    BadPayload { package: &'static str, what: String, context: String },
    /// A package too large for the 16-bit size field, or names over the 2048-byte limit.
    #[error("{package}: {what}")]
    TooLarge { package: &'static str, what: String },
    /// A data package whose fields do not fit its recipe.
    #[error("recipe {recipe_id}: {what}")]
    Recipe { recipe_id: u8, what: String },
}

/// Up to 24 bytes as hex, with a note when there are more.
pub(crate) fn context(bytes: &[u8]) -> String {
    const SHOWN: usize = 24;
    let hex: Vec<String> = bytes.iter().take(SHOWN).map(|b| format!("{b:02x}")).collect();
    if bytes.len() > SHOWN {
        format!("{} … ({} bytes)", hex.join(" "), bytes.len())
    } else if bytes.is_empty() {
        "(none)".into()
    } else {
        hex.join(" ")
    }
}
