//! REST integration tests against the real `aranet serve` binary on 127.0.0.1: model listing,
//! completions in every body format, answers in caller units as JSON and PLY, the error table.

use std::time::Duration;

use crate::serve_support::{
    Server, add_model, bad_request_message, client, lower_half, repository, sphere, survey_scan,
    tiny_manifest,
};
use aranet_geometry::cloud::{Point, PointCloud};
use aranet_geometry::io::ReadLimits;
use aranet_geometry::io::ply::{PlyEncoding, read_ply_with_comments, write_ply};
use reqwest::StatusCode;
use serde_json::{Value, json};

const CENTRE: [f32; 3] = [1500.0, -200.0, 40.0];
const RADIUS: f32 = 120.0;

/// A partial scan in millimetres: the lower half of a sphere, 1500 points.
fn scan() -> Vec<Point> {
    lower_half(&sphere(3000, RADIUS, CENTRE), CENTRE[1])
}

fn error_code(body: &Value) -> &str {
    body["error"]["code"].as_str().unwrap_or("")
}

#[test]
fn models_are_listed_and_a_broken_directory_does_not_take_the_others_down() {
    let repo = repository();
    add_model(repo.path(), "second", &tiny_manifest("second", "3"), 8);
    // A complete directory whose manifest names an architecture nobody knows.
    let broken = add_model(repo.path(), "broken", &tiny_manifest("broken", "1"), 9);
    let manifest = std::fs::read_to_string(broken.join("model.toml")).unwrap();
    let manifest = manifest.replace("arch = \"aranet-compact\"", "arch = \"nope\"");
    assert!(manifest.contains("\"nope\""), "{manifest}");
    std::fs::write(broken.join("model.toml"), manifest).unwrap();
    let server = Server::start(repo.path(), &[], &[]);
    let c = client();
    let list = server.get_json("/v1/models");
    let names: Vec<&str> = list["models"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["rail", "second"]);
    let rail = &list["models"][0];
    assert_eq!(rail["arch"], "aranet-compact");
    assert_eq!(rail["version"], "1");
    assert_eq!(rail["input_mode"], "resample");
    assert_eq!(rail["output_mode"], "missing_region");
    assert_eq!(rail["input_points"], json!([256, 128, 64]));
    assert_eq!(rail["output_points"], 512);
    assert_eq!(rail["default"], true);
    let failed = list["failed"].as_array().unwrap();
    assert_eq!(failed.len(), 1);
    assert!(failed[0]["dir"].as_str().unwrap().ends_with("broken"));
    assert!(
        failed[0]["error"].as_str().unwrap().contains("nope"),
        "{failed:?}"
    );

    let one = server.get_json("/v1/models/second");
    assert_eq!(one["version"], "3");
    let missing = c.get(server.url("/v1/models/absent")).send().unwrap();
    assert_eq!(missing.status(), StatusCode::NOT_FOUND);
    assert_eq!(
        c.get(server.url("/healthz")).send().unwrap().status(),
        StatusCode::OK
    );
    assert_eq!(
        c.get(server.url("/readyz")).send().unwrap().status(),
        StatusCode::OK
    );

    let done: Value = c
        .post(server.url("/v1/models/second/complete"))
        .json(&json!({ "points": scan() }))
        .send()
        .unwrap()
        .json()
        .unwrap();
    assert_eq!(done["model"], "second");
    assert_eq!(done["version"], "3");
}

#[test]
fn json_completion_answers_in_caller_units_with_timing_and_quality() {
    let repo = repository();
    let server = Server::start(repo.path(), &[], &[]);
    let observed = scan();
    let reference = sphere(2048, RADIUS, CENTRE);
    let response = client()
        .post(server.url("/v1/complete"))
        .header("x-request-id", "req-42")
        .json(&json!({ "points": observed, "reference": reference }))
        .send()
        .unwrap();
    assert_eq!(response.status(), StatusCode::OK);
    assert_eq!(response.headers()["x-request-id"], "req-42");
    let body: Value = response.json().unwrap();
    assert_eq!(body["model"], "rail");
    assert_eq!(body["request_id"], "req-42");
    let points = body["points"].as_array().unwrap();
    let source = body["source"].as_array().unwrap();
    let predicted = body["predicted"].as_array().unwrap();
    assert_eq!(predicted.len(), 512);
    assert_eq!(points.len(), observed.len() + 512);
    assert_eq!(source.len(), points.len());
    assert_eq!(source.iter().filter(|s| s == &&json!(1)).count(), 512);
    assert!(source[..observed.len()].iter().all(|s| s == &json!(0)));
    // Observed points come back untouched, in millimetres.
    let first: Vec<f32> = serde_json::from_value(points[0].clone()).unwrap();
    assert_eq!(first, observed[0].to_vec());
    // Predictions are denormalised: near the scan, not in the unit sphere.
    let p: Vec<[f32; 3]> = serde_json::from_value(body["predicted"].clone()).unwrap();
    let mean_x = p.iter().map(|q| q[0]).sum::<f32>() / p.len() as f32;
    assert!((mean_x - CENTRE[0]).abs() < 3.0 * RADIUS, "{mean_x}");
    assert_eq!(
        body["sampling"],
        json!({"input_points": observed.len(), "model_points": 256, "method": "fps",
               "support_plane_points": null})
    );
    for stage in ["queue", "preprocess", "inference", "postprocess", "total"] {
        assert!(body["timing_ms"][stage].as_f64().unwrap() >= 0.0, "{stage}");
    }
    assert!(body["timing_ms"]["total"].as_f64() >= body["timing_ms"]["inference"].as_f64());
    assert!(body["batch_size"].as_u64().unwrap() >= 1);
    let q = &body["quality"];
    assert_eq!(q["basis"], "reference");
    for key in [
        "gt_to_pre",
        "pre_to_gt",
        "chamfer_l2",
        "chamfer_l1",
        "f_score",
        "hausdorff",
    ] {
        assert!(q["reference"][key].as_f64().unwrap().is_finite(), "{key}");
    }
    for key in [
        "seam_gap",
        "density_cv",
        "missing_ratio_estimate",
        "coarse_fine_consistency",
    ] {
        assert!(q[key].as_f64().unwrap().is_finite(), "{key}");
    }
    assert!(q["plausibility"].is_null());
    assert!(q["expected_gt_to_pre"].is_null());

    // Without a reference the block says so.
    let free = server.post_json("/v1/complete", &json!({ "points": observed }));
    assert_eq!(free["quality"]["basis"], "reference_free");
    assert!(free["quality"]["reference"].is_null());
    assert!(!free["request_id"].as_str().unwrap().is_empty());
}

#[test]
fn file_bodies_by_content_type_and_a_ply_answer_with_the_source_property() {
    let repo = repository();
    let server = Server::start(repo.path(), &[], &[]);
    let observed = scan();
    let mut ply = Vec::new();
    write_ply(
        &PointCloud::from_points(observed.clone()),
        PlyEncoding::BinaryLittleEndian,
        &[],
        &mut ply,
    )
    .unwrap();
    let response = client()
        .post(server.url("/v1/complete"))
        .header("content-type", "application/x-ply")
        .header("accept", "application/x-ply")
        .body(ply)
        .send()
        .unwrap();
    assert_eq!(response.status(), StatusCode::OK);
    assert_eq!(response.headers()["content-type"], "application/x-ply");
    let bytes = response.bytes().unwrap();
    let (cloud, comments) = read_ply_with_comments(&bytes, &ReadLimits::default()).unwrap();
    assert_eq!(cloud.len(), observed.len() + 512);
    let source = cloud.attribute("source").expect("source property");
    assert_eq!(source.values.iter().filter(|&&v| v == 1.0).count(), 512);
    assert_eq!(&cloud.points[..observed.len()], &observed[..]);
    assert!(
        comments.iter().any(|c| c.starts_with("quality {")),
        "{comments:?}"
    );
    assert!(
        comments.iter().any(|c| c.starts_with("aranet model rail")),
        "{comments:?}"
    );

    let raw: Vec<u8> = observed
        .iter()
        .flatten()
        .flat_map(|c| c.to_le_bytes())
        .collect();
    let xyz: String = observed
        .iter()
        .map(|p| format!("{} {} {}\n", p[0], p[1], p[2]))
        .collect();
    for (media, body) in [
        ("application/octet-stream", raw),
        ("text/plain", xyz.into_bytes()),
    ] {
        let r = client()
            .post(server.url("/v1/complete?sampling=random&seed=3&surface_k=2.5"))
            .header("content-type", media)
            .body(body)
            .send()
            .unwrap();
        assert_eq!(r.status(), StatusCode::OK, "{media}");
        let v: Value = r.json().unwrap();
        assert_eq!(v["sampling"]["method"], "random", "{media}");
        assert_eq!(v["sampling"]["input_points"], observed.len(), "{media}");
        let surface = &v["quality"]["surface"];
        assert_eq!(surface["k"], 2.5, "{media}");
        let kept = surface["kept"].as_u64().unwrap();
        assert_eq!(kept + surface["dropped"].as_u64().unwrap(), 512);
        assert_eq!(v["predicted"].as_array().unwrap().len() as u64, kept);
    }
}

#[test]
fn every_error_class_of_the_table_has_its_status_and_code() {
    let repo = repository();
    let server = Server::start(
        repo.path(),
        &["--max-body-bytes", "400000", "--max-points", "20000"],
        &[],
    );
    let c = client();
    let post_json = |body: &str| {
        c.post(server.url("/v1/complete"))
            .header("content-type", "application/json")
            .body(body.to_string())
            .send()
            .unwrap()
    };
    let expect = |r: reqwest::blocking::Response, status: StatusCode, code: &str| {
        assert_eq!(r.status(), status, "{code}");
        let v: Value = r.json().unwrap();
        assert_eq!(error_code(&v), code, "{v}");
        assert!(!v["error"]["message"].as_str().unwrap().is_empty());
    };
    let bad = StatusCode::BAD_REQUEST;
    expect(
        post_json("{\"points\": [[1, 2, 3]"),
        bad,
        "invalid_argument",
    );
    expect(post_json("{\"points\": [[1, 2]]}"), bad, "invalid_argument");
    expect(
        post_json("{\"points\": [[\"a\", 2, 3]]}"),
        bad,
        "invalid_argument",
    );
    expect(
        post_json("{\"points\": [[1, 2, 3]], \"extra\": 1}"),
        bad,
        "invalid_argument",
    );
    let few = json!({ "points": sphere(63, 1.0, [0.0; 3]) }).to_string();
    expect(post_json(&few), bad, "invalid_argument");
    let huge = json!({ "points": [[1e39, 0, 0]] }).to_string();
    expect(post_json(&huge), bad, "invalid_argument");
    let mut nan: Vec<u8> = sphere(100, 1.0, [0.0; 3])
        .iter()
        .flatten()
        .flat_map(|c| c.to_le_bytes())
        .collect();
    nan[40..44].copy_from_slice(&f32::NAN.to_le_bytes());
    let r = c
        .post(server.url("/v1/complete"))
        .header("content-type", "application/octet-stream")
        .body(nan)
        .send()
        .unwrap();
    expect(r, bad, "invalid_argument");
    let odd = c
        .post(server.url("/v1/complete"))
        .header("content-type", "application/octet-stream")
        .body(vec![0u8; 1001])
        .send()
        .unwrap();
    expect(odd, bad, "invalid_argument");
    let unknown_type = c
        .post(server.url("/v1/complete"))
        .header("content-type", "image/png")
        .body(vec![1u8; 10])
        .send()
        .unwrap();
    expect(unknown_type, bad, "invalid_argument");
    let bad_option = c
        .post(server.url("/v1/complete?sampling=best"))
        .header("content-type", "text/plain")
        .body("1 2 3\n")
        .send()
        .unwrap();
    expect(bad_option, bad, "invalid_argument");
    let negative_k =
        json!({ "points": sphere(100, 1.0, [0.0; 3]), "options": { "surface_k": -1 } }).to_string();
    expect(post_json(&negative_k), bad, "invalid_argument");

    let big_body = vec![0u8; 500_000];
    let r = c
        .post(server.url("/v1/complete"))
        .header("content-type", "application/octet-stream")
        .body(big_body)
        .send()
        .unwrap();
    expect(r, StatusCode::PAYLOAD_TOO_LARGE, "too_large");
    let many: Vec<u8> = sphere(25_000, 1.0, [0.0; 3])
        .iter()
        .flatten()
        .flat_map(|c| c.to_le_bytes())
        .take(300_000)
        .collect();
    let r = c
        .post(server.url("/v1/complete"))
        .header("content-type", "application/octet-stream")
        .body(many)
        .send()
        .unwrap();
    expect(r, StatusCode::PAYLOAD_TOO_LARGE, "too_large");

    let r = c
        .post(server.url("/v1/models/absent/complete"))
        .json(&json!({ "points": scan() }))
        .send()
        .unwrap();
    expect(r, StatusCode::NOT_FOUND, "not_found");

    let r = c
        .post(server.url("/v1/complete"))
        .header("x-request-timeout-ms", "0")
        .json(&json!({ "points": scan() }))
        .send()
        .unwrap();
    expect(r, StatusCode::GATEWAY_TIMEOUT, "deadline_exceeded");
    let r = c
        .post(server.url("/v1/complete"))
        .json(&json!({ "points": scan(), "options": {"timeout_ms": 0} }))
        .send()
        .unwrap();
    expect(r, StatusCode::GATEWAY_TIMEOUT, "deadline_exceeded");

    // The server still answers after all of that.
    let ok = c
        .post(server.url("/v1/complete"))
        .json(&json!({ "points": scan() }))
        .send()
        .unwrap();
    assert_eq!(ok.status(), StatusCode::OK);
}

#[test]
fn api_keys_guard_the_api_but_not_the_probes() {
    let repo = repository();
    let server = Server::start(repo.path(), &[], &[("ARANET_API_KEYS", "k1,k2")]);
    let c = client();
    let r = c.get(server.url("/v1/models")).send().unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    let v: Value = r.json().unwrap();
    assert_eq!(error_code(&v), "unauthenticated");
    let r = c
        .post(server.url("/v1/complete"))
        .bearer_auth("wrong")
        .json(&json!({ "points": scan() }))
        .send()
        .unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    // The refused body is never read, so the connection is not reused for the next request.
    assert_eq!(r.headers()["connection"], "close");
    let r = c
        .get(server.url("/v1/models"))
        .bearer_auth("k2")
        .send()
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(
        c.get(server.url("/healthz")).send().unwrap().status(),
        StatusCode::OK
    );
    assert_eq!(
        c.get(server.url("/metrics")).send().unwrap().status(),
        StatusCode::OK
    );
}

#[test]
fn a_full_queue_answers_429_with_retry_after_and_concurrent_load_batches() {
    let repo = repository();
    let server = Server::start(
        repo.path(),
        &[
            "--max-queue",
            "2",
            "--max-batch",
            "4",
            "--max-queue-delay-ms",
            "300",
        ],
        &[],
    );
    let body = json!({ "points": scan() }).to_string();
    let statuses: Vec<(StatusCode, Option<String>, Option<u64>)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..12)
            .map(|_| {
                s.spawn(|| {
                    let r = client()
                        .post(server.url("/v1/complete"))
                        .header("content-type", "application/json")
                        .body(body.clone())
                        .send()
                        .unwrap();
                    let status = r.status();
                    let retry = r
                        .headers()
                        .get("retry-after")
                        .map(|v| v.to_str().unwrap().to_string());
                    let v: Value = r.json().unwrap();
                    (status, retry, v["batch_size"].as_u64())
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let full: Vec<_> = statuses
        .iter()
        .filter(|(s, _, _)| *s == StatusCode::TOO_MANY_REQUESTS)
        .collect();
    let ok: Vec<_> = statuses
        .iter()
        .filter(|(s, _, _)| *s == StatusCode::OK)
        .collect();
    assert_eq!(full.len() + ok.len(), statuses.len(), "{statuses:?}");
    assert!(!full.is_empty(), "{statuses:?}");
    assert!(full.iter().all(|(_, retry, _)| retry.is_some()));
    assert!(ok.iter().any(|(_, _, b)| b.unwrap() > 1), "{statuses:?}");
    let metrics = server.metrics_text();
    assert!(metrics.contains("aranet_batch_size_bucket"), "{metrics}");
    assert!(metrics.contains("code=\"429\""), "{metrics}");
    std::thread::sleep(Duration::from_millis(10));
}

#[test]
fn a_calibrated_model_answers_expected_gt_to_pre_and_the_start_logs_the_effective_config() {
    let root = tempfile::tempdir().unwrap();
    let mut manifest = tiny_manifest("cal", "2");
    manifest.calibration = Some(aranet_core::calibration::Calibration {
        gt_to_pre: 0.0012,
        gt_to_pre_low: 0.0008,
        gt_to_pre_high: 0.0019,
        samples: 40,
        signal_map: None,
        latent_map: None,
    });
    add_model(root.path(), "cal", &manifest, 3);
    let server = Server::start(root.path(), &["--max-batch", "3"], &[]);
    let v = server.post_json("/v1/complete", &json!({ "points": scan() }));
    let expected = &v["quality"]["expected_gt_to_pre"];
    assert_eq!(expected["value"], 0.0012, "{v}");
    assert_eq!(expected["low"], 0.0008);
    assert_eq!(expected["high"], 0.0019);
    let logs = server.logs();
    let line = logs
        .lines()
        .find(|l| l.contains("effective configuration"))
        .unwrap_or_else(|| panic!("no effective configuration in the log:\n{logs}"));
    assert!(line.contains("\"max_batch\":3"), "{line}");
}

#[test]
fn http2_with_prior_knowledge_is_served_too() {
    let repo = repository();
    let server = Server::start(repo.path(), &[], &[]);
    let h2 = reqwest::blocking::Client::builder()
        .http2_prior_knowledge()
        .timeout(Duration::from_secs(60))
        .build()
        .unwrap();
    let r = h2
        .post(server.url("/v1/complete"))
        .json(&json!({ "points": scan() }))
        .send()
        .unwrap();
    assert_eq!(r.version(), reqwest::Version::HTTP_2);
    assert_eq!(r.status(), StatusCode::OK);
    let v: Value = r.json().unwrap();
    assert_eq!(v["predicted"].as_array().unwrap().len(), 512);
    let r = client().get(server.url("/healthz")).send().unwrap();
    assert_eq!(r.version(), reqwest::Version::HTTP_11);
}

#[test]
fn sigterm_drains_accepted_work_refuses_new_work_and_exits_zero() {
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
    let body = json!({ "points": scan() }).to_string();
    let url = server.url("/v1/complete");
    let results = std::thread::scope(|s| {
        let handles: Vec<_> = (0..6)
            .map(|_| {
                let (url, body) = (url.clone(), body.clone());
                s.spawn(move || {
                    client()
                        .post(url)
                        .header("content-type", "application/json")
                        .body(body)
                        .send()
                        .map(|r| r.status())
                })
            })
            .collect();
        // Let the requests arrive, then signal while they wait for their batch to fill.
        std::thread::sleep(Duration::from_millis(400));
        server.terminate();
        std::thread::sleep(Duration::from_millis(100));
        let late = client()
            .get(server.url("/readyz"))
            .send()
            .map(|r| r.status());
        let refused = client()
            .post(server.url("/v1/complete"))
            .header("content-type", "application/json")
            .body(body.clone())
            .send()
            .map(|r| r.status());
        let results: Vec<_> = handles.into_iter().map(|h| h.join().unwrap()).collect();
        (results, late, refused)
    });
    let (answers, late, refused) = results;
    assert!(
        matches!(refused, Ok(StatusCode::SERVICE_UNAVAILABLE)),
        "new work after SIGTERM: {refused:?}"
    );
    for a in &answers {
        assert_eq!(a.as_ref().ok(), Some(&StatusCode::OK), "{answers:?}");
    }
    assert!(
        matches!(late, Ok(StatusCode::SERVICE_UNAVAILABLE)),
        "readiness after SIGTERM: {late:?}"
    );
    assert_eq!(
        server.wait(Duration::from_secs(20)),
        Some(0),
        "{}",
        server.logs()
    );
}

#[test]
fn a_million_point_binary_ply_is_sampled_and_answered_under_1_gib_peak_rss() {
    let repo = repository();
    let server = Server::start(repo.path(), &[], &[]);
    let big = sphere(1_000_000, 800.0, CENTRE);
    let mut ply = Vec::new();
    write_ply(
        &PointCloud::from_points(big),
        PlyEncoding::BinaryLittleEndian,
        &[],
        &mut ply,
    )
    .unwrap();
    let r = client()
        .post(server.url("/v1/complete"))
        .header("content-type", "application/x-ply")
        .header("accept", "application/x-ply")
        .body(ply)
        .send()
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let bytes = r.bytes().unwrap();
    let (cloud, comments) = read_ply_with_comments(&bytes, &ReadLimits::default()).unwrap();
    assert_eq!(cloud.len(), 1_000_000 + 512);
    assert!(
        comments
            .iter()
            .any(|c| c.contains("\"input_points\":1000000") && c.contains("\"fps\"")),
        "{comments:?}"
    );
    let peak_kib = server.peak_rss_kib();
    assert!(peak_kib < 1 << 20, "peak RSS {peak_kib} KiB");
}

#[test]
fn every_path_of_the_openapi_document_is_served_with_its_method() {
    let repo = repository();
    let server = Server::start(repo.path(), &["--model-control", "explicit"], &[]);
    let c = client();
    let doc = server.get_json("/openapi.json");
    assert!(doc["openapi"].as_str().unwrap().starts_with("3."));
    let paths = doc["paths"].as_object().unwrap();
    assert_eq!(paths.len(), 26);
    let oip_body = json!({"inputs": [{"name": "points", "shape": [scan().len(), 3],
        "datatype": "FP32", "data": scan().iter().flatten().collect::<Vec<_>>()}]});
    // The repository calls last, unload after load: the others need the model served.
    let mut ordered: Vec<_> = paths.iter().collect();
    ordered.sort_by_key(|(path, _)| (path.starts_with("/v2/repository"), path.ends_with("unload")));
    for (path, ops) in ordered {
        let url = server.url(&path.replace("{name}", "rail").replace("{version}", "1"));
        for method in ops.as_object().unwrap().keys() {
            let r = match method.as_str() {
                "get" => c.get(&url).send().unwrap(),
                "post" if path.starts_with("/v2/repository") => {
                    c.post(&url).json(&json!({})).send().unwrap()
                }
                "post" if path.starts_with("/v2") => c.post(&url).json(&oip_body).send().unwrap(),
                "post" => c
                    .post(&url)
                    .json(&json!({ "points": scan() }))
                    .send()
                    .unwrap(),
                other => panic!("unexpected method {other}"),
            };
            assert_eq!(r.status(), StatusCode::OK, "{method} {path}");
        }
    }
}

/// Validates an OpenAPI document (argv 1) with openapi-spec-validator, then each recorded
/// answer (argv 2: path, method, status, body) against the schema its path and status give,
/// as JSON Schema 2020-12 (OpenAPI 3.1's dialect) with the document's `$ref`s resolved.
const VALIDATE_OPENAPI: &str = r##"
import json, sys
from jsonschema import Draft202012Validator
from openapi_spec_validator import validate
from referencing import Registry, Resource
from referencing.jsonschema import DRAFT202012

doc = json.load(open(sys.argv[1]))
validate(doc)
base = "urn:aranet:openapi"
registry = Registry().with_resource(
    base, Resource.from_contents(doc, default_specification=DRAFT202012))

def escape(key):
    return key.replace("~", "~0").replace("/", "~1")

failures = []
for a in json.load(open(sys.argv[2])):
    pointer = "/paths/%s/%s/responses/%d" % (escape(a["path"]), a["method"], a["status"])
    response = doc["paths"][a["path"]][a["method"]]["responses"][str(a["status"])]
    if "$ref" in response:
        pointer = response["$ref"][1:]
        response = doc
        for part in pointer.strip("/").split("/"):
            response = response[part.replace("~1", "/").replace("~0", "~")]
    assert "application/json" in response["content"], (a["url"], response)
    schema = {"$ref": base + "#" + pointer + "/content/application~1json/schema"}
    validator = Draft202012Validator(schema, registry=registry)
    for error in validator.iter_errors(a["body"]):
        failures.append("%s %s %d: %s at %s" % (
            a["method"], a["url"], a["status"], error.message, list(error.absolute_path)))
if failures:
    sys.exit("\n".join(failures))
print(len(json.load(open(sys.argv[2]))))
"##;

/// One checked call: the document's path, method, URL, JSON body, with the key, expected status.
type Call<'a> = (&'a str, &'a str, &'a str, Option<Value>, bool, u16);

#[test]
fn the_openapi_document_is_valid_and_the_answers_match_its_schemas() {
    let repo = repository();
    let keys = [("ARANET_API_KEYS", "k1"), ("ARANET_ADMIN_KEYS", "k1")];
    let server = Server::start(repo.path(), &[], &keys);
    let c = client();
    let doc_text = c
        .get(server.url("/openapi.json"))
        .send()
        .unwrap()
        .text()
        .unwrap();
    let doc: Value = serde_json::from_str(&doc_text).unwrap();
    let points = scan();
    let reference = sphere(2000, RADIUS, CENTRE);
    let flat = |p: &[Point]| p.iter().flatten().copied().collect::<Vec<f32>>();
    let infer = json!({"id": "r1", "parameters": {"sampling": "random", "seed": 3},
        "inputs": [{"name": "points", "shape": [points.len(), 3], "datatype": "FP32",
                    "data": flat(&points)},
                   {"name": "reference", "shape": [1, reference.len(), 3], "datatype": "FP32",
                    "data": flat(&reference)}],
        "outputs": [{"name": "source"}, {"name": "report"}]});
    let few = json!({ "points": points[..10] });
    #[rustfmt::skip]
    let calls: Vec<Call> = vec![
        ("/v1/complete", "post", "/v1/complete", Some(json!({ "points": points })), true, 200),
        ("/v1/models/{name}/complete", "post", "/v1/models/rail/complete",
            Some(json!({"points": points, "reference": reference,
                        "options": {"sampling": "random", "seed": 3, "timeout_ms": 60000}})), true, 200),
        ("/v1/models/{name}/versions/{version}/complete", "post", "/v1/models/rail/versions/1/complete",
            Some(json!({ "points": points })), true, 200),
        ("/v1/models/{name}/versions/{version}/complete", "post", "/v1/models/rail/versions/9/complete",
            Some(json!({ "points": points })), true, 404),
        ("/v1/complete", "post", "/v1/complete", Some(few.clone()), true, 400),
        ("/v1/complete", "post", "/v1/complete", Some(few.clone()), false, 401),
        ("/v1/models/{name}/complete", "post", "/v1/models/absent/complete",
            Some(json!({ "points": points })), true, 404),
        ("/v1/models", "get", "/v1/models", None, true, 200),
        ("/v1/models", "get", "/v1/models", None, false, 401),
        ("/v1/models/{name}", "get", "/v1/models/rail", None, true, 200),
        ("/v1/models/{name}", "get", "/v1/models/absent", None, true, 404),
        ("/v2/health/live", "get", "/v2/health/live", None, false, 200),
        ("/v2/health/ready", "get", "/v2/health/ready", None, false, 200),
        ("/v2", "get", "/v2", None, true, 200),
        ("/v2/models/{name}", "get", "/v2/models/rail", None, true, 200),
        ("/v2/models/{name}", "get", "/v2/models/absent", None, true, 404),
        ("/v2/models/{name}/versions/{version}", "get", "/v2/models/rail/versions/1", None, true, 200),
        ("/v2/models/{name}/versions/{version}", "get", "/v2/models/rail/versions/7", None, true, 404),
        ("/v2/models/stats", "get", "/v2/models/stats", None, true, 200),
        ("/v2/models/{name}/stats", "get", "/v2/models/rail/stats", None, true, 200),
        ("/v2/models/{name}/stats", "get", "/v2/models/absent/stats", None, true, 404),
        ("/v2/models/{name}/versions/{version}/stats", "get", "/v2/models/rail/versions/1/stats", None, true, 200),
        ("/v2/models/{name}/config", "get", "/v2/models/rail/config", None, true, 200),
        ("/v2/models/{name}/config", "get", "/v2/models/absent/config", None, true, 404),
        ("/v2/models/{name}/versions/{version}/config", "get", "/v2/models/rail/versions/1/config", None, true, 200),
        ("/v2/models/{name}/ready", "get", "/v2/models/rail/ready", None, true, 200),
        ("/v2/models/{name}/versions/{version}/ready", "get", "/v2/models/rail/versions/1/ready", None, true, 200),
        ("/v2/models/{name}/ready", "get", "/v2/models/absent/ready", None, true, 404),
        ("/v2/models/{name}/infer", "post", "/v2/models/rail/infer", Some(infer.clone()), true, 200),
        ("/v2/models/{name}/versions/{version}/infer", "post", "/v2/models/rail/versions/1/infer",
            Some(json!({"inputs": []})), true, 400),
        ("/v2/models/{name}/infer", "post", "/v2/models/rail/infer", Some(infer), false, 401),
        ("/v2/repository/index", "post", "/v2/repository/index", Some(json!({"ready": true})), true, 200),
        ("/v2/repository/index", "post", "/v2/repository/index", Some(json!({"ready": 1})), true, 400),
        ("/v2/repository/index", "post", "/v2/repository/index", Some(json!({})), false, 401),
    ];
    let mut answers = Vec::new();
    for (path, method, url, body, keyed, status) in calls {
        let request = match &body {
            Some(b) => c.post(server.url(url)).json(b),
            None => c.get(server.url(url)),
        };
        let request = if keyed {
            request.header("authorization", "Bearer k1")
        } else {
            request
        };
        let r = request.send().unwrap();
        assert_eq!(r.status().as_u16(), status, "{method} {url}");
        let media = r.headers()["content-type"].to_str().unwrap().to_string();
        assert!(
            media.starts_with("application/json"),
            "{method} {url}: {media}"
        );
        let body: Value = r.json().unwrap();
        answers.push(
            json!({"path": path, "method": method, "url": url, "status": status,
                            "body": body}),
        );
    }
    // Every path that answers JSON has an answer checked here (but the document's own).
    for (path, ops) in doc["paths"].as_object().unwrap() {
        let json_answers = ops.as_object().unwrap().values().any(|op| {
            op["responses"]["200"]["content"]
                .get("application/json")
                .is_some()
        });
        if json_answers && path != "/openapi.json" {
            assert!(
                answers.iter().any(|a| a["path"] == *path),
                "no answer of {path} is checked"
            );
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let (doc_path, answers_path) = (
        dir.path().join("openapi.json"),
        dir.path().join("answers.json"),
    );
    std::fs::write(&doc_path, &doc_text).unwrap();
    std::fs::write(&answers_path, serde_json::to_vec(&answers).unwrap()).unwrap();
    let out = crate::common::python()
        .arg("-c")
        .arg(VALIDATE_OPENAPI)
        .arg(&doc_path)
        .arg(&answers_path)
        .output()
        .expect("run the OpenAPI validator");
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
    assert_eq!(
        String::from_utf8_lossy(&out.stdout).trim(),
        answers.len().to_string()
    );
}

#[test]
fn a_georeferenced_las_body_is_completed_in_its_frame_and_answered_in_json_ply_or_laz() {
    use aranet_geometry::io::{Format, read_located, write_located};

    let repo = repository();
    let server = Server::start(repo.path(), &[], &[]);
    let scan = survey_scan((1, 2));
    let mut laz = Vec::new();
    write_located(&scan, Format::Las { compressed: true }, &mut laz).unwrap();
    let url = server.url("/v1/models/rail/complete");
    let send = |accept: &str| {
        client()
            .post(&url)
            .header("content-type", "application/vnd.laszip")
            .header("accept", accept)
            .body(laz.clone())
            .send()
            .unwrap()
    };
    let input: Vec<[f64; 3]> = scan.absolute().collect();
    // JSON: the points relative to `origin`, which restores the survey coordinates.
    let answer: Value = send("application/json").json().unwrap();
    let origin: Vec<f64> = answer["origin"]
        .as_array()
        .expect("an origin for a recentred scan")
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(origin[0] > 5e6, "{origin:?}");
    let points = answer["points"].as_array().unwrap();
    assert_eq!(answer["source"].as_array().unwrap().len(), points.len());
    for (p, q) in points.iter().zip(&input) {
        for k in 0..3 {
            let absolute = origin[k] + p[k].as_f64().unwrap();
            assert!((absolute - q[k]).abs() <= 1e-3, "{absolute} vs {}", q[k]);
        }
    }
    // LAZ: in the scan's frame, `source` in user_data.
    let response = send("application/vnd.laszip");
    assert_eq!(response.headers()["content-type"], "application/vnd.laszip");
    let done = read_located(
        &response.bytes().unwrap(),
        Format::Las { compressed: true },
        &ReadLimits::default(),
    )
    .unwrap();
    let frame = done.las_frame().unwrap();
    assert_eq!(frame.offset, [5_432_000.0, 612_000.0, 0.0]);
    assert!(frame.vlrs.iter().any(|v| v.record_id == 2112));
    let done: Vec<[f64; 3]> = done.absolute().collect();
    assert_eq!(done.len(), points.len());
    for (a, b) in input.iter().zip(&done) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() <= 1e-3, "{a:?} vs {b:?}");
        }
    }
    // PLY: relative points and the origin in a header comment.
    let ply = send("application/x-ply").bytes().unwrap();
    let (_, comments) = read_ply_with_comments(&ply, &ReadLimits::default()).unwrap();
    assert!(
        comments.iter().any(|c| c.starts_with("origin [5432")),
        "{comments:?}"
    );
    // A LAS body that lies about its count: 400 with the header check's message.
    let mut bad = Vec::new();
    write_located(&scan, Format::Las { compressed: false }, &mut bad).unwrap();
    bad[107..111].copy_from_slice(&5_000u32.to_le_bytes());
    let response = client()
        .post(&url)
        .header("content-type", "application/vnd.las")
        .body(bad)
        .send()
        .unwrap();
    let message = bad_request_message(response);
    assert!(message.contains("records"), "{message}");
}

#[test]
fn an_e57_body_is_completed_in_its_frame_and_answered_in_e57() {
    use aranet_geometry::io::{Format, read_located, write_located};

    let repo = repository();
    let server = Server::start(repo.path(), &[], &[]);
    let scan = survey_scan((1, 2));
    let mut e57 = Vec::new();
    write_located(&scan, Format::E57, &mut e57).unwrap();
    let url = server.url("/v1/models/rail/complete");
    let send = |body: Vec<u8>, accept: &str| {
        client()
            .post(&url)
            .header("content-type", "application/vnd.e57")
            .header("accept", accept)
            .body(body)
            .send()
            .unwrap()
    };
    let response = send(e57.clone(), "application/vnd.e57");
    assert_eq!(response.status(), StatusCode::OK);
    assert_eq!(response.headers()["content-type"], "application/vnd.e57");
    let done = read_located(
        &response.bytes().unwrap(),
        Format::E57,
        &ReadLimits::default(),
    )
    .unwrap();
    assert!(done.origin[0] > 5e6, "{:?}", done.origin);
    assert_eq!(done.cloud.len(), scan.cloud.len() + 512);
    for (a, b) in scan.absolute().zip(done.absolute()) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() <= 1e-3, "{a:?} vs {b:?}");
        }
    }
    // Cut short: 400 with the reader's message, and the server keeps serving.
    let response = send(e57[..e57.len() - 1024].to_vec(), "application/json");
    let message = bad_request_message(response);
    assert!(message.contains("E57"), "{message}");
    assert_eq!(send(e57, "application/json").status(), StatusCode::OK);
}
