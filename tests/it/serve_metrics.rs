//! `/metrics` of the real server after some traffic: parsed by prometheus-client's text
//! parser (the reference Python venv) and checked by `promtool check metrics`.

use std::io::Write;
use std::process::{Command, Stdio};

use crate::serve_support::{Server, client, lower_half, repository, sphere};
use serde_json::{Value, json};

#[test]
fn metrics_parse_with_a_real_prometheus_parser_and_pass_promtool() {
    let repo = repository();
    let server = Server::start(repo.path(), &[], &[]);
    let scan = lower_half(&sphere(2000, 50.0, [0.0, 0.0, 0.0]), 0.0);
    for _ in 0..3 {
        let r = client()
            .post(server.url("/v1/complete"))
            .json(&json!({ "points": scan }))
            .send()
            .unwrap();
        assert!(r.status().is_success());
    }
    let bad = client()
        .post(server.url("/v1/models/absent/complete"))
        .json(&json!({ "points": scan }))
        .send()
        .unwrap();
    assert_eq!(bad.status(), 404);
    let text = server.metrics_text();

    let mut py = crate::common::python()
        .arg(crate::common::python_script("serve_metrics.py"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    py.stdin.take().unwrap().write_all(text.as_bytes()).unwrap();
    let out = py.wait_with_output().unwrap();
    assert!(out.status.success(), "the parser refused the exposition");
    let families: Value = serde_json::from_slice(&out.stdout).unwrap();
    for name in [
        "aranet_request_duration_seconds",
        "aranet_queue_duration_seconds",
        "aranet_inference_duration_seconds",
        "aranet_preprocess_duration_seconds",
        "aranet_postprocess_duration_seconds",
        "aranet_batch_size",
        "aranet_quality_seam_gap",
        "aranet_quality_density_cv",
        "aranet_quality_missing_ratio_estimate",
        "aranet_quality_coarse_fine_consistency",
    ] {
        assert_eq!(families[name]["type"], "histogram", "{name}: {families}");
        assert!(families[name]["count"].as_f64().unwrap() >= 3.0, "{name}");
    }
    assert_eq!(families["aranet_requests"]["type"], "counter");
    assert_eq!(families["aranet_queue_depth"]["type"], "gauge");
    assert_eq!(families["aranet_inflight_requests"]["type"], "gauge");
    assert_eq!(families["aranet_model_info"]["type"], "gauge");
    assert_eq!(families["aranet_points"]["type"], "counter");
    assert!(families["process_resident_memory_bytes"].is_object());
    assert!(
        text.contains(
            "aranet_requests_total{code=\"200\",model=\"rail\",protocol=\"rest\",version=\"1\"} 3"
        ),
        "{text}"
    );
    assert!(
        text.contains(
            "aranet_requests_total{code=\"404\",model=\"\",protocol=\"rest\",version=\"\"} 1"
        ),
        "{text}"
    );

    let mut promtool = Command::new("promtool")
        .args(["check", "metrics"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("promtool (Debian package prometheus) must be installed");
    promtool
        .stdin
        .take()
        .unwrap()
        .write_all(text.as_bytes())
        .unwrap();
    let out = promtool.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "promtool: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}
