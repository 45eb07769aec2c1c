//! gRPC integration tests against the real `aranet serve` binary on 127.0.0.1, with tonic
//! clients generated from our protos: unary completion (equal to the REST answer), model
//! listing, the error table, the bidirectional stream, health and reflection.

use std::time::Duration;

use crate::serve_support::{Server, lower_half, repository, sphere};
use aranet_geometry::cloud::Point;
use aranet_serve::grpc::proto::aranet::completion_service_client::CompletionServiceClient;
use aranet_serve::grpc::proto::aranet::{
    CompleteRequest, ListModelsRequest, Options, ScanChunk, StreamResult, stream_result,
};
use aranet_serve::grpc::{decode_points, encode_points};
use serde_json::json;
use tokio_stream::StreamExt;
use tonic::Code;
use tonic::transport::Channel;

const CENTRE: [f32; 3] = [1500.0, -200.0, 40.0];
const RADIUS: f32 = 120.0;

fn scan() -> Vec<Point> {
    lower_half(&sphere(3000, RADIUS, CENTRE), CENTRE[1])
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

async fn connect(server: &Server) -> CompletionServiceClient<Channel> {
    CompletionServiceClient::connect(server.grpc.clone())
        .await
        .expect("connect to the gRPC port")
}

fn request(points: &[Point]) -> CompleteRequest {
    CompleteRequest {
        points: encode_points(points),
        ..Default::default()
    }
}

#[test]
fn unary_completion_equals_the_rest_answer_and_models_are_listed() {
    let repo = repository();
    let server = Server::start(repo.path(), &[], &[]);
    let rest = server.post_json("/v1/complete", &json!({ "points": scan() }));
    let rest_filtered = server.post_json(
        "/v1/complete",
        &json!({ "points": scan(), "options": { "surface_k": 20.0 } }),
    );
    runtime().block_on(async {
        let mut c = connect(&server).await;
        let mut req = tonic::Request::new(request(&scan()));
        req.metadata_mut()
            .insert("x-request-id", "grpc-test-1".parse().unwrap());
        let response = c.complete(req).await.unwrap();
        assert_eq!(
            response.metadata().get("x-request-id").unwrap(),
            "grpc-test-1"
        );
        let r = response.into_inner();
        assert_eq!(r.model, "rail");
        assert_eq!(r.request_id, "grpc-test-1");
        let points = decode_points(&r.points, "points").unwrap();
        let predicted = decode_points(&r.predicted, "predicted").unwrap();
        assert_eq!(points.len(), scan().len() + 512);
        assert_eq!(predicted.len(), 512);
        assert_eq!(r.source.len(), points.len());
        assert_eq!(r.source.iter().filter(|&&s| s == 1).count(), 512);
        let rest_predicted: Vec<Point> = serde_json::from_value(rest["predicted"].clone()).unwrap();
        assert_eq!(predicted, rest_predicted, "gRPC and REST answers differ");
        let q = r.quality.unwrap();
        assert_eq!(q.basis, "reference_free");
        assert!(q.reference.is_none());
        assert!(q.seam_gap.is_finite() && q.density_cv > 0.0);
        let t = r.timing_ms.unwrap();
        assert!(t.total >= t.inference && t.inference > 0.0, "{t:?}");
        assert_eq!(r.sampling.unwrap().model_points, 256);

        let with_reference = CompleteRequest {
            reference: encode_points(&sphere(3000, RADIUS, CENTRE)),
            ..request(&scan())
        };
        let r = c.complete(with_reference).await.unwrap().into_inner();
        let q = r.quality.unwrap();
        assert_eq!(q.basis, "reference");
        assert!(q.reference.unwrap().gt_to_pre > 0.0);

        // The surface filter: the same points and counts as REST with the same option.
        let filtered = CompleteRequest {
            options: Some(Options {
                surface_k: Some(20.0),
                ..Default::default()
            }),
            ..request(&scan())
        };
        let r = c.complete(filtered).await.unwrap().into_inner();
        let s = r.quality.unwrap().surface.unwrap();
        assert_eq!(s.k, 20.0);
        assert_eq!(
            json!({"k": s.k, "kept": s.kept, "dropped": s.dropped}),
            rest_filtered["quality"]["surface"]
        );
        assert!(s.kept < 512 && s.kept + s.dropped == 512, "{s:?}");
        let predicted = decode_points(&r.predicted, "predicted").unwrap();
        assert_eq!(predicted.len() as u64, s.kept);
        assert_eq!(
            predicted,
            serde_json::from_value::<Vec<Point>>(rest_filtered["predicted"].clone()).unwrap()
        );
        assert_eq!(r.source.iter().filter(|&&b| b == 1).count() as u64, s.kept);

        let models = c
            .list_models(ListModelsRequest {})
            .await
            .unwrap()
            .into_inner();
        assert_eq!(models.models.len(), 1);
        let m = &models.models[0];
        assert_eq!(
            (m.name.as_str(), m.arch.as_str()),
            ("rail", "aranet-compact")
        );
        assert_eq!(m.input_points, [256, 128, 64]);
        assert_eq!((m.output_points, m.default), (512, true));
        assert_eq!(m.input_mode, "resample");
    });
}

#[test]
fn every_error_class_has_its_grpc_status_and_the_server_keeps_serving() {
    let repo = repository();
    let server = Server::start(
        repo.path(),
        &["--max-body-bytes", "400000", "--max-points", "20000"],
        &[],
    );
    runtime().block_on(async {
        let mut c = connect(&server).await;
        let code_of = |r: Result<tonic::Response<_>, tonic::Status>| match r {
            Ok(_) => Code::Ok,
            Err(s) => {
                assert!(!s.message().is_empty());
                s.code()
            }
        };
        let mut ragged = request(&scan());
        ragged.points.pop();
        assert_eq!(code_of(c.complete(ragged).await), Code::InvalidArgument);
        let mut nan = scan();
        nan[3][1] = f32::NAN;
        assert_eq!(
            code_of(c.complete(request(&nan)).await),
            Code::InvalidArgument
        );
        let few = sphere(63, 1.0, [0.0; 3]);
        assert_eq!(
            code_of(c.complete(request(&few)).await),
            Code::InvalidArgument
        );
        let bad_option = CompleteRequest {
            options: Some(Options {
                sampling: "best".into(),
                ..Default::default()
            }),
            ..request(&scan())
        };
        assert_eq!(code_of(c.complete(bad_option).await), Code::InvalidArgument);

        let many = sphere(25_000, 1.0, [0.0; 3]);
        assert_eq!(
            code_of(c.complete(request(&many[..24_000])).await),
            Code::ResourceExhausted
        );
        let unknown = CompleteRequest {
            model: "absent".into(),
            ..request(&scan())
        };
        assert_eq!(code_of(c.complete(unknown).await), Code::NotFound);
        let expired = CompleteRequest {
            options: Some(Options {
                timeout_ms: Some(0),
                ..Default::default()
            }),
            ..request(&scan())
        };
        assert_eq!(code_of(c.complete(expired).await), Code::DeadlineExceeded);
        // `grpc-timeout` from a client that leaves the deadline to the server.
        let connector = hyper_util::client::legacy::connect::HttpConnector::new();
        let http2 =
            hyper_util::client::legacy::Client::builder(hyper_util::rt::TokioExecutor::new())
                .http2_only(true)
                .build(connector);
        let mut plain = CompletionServiceClient::with_origin(http2, server.grpc.parse().unwrap());
        let mut short = tonic::Request::new(request(&scan()));
        short.set_timeout(Duration::from_micros(1));
        assert_eq!(code_of(plain.complete(short).await), Code::DeadlineExceeded);
        let mut ample = tonic::Request::new(request(&scan()));
        ample.set_timeout(Duration::from_secs(30));
        assert_eq!(code_of(plain.complete(ample).await), Code::Ok);

        assert_eq!(code_of(c.complete(request(&scan())).await), Code::Ok);
    });
}

#[test]
fn api_keys_guard_grpc_calls_but_not_health() {
    let repo = repository();
    let server = Server::start(repo.path(), &[], &[("ARANET_API_KEYS", "k1")]);
    runtime().block_on(async {
        let mut c = connect(&server).await;
        let err = c.list_models(ListModelsRequest {}).await.unwrap_err();
        assert_eq!(err.code(), Code::Unauthenticated);
        let mut wrong = tonic::Request::new(ListModelsRequest {});
        wrong
            .metadata_mut()
            .insert("authorization", "Bearer k2".parse().unwrap());
        assert_eq!(
            c.list_models(wrong).await.unwrap_err().code(),
            Code::Unauthenticated
        );
        let mut right = tonic::Request::new(ListModelsRequest {});
        right
            .metadata_mut()
            .insert("authorization", "Bearer k1".parse().unwrap());
        assert_eq!(
            c.list_models(right)
                .await
                .unwrap()
                .into_inner()
                .models
                .len(),
            1
        );

        let channel = Channel::from_shared(server.grpc.clone())
            .unwrap()
            .connect()
            .await
            .unwrap();
        let mut health = tonic_health::pb::health_client::HealthClient::new(channel);
        let status = health
            .check(tonic_health::pb::HealthCheckRequest {
                service: "aranet.v1.CompletionService".into(),
            })
            .await
            .unwrap()
            .into_inner()
            .status;
        assert_eq!(
            status,
            tonic_health::pb::health_check_response::ServingStatus::Serving as i32
        );
    });
}

/// The services a reflection client of protocol version `$v` (`v1`, `v1alpha`) lists.
macro_rules! reflected_services {
    ($v:ident, $channel:expr) => {{
        use tonic_reflection::pb::$v::ServerReflectionRequest;
        use tonic_reflection::pb::$v::server_reflection_client::ServerReflectionClient;
        use tonic_reflection::pb::$v::server_reflection_request::MessageRequest;
        use tonic_reflection::pb::$v::server_reflection_response::MessageResponse;
        let request = ServerReflectionRequest {
            host: String::new(),
            message_request: Some(MessageRequest::ListServices(String::new())),
        };
        let mut answers = ServerReflectionClient::new($channel)
            .server_reflection_info(tokio_stream::once(request))
            .await
            .unwrap()
            .into_inner();
        let answer = answers.next().await.unwrap().unwrap();
        let Some(MessageResponse::ListServicesResponse(list)) = answer.message_response else {
            panic!("unexpected reflection answer {answer:?}");
        };
        list.service
            .into_iter()
            .map(|s| s.name)
            .collect::<Vec<String>>()
    }};
}

#[test]
fn reflection_lists_our_services_in_v1_and_v1alpha() {
    let repo = repository();
    let server = Server::start(repo.path(), &[], &[]);
    runtime().block_on(async {
        let channel = Channel::from_shared(server.grpc.clone())
            .unwrap()
            .connect()
            .await
            .unwrap();
        let v1 = reflected_services!(v1, channel.clone());
        let v1alpha = reflected_services!(v1alpha, channel);
        for names in [&v1, &v1alpha] {
            for expected in [
                "aranet.v1.CompletionService",
                "inference.GRPCInferenceService",
                "grpc.health.v1.Health",
            ] {
                assert!(names.iter().any(|n| n == expected), "{names:?}");
            }
        }
        // The same services, each version naming its own reflection service.
        let others = |names: &[String]| -> Vec<String> {
            names
                .iter()
                .filter(|n| !n.starts_with("grpc.reflection."))
                .cloned()
                .collect()
        };
        assert_eq!(others(&v1), others(&v1alpha));
        assert!(
            v1alpha
                .iter()
                .any(|n| n == "grpc.reflection.v1alpha.ServerReflection")
        );
    });
}

/// The next result of a stream, within 60 s.
async fn next(results: &mut tonic::Streaming<StreamResult>) -> StreamResult {
    tokio::time::timeout(Duration::from_secs(60), results.next())
        .await
        .expect("a result within 60 s")
        .expect("the stream is open")
        .expect("no stream error")
}

/// Splits a scan into chunks of `per` points, the last one flagged.
fn chunks(scan_id: &str, points: &[Point], per: usize) -> Vec<ScanChunk> {
    let parts: Vec<&[Point]> = points.chunks(per).collect();
    let n = parts.len();
    parts
        .into_iter()
        .enumerate()
        .map(|(i, part)| ScanChunk {
            scan_id: scan_id.into(),
            points: encode_points(part),
            last: i + 1 == n,
            ..Default::default()
        })
        .collect()
}

#[test]
fn the_stream_assembles_chunked_scans_and_answers_each_as_soon_as_it_is_done() {
    let repo = repository();
    let server = Server::start(repo.path(), &[], &[]);
    runtime().block_on(async {
        let mut c = connect(&server).await;
        let (tx, rx) = tokio::sync::mpsc::channel::<ScanChunk>(16);
        let mut results = c
            .complete_stream(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
            .unwrap()
            .into_inner();
        // Scan A: its first half only, so it stays open.
        let a = chunks("a", &scan(), 400);
        tx.send(a[0].clone()).await.unwrap();
        // Scan B, in three chunks, completes while A is still open.
        for chunk in chunks("b", &scan(), 600) {
            tx.send(chunk).await.unwrap();
        }
        let first = next(&mut results).await;
        assert_eq!(first.scan_id, "b");
        let Some(stream_result::Outcome::Completion(b)) = first.outcome else {
            panic!("scan b failed: {first:?}");
        };
        assert_eq!(b.source.len(), scan().len() + 512);
        // A bad scan fails alone; the stream stays open.
        let mut bad = chunks("bad", &sphere(100, 1.0, [0.0; 3]), 100);
        bad[0].points.pop();
        tx.send(bad[0].clone()).await.unwrap();
        let failed = next(&mut results).await;
        assert_eq!(failed.scan_id, "bad");
        let Some(stream_result::Outcome::Error(e)) = failed.outcome else {
            panic!("expected an error: {failed:?}");
        };
        assert_eq!(e.code, Code::InvalidArgument as i32);
        assert_eq!(e.error_code, "invalid_argument");
        // The rest of A, then it comes back whole.
        for chunk in &a[1..] {
            tx.send(chunk.clone()).await.unwrap();
        }
        let done = next(&mut results).await;
        assert_eq!(done.scan_id, "a");
        let Some(stream_result::Outcome::Completion(a_result)) = done.outcome else {
            panic!("scan a failed: {done:?}");
        };
        assert_eq!(
            decode_points(&a_result.predicted, "p").unwrap(),
            decode_points(&b.predicted, "p").unwrap(),
            "the same scan, chunked differently, gives the same answer"
        );
        // A scan left without `last` is reported when the client closes its side.
        tx.send(chunks("open", &scan(), 400)[0].clone())
            .await
            .unwrap();
        drop(tx);
        let unfinished = next(&mut results).await;
        assert_eq!(unfinished.scan_id, "open");
        assert!(matches!(
            unfinished.outcome,
            Some(stream_result::Outcome::Error(_))
        ));
        assert!(
            results.next().await.is_none(),
            "the stream ends after the last result"
        );
    });
}

#[test]
fn sigterm_finishes_accepted_grpc_work_and_refuses_new_work_with_unavailable() {
    use tonic_health::pb::HealthCheckRequest;
    use tonic_health::pb::health_check_response::ServingStatus;
    let repo = repository();
    let mut server = Server::start(
        repo.path(),
        &[
            "--max-batch",
            "8",
            "--max-queue-delay-ms",
            "1500",
            "--shutdown-grace-s",
            "20",
        ],
        &[],
    );
    runtime().block_on(async {
        let c = connect(&server).await;
        let accepted: Vec<_> = (0..4)
            .map(|_| {
                let mut c = c.clone();
                tokio::spawn(async move { c.complete(request(&scan())).await.map(|_| ()) })
            })
            .collect();
        // Let them reach the queue, where they wait for their batch to fill, then signal.
        tokio::time::sleep(Duration::from_millis(400)).await;
        server.terminate();
        tokio::time::sleep(Duration::from_millis(100)).await;
        let refused = c.clone().complete(request(&scan())).await.unwrap_err();
        assert_eq!(refused.code(), Code::Unavailable, "{refused:?}");
        let channel = Channel::from_shared(server.grpc.clone())
            .unwrap()
            .connect()
            .await;
        if let Ok(channel) = channel {
            let status = tonic_health::pb::health_client::HealthClient::new(channel)
                .check(HealthCheckRequest {
                    service: String::new(),
                })
                .await
                .map(|r| r.into_inner().status);
            assert_ne!(status.ok(), Some(ServingStatus::Serving as i32));
        }
        for handle in accepted {
            handle.await.unwrap().expect("accepted work is answered");
        }
    });
    assert_eq!(
        server.wait(Duration::from_secs(20)),
        Some(0),
        "{}",
        server.logs()
    );
}
