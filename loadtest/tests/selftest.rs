//! Self-test of the generator against a tiny HTTP server on 127.0.0.1 started inside the test
//! (a test of the load generator, not of aranet): counts, codes, bounds and report files.

use aranet_loadtest::endpoint::Endpoint;
use aranet_loadtest::payload::{Encoding, Payload};
use aranet_loadtest::report::{FILES, Report, StepSummary};
use aranet_loadtest::rest::RestTarget;
use aranet_loadtest::schedule::{Limits, Schedule, run_step, run_steps};
use aranet_loadtest::server_metrics::MetricsProbe;
use bytes::Bytes;
use http_body_util::{BodyExt, Full};
use hyper::{Request, Response, StatusCode};
use std::convert::Infallible;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// What the stub server saw.
#[derive(Default)]
struct Seen {
    requests: AtomicU64,
    bad: AtomicU64,
}

/// Serves on an ephemeral loopback port: every POST with the expected body length is answered
/// 200 after `delay`, except every `reject_every`-th, answered 429; `GET /metrics` answers a
/// batch-size histogram counting each POST so far as a batch of one with 2 ms of inference and
/// 10 ms of process CPU; anything else 400.
async fn stub(expect_len: usize, delay: Duration, reject_every: u64) -> (String, Arc<Seen>) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    let seen = Arc::new(Seen::default());
    let state = Arc::clone(&seen);
    tokio::spawn(async move {
        loop {
            let (stream, _) = listener.accept().await.unwrap();
            let state = Arc::clone(&state);
            let service = hyper::service::service_fn(move |req: Request<hyper::body::Incoming>| {
                let state = Arc::clone(&state);
                async move {
                    if req.method() == hyper::Method::GET && req.uri().path() == "/metrics" {
                        let n = state.requests.load(Ordering::SeqCst);
                        let text = format!(
                            "aranet_batch_size_bucket{{model=\"m\",le=\"1\"}} {n}\n\
                             aranet_batch_size_bucket{{model=\"m\",le=\"+Inf\"}} {n}\n\
                             aranet_batch_size_sum{{model=\"m\"}} {n}\n\
                             aranet_batch_size_count{{model=\"m\"}} {n}\n\
                             aranet_inference_duration_seconds_sum{{model=\"m\"}} {}\n\
                             aranet_inference_duration_seconds_count{{model=\"m\"}} {n}\n\
                             process_cpu_seconds_total {}\n\
                             process_resident_memory_bytes 2097152\n",
                            n as f64 * 0.002,
                            n as f64 * 0.01
                        );
                        return Ok::<_, Infallible>(Response::new(Full::new(Bytes::from(text))));
                    }
                    let ok_shape = req.method() == hyper::Method::POST
                        && req.uri().path() == "/v1/complete"
                        && req.headers()["content-type"] == "application/octet-stream";
                    let body = req.into_body().collect().await.unwrap().to_bytes();
                    let n = state.requests.fetch_add(1, Ordering::SeqCst) + 1;
                    let status = if !ok_shape || body.len() != expect_len {
                        state.bad.fetch_add(1, Ordering::SeqCst);
                        StatusCode::BAD_REQUEST
                    } else if n % reject_every == 0 {
                        StatusCode::TOO_MANY_REQUESTS
                    } else {
                        tokio::time::sleep(delay).await;
                        StatusCode::OK
                    };
                    let mut resp = Response::new(Full::new(Bytes::from_static(b"{\"points\":[]}")));
                    *resp.status_mut() = status;
                    Ok::<_, Infallible>(resp)
                }
            });
            tokio::spawn(async move {
                let io = hyper_util::rt::TokioIo::new(stream);
                let _ = hyper::server::conn::http1::Builder::new()
                    .serve_connection(io, service)
                    .await;
            });
        }
    });
    (url, seen)
}

fn rest(url: &str, points: usize) -> Arc<RestTarget> {
    let payload = Payload::synthetic(points, Encoding::F32le);
    Arc::new(RestTarget::new(&Endpoint::parse(url).unwrap(), "/v1/complete", payload).unwrap())
}

#[tokio::test]
async fn every_scheduled_request_reaches_the_server_and_is_counted_by_code() {
    let (url, seen) = stub(64 * 12, Duration::from_millis(5), 4).await;
    let limits = Limits::new(Duration::from_millis(500), 1000, Duration::from_secs(5), 64).unwrap();
    let r = run_step(rest(&url, 64), Schedule::new(80.0).unwrap(), limits).await;
    assert_eq!(r.scheduled, 40);
    assert_eq!(seen.requests.load(Ordering::SeqCst), 40);
    assert_eq!(
        seen.bad.load(Ordering::SeqCst),
        0,
        "generator sent malformed requests"
    );
    assert_eq!(r.codes.get("200"), Some(&30));
    assert_eq!(r.codes.get("429"), Some(&10));
    assert_eq!(r.ok(), 30);
    // Successes took at least the server's 5 ms; latency runs from the intended send time.
    assert!(r.latency_us.min() >= 5000, "min {} us", r.latency_us.min());
    assert!(r.elapsed >= Duration::from_millis(480), "{:?}", r.elapsed);
}

#[tokio::test]
async fn request_count_bounds_a_long_step() {
    let (url, seen) = stub(64 * 12, Duration::ZERO, u64::MAX).await;
    let limits = Limits::new(Duration::from_secs(600), 7, Duration::from_secs(5), 64).unwrap();
    let begun = Instant::now();
    let r = run_step(rest(&url, 64), Schedule::new(100.0).unwrap(), limits).await;
    assert!(
        begun.elapsed() < Duration::from_secs(3),
        "{:?}",
        begun.elapsed()
    );
    assert_eq!((r.scheduled, r.ok()), (7, 7));
    assert_eq!(seen.requests.load(Ordering::SeqCst), 7);
}

#[tokio::test]
async fn a_refused_connection_is_an_error_not_a_hang() {
    // Bind then drop: nothing listens on the port any more.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let limits = Limits::new(Duration::from_millis(100), 100, Duration::from_secs(2), 8).unwrap();
    let r = run_step(
        rest(&format!("http://127.0.0.1:{port}"), 64),
        Schedule::new(50.0).unwrap(),
        limits,
    )
    .await;
    assert_eq!(r.codes.get("connect"), Some(&5));
    assert_eq!(r.ok(), 0);
}

#[tokio::test]
async fn a_stepped_run_writes_json_markdown_and_png() {
    let (url, _) = stub(100 * 12, Duration::from_millis(2), u64::MAX).await;
    let limits = Limits::new(Duration::from_millis(300), 1000, Duration::from_secs(5), 64).unwrap();
    let probe = MetricsProbe::new(&format!("{url}/metrics")).unwrap();
    let steps = run_steps(rest(&url, 100), &[20.0, 40.0, 60.0], limits, Some(&probe))
        .await
        .unwrap();
    let report = Report {
        target: format!("rest {url}/v1/complete"),
        content_type: "application/octet-stream".into(),
        body_bytes: 1200,
        limits: limits.into(),
        steps: steps.iter().map(StepSummary::from).collect(),
    };
    let dir = tempfile::tempdir().unwrap();
    let paths = report.write(dir.path()).unwrap();
    assert_eq!(paths.len(), FILES.len());
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&paths[0]).unwrap()).unwrap();
    let scheduled: Vec<u64> = json["steps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["scheduled"].as_u64().unwrap())
        .collect();
    assert_eq!(scheduled, [6, 12, 18]);
    assert!(json["steps"][2]["latency_ms"]["p99"].as_f64().unwrap() >= 2.0);
    // The server's metrics, scraped around each step, saw exactly that step's requests.
    for (step, n) in json["steps"].as_array().unwrap().iter().zip([6, 12, 18]) {
        let server = &step["server"];
        assert_eq!(server["batches"], n, "{server}");
        assert_eq!(server["mean_batch_size"], 1.0);
        assert_eq!(server["batch_sizes"][0]["batches"], n);
        assert_eq!(server["rss_mib"], 2.0);
        assert!((server["cpu_s"].as_f64().unwrap() - 0.01 * n as f64).abs() < 1e-9);
        assert!((server["mean_stage_ms"][2].as_f64().unwrap() - 2.0).abs() < 1e-9);
        assert!(server["mean_stage_ms"][0].is_null());
    }
    let md = std::fs::read_to_string(&paths[1]).unwrap();
    assert_eq!(
        md.lines().filter(|l| l.starts_with("| 40 |")).count(),
        2,
        "one row per table: {md}"
    );
    assert!(
        md.contains("| 40 | 12 | 1.00 | 1: 100 % | – | 2.0 | 10.0 | 2 |"),
        "{md}"
    );
    let png = std::fs::read(&paths[2]).unwrap();
    assert_eq!(&png[1..4], b"PNG");
}

#[test]
fn non_loopback_targets_never_get_a_target() {
    assert!(Endpoint::parse("http://192.168.0.10:8080").is_err());
    assert!(Endpoint::parse("http://[2001:db8::1]:8080").is_err());
    assert!(MetricsProbe::new("http://10.0.0.1:8080/metrics").is_err());
    assert!(MetricsProbe::new("https://127.0.0.1:8080/metrics").is_err());
}
