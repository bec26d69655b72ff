//! # facecodec over QUIC
//!
//! A call's stream between two machines (SPEC §7): the packets that must arrive
//! (Header, textures, Recalibration) on one reliable QUIC stream, the parameter packets
//! (Parameters, Refresh, End) as QUIC datagrams, numbered so that the receiver puts
//! them back in order and reports what was lost; the sender answers a loss with a
//! Refresh. Both ends have a long-lived identity ([`Identity`], `--key FILE`) and pin
//! each other's certificate by fingerprint (mutual TLS 1.3; no plaintext mode).
//!
//! The cores are sans-IO ([`wire`], [`reorder`], [`call`]: state machines over bytes
//! and times passed in, tested deterministically); [`CallSender`] and [`Listener`]
//! are the edges, each a thread running quinn.

pub mod call;
mod duplex;
mod error;
mod identity;
mod listen;
mod quic;
pub mod reorder;
mod send;
mod verify;
pub mod wire;

pub use duplex::{CallPeer, PeerOptions, Role};
pub use error::TransportError;
pub use identity::{Fingerprint, Identity};
pub use listen::{CallSummary, ListenEvent, ListenOptions, Listener, DEFAULT_REORDER_WINDOW};
pub use quic::{IDLE_TIMEOUT, KEEP_ALIVE};
pub use send::{CallSender, SendOptions, SendReport, SenderEvent};

/// UDP traffic of a connection, as QUIC sent and received it (UDP payloads: QUIC
/// headers, frames and AEAD tags included; the 28-48 bytes of IP and UDP headers per
/// datagram are not).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct WireCounts {
    pub datagrams_sent: u64,
    pub bytes_sent: u64,
    pub datagrams_received: u64,
    pub bytes_received: u64,
}

impl WireCounts {
    pub fn of(stats: &quinn::ConnectionStats) -> WireCounts {
        WireCounts {
            datagrams_sent: stats.udp_tx.datagrams,
            bytes_sent: stats.udp_tx.bytes,
            datagrams_received: stats.udp_rx.datagrams,
            bytes_received: stats.udp_rx.bytes,
        }
    }

    pub fn add(&mut self, o: &WireCounts) {
        self.datagrams_sent += o.datagrams_sent;
        self.bytes_sent += o.bytes_sent;
        self.datagrams_received += o.datagrams_received;
        self.bytes_received += o.bytes_received;
    }

    pub fn minus(&self, o: &WireCounts) -> WireCounts {
        WireCounts {
            datagrams_sent: self.datagrams_sent.saturating_sub(o.datagrams_sent),
            bytes_sent: self.bytes_sent.saturating_sub(o.bytes_sent),
            datagrams_received: self.datagrams_received.saturating_sub(o.datagrams_received),
            bytes_received: self.bytes_received.saturating_sub(o.bytes_received),
        }
    }
}
