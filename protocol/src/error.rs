//! The one error type of the crate. Every failure a hostile or damaged stream can cause is
//! a variant here (the reader never panics); the `Limit` variant is the analogue of
//! symphonia's `LimitError`: a size or count in the stream that is larger than this decoder
//! is willing to allocate or loop over.

use thiserror::Error;

pub type Result<T, E = ProtocolError> = std::result::Result<T, E>;

#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum ProtocolError {
    /// The first bytes of a stream are not the facecodec signature (SPEC.md §2).
    #[error("not a facecodec stream: signature {0:02x?}, expected \"FCDC\"")]
    BadMagic([u8; 4]),
    /// A major version this decoder does not read (SPEC.md §2: minor versions only add).
    #[error("unsupported stream version {major}.{minor}: this decoder reads {supported}.x")]
    UnsupportedVersion { major: u8, minor: u8, supported: u8 },
    /// A field ran past the end of its packet payload.
    #[error("truncated: {0} runs past the end of the payload")]
    Truncated(&'static str),
    /// The stream ended inside a packet (only reported after `StreamReader::finish`).
    #[error("stream ends inside a packet ({available} of at least {needed} bytes)")]
    UnexpectedEof { available: usize, needed: usize },
    /// Packet type byte with the reserved top bit set (SPEC.md §3).
    #[error("invalid packet type byte {0:#04x}")]
    InvalidType(u8),
    /// The integrity check of a packet failed (SPEC.md §3).
    #[error("checksum mismatch in packet of type {kind:#04x}: stored {stored:#x}, computed {computed:#x}")]
    Checksum {
        kind: u8,
        stored: u32,
        computed: u32,
    },
    /// A varint longer than its field allows (SPEC.md §1).
    #[error("malformed varint in {0}")]
    Varint(&'static str),
    /// A size or count beyond what this decoder accepts (hostile-input guard).
    #[error("limit exceeded: {what} is {value}, the limit is {limit}")]
    Limit {
        what: &'static str,
        value: u64,
        limit: u64,
    },
    /// A field with a value outside its domain (non-finite float, zero denominator...).
    #[error("invalid {field}: {reason}")]
    Invalid { field: &'static str, reason: String },
    /// The stream was made for another face model than the decoder's.
    #[error(
        "model mismatch: the stream was encoded with model fingerprint {stream:#018x}, \
         this decoder has {local:#018x}; decode with the same Candide model as the encoder"
    )]
    ModelMismatch { stream: u64, local: u64 },
    /// Parameter data that decodes to something impossible (bad q, runaway values).
    #[error("corrupt parameter data: {0}")]
    CorruptParameters(String),
    /// A packet that needs a header arrived before any header.
    #[error("{0} packet before the stream header")]
    NoHeader(&'static str),
    /// A frame vector of the wrong length, a non-finite value, or an out-of-order call.
    #[error("bad encoder input: {0}")]
    BadInput(String),
    /// The reference texture could not be coded or decoded.
    #[error("texture: {0}")]
    Texture(String),
    /// The stream reader skipped damaged bytes to find the next valid packet.
    #[error("corrupt data at stream offset {offset}: skipped {skipped} bytes ({cause})")]
    Corrupt {
        offset: u64,
        skipped: u64,
        #[source]
        cause: Box<ProtocolError>,
    },
}

impl ProtocolError {
    pub(crate) fn invalid(field: &'static str, reason: impl Into<String>) -> ProtocolError {
        ProtocolError::Invalid {
            field,
            reason: reason.into(),
        }
    }

    pub(crate) fn limit(what: &'static str, value: u64, limit: u64) -> ProtocolError {
        ProtocolError::Limit { what, value, limit }
    }
}
