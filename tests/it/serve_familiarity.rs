//! Familiarity end to end: `aranet fit-familiarity` writes a reference into a model directory,
//! and the model's answers carry `quality.familiarity` alike over REST and gRPC, counted in the
//! `aranet_quality_familiarity` histogram; a reference of the wrong width is refused on load.

use std::process::Command;

use crate::serve_support::{Server, lower_half, repository, sphere};
use aranet_models::Familiarity;
use aranet_models::package::{Manifest, ModelPackage};
use aranet_serve::grpc::encode_points;
use aranet_serve::grpc::proto::aranet::CompleteRequest;
use serde_json::{Value, json};

#[test]
fn fit_familiarity_writes_a_reference_and_answers_carry_the_familiarity() {
    let repo = repository();
    let model = repo.path().join("rail");
    let out = tempfile::tempdir().unwrap();
    let status = Command::new(env!("CARGO_BIN_EXE_aranet"))
        .args(["fit-familiarity", "--reference", "24", "--held-out", "16"])
        .args([
            "--k",
            "3",
            "--stream-points",
            "1024",
            "--stream-pose",
            "so3",
        ])
        .args(["--write", "--model"])
        .arg(&model)
        .arg("--out")
        .arg(out.path())
        .status()
        .unwrap();
    assert!(status.success());
    let report: Value =
        serde_json::from_slice(&std::fs::read(out.path().join("familiarity.json")).unwrap())
            .unwrap();
    assert_eq!(
        (&report["reference"], &report["held_out"], &report["k"]),
        (&json!(24), &json!(16), &json!(3)),
        "{report}"
    );
    let manifest = Manifest::read(&model).unwrap();
    let entry = manifest.familiarity.clone().expect("--write records it");
    assert!(entry.fitted_on.contains("24 reference"), "{entry:?}");
    let fitted = Familiarity::read(&model.join(&entry.file)).unwrap();
    assert_eq!(fitted.dim(), report["latent"].as_u64().unwrap() as usize);

    let scan = lower_half(&sphere(2400, 30.0, [10.0, 20.0, 30.0]), 20.0);
    let server = Server::start(repo.path(), &[], &[]);
    let rest =
        server.post_json("/v1/complete", &json!({ "points": scan }))["quality"]["familiarity"]
            .as_f64()
            .expect("a familiarity in the quality block");
    assert!((0.0..=1.0).contains(&rest), "{rest}");
    // In steps of one held-out scan.
    assert!((rest * 16.0 - (rest * 16.0).round()).abs() < 1e-4, "{rest}");
    let grpc = server.with_grpc(async |mut c| {
        c.complete(CompleteRequest {
            points: encode_points(&scan),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner()
        .quality
        .unwrap()
        .familiarity
    });
    assert_eq!(grpc.map(f64::from), Some(rest));
    let text = server.metrics_text();
    let count = text
        .lines()
        .find(|l| l.starts_with("aranet_quality_familiarity_count{"))
        .and_then(|l| l.rsplit(' ').next())
        .and_then(|v| v.parse::<f64>().ok());
    assert_eq!(count, Some(2.0), "{text}");
    drop(server);

    // A reference of another width does not load.
    Familiarity::fit(&[vec![1.0, 0.0], vec![0.0, 1.0]], &[vec![1.0, 1.0]], 1)
        .unwrap()
        .write(&model.join(&entry.file))
        .unwrap();
    let err = ModelPackage::open(&model, None)
        .and_then(|p| p.loaded())
        .err()
        .expect("a 2-channel reference loads");
    assert!(err.to_string().contains("reads 2 latent channels"), "{err}");
}
