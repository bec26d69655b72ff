//! A long-lived identity (`--key FILE`): a private key and its self-signed certificate
//! in one PEM file, made on first use (mode 0600, never overwritten), and the
//! certificate's fingerprint by which peers pin each other.

use crate::TransportError;
use quinn::rustls::pki_types::pem::PemObject;
use quinn::rustls::pki_types::{CertificateDer, PrivateKeyDer};
use std::io::Write;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::Path;

/// SHA-256 of a certificate's DER, shown as `sha256:` and 64 lowercase hex digits.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Fingerprint(pub [u8; 32]);

impl Fingerprint {
    pub fn of(cert_der: &[u8]) -> Fingerprint {
        let d = ring::digest::digest(&ring::digest::SHA256, cert_der);
        let mut out = [0u8; 32];
        out.copy_from_slice(d.as_ref());
        Fingerprint(out)
    }
}

impl std::fmt::Display for Fingerprint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("sha256:")?;
        for b in self.0 {
            write!(f, "{b:02x}")?;
        }
        Ok(())
    }
}

impl std::fmt::Debug for Fingerprint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        std::fmt::Display::fmt(self, f)
    }
}

impl serde::Serialize for Fingerprint {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl std::str::FromStr for Fingerprint {
    type Err = TransportError;

    /// `sha256:` and 64 hex digits (either case; `:` between byte pairs allowed, as
    /// openssl prints them).
    fn from_str(s: &str) -> Result<Fingerprint, TransportError> {
        let bad = || TransportError::BadFingerprint(s.to_string());
        let hex = s
            .trim()
            .strip_prefix("sha256:")
            .or_else(|| s.trim().strip_prefix("SHA256:"))
            .ok_or_else(bad)?;
        let digits: Vec<u8> = hex.bytes().filter(|&b| b != b':').collect();
        if digits.len() != 64 {
            return Err(bad());
        }
        let mut out = [0u8; 32];
        for (i, pair) in digits.chunks(2).enumerate() {
            let text = std::str::from_utf8(pair).map_err(|_| bad())?;
            out[i] = u8::from_str_radix(text, 16).map_err(|_| bad())?;
        }
        Ok(Fingerprint(out))
    }
}

/// A private key and its certificate.
#[derive(Debug)]
pub struct Identity {
    pub cert: CertificateDer<'static>,
    key: PrivateKeyDer<'static>,
    pem: String,
}

impl Clone for Identity {
    fn clone(&self) -> Identity {
        Identity {
            cert: self.cert.clone(),
            key: self.key.clone_key(),
            pem: self.pem.clone(),
        }
    }
}

impl Identity {
    /// A new identity, in memory only.
    pub fn generate() -> Result<Identity, TransportError> {
        let made = rcgen::generate_simple_self_signed(vec!["facecodec".to_string()])
            .map_err(|e| TransportError::Io(format!("cannot make a certificate: {e}")))?;
        Identity::from_pem(
            "(new)",
            format!("{}{}", made.signing_key.serialize_pem(), made.cert.pem()).as_bytes(),
        )
    }

    /// Reads `path`, or makes a new identity there when there is no such file (mode
    /// 0600, created exclusively: an existing file is never overwritten). Returns the
    /// identity and whether it was created.
    pub fn load_or_create(path: &Path) -> Result<(Identity, bool), TransportError> {
        let err = |why: String| TransportError::Identity {
            path: path.display().to_string(),
            why,
        };
        match std::fs::metadata(path) {
            Ok(meta) => {
                if meta.permissions().mode() & 0o077 != 0 {
                    return Err(err(format!(
                        "the key file is readable by others (mode {:o}): run chmod 600 on it",
                        meta.permissions().mode() & 0o777
                    )));
                }
                let pem = std::fs::read(path).map_err(|e| err(format!("cannot read it: {e}")))?;
                Ok((
                    Identity::from_pem(&path.display().to_string(), &pem)?,
                    false,
                ))
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                let id = Identity::generate()?;
                let mut file = std::fs::OpenOptions::new()
                    .write(true)
                    .create_new(true)
                    .mode(0o600)
                    .open(path)
                    .map_err(|e| err(format!("cannot create it: {e}")))?;
                file.write_all(id.to_pem().as_bytes())
                    .and_then(|()| file.sync_all())
                    .map_err(|e| err(format!("cannot write it: {e}")))?;
                Ok((id, true))
            }
            Err(e) => Err(err(format!("cannot read it: {e}"))),
        }
    }

    fn from_pem(path: &str, pem: &[u8]) -> Result<Identity, TransportError> {
        let err = |why: &str| TransportError::Identity {
            path: path.to_string(),
            why: format!(
                "{why}: not a facecodec key file (made by --key on first use), or damaged"
            ),
        };
        let key = PrivateKeyDer::from_pem_slice(pem).map_err(|_| err("no private key"))?;
        let cert = CertificateDer::from_pem_slice(pem).map_err(|_| err("no certificate"))?;
        // The key must be the certificate's: a TLS config with a mismatched pair would
        // fail only at the first handshake, far from the cause.
        let provider = crate::quic::provider();
        let signing = provider
            .key_provider
            .load_private_key(key.clone_key())
            .map_err(|_| err("a private key of an unsupported kind"))?;
        let certified = quinn::rustls::sign::CertifiedKey::new(vec![cert.clone()], signing);
        if certified.keys_match().is_err() {
            return Err(err("the private key does not belong to the certificate"));
        }
        Ok(Identity {
            cert,
            key,
            pem: String::from_utf8_lossy(pem).into_owned(),
        })
    }

    /// The key file's text (PEM: the private key, then the certificate).
    pub fn to_pem(&self) -> &str {
        &self.pem
    }

    pub fn fingerprint(&self) -> Fingerprint {
        Fingerprint::of(&self.cert)
    }

    pub(crate) fn parts(&self) -> (Vec<CertificateDer<'static>>, PrivateKeyDer<'static>) {
        (vec![self.cert.clone()], self.key.clone_key())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingerprints_print_and_parse() {
        let f = Fingerprint::of(b"certificate");
        let s = f.to_string();
        assert!(s.starts_with("sha256:") && s.len() == 7 + 64);
        assert_eq!(s, s.to_lowercase());
        assert_eq!(s.parse::<Fingerprint>().unwrap(), f);
        assert_eq!(
            s.to_uppercase()
                .replacen("SHA256", "sha256", 1)
                .parse::<Fingerprint>()
                .unwrap(),
            f
        );
        for bad in ["", "sha256:", "md5:00", &s[..s.len() - 1], &format!("{s}0")] {
            assert!(bad.parse::<Fingerprint>().is_err(), "{bad}");
        }
    }

    #[test]
    fn a_key_file_is_made_once_kept_private_and_read_back() {
        let dir = std::env::temp_dir().join(format!("fc-id-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("me.key");
        let (a, created) = Identity::load_or_create(&path).unwrap();
        assert!(created);
        let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
        let (b, created) = Identity::load_or_create(&path).unwrap();
        assert!(!created);
        assert_eq!(a.fingerprint(), b.fingerprint());
        // Damaged: an error, and the file is left as it is.
        std::fs::write(&path, b"not a key").unwrap();
        let e = Identity::load_or_create(&path).unwrap_err().to_string();
        assert!(e.contains("not a facecodec key file"), "{e}");
        assert_eq!(std::fs::read(&path).unwrap(), b"not a key");
        // Readable by others: refused.
        std::fs::write(&path, a.to_pem()).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = Identity::load_or_create(&path).unwrap_err().to_string();
        assert!(e.contains("chmod 600"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
