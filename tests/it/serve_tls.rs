//! TLS and mTLS on both listeners (D-serve-17), against a CA made in the test (rcgen): reqwest
//! and tonic complete over TLS; plain bytes on a TLS port get no answer; under mTLS a client
//! without a certificate, or with one from another CA, is refused; a swapped certificate is
//! served to new connections after SIGHUP while an open connection keeps working; probes and
//! scrapes reach the plain ops port (`--metrics`) without a client certificate.

use std::io::{Read, Write};
use std::path::Path;
use std::time::{Duration, Instant};

use rcgen::{
    BasicConstraints, CertificateParams, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use reqwest::StatusCode;
use serde_json::json;
use tonic::transport::{Certificate, ClientTlsConfig, Endpoint, Identity};

use crate::serve_support::{Server, lower_half, repository, sphere};
use aranet_serve::grpc::encode_points;
use aranet_serve::grpc::proto::aranet::CompleteRequest;
use aranet_serve::grpc::proto::aranet::completion_service_client::CompletionServiceClient;

/// A certificate authority of the test.
struct Ca {
    pem: String,
    issuer: Issuer<'static, KeyPair>,
}

impl Ca {
    fn new(name: &str) -> Ca {
        let mut params = CertificateParams::new(Vec::<String>::new()).unwrap();
        params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        params.key_usages = vec![
            KeyUsagePurpose::KeyCertSign,
            KeyUsagePurpose::DigitalSignature,
        ];
        params
            .distinguished_name
            .push(rcgen::DnType::CommonName, name);
        let key = KeyPair::generate().unwrap();
        let pem = params.self_signed(&key).unwrap().pem();
        Ca {
            pem,
            issuer: Issuer::new(params, key),
        }
    }

    /// A leaf certificate and its key (PEM) for `localhost` and 127.0.0.1.
    fn leaf(&self, purpose: ExtendedKeyUsagePurpose) -> (String, String) {
        let mut params =
            CertificateParams::new(vec!["localhost".to_string(), "127.0.0.1".to_string()]).unwrap();
        params.extended_key_usages = vec![purpose];
        let key = KeyPair::generate().unwrap();
        let cert = params.signed_by(&key, &self.issuer).unwrap();
        (cert.pem(), key.serialize_pem())
    }
}

fn write(dir: &Path, name: &str, text: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path.display().to_string()
}

/// A server on a fresh repository with TLS from `cert` and `key` (written into `dir` as
/// `server.pem` and `server.key`) and `extra` flags; the repository lives as long as the first.
fn tls_server(dir: &Path, cert: &str, key: &str, extra: &[&str]) -> (tempfile::TempDir, Server) {
    let repo = repository();
    let (cert, key) = (
        write(dir, "server.pem", cert),
        write(dir, "server.key", key),
    );
    let mut flags = vec!["--tls-cert", cert.as_str(), "--tls-key", key.as_str()];
    flags.extend_from_slice(extra);
    let server = Server::start(repo.path(), &flags, &[]);
    (repo, server)
}

fn https(server: &Server, path: &str) -> String {
    format!("{}{path}", server.base.replace("http://", "https://"))
}

/// A blocking reqwest client trusting `ca`, with a client identity when given.
fn client(ca: &str, identity: Option<&(String, String)>) -> reqwest::blocking::Client {
    let mut builder = reqwest::blocking::Client::builder()
        .use_rustls_tls()
        .tls_built_in_root_certs(false)
        .add_root_certificate(reqwest::Certificate::from_pem(ca.as_bytes()).unwrap())
        .tls_info(true)
        .timeout(Duration::from_secs(30));
    if let Some((cert, key)) = identity {
        let pem = format!("{cert}{key}");
        builder = builder.identity(reqwest::Identity::from_pem(pem.as_bytes()).unwrap());
    }
    builder.build().unwrap()
}

fn scan() -> Vec<[f32; 3]> {
    lower_half(&sphere(600, 80.0, [500.0, 20.0, -30.0]), 20.0)
}

/// The DER of the certificate a response came over.
fn served_certificate(r: &reqwest::blocking::Response) -> Vec<u8> {
    r.extensions()
        .get::<reqwest::tls::TlsInfo>()
        .and_then(|i| i.peer_certificate().map(<[u8]>::to_vec))
        .expect("TLS info")
}

#[test]
fn rest_and_grpc_answer_over_tls_and_plain_bytes_get_no_answer() {
    let ca = Ca::new("test CA");
    let (cert, key) = ca.leaf(ExtendedKeyUsagePurpose::ServerAuth);
    let dir = tempfile::tempdir().unwrap();
    let (_repo, server) = tls_server(dir.path(), &cert, &key, &[]);
    let c = client(&ca.pem, None);
    let r = c
        .post(https(&server, "/v1/complete"))
        .json(&json!({ "points": scan() }))
        .send()
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(r.json::<serde_json::Value>().unwrap()["model"], "rail");

    // Plain HTTP on the TLS port: no status line, the connection just closes.
    let plain = reqwest::blocking::Client::new()
        .get(server.url("/healthz"))
        .send();
    assert!(plain.is_err(), "{plain:?}");
    let port = server.base.rsplit(':').next().unwrap();
    let mut raw = std::net::TcpStream::connect(format!("127.0.0.1:{port}")).unwrap();
    raw.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    raw.write_all(b"GET /healthz HTTP/1.1\r\nhost: x\r\n\r\n")
        .unwrap();
    let mut answer = Vec::new();
    let _ = raw.read_to_end(&mut answer);
    assert!(answer.is_empty(), "{}", String::from_utf8_lossy(&answer));

    assert_eq!(
        runtime().block_on(grpc_complete(&server, &ca.pem, None)),
        Ok(())
    );
    // The metrics count the unanswered connections.
    let metrics = c
        .get(https(&server, "/metrics"))
        .send()
        .unwrap()
        .text()
        .unwrap();
    let plaintext = metrics
        .lines()
        .find(|l| {
            l.starts_with(r#"aranet_connection_closes_total{listener="http",reason="plaintext"}"#)
        })
        .unwrap();
    assert!(!plaintext.ends_with(" 0"), "{plaintext}");
}

#[test]
fn mtls_refuses_clients_without_a_certificate_of_its_ca() {
    let ca = Ca::new("test CA");
    let other = Ca::new("another CA");
    let (cert, key) = ca.leaf(ExtendedKeyUsagePurpose::ServerAuth);
    let good = ca.leaf(ExtendedKeyUsagePurpose::ClientAuth);
    let foreign = other.leaf(ExtendedKeyUsagePurpose::ClientAuth);
    let dir = tempfile::tempdir().unwrap();
    let clients = write(dir.path(), "clients.pem", &ca.pem);
    let (_repo, server) = tls_server(dir.path(), &cert, &key, &["--tls-client-ca", &clients]);
    let ok = client(&ca.pem, Some(&good))
        .get(https(&server, "/healthz"))
        .send()
        .unwrap();
    assert_eq!(ok.status(), StatusCode::OK);
    for (who, identity) in [("no certificate", None), ("another CA", Some(&foreign))] {
        let refused = client(&ca.pem, identity)
            .get(https(&server, "/healthz"))
            .send();
        assert!(refused.is_err(), "{who}: {refused:?}");
    }
    let runtime = runtime();
    runtime.block_on(async {
        assert_eq!(grpc_complete(&server, &ca.pem, Some(&good)).await, Ok(()));
        for identity in [None, Some(&foreign)] {
            assert!(grpc_complete(&server, &ca.pem, identity).await.is_err());
        }
    });
}

/// Runs the image's HEALTHCHECK script (`deploy/docker/healthcheck`) against `port`.
fn container_healthcheck(port: &str) -> std::process::ExitStatus {
    std::process::Command::new("bash")
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/deploy/docker/healthcheck"
        ))
        .env("HEALTHCHECK_PORT", port)
        .status()
        .unwrap()
}

#[test]
fn probes_and_scrapes_reach_the_plain_ops_port_under_mtls() {
    let ca = Ca::new("test CA");
    let (cert, key) = ca.leaf(ExtendedKeyUsagePurpose::ServerAuth);
    let dir = tempfile::tempdir().unwrap();
    let clients = write(dir.path(), "clients.pem", &ca.pem);
    let flags = ["--tls-client-ca", &clients, "--metrics", "127.0.0.1:0"];
    let (_repo, server) = tls_server(dir.path(), &cert, &key, &flags);
    let ops = server.ops.clone().expect("ops listener");
    let ops_port = ops.rsplit(':').next().unwrap();
    let tls_port = server.base.rsplit(':').next().unwrap();

    // The container healthcheck passes on the ops port and fails on the TLS port.
    assert!(container_healthcheck(ops_port).success());
    assert!(!container_healthcheck(tls_port).success());

    // Kubelet-style probes and a Prometheus scrape: plain HTTP, no client certificate.
    let plain = reqwest::blocking::Client::new();
    for path in ["/healthz", "/readyz"] {
        let r = plain.get(format!("http://{ops}{path}")).send().unwrap();
        assert_eq!(r.status(), StatusCode::OK, "{path}");
    }
    let metrics = plain
        .get(format!("http://{ops}/metrics"))
        .send()
        .unwrap()
        .text()
        .unwrap();
    assert!(metrics.contains("\naranet_ready 1"), "{metrics}");
    // /metrics has left the TLS port for the ops port.
    let good = ca.leaf(ExtendedKeyUsagePurpose::ClientAuth);
    let r = client(&ca.pem, Some(&good))
        .get(https(&server, "/metrics"))
        .send()
        .unwrap();
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
}

#[test]
fn a_swapped_certificate_serves_new_connections_while_open_ones_go_on() {
    let (ca1, ca2) = (Ca::new("first CA"), Ca::new("second CA"));
    let (cert1, key1) = ca1.leaf(ExtendedKeyUsagePurpose::ServerAuth);
    let (cert2, key2) = ca2.leaf(ExtendedKeyUsagePurpose::ServerAuth);
    let dir = tempfile::tempdir().unwrap();
    let flags = ["--tls-reload-interval-s", "0", "--metrics", "127.0.0.1:0"];
    let (_repo, server) = tls_server(dir.path(), &cert1, &key1, &flags);
    let first = client(&ca1.pem, None);
    let before = first.get(https(&server, "/healthz")).send().unwrap();
    let served_before = served_certificate(&before);
    assert_eq!(before.status(), StatusCode::OK);
    let hangup = || {
        let hup = std::process::Command::new("kill")
            .args(["-HUP", &server.pid().to_string()])
            .status()
            .unwrap();
        assert!(hup.success());
    };

    // A half-written key is refused and counted; the old pair serves new connections on.
    write(dir.path(), "server.key", &key1[..key1.len() / 2]);
    hangup();
    wait_for_reloads(&server, "error", 1);
    let during = client(&ca1.pem, None)
        .get(https(&server, "/healthz"))
        .send()
        .unwrap();
    assert_eq!(served_certificate(&during), served_before);

    // Rotate as Kubernetes does: new files renamed into place, then SIGHUP.
    write(dir.path(), "new.pem", &cert2);
    write(dir.path(), "new.key", &key2);
    std::fs::rename(dir.path().join("new.pem"), dir.path().join("server.pem")).unwrap();
    std::fs::rename(dir.path().join("new.key"), dir.path().join("server.key")).unwrap();
    hangup();
    wait_for_reloads(&server, "ok", 1);
    // The open connection (trusting only the first CA) goes on with the old session.
    let again = first.get(https(&server, "/healthz")).send().unwrap();
    assert_eq!(again.status(), StatusCode::OK);
    assert_eq!(served_certificate(&again), served_before);
    // New connections get the new certificate.
    let second = client(&ca2.pem, None)
        .get(https(&server, "/healthz"))
        .send()
        .unwrap();
    assert_eq!(second.status(), StatusCode::OK);
    assert_ne!(served_certificate(&second), served_before);
    assert!(
        client(&ca1.pem, None)
            .get(https(&server, "/healthz"))
            .send()
            .is_err()
    );
}

/// Waits (30 s at most) until the ops port counts `n` TLS reloads with `result`.
fn wait_for_reloads(server: &Server, result: &str, n: u64) {
    let ops = server.ops.as_deref().expect("ops listener");
    let series = format!("aranet_tls_reloads_total{{result=\"{result}\"}} ");
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        let metrics = reqwest::blocking::get(format!("http://{ops}/metrics"))
            .unwrap()
            .text()
            .unwrap();
        let count = metrics
            .lines()
            .find_map(|l| l.strip_prefix(series.as_str()))
            .map(|v| v.parse::<u64>().unwrap());
        if count == Some(n) {
            return;
        }
        assert!(
            Instant::now() < until,
            "{series}{count:?}: {}",
            server.logs()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

/// One gRPC completion over TLS trusting `ca`, with `identity` as the client certificate.
async fn grpc_complete(
    server: &Server,
    ca: &str,
    identity: Option<&(String, String)>,
) -> Result<(), String> {
    let mut tls = ClientTlsConfig::new()
        .ca_certificate(Certificate::from_pem(ca))
        .domain_name("localhost");
    if let Some((cert, key)) = identity {
        tls = tls.identity(Identity::from_pem(cert, key));
    }
    let channel = Endpoint::from_shared(server.grpc.replace("http://", "https://"))
        .map_err(|e| e.to_string())?
        .tls_config(tls)
        .map_err(|e| e.to_string())?
        .connect()
        .await
        .map_err(|e| e.to_string())?;
    CompletionServiceClient::new(channel)
        .complete(CompleteRequest {
            points: encode_points(&scan()),
            ..Default::default()
        })
        .await
        .map(|_| ())
        .map_err(|e| e.to_string())
}
