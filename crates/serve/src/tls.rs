//! TLS and mTLS on the HTTP and gRPC listeners (rustls with ring; D-serve-17). The server's
//! certificate chain, key and (for mTLS) client CA come from PEM files; they are read again
//! every `tls_reload_interval_s` and on SIGHUP, and when their bytes have changed (hashed) a new
//! server configuration replaces the old for the connections accepted from then on — open
//! connections keep the session they have. Kubernetes swaps a secret by a symlink, so the files
//! are read by path each time rather than watched. A pair that does not load (a half-written
//! rotation) is logged and the old configuration serves on.

use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};
use std::sync::{Arc, PoisonError, RwLock};
use std::time::Duration;

use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, PrivateKeyDer};
use rustls::server::WebPkiClientVerifier;
use rustls::{RootCertStore, ServerConfig};
use thiserror::Error;
use tokio_rustls::TlsAcceptor;

use super::shutdown::Hangups;

/// Why the TLS files could not be used.
#[derive(Debug, Error)]
pub enum TlsError {
    /// A file could not be read.
    #[error("{}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file holds no usable PEM item of the kind expected.
    #[error("{}: {what}", path.display())]
    Pem {
        /// The file.
        path: PathBuf,
        /// What was missing or wrong.
        what: String,
    },
    /// rustls refused the certificate, key or CA (a key that does not match, say).
    #[error("TLS configuration: {0}")]
    Config(String),
}

/// Where the PEM files are.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TlsFiles {
    /// The certificate chain, leaf first.
    pub cert: PathBuf,
    /// The private key (PKCS#8, PKCS#1 or SEC1).
    pub key: PathBuf,
    /// CA certificates a client's certificate must chain to (mTLS); none: no client
    /// certificates asked for.
    pub client_ca: Option<PathBuf>,
}

/// The TLS side of the listeners: the configuration new connections get.
pub(crate) struct Tls {
    files: TlsFiles,
    current: RwLock<(u64, Arc<ServerConfig>)>,
}

impl Tls {
    /// Reads `files` and builds the first configuration.
    pub(crate) fn load(files: TlsFiles) -> Result<Self, TlsError> {
        let (hash, bytes) = read_files(&files)?;
        let config = server_config(&files, &bytes)?;
        Ok(Self {
            files,
            current: RwLock::new((hash, config)),
        })
    }

    /// The acceptor of a new connection (the configuration in force now).
    pub(crate) fn acceptor(&self) -> TlsAcceptor {
        let current = self.current.read().unwrap_or_else(PoisonError::into_inner);
        TlsAcceptor::from(Arc::clone(&current.1))
    }

    /// Reads the files again and, when their bytes changed (or `force`), builds and installs a
    /// new configuration. `Ok(true)` when one was installed.
    pub(crate) fn reload(&self, force: bool) -> Result<bool, TlsError> {
        let (hash, bytes) = read_files(&self.files)?;
        let seen = self
            .current
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .0;
        if hash == seen && !force {
            return Ok(false);
        }
        let config = server_config(&self.files, &bytes)?;
        *self.current.write().unwrap_or_else(PoisonError::into_inner) = (hash, config);
        Ok(true)
    }

    /// Reloads every `every` (when not zero) and at each of `hangups` (forced), logging and
    /// counting the outcome in `reloads` (by `ok` / `error`), until the task is dropped.
    pub(crate) async fn watch(
        self: Arc<Self>,
        every: Duration,
        mut hangups: Hangups,
        reloads: prometheus::IntCounterVec,
    ) {
        let mut ticks = (!every.is_zero()).then(|| tokio::time::interval(every));
        loop {
            let force = tokio::select! {
                () = tick(&mut ticks) => false,
                () = hangups.next() => true,
            };
            let tls = Arc::clone(&self);
            let outcome = tokio::task::spawn_blocking(move || tls.reload(force))
                .await
                .map_err(|e| format!("the reload task failed: {e}"))
                .and_then(|r| r.map_err(|e| e.to_string()));
            match outcome {
                Ok(true) => {
                    reloads.with_label_values(&["ok"]).inc();
                    tracing::info!(force, "TLS certificates reloaded")
                }
                Ok(false) => {}
                Err(error) => {
                    reloads.with_label_values(&["error"]).inc();
                    tracing::error!(%error, "TLS certificates not reloaded; the old ones serve on")
                }
            }
        }
    }
}

/// The next tick of `ticks` (never, without an interval).
async fn tick(ticks: &mut Option<tokio::time::Interval>) {
    match ticks.as_mut() {
        Some(t) => {
            t.tick().await;
        }
        None => std::future::pending().await,
    }
}

/// The bytes of the certificate, key and CA files, and a hash of them all.
fn read_files(files: &TlsFiles) -> Result<(u64, Vec<Vec<u8>>), TlsError> {
    let read = |path: &Path| {
        std::fs::read(path).map_err(|source| TlsError::Read {
            path: path.to_path_buf(),
            source,
        })
    };
    let mut bytes = vec![read(&files.cert)?, read(&files.key)?];
    if let Some(ca) = &files.client_ca {
        bytes.push(read(ca)?);
    }
    let mut hasher = std::collections::hash_map::DefaultHasher::new();
    bytes.hash(&mut hasher);
    Ok((hasher.finish(), bytes))
}

/// A server configuration from the files' bytes (cert, key, CA): TLS 1.2 and 1.3 with ring,
/// ALPN h2 and http/1.1 (gRPC clients require h2), client certificates required when a CA is
/// given.
fn server_config(files: &TlsFiles, bytes: &[Vec<u8>]) -> Result<Arc<ServerConfig>, TlsError> {
    let pem = |path: &Path, what: &str| TlsError::Pem {
        path: path.to_path_buf(),
        what: what.to_string(),
    };
    let chain: Vec<CertificateDer<'static>> = CertificateDer::pem_slice_iter(&bytes[0])
        .collect::<Result<_, _>>()
        .map_err(|e| pem(&files.cert, &format!("bad PEM: {e}")))?;
    if chain.is_empty() {
        return Err(pem(&files.cert, "no CERTIFICATE in the file"));
    }
    let key = PrivateKeyDer::from_pem_slice(&bytes[1])
        .map_err(|e| pem(&files.key, &format!("no private key: {e}")))?;
    // ring, not aws-lc-rs: rustls 0.23.48 deprecates ring's provider for lacking post-quantum
    // key exchange, but aws-lc-rs needs cmake and a long C build on every CI run (D-serve-17).
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let config = |e: rustls::Error| TlsError::Config(e.to_string());
    let builder = ServerConfig::builder_with_provider(Arc::clone(&provider))
        .with_safe_default_protocol_versions()
        .map_err(config)?;
    let builder = match (&files.client_ca, bytes.get(2)) {
        (Some(path), Some(ca)) => {
            let mut roots = RootCertStore::empty();
            for cert in CertificateDer::pem_slice_iter(ca) {
                let cert = cert.map_err(|e| pem(path, &format!("bad PEM: {e}")))?;
                roots.add(cert).map_err(config)?;
            }
            if roots.is_empty() {
                return Err(pem(path, "no CERTIFICATE in the file"));
            }
            let verifier = WebPkiClientVerifier::builder_with_provider(Arc::new(roots), provider)
                .build()
                .map_err(|e| TlsError::Config(e.to_string()))?;
            builder.with_client_cert_verifier(verifier)
        }
        _ => builder.with_no_client_auth(),
    };
    let mut server = builder.with_single_cert(chain, key).map_err(config)?;
    server.alpn_protocols = vec![b"h2".to_vec(), b"http/1.1".to_vec()];
    Ok(Arc::new(server))
}

/// The first byte of a TLS connection: a handshake record.
pub(crate) const HANDSHAKE_RECORD: u8 = 0x16;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_and_malformed_files_are_named_in_the_error() {
        let dir = tempfile::tempdir().unwrap();
        let files = |cert: &str, key: &str| TlsFiles {
            cert: dir.path().join(cert),
            key: dir.path().join(key),
            client_ca: None,
        };
        let err = Tls::load(files("absent.pem", "absent.key")).err().unwrap();
        assert!(matches!(err, TlsError::Read { .. }), "{err}");
        assert!(err.to_string().contains("absent.pem"), "{err}");
        std::fs::write(dir.path().join("empty.pem"), "not a certificate\n").unwrap();
        std::fs::write(dir.path().join("empty.key"), "not a key\n").unwrap();
        let err = Tls::load(files("empty.pem", "empty.key")).err().unwrap();
        assert!(err.to_string().contains("no CERTIFICATE"), "{err}");
    }
}
