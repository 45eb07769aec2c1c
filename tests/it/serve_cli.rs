//! `aranet complete` runs the service's pipeline offline: for the same scan and model its
//! answer equals the server's (timing, request id and batch size aside).

use std::process::Command;

use crate::serve_support::{Server, client, lower_half, repository, sphere, write_ply_file};
use aranet_geometry::io::ReadLimits;
use aranet_geometry::io::ply::read_ply_with_comments;
use serde_json::Value;

#[test]
fn the_cli_answer_equals_the_servers_for_the_same_input_and_model() {
    let repo = repository();
    let dir = tempfile::tempdir().unwrap();
    let scan = lower_half(&sphere(2400, 30.0, [10.0, 20.0, 30.0]), 20.0);
    let reference = sphere(1500, 30.0, [10.0, 20.0, 30.0]);
    let write = |name: &str, points: &[[f32; 3]]| {
        let path = dir.path().join(name);
        write_ply_file(&path, points);
        path
    };
    let input = write("scan.ply", &scan);
    let reference_path = write("reference.ply", &reference);
    let out = dir.path().join("done.ply");
    let json = dir.path().join("done.json");
    // `aranet complete` of the scan with the test model, writing `out`.
    let complete = |out: &std::path::Path| {
        let mut command = Command::new(env!("CARGO_BIN_EXE_aranet"));
        command
            .arg("complete")
            .arg(&input)
            .arg("--out")
            .arg(out)
            .arg("--model")
            .arg(repo.path().join("rail"));
        command
    };
    let status = complete(&out)
        .arg("--reference")
        .arg(&reference_path)
        .arg("--json")
        .arg(&json)
        .status()
        .unwrap();
    assert!(status.success());
    let offline: Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();

    let server = Server::start(repo.path(), &[], &[]);
    let online: Value = client()
        .post(server.url("/v1/models/rail/complete"))
        .json(&serde_json::json!({ "points": scan, "reference": reference }))
        .send()
        .unwrap()
        .json()
        .unwrap();
    for key in [
        "model",
        "version",
        "points",
        "source",
        "predicted",
        "sampling",
        "quality",
    ] {
        assert_eq!(offline[key], online[key], "{key}");
    }
    assert_eq!(offline["predicted"].as_array().unwrap().len(), 512);

    // With the surface filter: the same answer too, and it says what it kept.
    let filtered = dir.path().join("filtered.json");
    let status = complete(&dir.path().join("filtered.ply"))
        .args(["--surface-k", "20"])
        .arg("--json")
        .arg(&filtered)
        .status()
        .unwrap();
    assert!(status.success());
    let offline: Value = serde_json::from_slice(&std::fs::read(&filtered).unwrap()).unwrap();
    let online: Value = client()
        .post(server.url("/v1/models/rail/complete"))
        .json(&serde_json::json!({ "points": scan, "options": { "surface_k": 20 } }))
        .send()
        .unwrap()
        .json()
        .unwrap();
    for key in ["points", "source", "predicted", "quality"] {
        assert_eq!(offline[key], online[key], "{key}");
    }
    let kept = offline["quality"]["surface"]["kept"].as_u64().unwrap();
    assert!(kept < 512);
    assert_eq!(offline["predicted"].as_array().unwrap().len() as u64, kept);

    // A factor the service refuses, the CLI refuses too: one line naming it, exit ≠ 0.
    for bad in ["-1", "NaN", "inf"] {
        let output = complete(&dir.path().join("refused.ply"))
            .arg(format!("--surface-k={bad}"))
            .output()
            .unwrap();
        assert!(!output.status.success(), "--surface-k={bad} was accepted");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
        assert!(stderr.contains("surface_k"), "{stderr}");
        assert!(!dir.path().join("refused.ply").exists());
    }

    let (cloud, comments) =
        read_ply_with_comments(&std::fs::read(&out).unwrap(), &ReadLimits::default()).unwrap();
    assert_eq!(cloud.len(), scan.len() + 512);
    let source = cloud.attribute("source").unwrap();
    assert_eq!(source.values.iter().filter(|&&v| v == 1.0).count(), 512);
    assert!(comments.iter().any(|c| c.starts_with("quality ")));
}
