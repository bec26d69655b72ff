//! Certificate checks by pinned fingerprint, both ways (mutual TLS): the sender
//! accepts only the receiver it was given (`--peer`), the receiver only the senders it
//! allows (`--allow`). Self-signed identities have no CA to chain to: the fingerprint
//! is the trust. TLS signatures are still verified with the provider's algorithms, so
//! the peer proves it holds the key.

use crate::Fingerprint;
use quinn::rustls;
use rustls::client::danger::{HandshakeSignatureValid, ServerCertVerified, ServerCertVerifier};
use rustls::crypto::{verify_tls12_signature, verify_tls13_signature, CryptoProvider};
use rustls::pki_types::{CertificateDer, ServerName, UnixTime};
use rustls::server::danger::{ClientCertVerified, ClientCertVerifier};
use rustls::{CertificateError, DigitallySignedStruct, DistinguishedName, SignatureScheme};
use std::sync::{Arc, Mutex};

/// The last certificate a verifier saw (for the message when it refuses one).
pub type Seen = Arc<Mutex<Option<Fingerprint>>>;

fn remember(seen: &Seen, f: Fingerprint) {
    if let Ok(mut s) = seen.lock() {
        *s = Some(f);
    }
}

/// The provider's signature algorithms: both verifiers check the peer's handshake
/// signatures with them (the certificate's key is proven; only the chain is replaced by
/// the pin).
fn algorithms(provider: &CryptoProvider) -> &rustls::crypto::WebPkiSupportedAlgorithms {
    &provider.signature_verification_algorithms
}

fn refused() -> rustls::Error {
    rustls::Error::InvalidCertificate(CertificateError::ApplicationVerificationFailure)
}

#[derive(Debug)]
pub struct PinnedReceiver {
    pub expected: Fingerprint,
    pub seen: Seen,
    pub provider: Arc<CryptoProvider>,
}

impl ServerCertVerifier for PinnedReceiver {
    fn verify_server_cert(
        &self,
        end_entity: &CertificateDer<'_>,
        _intermediates: &[CertificateDer<'_>],
        _server_name: &ServerName<'_>,
        _ocsp: &[u8],
        _now: UnixTime,
    ) -> Result<ServerCertVerified, rustls::Error> {
        let f = Fingerprint::of(end_entity);
        remember(&self.seen, f);
        if f == self.expected {
            Ok(ServerCertVerified::assertion())
        } else {
            Err(refused())
        }
    }

    fn verify_tls12_signature(
        &self,
        message: &[u8],
        cert: &CertificateDer<'_>,
        dss: &DigitallySignedStruct,
    ) -> Result<HandshakeSignatureValid, rustls::Error> {
        verify_tls12_signature(message, cert, dss, algorithms(&self.provider))
    }

    fn verify_tls13_signature(
        &self,
        message: &[u8],
        cert: &CertificateDer<'_>,
        dss: &DigitallySignedStruct,
    ) -> Result<HandshakeSignatureValid, rustls::Error> {
        verify_tls13_signature(message, cert, dss, algorithms(&self.provider))
    }

    fn supported_verify_schemes(&self) -> Vec<SignatureScheme> {
        algorithms(&self.provider).supported_schemes()
    }
}

#[derive(Debug)]
pub struct AllowedSenders {
    pub allowed: Vec<Fingerprint>,
    pub seen: Seen,
    pub provider: Arc<CryptoProvider>,
}

impl ClientCertVerifier for AllowedSenders {
    fn root_hint_subjects(&self) -> &[DistinguishedName] {
        &[]
    }

    fn verify_client_cert(
        &self,
        end_entity: &CertificateDer<'_>,
        _intermediates: &[CertificateDer<'_>],
        _now: UnixTime,
    ) -> Result<ClientCertVerified, rustls::Error> {
        let f = Fingerprint::of(end_entity);
        remember(&self.seen, f);
        if self.allowed.contains(&f) {
            Ok(ClientCertVerified::assertion())
        } else {
            Err(refused())
        }
    }

    fn client_auth_mandatory(&self) -> bool {
        true
    }

    fn verify_tls12_signature(
        &self,
        message: &[u8],
        cert: &CertificateDer<'_>,
        dss: &DigitallySignedStruct,
    ) -> Result<HandshakeSignatureValid, rustls::Error> {
        verify_tls12_signature(message, cert, dss, algorithms(&self.provider))
    }

    fn verify_tls13_signature(
        &self,
        message: &[u8],
        cert: &CertificateDer<'_>,
        dss: &DigitallySignedStruct,
    ) -> Result<HandshakeSignatureValid, rustls::Error> {
        verify_tls13_signature(message, cert, dss, algorithms(&self.provider))
    }

    fn supported_verify_schemes(&self) -> Vec<SignatureScheme> {
        algorithms(&self.provider).supported_schemes()
    }
}
