//! The KServe example of `deploy/kserve/`: the ServingRuntime's container command line and
//! environment, as KServe would run them for the example InferenceService (moved onto
//! 127.0.0.1, `tests/python/kserve_runtime.py`), start the real server on the shipped models;
//! its readiness probe and Prometheus scrape answer on the one container port, and the model
//! KServe names answers the v2 protocol and `/v1/complete`. The manifests' fields are checked
//! against the kserve SDK's models by `deploy/check.py kserve` (`.ci/validate-deploy`).

use std::ffi::OsStr;
use std::path::Path;

use crate::serve_support::{Server, client};
use aranet_geometry::io::{ReadLimits, read_path};
use serde_json::{Value, json};

#[test]
fn the_kserve_runtime_serves_its_inference_service_on_one_port() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let models = root.join("models");
    let runtime: Value = serde_json::from_str(&crate::common::run_python(
        "kserve_runtime.py",
        &[models.as_os_str()],
    ))
    .unwrap();
    let strings = |v: &Value| -> Vec<String> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|a| a.as_str().unwrap().to_string())
            .collect()
    };
    let mut args = strings(&runtime["args"]);
    // The pod's gRPC listener, off loopback in the cluster, on an ephemeral loopback port here.
    args.extend(["--grpc".into(), "127.0.0.1:0".into()]);
    let env: Vec<(String, String)> = runtime["env"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v.as_str().unwrap().to_string()))
        .collect();
    let env: Vec<(&str, &str)> = env.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
    let args: Vec<&OsStr> = args.iter().map(OsStr::new).collect();
    let server = Server::spawn(&args, &env);

    // One port: the probe and the scrape go to the container port, which is the REST listener.
    let port = &runtime["port"];
    assert_eq!(runtime["readiness"]["port"], *port, "{runtime}");
    assert_eq!(runtime["metrics"]["port"], *port, "{runtime}");
    // The server announces where its scrape is: the REST listener itself, no second one.
    assert_eq!(
        server.ops.as_deref(),
        Some(server.base.trim_start_matches("http://")),
        "one listener: Knative routes one port"
    );
    let get = |path: &str| client().get(server.url(path)).send().unwrap();
    let ready = get(runtime["readiness"]["path"].as_str().unwrap());
    assert_eq!(ready.status(), 200, "{}", server.logs());
    let metrics = get(runtime["metrics"]["path"].as_str().unwrap())
        .text()
        .unwrap();
    assert!(
        metrics.lines().any(|l| l.trim() == "aranet_ready 1"),
        "{metrics}"
    );

    // The InferenceService's name is the model KServe routes to: v2 and the default model.
    let model = runtime["model"].as_str().unwrap();
    let scan = read_path(
        &root.join("tests/fixtures/aranet-rail/coupler/partial.bin"),
        &ReadLimits::default(),
    )
    .unwrap()
    .points;
    let (status, answer) = server.oip_infer_json(model, &scan, json!({}));
    assert_eq!(status, 200, "{answer}");
    assert_eq!(answer["model_name"], model, "{answer}");
    let default = server.post_json("/v1/complete", &json!({ "points": scan }));
    assert_eq!(default["model"], model, "{default}");
    // The runtime's environment configures the batcher the concurrency target is sized on.
    let config = server.get_json(&format!("/v2/models/{model}/config"));
    assert_eq!(
        config["parameters"]["aranet_max_batch"]["string_value"],
        runtime["env"]["ARANET_MAX_BATCH"],
        "{config}"
    );
    // JSON logs, as the runtime's environment asks (a cluster's log pipeline parses them).
    let logs = server.logs();
    let first = logs.lines().next().unwrap_or_default();
    assert!(serde_json::from_str::<Value>(first).is_ok(), "{logs}");
}
