//! The QUIC settings of a facecodec call, tuned for a few small datagrams a second
//! (SPEC §7.1): zero-length connection IDs, no path-MTU probing (no packet of ours
//! needs more than QUIC's 1200-byte minimum), keep-alives from the sender only, TLS 1.3
//! with pinned certificates both ways.

use crate::verify::{AllowedSenders, PinnedReceiver, Seen};
use crate::wire::ALPN;
use crate::{Fingerprint, Identity, TransportError};
use quinn::crypto::rustls::{QuicClientConfig, QuicServerConfig};
use quinn::rustls;
use quinn::{ConnectionId, ConnectionIdGenerator, EndpointConfig, TransportConfig};
use std::sync::Arc;
use std::time::Duration;

/// A connection that hears nothing for this long is over (the sender then reconnects:
/// a receiver that restarted picks the call up). Longer than any outage a call should
/// survive (the tests black the path out for 2 s).
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(5);
/// The sender's keep-alive while it has nothing to send (datagrams keep the path alive
/// otherwise).
pub const KEEP_ALIVE: Duration = Duration::from_secs(2);

/// Zero-length connection IDs: 8-20 bytes fewer in every packet. Each endpoint serves
/// one call at a time per peer address, so the address is enough to route by.
struct NoConnectionIds;

impl ConnectionIdGenerator for NoConnectionIds {
    fn generate_cid(&mut self) -> ConnectionId {
        ConnectionId::new(&[])
    }
    fn cid_len(&self) -> usize {
        0
    }
    fn cid_lifetime(&self) -> Option<Duration> {
        None
    }
}

pub(crate) fn endpoint_config() -> EndpointConfig {
    let mut c = EndpointConfig::default();
    c.cid_generator(|| Box::new(NoConnectionIds));
    c
}

fn transport(sender: bool) -> Result<Arc<TransportConfig>, TransportError> {
    let mut t = TransportConfig::default();
    let idle = IDLE_TIMEOUT
        .try_into()
        .map_err(|_| TransportError::Io("idle timeout out of range".into()))?;
    t.max_idle_timeout(Some(idle));
    t.keep_alive_interval(sender.then_some(KEEP_ALIVE));
    // Loss is detected and reported sooner than QUIC's 333-ms default guess allows.
    t.initial_rtt(Duration::from_millis(100));
    t.mtu_discovery_config(None);
    t.max_concurrent_uni_streams(0u32.into());
    // One media stream each way at most (a two-way call opens one from each side).
    t.max_concurrent_bidi_streams(1u32.into());
    t.datagram_receive_buffer_size(Some(256 * 1024));
    Ok(Arc::new(t))
}

/// The ring provider (the build notes' choice: no C toolchain beyond ring's own).
/// rustls 0.23.48 deprecated it for lacking post-quantum key exchange; aws-lc-rs has
/// it, at the cost of a cmake build.
#[allow(deprecated)]
pub(crate) fn provider() -> Arc<rustls::crypto::CryptoProvider> {
    Arc::new(rustls::crypto::ring::default_provider())
}

/// The side that connects: it pins the listener's certificate.
pub(crate) fn client_config(
    identity: &Identity,
    peer: Fingerprint,
    seen: Seen,
    sender: bool,
) -> Result<quinn::ClientConfig, TransportError> {
    let provider = provider();
    let (certs, key) = identity.parts();
    let tls_err = |e: rustls::Error| TransportError::Io(format!("TLS setup: {e}"));
    let mut tls = rustls::ClientConfig::builder_with_provider(provider.clone())
        .with_protocol_versions(&[&rustls::version::TLS13])
        .map_err(tls_err)?
        .dangerous()
        .with_custom_certificate_verifier(Arc::new(PinnedReceiver {
            expected: peer,
            seen,
            provider,
        }))
        .with_client_auth_cert(certs, key)
        .map_err(tls_err)?;
    tls.alpn_protocols = vec![ALPN.to_vec()];
    let quic = QuicClientConfig::try_from(tls)
        .map_err(|e| TransportError::Io(format!("QUIC TLS setup: {e}")))?;
    let mut c = quinn::ClientConfig::new(Arc::new(quic));
    c.transport_config(transport(sender)?);
    Ok(c)
}

/// The side that listens: it accepts only the allowed certificates.
pub(crate) fn server_config(
    identity: &Identity,
    allowed: Vec<Fingerprint>,
    seen: Seen,
    sender: bool,
) -> Result<quinn::ServerConfig, TransportError> {
    let provider = provider();
    let (certs, key) = identity.parts();
    let tls_err = |e: rustls::Error| TransportError::Io(format!("TLS setup: {e}"));
    let mut tls = rustls::ServerConfig::builder_with_provider(provider.clone())
        .with_protocol_versions(&[&rustls::version::TLS13])
        .map_err(tls_err)?
        .with_client_cert_verifier(Arc::new(AllowedSenders {
            allowed,
            seen,
            provider,
        }))
        .with_single_cert(certs, key)
        .map_err(tls_err)?;
    tls.alpn_protocols = vec![ALPN.to_vec()];
    let quic = QuicServerConfig::try_from(tls)
        .map_err(|e| TransportError::Io(format!("QUIC TLS setup: {e}")))?;
    let mut c = quinn::ServerConfig::with_crypto(Arc::new(quic));
    c.transport_config(transport(sender)?);
    Ok(c)
}

/// A certificate alert carried in a QUIC close (RFC 9001 §4.8: error code 0x100 +
/// alert): how a refused certificate shows at either end. Other alerts (a protocol
/// version or ALPN another release speaks) are not refusals.
pub(crate) fn is_tls_refusal(e: &quinn::ConnectionError) -> bool {
    let code = match e {
        quinn::ConnectionError::TransportError(t) => t.code,
        quinn::ConnectionError::ConnectionClosed(c) => c.error_code,
        _ => return false,
    };
    // bad_certificate 42 … certificate_unknown 46, unknown_ca 48, access_denied 49
    // (rustls's for a verifier's refusal), certificate_required 116.
    matches!(
        u64::from(code).checked_sub(0x100),
        Some(42..=46 | 48 | 49 | 116)
    )
}
