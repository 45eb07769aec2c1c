//! `aranet complete` runs the service's pipeline offline: for the same scan and model its
//! answer equals the server's (timing, request id and batch size aside).

use std::process::Command;

use crate::serve_support::{
    Server, client, lower_half, repository, sphere, survey_scan, write_ply_file,
};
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

#[test]
fn a_georeferenced_las_scan_is_converted_to_laz_and_e57_inspected_and_completed_in_its_own_frame() {
    use aranet_geometry::io::{Format, read_path_located, write_path_located};

    let repo = repository();
    let dir = tempfile::tempdir().unwrap();
    let scan = survey_scan((1, 4));
    let origin = scan.origin;
    let las = dir.path().join("scan.las");
    write_path_located(&scan, Format::Las { compressed: false }, &las).unwrap();
    let aranet = |args: &[&std::ffi::OsStr]| {
        let out = Command::new(env!("CARGO_BIN_EXE_aranet"))
            .args(args)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    };
    let laz = dir.path().join("scan.laz");
    aranet(&["convert".as_ref(), las.as_os_str(), laz.as_os_str()]);
    let info: Value = serde_json::from_str(&aranet(&[
        "inspect".as_ref(),
        laz.as_os_str(),
        "--json".as_ref(),
    ]))
    .unwrap();
    assert_eq!(info["points"], 1200, "{info}");
    assert_eq!(info["las"]["version"], "1.4", "{info}");
    assert_eq!(
        info["las"]["vlrs"],
        serde_json::json!(["LASF_Projection/2112"])
    );
    assert!(info["origin"][0].as_f64().unwrap() > 5e6, "{info}");
    // A converted file against the LAS it came from: the same points.
    let same_points_as_the_las = |file: &std::path::Path| {
        let same: Value = serde_json::from_str(&aranet(&[
            "metrics".as_ref(),
            "--pred".as_ref(),
            file.as_os_str(),
            "--gt".as_ref(),
            las.as_os_str(),
            "--json".as_ref(),
        ]))
        .unwrap();
        assert!(
            same["original_units"]["chamfer_l2"].as_f64().unwrap() < 1e-8,
            "{}: {same}",
            file.display()
        );
    };
    same_points_as_the_las(&laz);
    // E57 from the LAZ: one scan in the same coordinates.
    let e57 = dir.path().join("scan.e57");
    aranet(&["convert".as_ref(), laz.as_os_str(), e57.as_os_str()]);
    let info: Value = serde_json::from_str(&aranet(&[
        "inspect".as_ref(),
        e57.as_os_str(),
        "--json".as_ref(),
    ]))
    .unwrap();
    assert_eq!(info["points"], 1200, "{info}");
    assert_eq!(info["e57"]["scans"], 1, "{info}");
    assert!(info["origin"][0].as_f64().unwrap() > 5e6, "{info}");
    same_points_as_the_las(&e57);

    let out = dir.path().join("done.laz");
    aranet(&[
        "complete".as_ref(),
        laz.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
        "--model".as_ref(),
        repo.path().join("rail").as_os_str(),
    ]);
    let done = read_path_located(&out, &ReadLimits::default()).unwrap();
    let frame = done.las_frame().unwrap();
    assert_eq!(frame.offset, [5_432_000.0, 612_000.0, 0.0]);
    assert!(frame.vlrs.iter().any(|v| v.record_id == 2112));
    let done: Vec<[f64; 3]> = done.absolute().collect();
    let input: Vec<[f64; 3]> = scan.absolute().collect();
    assert!(done.len() > input.len(), "the prediction is added");
    // The observed points come back at the file's precision, not f32's half metre.
    for (a, b) in input.iter().zip(&done) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() <= 1e-3, "{a:?} vs {b:?}");
        }
    }
    // The predicted points lie near the scan, in survey coordinates.
    for p in &done[input.len()..] {
        let d = (0..3)
            .map(|k| (p[k] - origin[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(d < 20.0, "a predicted point {d} m from the part: {p:?}");
    }
}
