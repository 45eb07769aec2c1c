//! The memory budget of the real server (docs/operations.md "Memory"): bursts of oversized
//! bodies and of many concurrent large bodies, over REST and gRPC, keep the peak resident size
//! within the idle baseline plus the budget plus a stated slack, while normal requests are
//! answered throughout; refusals come before the bodies are read.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::serve_support::{Server, client, lower_half, repository, sphere};
use aranet_serve::grpc::encode_points;
use aranet_serve::grpc::proto::aranet::completion_service_client::CompletionServiceClient;
use aranet_serve::grpc::proto::aranet::{CompleteRequest, ScanChunk, stream_result};
use serde_json::json;
use tokio_stream::StreamExt;

const MIB: u64 = 1 << 20;
/// The budget of these servers.
const BUDGET: u64 = 64 * MIB;
/// What the resident size may pass `idle + BUDGET` by: allocator pages of the few threads
/// that allocate (≈ 16 MiB), code and data first touched by the refusal paths (≈ 8 MiB),
/// connection buffers and queued model inputs (≈ 2 MiB), the error of the per-point charge on
/// the admitted clouds (≈ 14 MiB), rounding (≈ 8 MiB).
const SLACK: u64 = 48 * MIB;

/// The server's resident size now (`VmRSS`), in bytes.
fn rss(server: &Server) -> u64 {
    proc_status(server, "VmRSS:")
}

fn proc_status(server: &Server, key: &str) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{}/status", server.pid())).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix(key))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .expect("a size in /proc/PID/status")
        * 1024
}

/// Restarts the server's peak resident size (`VmHWM`) from its current size.
fn reset_peak(server: &Server) {
    std::fs::write(format!("/proc/{}/clear_refs", server.pid()), "5").unwrap();
}

/// Waits up to 5 s for every reservation to be given back.
fn reserved_returns_to_zero(server: &Server) {
    let until = Instant::now() + Duration::from_secs(5);
    loop {
        let reserved = server.metric("aranet_memory_reserved_bytes");
        if reserved == 0.0 {
            return;
        }
        assert!(Instant::now() < until, "{reserved} bytes still reserved");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Sends normal completions one after another until `stop`; returns every status.
fn normal_traffic(server: &Server, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<Vec<u16>> {
    let url = server.url("/v1/complete");
    std::thread::spawn(move || {
        let scan = lower_half(&sphere(400, 50.0, [0.0; 3]), 0.0);
        let body = json!({ "points": scan }).to_string();
        let c = client();
        let mut statuses = Vec::new();
        while !stop.load(Ordering::Relaxed) {
            let r = c
                .post(&url)
                .header("content-type", "application/json")
                .body(body.clone())
                .send();
            statuses.push(r.map_or(0, |r| r.status().as_u16()));
            std::thread::sleep(Duration::from_millis(20));
        }
        statuses
    })
}

/// The status line of an HTTP/1 answer to `head` followed by `prefix` of its body, read
/// within `limit` (the rest of the body is never sent).
fn status_of_head(addr: &str, head: &str, prefix: &[u8], limit: Duration) -> String {
    let mut s = TcpStream::connect(addr).unwrap();
    s.write_all(head.as_bytes()).unwrap();
    s.write_all(prefix).unwrap();
    s.set_read_timeout(Some(limit)).unwrap();
    let mut got = Vec::new();
    let mut buf = [0u8; 1024];
    while !got.windows(2).any(|w| w == b"\r\n") {
        match s.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => got.extend_from_slice(&buf[..n]),
        }
    }
    let text = String::from_utf8_lossy(&got);
    text.lines().next().unwrap_or("").to_string()
}

fn json_points(n: usize) -> Vec<u8> {
    let points: Vec<[f32; 3]> = sphere(n, 50.0, [0.0; 3]);
    json!({ "points": points }).to_string().into_bytes()
}

fn start(repo: &std::path::Path) -> Server {
    let budget = BUDGET.to_string();
    let server = Server::start(
        repo,
        &[
            "--memory-budget-bytes",
            &budget,
            "--max-body-bytes",
            "16777216",
            "--max-points",
            "200000",
            "--memory-wait-ms",
            "50",
            "--body-read-timeout-ms",
            "3000",
        ],
        &[],
    );
    let scan = lower_half(&sphere(400, 50.0, [0.0; 3]), 0.0);
    let warm = server.post_json("/v1/complete", &json!({ "points": scan }));
    assert!(warm["points"].is_array(), "{warm}");
    assert_eq!(server.metric("aranet_memory_budget_bytes"), BUDGET as f64);
    std::thread::sleep(Duration::from_millis(300));
    server
}

#[test]
fn rest_bursts_stay_within_the_budget_while_normal_requests_are_answered() {
    let repo = repository();
    let server = start(repo.path());
    let idle = rss(&server);
    reset_peak(&server);
    let stop = Arc::new(AtomicBool::new(false));
    let traffic = normal_traffic(&server, Arc::clone(&stop));
    let addr = server.base.trim_start_matches("http://").to_string();

    // Oversized: a declared 64 MiB body is refused with 413 before it is read.
    let head = |len: u64| {
        format!(
            "POST /v1/complete HTTP/1.1\r\nhost: x\r\ncontent-type: application/octet-stream\r\n\
             content-length: {len}\r\n\r\n"
        )
    };
    let oversized: Vec<_> = (0..16)
        .map(|_| {
            let (addr, head) = (addr.clone(), head(64 * MIB));
            std::thread::spawn(move || {
                status_of_head(&addr, &head, &[0u8; 100], Duration::from_secs(2))
            })
        })
        .collect();
    for t in oversized {
        let line = t.join().unwrap();
        assert!(line.starts_with("HTTP/1.1 413"), "{line:?}");
    }

    // Declared, never sent: three 15 MiB heads hold 45 MiB while they trickle; a fourth large
    // one finds no room within its wait and is refused with 429, before its body is read.
    let holders: Vec<TcpStream> = (0..3)
        .map(|_| {
            let mut s = TcpStream::connect(&addr).unwrap();
            s.write_all(head(15 * MIB).as_bytes()).unwrap();
            s
        })
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    let reserved = server.metric("aranet_memory_reserved_bytes");
    assert!(reserved >= (45 * MIB) as f64, "{reserved}");
    let line = status_of_head(&addr, &head(15 * MIB), &[], Duration::from_secs(2));
    assert!(line.starts_with("HTTP/1.1 429"), "{line:?}");
    drop(holders);

    // Many concurrent large bodies: 12 over the point limit (refused with 413 once the
    // count passes it, or 429), 6 within it (answered, or 429).
    let over = Arc::new(json_points(250_000));
    let within = Arc::new(json_points(150_000));
    let sent: Vec<_> = (0..18)
        .map(|i| {
            let body = if i % 3 == 2 { &within } else { &over };
            let (body, url) = (Arc::clone(body), server.url("/v1/complete"));
            std::thread::spawn(move || {
                let r = client()
                    .post(url)
                    .header("content-type", "application/json")
                    .body(body.as_ref().clone())
                    .send()
                    .unwrap();
                (i % 3 == 2, r.status().as_u16())
            })
        })
        .collect();
    let mut refused_full = 0;
    for t in sent {
        let (valid, status) = t.join().unwrap();
        match (valid, status) {
            (_, 429) => refused_full += 1,
            (true, 200) | (false, 413) => {}
            other => panic!("{other:?}"),
        }
    }
    stop.store(true, Ordering::Relaxed);
    let statuses = traffic.join().unwrap();
    assert!(statuses.len() >= 5, "{statuses:?}");
    assert!(statuses.iter().all(|&s| s == 200), "{statuses:?}");

    let full = after_burst(&server, idle, "rest");
    // Every 429 here is the budget's: the fourth head's and those of the burst.
    assert!(full as usize > refused_full, "{full} < {refused_full} + 1");
}

/// A gRPC client of the server at `addr` that sends and takes messages of up to 64 MiB.
async fn grpc_client(addr: String) -> CompletionServiceClient<tonic::transport::Channel> {
    CompletionServiceClient::connect(addr)
        .await
        .unwrap()
        .max_decoding_message_size(64 << 20)
        .max_encoding_message_size(64 << 20)
}

/// After a burst: the peak resident size within idle + budget + slack, and every reservation
/// given back (within 5 s). Returns the budget's `full` refusals on `protocol`.
fn after_burst(server: &Server, idle: u64, protocol: &str) -> f64 {
    let peak = proc_status(server, "VmHWM:");
    eprintln!(
        "idle {} MiB, peak {} MiB, budget {} MiB",
        idle / MIB,
        peak / MIB,
        BUDGET / MIB
    );
    assert!(
        peak <= idle + BUDGET + SLACK,
        "peak {} MiB over idle {} MiB + budget + slack",
        peak / MIB,
        idle / MIB
    );
    reserved_returns_to_zero(server);
    server.metric(&format!(
        "aranet_memory_refusals_total{{protocol=\"{protocol}\",reason=\"full\"}}"
    ))
}

/// Runs `burst` (given the gRPC address) against a fresh budgeted server and checks the
/// peak resident size, that every reservation is given back, and that the budget refused
/// something on gRPC.
fn grpc_burst<F: Future<Output = ()>>(burst: impl FnOnce(String) -> F) {
    let repo = repository();
    let server = start(repo.path());
    let idle = rss(&server);
    reset_peak(&server);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(burst(server.grpc.clone()));
    let full = after_burst(&server, idle, "grpc");
    assert!(full >= 1.0, "{full}");
}

fn small_scan() -> Vec<u8> {
    encode_points(&lower_half(&sphere(400, 50.0, [0.0; 3]), 0.0))
}

#[test]
fn concurrent_large_grpc_calls_are_held_to_the_budget() {
    grpc_burst(|grpc| async move {
        let client = grpc_client(grpc).await;
        let large = encode_points(&sphere(150_000, 50.0, [0.0; 3]));
        // 12 large unary calls (150,000 points: a 1.8 MB message charged twice and its
        // cloud) at once, beside 4 small ones.
        let mut calls = tokio::task::JoinSet::new();
        for i in 0..16 {
            let mut c = client.clone();
            let points = if i % 4 == 3 {
                small_scan()
            } else {
                large.clone()
            };
            calls.spawn(async move {
                let r = c
                    .complete(CompleteRequest {
                        points,
                        ..Default::default()
                    })
                    .await;
                (i % 4 == 3, r.map(|_| ()))
            });
        }
        let mut exhausted = 0;
        while let Some(done) = calls.join_next().await {
            match done.unwrap() {
                (_, Ok(())) => {}
                (false, Err(s)) if s.code() == tonic::Code::ResourceExhausted => {
                    assert!(s.metadata().get("retry-after").is_some(), "{s:?}");
                    exhausted += 1;
                }
                (small, Err(s)) => panic!("small {small}: {s:?}"),
            }
        }
        assert!(exhausted >= 1, "no large call was refused");
    });
}

#[test]
fn stream_scans_over_the_budget_are_refused_and_the_stream_goes_on() {
    grpc_burst(|grpc| async move {
        let mut client = grpc_client(grpc).await;
        // 24 scans of 3 MiB each held open (72 MiB, beside the 6 MiB its largest message
        // holds): the scans that do not fit are refused one by one as `overloaded`, the
        // stream goes on, and a small scan after them is completed.
        let mut chunks: Vec<ScanChunk> = (0..24)
            .map(|i| ScanChunk {
                scan_id: format!("big-{i}"),
                points: vec![0; 3 << 20],
                ..Default::default()
            })
            .collect();
        chunks.push(ScanChunk {
            scan_id: "small".into(),
            points: small_scan(),
            last: true,
            ..Default::default()
        });
        let mut results = client
            .complete_stream(tokio_stream::iter(chunks))
            .await
            .unwrap()
            .into_inner();
        let (mut refused, mut completed) = (0, false);
        while let Some(r) = results.next().await {
            let r = r.unwrap();
            match r.outcome.unwrap() {
                stream_result::Outcome::Completion(_) => completed = r.scan_id == "small",
                stream_result::Outcome::Error(e) => {
                    assert!(r.scan_id.starts_with("big-"), "{}: {e:?}", r.scan_id);
                    if e.error_code == "overloaded" {
                        refused += 1;
                    }
                }
            }
        }
        assert!(
            refused >= 1 && completed,
            "refused {refused}, small {completed}"
        );
    });
}
