//! Golden test of the names the service shows the outside: every Prometheus metric name, type,
//! label name and label value of `/metrics`, every JSON error `code` of a REST answer and every
//! gRPC status a client sees, after traffic that triggers each error class on both protocols.
//! Dashboards and alerts depend on them, so they stay byte-identical through refactors:
//! `ARANET_BLESS=1 cargo test --workspace --test it serve_golden` rewrites
//! `tests/golden/observable-names.txt` when a change is deliberate.
//!
//! Triggered on REST and gRPC: success, invalid_argument (NaN coordinate, too few points),
//! too_large (points over `max_points`; on REST also a body over `max_body_bytes`, while gRPC
//! answers a message over its limit with tonic's OUT_OF_RANGE), not_found (unknown model),
//! unauthenticated (no API key), deadline_exceeded (a 0 ms timeout, expired on arrival), and,
//! in a second short-lived server whose only request waits 3 s in a one-slot queue for company,
//! overloaded (the queue is full) and unavailable (after SIGTERM, while that request drains).
//! Not triggered: internal (needs a model that fails or panics in a worker), and the
//! concurrency-limit flavour of overloaded (the same code and status, but it needs many
//! requests in flight at once, which is timing dependent).

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use crate::serve_support::{Server, client, lower_half, repository, sphere};
use aranet_geometry::cloud::Point;
use aranet_serve::grpc::encode_points;
use aranet_serve::grpc::proto::aranet::completion_service_client::CompletionServiceClient;
use aranet_serve::grpc::proto::aranet::{CompleteRequest, Options};
use reqwest::StatusCode;
use reqwest::blocking::{Client, RequestBuilder};
use serde_json::{Value, json};
use tonic::Code;
use tonic::transport::Channel;

const GOLDEN: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/golden/observable-names.txt"
);
const KEY: &str = "golden-key";
const LIMITS: [&str; 4] = ["--max-body-bytes", "100000", "--max-points", "2000"];

/// 1500 points, the lower half of a sphere.
fn scan() -> Vec<Point> {
    lower_half(&sphere(3000, 120.0, [1500.0, -200.0, 40.0]), -200.0)
}

fn with_nan() -> Vec<Point> {
    let mut points = scan();
    points[3][1] = f32::NAN;
    points
}

fn grpc_request(points: &[Point], model: &str, timeout_ms: Option<u64>) -> CompleteRequest {
    CompleteRequest {
        points: encode_points(points),
        model: model.into(),
        options: timeout_ms.map(|t| Options {
            timeout_ms: Some(t),
            ..Default::default()
        }),
        ..Default::default()
    }
}

/// `message` with the API key in its metadata.
fn authed<T>(message: T) -> tonic::Request<T> {
    let mut r = tonic::Request::new(message);
    let bearer = format!("Bearer {KEY}").parse().unwrap();
    r.metadata_mut().insert("authorization", bearer);
    r
}

/// What the clients saw: `error_code …` and `grpc_status …` lines.
#[derive(Default)]
struct Seen(BTreeSet<String>);

impl Seen {
    /// Sends `request`, checks its status and records the `code` of an error body.
    fn rest(&mut self, request: RequestBuilder, status: StatusCode) {
        let r = request.send().unwrap();
        assert_eq!(r.status(), status, "{}", r.url());
        if !status.is_success() {
            let v: Value = r.json().unwrap();
            let code = v["error"]["code"].as_str();
            let code = code.unwrap_or_else(|| panic!("no error code in {v}"));
            self.0.insert(format!("error_code {code}"));
        }
    }

    /// Checks a gRPC outcome and records its status.
    fn grpc<T>(&mut self, outcome: Result<tonic::Response<T>, tonic::Status>, expected: Code) {
        let code = outcome.map_or_else(|s| s.code(), |_| Code::Ok);
        assert_eq!(code, expected);
        self.0.insert(format!("grpc_status {}", grpc_name(code)));
    }
}

/// The canonical name of a gRPC status code.
fn grpc_name(code: Code) -> &'static str {
    const NAMES: [&str; 17] = [
        "OK",
        "CANCELLED",
        "UNKNOWN",
        "INVALID_ARGUMENT",
        "DEADLINE_EXCEEDED",
        "NOT_FOUND",
        "ALREADY_EXISTS",
        "PERMISSION_DENIED",
        "RESOURCE_EXHAUSTED",
        "FAILED_PRECONDITION",
        "ABORTED",
        "OUT_OF_RANGE",
        "UNIMPLEMENTED",
        "INTERNAL",
        "UNAVAILABLE",
        "DATA_LOSS",
        "UNAUTHENTICATED",
    ];
    NAMES[code as i32 as usize]
}

/// Splits a sample's series `name{k="v",…}` into its name and labels (values still escaped).
fn series(line: &str) -> (&str, Vec<(&str, &str)>) {
    let Some((name, mut rest)) = line.split_once('{') else {
        return (line.split_whitespace().next().unwrap_or(""), Vec::new());
    };
    let mut labels = Vec::new();
    while let Some((key, after)) = rest.split_once("=\"") {
        let mut end = 0;
        let bytes = after.as_bytes();
        while bytes[end] != b'"' {
            end += if bytes[end] == b'\\' { 2 } else { 1 };
        }
        labels.push((key.trim_start_matches(','), &after[..end]));
        rest = &after[end + 1..];
        if rest.starts_with('}') {
            break;
        }
    }
    (name, labels)
}

/// The exposition reduced to its names: `# TYPE` lines and one `name{labels}` line per series
/// (`{}` when it has none), without sample values, `le` labels and the platform's `process_*`
/// metrics.
fn reduce(exposition: &str) -> BTreeSet<String> {
    exposition
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with("# HELP"))
        .filter(|l| !l.starts_with("process_") && !l.starts_with("# TYPE process_"))
        .map(|l| {
            if l.starts_with('#') {
                return l.to_string();
            }
            let (name, labels) = series(l);
            let labels: Vec<String> = labels
                .into_iter()
                .filter(|(k, _)| *k != "le")
                .map(|(k, v)| format!("{k}=\"{v}\""))
                .collect();
            format!("{name}{{{}}}", labels.join(","))
        })
        .collect()
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

/// Every class but overloaded and unavailable, on a server with API keys and small limits;
/// returns its reduced `/metrics`.
fn main_server(seen: &mut Seen) -> BTreeSet<String> {
    let repo = repository();
    let server = Server::start(repo.path(), &LIMITS, &[("ARANET_API_KEYS", KEY)]);
    let mut headers = reqwest::header::HeaderMap::new();
    let bearer = format!("Bearer {KEY}").parse().unwrap();
    headers.insert(reqwest::header::AUTHORIZATION, bearer);
    let c = Client::builder()
        .timeout(Duration::from_secs(60))
        .default_headers(headers)
        .build()
        .unwrap();
    let complete = server.url("/v1/complete");
    let octets = |body: Vec<u8>| {
        c.post(&complete)
            .header("content-type", "application/octet-stream")
            .body(body)
    };
    seen.rest(
        c.post(&complete).json(&json!({"points": scan()})),
        StatusCode::OK,
    );
    let named = c.post(server.url("/v1/models/rail/complete"));
    seen.rest(named.json(&json!({"points": scan()})), StatusCode::OK);
    let bad = StatusCode::BAD_REQUEST;
    seen.rest(octets(encode_points(&with_nan())), bad);
    let few = json!({"points": sphere(63, 1.0, [0.0; 3])});
    seen.rest(c.post(&complete).json(&few), bad);
    seen.rest(octets(vec![0; 120_000]), StatusCode::PAYLOAD_TOO_LARGE);
    let many = encode_points(&sphere(2500, 1.0, [0.0; 3]));
    seen.rest(octets(many), StatusCode::PAYLOAD_TOO_LARGE);
    let absent = c.post(server.url("/v1/models/absent/complete"));
    seen.rest(
        absent.json(&json!({"points": scan()})),
        StatusCode::NOT_FOUND,
    );
    let info = c.get(server.url("/v1/models/absent"));
    seen.rest(info, StatusCode::NOT_FOUND);
    let anonymous = client().post(&complete).json(&json!({"points": scan()}));
    seen.rest(anonymous, StatusCode::UNAUTHORIZED);
    let expired = c.post(&complete).header("x-request-timeout-ms", "0");
    let expired = expired.json(&json!({"points": scan()}));
    seen.rest(expired, StatusCode::GATEWAY_TIMEOUT);

    runtime().block_on(async {
        let mut g = CompletionServiceClient::connect(server.grpc.clone())
            .await
            .unwrap();
        let req =
            |points: &[Point], model: &str, timeout| authed(grpc_request(points, model, timeout));
        seen.grpc(g.complete(req(&scan(), "", None)).await, Code::Ok);
        seen.grpc(g.complete(req(&scan(), "rail", None)).await, Code::Ok);
        let nan = g.complete(req(&with_nan(), "", None)).await;
        seen.grpc(nan, Code::InvalidArgument);
        let few = g.complete(req(&sphere(63, 1.0, [0.0; 3]), "", None)).await;
        seen.grpc(few, Code::InvalidArgument);
        let many = g
            .complete(req(&sphere(2500, 1.0, [0.0; 3]), "", None))
            .await;
        seen.grpc(many, Code::ResourceExhausted);
        // Over the message limit (max_body_bytes plus 64 KiB of envelope): tonic's decoder
        // refuses it before our handler sees it.
        let huge = g
            .complete(req(&sphere(20_000, 1.0, [0.0; 3]), "", None))
            .await;
        seen.grpc(huge, Code::OutOfRange);
        let absent = g.complete(req(&scan(), "absent", None)).await;
        seen.grpc(absent, Code::NotFound);
        let anonymous = g.complete(grpc_request(&scan(), "", None)).await;
        seen.grpc(anonymous, Code::Unauthenticated);
        let expired = g.complete(req(&scan(), "", Some(0))).await;
        seen.grpc(expired, Code::DeadlineExceeded);
    });
    reduce(&server.metrics_text())
}

/// Overloaded and unavailable: one request waits 3 s for company in a one-slot queue, so the
/// queue is full; SIGTERM then drains it. Returns the `aranet_requests_total` series seen
/// while it drains (the rest of this server's exposition depends on when that batch runs).
fn draining_server(seen: &mut Seen) -> BTreeSet<String> {
    let repo = repository();
    let flags = ["--max-queue", "1", "--max-queue-delay-ms", "3000"];
    let mut server = Server::start(repo.path(), &flags, &[]);
    let rt = runtime();
    let mut g = rt.block_on(async {
        CompletionServiceClient::<Channel>::connect(server.grpc.clone())
            .await
            .unwrap()
    });
    let body = json!({"points": scan()});
    let complete = server.url("/v1/complete");
    let names = std::thread::scope(|s| {
        let held = s.spawn(|| {
            client()
                .post(&complete)
                .json(&body)
                .send()
                .unwrap()
                .status()
        });
        let until = Instant::now() + Duration::from_secs(30);
        while !server
            .metrics_text()
            .contains("aranet_queue_depth{model=\"rail\",version=\"1\"} 1")
        {
            assert!(Instant::now() < until, "the first request never queued");
            std::thread::sleep(Duration::from_millis(10));
        }
        seen.rest(
            client().post(&complete).json(&body),
            StatusCode::TOO_MANY_REQUESTS,
        );
        let full = rt.block_on(g.complete(authed(grpc_request(&scan(), "", None))));
        seen.grpc(full, Code::ResourceExhausted);
        server.terminate();
        while client().get(server.url("/readyz")).send().unwrap().status() == StatusCode::OK {
            assert!(Instant::now() < until, "SIGTERM did not start the drain");
            std::thread::sleep(Duration::from_millis(10));
        }
        seen.rest(
            client().get(server.url("/readyz")),
            StatusCode::SERVICE_UNAVAILABLE,
        );
        seen.rest(
            client().post(&complete).json(&body),
            StatusCode::SERVICE_UNAVAILABLE,
        );
        let refused = rt.block_on(g.complete(authed(grpc_request(&scan(), "", None))));
        seen.grpc(refused, Code::Unavailable);
        let names = reduce(&server.metrics_text());
        assert_eq!(
            held.join().unwrap(),
            StatusCode::OK,
            "the queued request drains"
        );
        names
    });
    // Its connection closed, the server has nothing left to wait for.
    drop((g, rt));
    assert_eq!(
        server.wait(Duration::from_secs(20)),
        Some(0),
        "{}",
        server.logs()
    );
    names
        .into_iter()
        .filter(|l| l.starts_with("aranet_requests_total{"))
        .collect()
}

#[test]
fn metric_label_and_error_code_names_match_the_golden_file() {
    let mut seen = Seen::default();
    let mut names = main_server(&mut seen);
    names.extend(draining_server(&mut seen));
    names.extend(seen.0);
    let produced: String = names.iter().map(|l| format!("{l}\n")).collect();
    if std::env::var("ARANET_BLESS").as_deref() == Ok("1") {
        std::fs::create_dir_all(std::path::Path::new(GOLDEN).parent().unwrap()).unwrap();
        std::fs::write(GOLDEN, &produced).unwrap();
        return;
    }
    let golden = std::fs::read_to_string(GOLDEN)
        .unwrap_or_else(|e| panic!("{GOLDEN}: {e} (ARANET_BLESS=1 writes it)"));
    let expected: BTreeSet<&str> = golden.lines().collect();
    let actual: BTreeSet<&str> = produced.lines().collect();
    let missing: Vec<_> = expected
        .difference(&actual)
        .map(|l| format!("- {l}"))
        .collect();
    let extra: Vec<_> = actual
        .difference(&expected)
        .map(|l| format!("+ {l}"))
        .collect();
    assert!(
        missing.is_empty() && extra.is_empty() && golden == produced,
        "observable names differ from {GOLDEN} (or only its layout does; rerun with \
         ARANET_BLESS=1 if the change is deliberate):\nlines missing:\n{}\nlines extra:\n{}\n",
        missing.join("\n"),
        extra.join("\n"),
    );
}
