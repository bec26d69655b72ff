//! The one error type of the transport crate.

use crate::Fingerprint;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TransportError {
    /// The identity file (`--key`).
    #[error("{path}: {why}")]
    Identity { path: String, why: String },
    /// A fingerprint that is not `sha256:` and 64 hex digits.
    #[error(
        "{0:?} is not a fingerprint: expected sha256: and 64 hex digits (from `--fingerprint`)"
    )]
    BadFingerprint(String),
    #[error("cannot listen on {addr}: {why}")]
    Bind { addr: String, why: String },
    #[error("{addr}: {why}")]
    Address { addr: String, why: String },
    /// Nothing answered within the connect timeout.
    #[error("no receiver answered at {addr} within {seconds:.0} s (is `decode --listen` running there, and the port open?)")]
    ConnectTimeout { addr: String, seconds: f64 },
    /// The stream ended (a short file) before any receiver answered.
    #[error("the stream ended after {seconds:.1} s, before a connection with the other side at {addr}: no receiver answered (is `decode --listen` or `call --listen` running there, and the port open?)")]
    EndedBeforeConnect { addr: String, seconds: f64 },
    /// Our pinned fingerprint did not match the receiver's certificate.
    #[error("the receiver at {addr} has certificate {got}, not the expected {expected}: refused (check --peer)")]
    WrongPeer {
        addr: String,
        got: Fingerprint,
        expected: Fingerprint,
    },
    /// The receiver refused our certificate.
    #[error("the receiver at {addr} refused this sender (its fingerprint {ours} is not in the receiver's --allow list)")]
    NotAllowed { addr: String, ours: Fingerprint },
    /// The connection failed or closed in a way nobody asked for.
    #[error("connection to {addr}: {why}")]
    Connection { addr: String, why: String },
    /// Bytes from the peer that do not follow SPEC §7.
    #[error("malformed {0} from the peer")]
    Malformed(String),
    /// A hostile size.
    #[error("{what} of {value} bytes is over the limit of {limit}")]
    Limit {
        what: &'static str,
        value: u64,
        limit: u64,
    },
    #[error("{0}")]
    Io(String),
}
