//! Model control (D-serve-15): the stock tritonclient drives the repository calls over HTTP
//! and gRPC with and without the admin key; a reload under loopback load loses no request and
//! every answer names the version that produced it; a broken version leaves the old one
//! serving; poll mode follows the folder; bad control calls get clear errors.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use reqwest::StatusCode;
use serde_json::{Value, json};

use crate::serve_support::{
    Server, add_model, client, lower_half, repository, sphere, tiny_manifest,
};

const ADMIN: &str = "root-key";
const USER: &str = "user-key";

fn keyed() -> [(&'static str, &'static str); 2] {
    [("ARANET_API_KEYS", USER), ("ARANET_ADMIN_KEYS", ADMIN)]
}

fn scan() -> Vec<[f32; 3]> {
    lower_half(&sphere(600, 80.0, [500.0, 20.0, -30.0]), 20.0)
}

/// POSTs `body` to a repository path with `key`; the status and the body's text.
fn control(server: &Server, path: &str, key: Option<&str>, body: &str) -> (StatusCode, String) {
    let mut request = client()
        .post(server.url(path))
        .header("content-type", "application/json")
        .body(body.to_string());
    if let Some(k) = key {
        request = request.header("authorization", format!("Bearer {k}"));
    }
    let r = request.send().unwrap();
    (r.status(), r.text().unwrap())
}

fn index(server: &Server) -> Vec<Value> {
    let (status, text) = control(server, "/v2/repository/index", Some(ADMIN), "");
    assert_eq!(status, StatusCode::OK, "{text}");
    serde_json::from_str(&text).unwrap()
}

#[test]
fn tritonclient_controls_the_repository_over_http_and_grpc() {
    let repo = repository();
    let server = Server::start(repo.path(), &["--model-control", "explicit"], &keyed());
    let report = server.python_report(
        "repository_client.py",
        &[ADMIN.as_ref(), USER.as_ref(), "rail".as_ref()],
    );
    for protocol in ["http", "grpc"] {
        let r = &report[protocol];
        let only = |key: &str| -> Value { r[key].as_array().unwrap()[0].clone() };
        assert_eq!(r["index_before"].as_array().unwrap().len(), 1, "{r}");
        assert_eq!(only("index_before")["state"], "READY", "{protocol}");
        assert_eq!(only("index_before")["version"], "1", "{protocol}");
        assert_eq!(only("index_unloaded")["state"], "UNAVAILABLE", "{protocol}");
        assert_eq!(only("index_unloaded")["reason"], "unloaded", "{protocol}");
        assert_eq!(r["ready_unloaded"], false, "{protocol}");
        assert_eq!(only("index_loaded")["state"], "READY", "{protocol}");
        assert_eq!(r["ready_loaded"], true, "{protocol}");
        let refusal = |key: &str, status: &str, message: &str| {
            let got = &r[key];
            let text = got["message"].as_str().unwrap_or_default();
            assert!(text.contains(message), "{protocol} {key}: {got}");
            assert!(
                got["status"].as_str().unwrap_or_default().contains(status),
                "{protocol} {key}: {got}"
            );
        };
        let (unauthenticated, invalid, not_found) = match protocol {
            "http" => ("401", "400", "404"),
            _ => ("UNAUTHENTICATED", "INVALID_ARGUMENT", "NOT_FOUND"),
        };
        refusal("load_with_user_key", unauthenticated, "admin key");
        refusal("index_with_user_key", unauthenticated, "admin key");
        // Without any key gRPC's interceptor refuses first (REST: the admin check).
        refusal("unload_without_key", unauthenticated, "key");
        refusal("load_absent", not_found, "unknown model `absent`");
        refusal("load_with_config", invalid, "`config` is not supported");
    }
    // Still serving after every call, to inference keys.
    let answer = client()
        .post(server.url("/v1/complete"))
        .header("authorization", format!("Bearer {USER}"))
        .json(&json!({ "points": scan() }))
        .send()
        .unwrap();
    assert_eq!(answer.status(), StatusCode::OK);
}

#[test]
fn a_reload_under_load_loses_no_request_and_each_answer_names_its_version() {
    let repo = repository();
    let server = Arc::new(Server::start(
        repo.path(),
        &["--model-control", "explicit", "--max-queue", "256"],
        &[],
    ));
    let stop = Arc::new(AtomicBool::new(false));
    let callers: Vec<_> = (0..3)
        .map(|_| {
            let (server, stop) = (Arc::clone(&server), Arc::clone(&stop));
            std::thread::spawn(move || {
                let (c, body) = (client(), json!({ "points": scan() }));
                let mut seen = Vec::new();
                let until = Instant::now() + Duration::from_secs(60);
                while !stop.load(Ordering::SeqCst) && Instant::now() < until {
                    let r = c
                        .post(server.url("/v1/complete"))
                        .json(&body)
                        .send()
                        .unwrap();
                    let status = r.status();
                    let answer: Value = r.json().unwrap();
                    seen.push((status, answer["version"].as_str().unwrap_or("").to_string()));
                }
                seen
            })
        })
        .collect();
    let pause = || std::thread::sleep(Duration::from_millis(400));
    pause();
    add_model(repo.path(), "rail", &tiny_manifest("rail", "2"), 8);
    let (status, text) = control(&server, "/v2/repository/models/rail/load", None, "{}");
    assert_eq!(status, StatusCode::OK, "{text}");
    pause();
    // A broken version 3: the manifest is there, the weights are cut short.
    let dir = add_model(repo.path(), "rail", &tiny_manifest("rail", "3"), 9);
    let weights = std::fs::read(dir.join("weights.bpk")).unwrap();
    std::fs::write(dir.join("weights.bpk"), &weights[..weights.len() / 3]).unwrap();
    let (status, text) = control(&server, "/v2/repository/models/rail/load", None, "");
    assert_eq!(status, StatusCode::BAD_REQUEST, "{text}");
    let error: Value = serde_json::from_str(&text).unwrap();
    assert!(
        error["error"]
            .as_str()
            .unwrap()
            .contains("failed to load `rail`"),
        "{text}"
    );
    pause();
    stop.store(true, Ordering::SeqCst);
    let mut answers = 0;
    for caller in callers {
        let seen = caller.join().unwrap();
        answers += seen.len();
        assert!(seen.iter().all(|(s, _)| *s == StatusCode::OK), "{seen:?}");
        let versions: Vec<&str> = seen.iter().map(|(_, v)| v.as_str()).collect();
        assert!(versions.windows(2).all(|w| w[0] <= w[1]), "{versions:?}");
        assert_eq!(versions.first(), Some(&"1"), "{versions:?}");
        assert_eq!(
            versions.last(),
            Some(&"2"),
            "the broken 3 never served: {versions:?}"
        );
    }
    assert!(answers > 30, "only {answers} answers under load");
    let rail = &index(&server)[0];
    assert_eq!(
        (rail["state"].as_str(), rail["version"].as_str()),
        (Some("READY"), Some("2"))
    );
    assert!(
        rail["reason"]
            .as_str()
            .unwrap()
            .contains("the last load failed"),
        "{rail}"
    );
    let metrics = server.metrics_text();
    assert!(
        metrics.contains(r#"aranet_model_info{model="rail",version="2"} 1"#),
        "{metrics}"
    );
    assert!(
        !metrics.contains(r#"aranet_model_info{model="rail",version="1"}"#),
        "the old version's info is gone"
    );
    assert!(server.logs().contains("model directory not loaded"));
}

#[test]
fn poll_mode_follows_new_changed_and_removed_directories() {
    let repo = repository();
    let server = Server::start(
        repo.path(),
        &["--model-control", "poll", "--poll-interval-s", "0.2"],
        &[],
    );
    let names = || -> Vec<String> {
        server.get_json("/v1/models")["models"]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| {
                format!(
                    "{}:{}",
                    m["name"].as_str().unwrap(),
                    m["version"].as_str().unwrap()
                )
            })
            .collect()
    };
    let wait_for = |want: &[&str]| {
        let until = Instant::now() + Duration::from_secs(30);
        while names() != want {
            assert!(
                Instant::now() < until,
                "{:?} never became {want:?}",
                names()
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    };
    assert_eq!(names(), ["rail:1"]);
    add_model(repo.path(), "spare", &tiny_manifest("spare", "1"), 3);
    wait_for(&["rail:1", "spare:1"]);
    add_model(repo.path(), "rail", &tiny_manifest("rail", "2"), 4);
    wait_for(&["rail:2", "spare:1"]);
    std::fs::remove_dir_all(repo.path().join("spare")).unwrap();
    wait_for(&["rail:2"]);
    let answer = server.post_json("/v1/complete", &json!({ "points": scan() }));
    assert_eq!(answer["version"], "2");
    // Load and unload calls belong to explicit control.
    let (status, text) = control(&server, "/v2/repository/models/rail/unload", None, "");
    assert_eq!(status, StatusCode::BAD_REQUEST);
    assert!(text.contains("--model-control explicit"), "{text}");
}

#[test]
fn bad_control_calls_get_clear_errors_and_the_server_serves_on() {
    let repo = repository();
    let server = Server::start(repo.path(), &["--model-control", "explicit"], &keyed());
    let load = "/v2/repository/models/rail/load";
    let cases: [(&str, Option<&str>, &str, StatusCode, &str); 8] = [
        (load, None, "", StatusCode::UNAUTHORIZED, "admin key"),
        (load, Some(USER), "", StatusCode::UNAUTHORIZED, "admin key"),
        (
            load,
            Some(ADMIN),
            "{\"parameters\": 3",
            StatusCode::BAD_REQUEST,
            "invalid repository request",
        ),
        (
            load,
            Some(ADMIN),
            "[1, 2]",
            StatusCode::BAD_REQUEST,
            "invalid repository request",
        ),
        (
            load,
            Some(ADMIN),
            r#"{"parameters": {"file:1/weights.bpk": "AAAA"}}"#,
            StatusCode::BAD_REQUEST,
            "is not supported",
        ),
        (
            "/v2/repository/models/..%2Frail/load",
            Some(ADMIN),
            "",
            StatusCode::BAD_REQUEST,
            "is not a model name",
        ),
        (
            "/v2/repository/models/absent/unload",
            Some(ADMIN),
            "",
            StatusCode::NOT_FOUND,
            "unknown model",
        ),
        (
            "/v2/repository/index",
            Some(ADMIN),
            "{\"ready\": \"yes\"}",
            StatusCode::BAD_REQUEST,
            "invalid repository request",
        ),
    ];
    for (path, key, body, status, message) in cases {
        let (got, text) = control(&server, path, key, body);
        assert_eq!(got, status, "{path} {body}: {text}");
        assert!(text.contains(message), "{path} {body}: {text}");
    }
    let ready: Value = control(
        &server,
        "/v2/repository/index",
        Some(ADMIN),
        r#"{"ready": true}"#,
    )
    .1
    .parse()
    .unwrap();
    assert_eq!(ready[0]["name"], "rail");
    // Unloading the only model: not ready, completions refused clearly; loading brings it back.
    let (status, _) = control(
        &server,
        "/v2/repository/models/rail/unload",
        Some(ADMIN),
        "",
    );
    assert_eq!(status, StatusCode::OK);
    assert_eq!(
        client().get(server.url("/readyz")).send().unwrap().status(),
        StatusCode::SERVICE_UNAVAILABLE
    );
    let refused = client()
        .post(server.url("/v1/complete"))
        .header("authorization", format!("Bearer {USER}"))
        .json(&json!({ "points": scan() }))
        .send()
        .unwrap();
    assert_eq!(refused.status(), StatusCode::SERVICE_UNAVAILABLE);
    let (status, _) = control(&server, load, Some(ADMIN), "");
    assert_eq!(status, StatusCode::OK);
    assert_eq!(
        client().get(server.url("/readyz")).send().unwrap().status(),
        StatusCode::OK
    );
}

#[test]
fn numbered_versions_are_routed_and_counted_apart() {
    let root = tempfile::tempdir().unwrap();
    for (version, seed) in [(1, 5), (2, 6), (3, 7)] {
        let manifest = tiny_manifest("rail", "card");
        add_model(
            &root.path().join("rail"),
            &version.to_string(),
            &manifest,
            seed,
        );
    }
    std::fs::write(
        root.path().join("rail/versions.toml"),
        "policy = \"latest\"\nlatest = 2\n",
    )
    .unwrap();
    let server = Server::start(root.path(), &[], &[]);
    let models = server.get_json("/v1/models");
    let listed: Vec<(&str, bool)> = models["models"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            (
                m["version"].as_str().unwrap(),
                m["default"].as_bool().unwrap(),
            )
        })
        .collect();
    assert_eq!(listed, [("2", false), ("3", true)], "{models}");
    let body = json!({ "points": scan() });
    let complete = |path: &str| {
        let r = client().post(server.url(path)).json(&body).send().unwrap();
        (r.status(), r.json::<Value>().unwrap())
    };
    assert_eq!(complete("/v1/complete").1["version"], "3");
    assert_eq!(complete("/v1/models/rail/complete").1["version"], "3");
    let (status, two) = complete("/v1/models/rail/versions/2/complete");
    assert_eq!(
        (status, two["version"].as_str()),
        (StatusCode::OK, Some("2"))
    );
    let (status, one) = complete("/v1/models/rail/versions/1/complete");
    assert_eq!(status, StatusCode::NOT_FOUND);
    assert_eq!(one["error"]["message"], "unknown model `rail version 1`");
    // The versions answer differently (their weights differ) and OIP routes to them too.
    assert_ne!(two["predicted"], complete("/v1/complete").1["predicted"]);
    let infer = json!({"inputs": [{"name": "points", "shape": [scan().len(), 3],
        "datatype": "FP32", "data": scan().iter().flatten().collect::<Vec<_>>()}]});
    let oip = server.post_json("/v2/models/rail/versions/2/infer", &infer);
    assert_eq!(oip["model_version"], "2", "{oip}");
    let metadata = server.get_json("/v2/models/rail");
    assert_eq!(metadata["versions"], json!(["2", "3"]), "{metadata}");
    let metrics = server.metrics_text();
    for version in ["2", "3"] {
        let line = format!(
            r#"aranet_requests_total{{code="200",model="rail",protocol="rest",version="{version}"}}"#
        );
        assert!(metrics.contains(&line), "{line}\n{metrics}");
        let info = format!(r#"aranet_model_info{{model="rail",version="{version}"}} 1"#);
        assert!(metrics.contains(&info), "{info}");
    }
}
