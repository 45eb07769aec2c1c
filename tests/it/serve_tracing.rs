//! Distributed tracing (D-serve-18) against an OTLP/gRPC receiver the test starts on loopback:
//! a caller's `traceparent` on REST and on gRPC becomes the parent of the `request` span, which
//! has `queue`, `preprocess`, `inference` and `postprocess` children; each batched `forward` is
//! a root span linked to the requests it served; the answer's `traceparent` names the request
//! span. Without an endpoint the caller's `traceparent` comes back unchanged.

use std::collections::HashSet;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use opentelemetry_proto::tonic::collector::trace::v1::trace_service_server::{
    TraceService, TraceServiceServer,
};
use opentelemetry_proto::tonic::collector::trace::v1::{
    ExportTraceServiceRequest, ExportTraceServiceResponse,
};
use opentelemetry_proto::tonic::trace::v1::Span;
use serde_json::json;

use crate::serve_support::{Server, lower_half, repository, sphere};
use aranet_serve::grpc::encode_points;
use aranet_serve::grpc::proto::aranet::CompleteRequest;
use aranet_serve::grpc::proto::aranet::completion_service_client::CompletionServiceClient;

/// The spans exported to the receiver so far.
#[derive(Clone, Default)]
struct Received(Arc<Mutex<Vec<Span>>>);

#[tonic::async_trait]
impl TraceService for Received {
    async fn export(
        &self,
        request: tonic::Request<ExportTraceServiceRequest>,
    ) -> Result<tonic::Response<ExportTraceServiceResponse>, tonic::Status> {
        let mut spans = self.0.lock().unwrap();
        for resource in request.into_inner().resource_spans {
            let service = resource
                .resource
                .iter()
                .flat_map(|r| &r.attributes)
                .find(|a| a.key == "service.name")
                .and_then(|a| a.value.as_ref())
                .map(|v| format!("{:?}", v.value));
            assert!(
                service.as_ref().is_some_and(|s| s.contains("\"aranet\"")),
                "{service:?}"
            );
            spans.extend(resource.scope_spans.into_iter().flat_map(|s| s.spans));
        }
        Ok(tonic::Response::new(ExportTraceServiceResponse::default()))
    }
}

/// An OTLP/gRPC receiver on 127.0.0.1, serving on `runtime` until it is dropped.
fn receiver(runtime: &tokio::runtime::Runtime) -> (String, Received) {
    let received = Received::default();
    let listener = runtime
        .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
        .unwrap();
    let endpoint = format!("http://{}", listener.local_addr().unwrap());
    runtime.spawn(
        tonic::transport::Server::builder()
            .add_service(TraceServiceServer::new(received.clone()))
            .serve_with_incoming(tokio_stream::wrappers::TcpListenerStream::new(listener)),
    );
    (endpoint, received)
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn scan() -> Vec<[f32; 3]> {
    lower_half(&sphere(600, 80.0, [500.0, 20.0, -30.0]), 20.0)
}

/// A caller's trace context: trace `t`, parent span `p`, sampled.
fn traceparent(t: usize, p: usize) -> (String, String, String) {
    let (trace, parent) = (format!("{t:032x}"), format!("{p:016x}"));
    (format!("00-{trace}-{parent}-01"), trace, parent)
}

/// The trace id and span id an answer's `traceparent` names.
fn echoed(header: &str) -> (String, String) {
    let parts: Vec<&str> = header.split('-').collect();
    assert_eq!(
        (parts.len(), parts[0], parts[3]),
        (4, "00", "01"),
        "{header}"
    );
    (parts[1].to_string(), parts[2].to_string())
}

/// REST completion with `traceparent`; the `traceparent` of the answer.
fn rest_complete(server: &Server, traceparent: &str) -> String {
    let r = reqwest::blocking::Client::new()
        .post(server.url("/v1/complete"))
        .header("traceparent", traceparent)
        .json(&json!({ "points": scan() }))
        .send()
        .unwrap();
    assert_eq!(r.status(), reqwest::StatusCode::OK);
    r.headers()["traceparent"].to_str().unwrap().to_string()
}

/// Waits (30 s at most) until the receiver holds the spans `done` accepts.
fn wait_for(received: &Received, server: &Server, done: impl Fn(&[Span]) -> bool) -> Vec<Span> {
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        let spans = received.0.lock().unwrap().clone();
        if done(&spans) {
            return spans;
        }
        assert!(
            Instant::now() < until,
            "{} spans so far: {:?}\n{}",
            spans.len(),
            spans.iter().map(|s| &s.name).collect::<Vec<_>>(),
            server.logs()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Whether `spans` hold the request span `(trace, id)` with parent `parent`, its four children,
/// and a `forward` span linked to it.
fn traced_whole(spans: &[Span], trace: &str, id: &str, parent: &str) -> bool {
    let in_trace = |s: &&Span| hex(&s.trace_id) == trace;
    let request = spans
        .iter()
        .filter(in_trace)
        .any(|s| s.name == "request" && hex(&s.span_id) == id && hex(&s.parent_span_id) == parent);
    let children: HashSet<&str> = spans
        .iter()
        .filter(in_trace)
        .filter(|s| hex(&s.parent_span_id) == id)
        .map(|s| s.name.as_str())
        .collect();
    let linked = spans.iter().any(|s| {
        s.name == "forward"
            && s.parent_span_id.is_empty()
            && s.links
                .iter()
                .any(|l| hex(&l.trace_id) == trace && hex(&l.span_id) == id)
    });
    request
        && ["queue", "preprocess", "inference", "postprocess"]
            .iter()
            .all(|c| children.contains(c))
        && linked
}

#[test]
fn rest_and_grpc_calls_are_traced_from_the_callers_span_to_the_batched_forward() {
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let (endpoint, received) = receiver(&runtime);
    let repo = repository();
    let server = Server::start(
        repo.path(),
        &[
            "--otlp-endpoint",
            &endpoint,
            "--max-batch",
            "4",
            "--max-queue-delay-ms",
            "2000",
            "--workers",
            "1",
        ],
        &[("OTEL_BSP_SCHEDULE_DELAY", "100")],
    );

    // Four concurrent REST calls, each in its own trace, fill one batch of four.
    let calls: Vec<_> = (1..=4).map(|i| traceparent(i, 100 + i)).collect();
    let answers: Vec<String> = std::thread::scope(|s| {
        let handles: Vec<_> = calls
            .iter()
            .map(|(header, _, _)| s.spawn(|| rest_complete(&server, header)))
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let mut ids = Vec::new();
    for ((_, trace, parent), answer) in calls.iter().zip(&answers) {
        let (echoed_trace, id) = echoed(answer);
        assert_eq!(
            &echoed_trace, trace,
            "the answer stays in the caller's trace"
        );
        assert_ne!(&id, parent, "the answer names our request span");
        ids.push(id);
    }
    let spans = wait_for(&received, &server, |spans| {
        calls
            .iter()
            .zip(&ids)
            .all(|((_, t, p), id)| traced_whole(spans, t, id, p))
    });
    let forward = spans
        .iter()
        .find(|s| s.name == "forward" && s.links.len() == 4)
        .expect("one forward served all four");
    let linked: HashSet<String> = forward.links.iter().map(|l| hex(&l.span_id)).collect();
    assert_eq!(linked, ids.iter().cloned().collect::<HashSet<_>>());

    // gRPC: the trace context travels in metadata and comes back in the initial metadata.
    let (header, trace, parent) = traceparent(5, 105);
    let answer = runtime.block_on(async {
        let mut client = CompletionServiceClient::connect(server.grpc.clone())
            .await
            .unwrap();
        let mut request = tonic::Request::new(CompleteRequest {
            points: encode_points(&scan()),
            ..Default::default()
        });
        request
            .metadata_mut()
            .insert("traceparent", header.parse().unwrap());
        let response = client.complete(request).await.unwrap();
        response
            .metadata()
            .get("traceparent")
            .unwrap()
            .to_str()
            .unwrap()
            .to_string()
    });
    let (echoed_trace, id) = echoed(&answer);
    assert_eq!(echoed_trace, trace);
    wait_for(&received, &server, |spans| {
        traced_whole(spans, &trace, &id, &parent)
    });
}

#[test]
fn without_an_endpoint_the_callers_traceparent_comes_back_unchanged() {
    let repo = repository();
    let server = Server::start(repo.path(), &[], &[]);
    let (header, _, _) = traceparent(7, 107);
    assert_eq!(rest_complete(&server, &header), header);
    let r = reqwest::blocking::get(server.url("/healthz")).unwrap();
    assert!(r.headers().get("traceparent").is_none());
}
