//! Priority levels (D-serve-16): `priority` is taken from REST (query and JSON options), OIP
//! parameters and the gRPC options, and a level the server does not have is a clear 400 /
//! INVALID_ARGUMENT. The ordering, per-level limits and aging are unit-tested in
//! `aranet_serve::priority` and `batcher`; the latency under load is `benches/priorities.sh`.

use reqwest::StatusCode;
use serde_json::{Value, json};
use tonic::Code;

use crate::serve_support::{Server, client, lower_half, repository, sphere};
use aranet_serve::grpc::encode_points;
use aranet_serve::grpc::proto::aranet::completion_service_client::CompletionServiceClient;
use aranet_serve::grpc::proto::aranet::{CompleteRequest, Options};

fn scan() -> Vec<[f32; 3]> {
    lower_half(&sphere(600, 80.0, [500.0, 20.0, -30.0]), 20.0)
}

#[test]
fn every_transport_takes_a_priority_and_refuses_a_level_it_lacks() {
    let repo = repository();
    let server = Server::start(
        repo.path(),
        &["--priority-levels", "2", "--priority-max-queue", "8,32"],
        &[],
    );
    let post = |path: &str, body: &Value| {
        let r = client().post(server.url(path)).json(body).send().unwrap();
        (r.status(), r.json::<Value>().unwrap())
    };
    let points = json!({ "points": scan() });
    for path in [
        "/v1/complete?priority=1",
        "/v1/complete?priority=0",
        "/v1/complete",
    ] {
        assert_eq!(post(path, &points).0, StatusCode::OK, "{path}");
    }
    let in_options = json!({ "points": scan(), "options": { "priority": 2 } });
    assert_eq!(post("/v1/complete", &in_options).0, StatusCode::OK);
    let (status, body) = post("/v1/complete?priority=3", &points);
    assert_eq!(status, StatusCode::BAD_REQUEST);
    let message = body["error"]["message"].as_str().unwrap();
    assert!(
        message.contains("priority 3 is outside the server's levels 1 to 2"),
        "{message}"
    );

    let infer = |priority: i64| {
        json!({"parameters": {"priority": priority}, "inputs": [{"name": "points",
            "shape": [scan().len(), 3], "datatype": "FP32",
            "data": scan().iter().flatten().collect::<Vec<_>>()}]})
    };
    assert_eq!(post("/v2/models/rail/infer", &infer(1)).0, StatusCode::OK);
    let (status, body) = post("/v2/models/rail/infer", &infer(5));
    assert_eq!(status, StatusCode::BAD_REQUEST);
    assert!(
        body["error"].as_str().unwrap().contains("priority 5"),
        "{body}"
    );
    let (status, body) = post("/v2/models/rail/infer", &infer(-1));
    assert_eq!(status, StatusCode::BAD_REQUEST);
    assert!(
        body["error"].as_str().unwrap().contains("`priority`"),
        "{body}"
    );

    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let mut c = CompletionServiceClient::connect(server.grpc.clone())
            .await
            .unwrap();
        let request = |priority| CompleteRequest {
            points: encode_points(&scan()),
            options: Some(Options {
                priority: Some(priority),
                ..Default::default()
            }),
            ..Default::default()
        };
        assert!(c.complete(request(1)).await.is_ok());
        let refused = c.complete(request(9)).await.unwrap_err();
        assert_eq!(refused.code(), Code::InvalidArgument);
        assert!(
            refused.message().contains("priority 9"),
            "{}",
            refused.message()
        );
    });
}
