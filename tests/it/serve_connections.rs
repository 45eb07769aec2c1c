//! Connection limits of the real server (docs/operations.md "Connections"): clients that never
//! finish their request head, bodies that stall, idle HTTP/2 connections and the connection
//! cap, each beside normal traffic, spoken byte by byte over raw loopback sockets.

use std::io::{ErrorKind, Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use crate::serve_support::{Server, client, lower_half, repository, sphere};
use serde_json::json;

/// The `host:port` of a server URL.
fn addr(url: &str) -> &str {
    url.trim_start_matches("http://")
}

/// Reads until the server closes the connection (EOF or reset), at most `limit`; returns the
/// bytes read and how long it took.
fn read_until_closed(s: &mut TcpStream, limit: Duration) -> (Vec<u8>, Duration) {
    let start = Instant::now();
    s.set_read_timeout(Some(limit)).unwrap();
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        match s.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => got.extend_from_slice(&buf[..n]),
            Err(e) if e.kind() == ErrorKind::ConnectionReset => break,
            Err(e) => panic!(
                "the server did not close the connection within {limit:?} ({e}); read {:?}",
                String::from_utf8_lossy(&got)
            ),
        }
    }
    (got, start.elapsed())
}

/// One normal completion over a fresh connection.
fn complete_once(server: &Server) -> reqwest::StatusCode {
    let scan = lower_half(&sphere(400, 50.0, [0.0; 3]), 0.0);
    client()
        .post(server.url("/v1/complete"))
        .json(&json!({ "points": scan }))
        .send()
        .unwrap()
        .status()
}

#[test]
fn slow_heads_and_stalled_bodies_are_closed_after_their_timeouts_while_others_are_served() {
    let repo = repository();
    let server = Server::start(
        repo.path(),
        &[
            "--header-read-timeout-ms",
            "600",
            "--body-read-timeout-ms",
            "900",
        ],
        &[],
    );
    let http = addr(&server.base);
    // A head that never ends, a connection that sends nothing, and a body that stalls.
    let mut partial = TcpStream::connect(http).unwrap();
    partial
        .write_all(b"POST /v1/complete HTTP/1.1\r\nHost: x\r\n")
        .unwrap();
    let mut silent = TcpStream::connect(http).unwrap();
    let mut stalled = TcpStream::connect(http).unwrap();
    stalled
        .write_all(
            b"POST /v1/complete HTTP/1.1\r\nHost: x\r\ncontent-type: application/octet-stream\r\ncontent-length: 12000\r\n\r\n0123456789",
        )
        .unwrap();
    // Meanwhile normal traffic is answered.
    assert_eq!(complete_once(&server), 200);

    let limit = Duration::from_secs(10);
    for (name, conn) in [("partial head", &mut partial), ("silent", &mut silent)] {
        let (bytes, took) = read_until_closed(conn, limit);
        assert!(bytes.is_empty(), "{name}: no answer to an unfinished head");
        assert!(
            took < Duration::from_secs(5),
            "{name}: closed after {took:?}"
        );
    }
    let (bytes, took) = read_until_closed(&mut stalled, limit);
    let answer = String::from_utf8_lossy(&bytes);
    assert!(answer.starts_with("HTTP/1.1 408"), "{answer}");
    assert!(answer.contains("request_timeout"), "{answer}");
    assert!(
        answer.to_ascii_lowercase().contains("connection: close"),
        "{answer}"
    );
    assert!(
        took < Duration::from_secs(5),
        "stalled body answered after {took:?}"
    );

    // A keep-alive connection idle after its answer is closed by the same head timeout.
    let mut keep = TcpStream::connect(http).unwrap();
    keep.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        .unwrap();
    let (bytes, took) = read_until_closed(&mut keep, limit);
    assert!(String::from_utf8_lossy(&bytes).starts_with("HTTP/1.1 200"));
    assert!(
        took >= Duration::from_millis(500) && took < Duration::from_secs(5),
        "idle keep-alive closed after {took:?}"
    );

    assert_eq!(complete_once(&server), 200);
    let timeouts = server
        .metric("aranet_connection_closes_total{listener=\"http\",reason=\"header_timeout\"}");
    assert!(timeouts >= 3.0, "header timeouts counted: {timeouts}");
}

#[test]
fn an_idle_http2_connection_gets_goaway_and_is_closed() {
    let repo = repository();
    let server = Server::start(
        repo.path(),
        &[
            "--idle-timeout-ms",
            "800",
            "--connection-drain-grace-s",
            "1",
        ],
        &[],
    );
    let mut h2 = TcpStream::connect(addr(&server.grpc)).unwrap();
    // The client preface and an empty SETTINGS frame; then nothing.
    h2.write_all(b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n\x00\x00\x00\x04\x00\x00\x00\x00\x00")
        .unwrap();
    let (bytes, took) = read_until_closed(&mut h2, Duration::from_secs(10));
    // Frame headers: 3 bytes length, 1 type, 1 flags, 4 stream id.
    let mut types = Vec::new();
    let mut at = 0;
    while at + 9 <= bytes.len() {
        let len = u32::from_be_bytes([0, bytes[at], bytes[at + 1], bytes[at + 2]]) as usize;
        types.push(bytes[at + 3]);
        at += 9 + len;
    }
    assert!(types.contains(&0x7), "a GOAWAY frame among {types:?}");
    assert!(
        took >= Duration::from_millis(700) && took < Duration::from_secs(6),
        "closed after {took:?}"
    );
    let idle = server.metric("aranet_connection_closes_total{listener=\"grpc\",reason=\"idle\"}");
    assert!(idle >= 1.0, "idle closes counted: {idle}");
}

#[test]
fn over_the_connection_cap_a_new_connection_is_reset_and_the_server_keeps_serving() {
    let repo = repository();
    let server = Server::start(repo.path(), &["--max-connections", "2"], &[]);
    let http = addr(&server.base);
    let held: Vec<TcpStream> = (0..2).map(|_| TcpStream::connect(http).unwrap()).collect();
    // The third connection is accepted by the kernel, then reset by the server at once.
    let mut third = TcpStream::connect(http).unwrap();
    let _ = third.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n");
    let (bytes, took) = read_until_closed(&mut third, Duration::from_secs(5));
    assert!(bytes.is_empty(), "{:?}", String::from_utf8_lossy(&bytes));
    assert!(took < Duration::from_secs(2), "refused after {took:?}");

    // With one slot free again, requests are answered (the slot frees once the server sees the
    // close, so give it a moment).
    drop(held);
    let until = Instant::now() + Duration::from_secs(5);
    loop {
        match client().get(server.url("/healthz")).send() {
            Ok(r) if r.status() == 200 => break,
            _ if Instant::now() < until => std::thread::sleep(Duration::from_millis(50)),
            other => panic!("not served again: {other:?}"),
        }
    }
    assert_eq!(complete_once(&server), 200);
    let refused = server.metric("aranet_connections_refused_total{listener=\"http\"}");
    assert!(refused >= 1.0, "refusals counted: {refused}");
}
