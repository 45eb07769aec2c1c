//! The backend choice: `backend` in model.toml (default flex, unknown names refused),
//! `--backend` on `aranet complete` and `aranet serve` overriding it, the same answer on both.

use std::path::Path;
use std::process::Command;

use crate::serve_support::{
    Server, add_model, client, lower_half, sphere, tiny_manifest, write_ply_file,
};
use aranet_core::Backend;
use aranet_models::package::{Manifest, ModelPackage, PackageError};
use serde_json::Value;

fn complete(model: &Path, input: &Path, out: &Path, backend: Option<&str>) -> Value {
    let json = out.with_extension("json");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_aranet"));
    cmd.arg("complete")
        .arg(input)
        .arg("--out")
        .arg(out)
        .arg("--model")
        .arg(model)
        .arg("--json")
        .arg(&json);
    if let Some(b) = backend {
        cmd.args(["--backend", b]);
    }
    let output = cmd.output().unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap()
}

/// Every number of the `predicted` field, flattened.
fn predicted(v: &Value) -> Vec<f64> {
    fn flatten(v: &Value, out: &mut Vec<f64>) {
        match v {
            Value::Array(items) => items.iter().for_each(|i| flatten(i, out)),
            Value::Number(n) => out.push(n.as_f64().unwrap()),
            other => panic!("unexpected {other}"),
        }
    }
    let mut out = Vec::new();
    flatten(&v["predicted"], &mut out);
    out
}

#[test]
fn model_toml_names_the_backend_and_the_cli_overrides_it() {
    let root = tempfile::tempdir().unwrap();
    let mut manifest = tiny_manifest("rail", "1");
    manifest.backend = Backend::Ndarray;
    let dir = add_model(root.path(), "rail", &manifest, 7);
    let text = std::fs::read_to_string(dir.join("model.toml")).unwrap();
    assert!(text.contains("backend = \"ndarray\""), "{text}");
    assert_eq!(Manifest::read(&dir).unwrap().backend, Backend::Ndarray);
    let opened = ModelPackage::open(&dir, None).unwrap();
    assert_eq!(opened.manifest.backend, Backend::Ndarray);
    let opened = ModelPackage::open(&dir, Some(Backend::Flex)).unwrap();
    assert_eq!(opened.manifest.backend, Backend::Flex);

    // No key: flex, and the key is not written for the default.
    let rail_text = text;
    let flex_dir = add_model(root.path(), "plain", &tiny_manifest("plain", "1"), 7);
    let text = std::fs::read_to_string(flex_dir.join("model.toml")).unwrap();
    assert!(!text.contains("backend"), "{text}");
    assert_eq!(Manifest::read(&flex_dir).unwrap().backend, Backend::Flex);

    // An unknown backend is a manifest error naming it.
    std::fs::write(
        dir.join("model.toml"),
        rail_text.replace("backend = \"ndarray\"", "backend = \"cuda\""),
    )
    .unwrap();
    let err = Manifest::read(&dir).unwrap_err();
    assert!(matches!(err, PackageError::Manifest(_)), "{err}");
    assert!(err.to_string().contains("cuda"), "{err}");
    std::fs::write(dir.join("model.toml"), &rail_text).unwrap();

    // `aranet complete`: model.toml's ndarray, --backend flex, same answer within 1e-4.
    let scan = lower_half(&sphere(2400, 30.0, [10.0, 20.0, 30.0]), 20.0);
    let input = root.path().join("scan.ply");
    write_ply_file(&input, &scan);
    let on_ndarray = complete(&dir, &input, &root.path().join("a.ply"), None);
    let on_flex = complete(&dir, &input, &root.path().join("b.ply"), Some("flex"));
    for v in [&on_ndarray, &on_flex] {
        let t = v["predicted"].to_string();
        eprintln!(
            "nulls {} pos {:?}",
            t.matches("null").count(),
            t.find("null").map(|i| &t[i.saturating_sub(200)..i + 50])
        );
    }
    let (a, b) = (predicted(&on_ndarray), predicted(&on_flex));
    assert_eq!(a.len(), 512 * 3);
    let diff = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    // Predictions are in the scan's frame (radius 30): 1e-4 of the normalised unit is 3e-3.
    assert!(diff < 3e-3, "flex and ndarray differ by {diff}");

    // A bad --backend is one line and a non-zero exit.
    let out = Command::new(env!("CARGO_BIN_EXE_aranet"))
        .args(["complete", "x.ply", "--out", "y.ply", "--backend", "cuda"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("cuda"));

    // `aranet serve --backend ndarray` serves the same answer and logs its backend.
    std::fs::remove_dir_all(&flex_dir).unwrap();
    let server = Server::start(root.path(), &["--backend", "ndarray"], &[]);
    let online: Value = client()
        .post(server.url("/v1/models/rail/complete"))
        .json(&serde_json::json!({ "points": scan }))
        .send()
        .unwrap()
        .json()
        .unwrap();
    assert!(online.get("predicted").is_some(), "{online}");
    assert_eq!(
        predicted(&online),
        a,
        "the server on ndarray = complete on ndarray"
    );
    let logs = server.logs();
    assert!(
        logs.contains(r#""backend":"ndarray""#) || logs.contains(r#"\"backend\":\"ndarray\""#),
        "{logs}"
    );
}
