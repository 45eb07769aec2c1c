//! The Open Inference Protocol v2: the stock Python `tritonclient[http,grpc]` completes a cloud
//! against the real `aranet serve` over REST (JSON and binary tensors) and gRPC, and gets the
//! same prediction as `/v1/complete`.

use crate::serve_support::{Server, lower_half, repository, sphere};
use aranet_geometry::cloud::Point;
use serde_json::json;

#[test]
fn tritonclient_completes_a_cloud_over_http_and_grpc() {
    let repo = repository();
    let server = Server::start(repo.path(), &[], &[]);
    let scan = lower_half(&sphere(3000, 120.0, [1500.0, -200.0, 40.0]), -200.0);
    let dir = tempfile::tempdir().unwrap();
    let scan_path = dir.path().join("scan.f32");
    let raw: Vec<u8> = scan
        .iter()
        .flatten()
        .flat_map(|c| c.to_le_bytes())
        .collect();
    std::fs::write(&scan_path, raw).unwrap();
    let report = server.python_report(
        "oip_client.py",
        &[scan_path.as_os_str(), dir.path().as_os_str()],
    );
    let rest = server.post_json("/v1/complete", &json!({ "points": scan }));
    let expected: Vec<Point> = serde_json::from_value(rest["predicted"].clone()).unwrap();
    let filtered = server.post_json(
        "/v1/complete",
        &json!({ "points": scan, "options": { "surface_k": 20.0 } }),
    );
    let kept = filtered["quality"]["surface"]["kept"].as_u64().unwrap();
    assert!(kept < 512, "{}", filtered["quality"]);
    let read_points = |name: &str| -> Vec<Point> {
        std::fs::read(dir.path().join(name))
            .unwrap()
            .chunks_exact(12)
            .map(|b| {
                let f = |i: usize| f32::from_le_bytes(b[i..i + 4].try_into().unwrap());
                [f(0), f(4), f(8)]
            })
            .collect()
    };
    for protocol in ["http", "grpc"] {
        let r = &report[protocol];
        // The same filter over OIP: the same block, the same kept points.
        assert_eq!(
            r["filtered"]["surface"], filtered["quality"]["surface"],
            "{protocol}"
        );
        assert_eq!(r["filtered"]["predicted_shape"], json!([kept, 3]));
        let got = read_points(&format!("{protocol}-filtered.f32"));
        assert_eq!(
            got,
            serde_json::from_value::<Vec<Point>>(filtered["predicted"].clone()).unwrap()
        );
        assert_eq!(r["live"], true, "{r}");
        assert_eq!(r["ready"], true);
        assert_eq!(r["model_ready"], true);
        assert_eq!(r["absent_ready"], false);
        assert_eq!(r["server_name"], "aranet");
        assert_eq!(r["inputs"], json!(["points", "reference"]));
        assert_eq!(
            r["outputs"],
            json!(["completed", "source", "predicted", "report"])
        );
        let cases: &[&str] = if protocol == "http" {
            &["binary", "json"]
        } else {
            &["binary"]
        };
        for case in cases {
            let c = &r[*case];
            assert_eq!(
                c["completed_shape"],
                json!([scan.len() + 512, 3]),
                "{protocol} {case}"
            );
            assert_eq!(c["source_predicted"], 512);
            assert_eq!(c["predicted_shape"], json!([512, 3]));
            assert_eq!(c["basis"], "reference_free");
            assert_eq!(c["id"], format!("{protocol}-{case}"));
            let got = read_points(&format!("{protocol}-{case}.f32"));
            assert_eq!(got, expected, "{protocol} {case} differs from /v1/complete");
        }
        assert!(r["too_few_error"].as_str().unwrap().contains("64"), "{r}");
        assert!(
            r["unknown_model_error"]
                .as_str()
                .unwrap()
                .contains("absent"),
            "{r}"
        );
    }
}
