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
        let config = &r["config"];
        assert_eq!(config["max_batch_size"], 0, "{config}");
        assert_eq!(
            config["inputs"],
            json!([["points", "TYPE_FP32"], ["reference", "TYPE_FP32"]]),
            "{config}"
        );
        assert!(config["instances"].as_u64().unwrap() >= 1, "{config}");
        assert!(
            config["max_batch"]
                .as_str()
                .unwrap()
                .parse::<usize>()
                .unwrap()
                >= 1
        );
        // Each protocol's completions so far (two cases on HTTP, one on gRPC) are counted.
        let stats = &r["stats"];
        assert!(stats["inference_count"].as_u64().unwrap() >= 1, "{stats}");
        assert_eq!(stats["success"], stats["inference_count"], "{stats}");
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

/// Triton's own load tool, `perf_analyzer` (tests/python/perf-analyzer.sh puts it in place; the
/// path comes in `ARANET_PERF_ANALYZER`), drives the server over HTTP and over gRPC: it reads
/// the model's metadata and Triton configuration, sends the scan of an input-data file at
/// concurrency 1 for 10 requests a window, and writes its throughput and latencies.
#[test]
fn tritons_perf_analyzer_loads_the_server_over_http_and_grpc() {
    let exe = std::env::var_os("ARANET_PERF_ANALYZER")
        .map(std::path::PathBuf::from)
        .or_else(|| {
            std::env::var_os("HOME").map(|h| {
                std::path::PathBuf::from(h).join(".cache/aranet-perf-analyzer/perf_analyzer")
            })
        })
        .unwrap();
    assert!(
        exe.exists(),
        "perf_analyzer not found at {} — run tests/run.sh (tests/python/perf-analyzer.sh) or set \
         ARANET_PERF_ANALYZER",
        exe.display()
    );
    let repo = repository();
    let server = Server::start(repo.path(), &[], &[]);
    let scan = lower_half(&sphere(3000, 120.0, [1500.0, -200.0, 40.0]), -200.0);
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("input.json");
    let content: Vec<f32> = scan.iter().flatten().copied().collect();
    let input = json!({"data": [{"points": {"content": content, "shape": [scan.len(), 3]}}]});
    std::fs::write(&data, input.to_string()).unwrap();
    for (protocol, url) in [("http", server.url("")), ("grpc", server.grpc.clone())] {
        let csv = dir.path().join(format!("{protocol}.csv"));
        let out = std::process::Command::new(&exe)
            .args(["-m", "rail", "-i", protocol, "-u"])
            .arg(url.trim_start_matches("http://"))
            .arg("--input-data")
            .arg(&data)
            .args(["--measurement-mode", "count_windows"])
            .args(["--measurement-request-count", "10"])
            .args(["--stability-percentage", "100", "--max-trials", "3"])
            .arg("-f")
            .arg(&csv)
            .env("LD_LIBRARY_PATH", exe.parent().unwrap().join("lib"))
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{protocol}: {stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        // Concurrency,Inferences/Second,Client Send,Client Recv,p50 latency,…
        let report = std::fs::read_to_string(&csv).unwrap();
        let row: Vec<f64> = report
            .lines()
            .nth(1)
            .unwrap_or_else(|| panic!("{protocol}: no measurement in {report}"))
            .split(',')
            .map(|v| v.parse().unwrap())
            .collect();
        assert_eq!(row[0], 1.0, "{protocol}: concurrency");
        assert!(row[1] > 0.0, "{protocol}: throughput {report}");
        assert!(row[4] > 0.0, "{protocol}: p50 latency {report}");
    }
}
