//! The `aranet` binary end to end: synth → convert → inspect → metrics, and clean failures.

use std::path::Path;

use crate::common::{aranet, ok};

fn json(args: &[&str]) -> serde_json::Value {
    serde_json::from_str(&ok(args)).expect("JSON output")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

#[test]
fn synth_convert_inspect_metrics_pipeline() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("rail");
    ok(&[
        "synth",
        "--out",
        s(&data),
        "--per-family",
        "2",
        "--seed",
        "3",
        "--points",
        "1024",
        "--families",
        "wheelset,i_beam",
        "--previews",
        "1",
    ]);
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(data.join("manifest.json")).unwrap()).unwrap();
    assert!(manifest.is_object());
    assert!(data.join("previews").read_dir().unwrap().count() >= 2);

    let sample = data.join("wheelset/00000");
    let complete_ply = dir.path().join("complete.ply");
    let partial_pcd = dir.path().join("partial.pcd");
    ok(&["convert", s(&sample.join("complete.bin")), s(&complete_ply)]);
    ok(&[
        "convert",
        s(&sample.join("partial.bin")),
        s(&partial_pcd),
        "--ascii",
    ]);
    assert!(
        std::fs::read_to_string(&partial_pcd)
            .unwrap()
            .contains("DATA ascii")
    );

    let info = json(&["inspect", s(&complete_ply), "--json"]);
    assert_eq!(info["points"], 1024);
    assert!(info["spacing"]["mean"].as_f64().unwrap() > 0.0);
    let extent = info["extent"].as_array().unwrap();
    assert!(extent.iter().all(|e| e.as_f64().unwrap() > 0.0));

    // A cloud against itself scores zero; the partial scan against the complete one does not,
    // and every point of the partial scan lies on the complete surface: Pre→Gt ≪ Gt→Pre.
    let same = json(&[
        "metrics",
        "--pred",
        s(&complete_ply),
        "--gt",
        s(&complete_ply),
        "--json",
    ]);
    assert_eq!(same["normalised"]["chamfer_l2"], 0.0);
    assert_eq!(same["normalised"]["f_score"], 1.0);
    let m = json(&[
        "metrics",
        "--pred",
        s(&partial_pcd),
        "--gt",
        s(&complete_ply),
        "--json",
    ]);
    let (g2p, p2g) = (
        m["normalised"]["gt_to_pre"].as_f64().unwrap(),
        m["normalised"]["pre_to_gt"].as_f64().unwrap(),
    );
    assert!(g2p > 0.0 && g2p > p2g, "gt_to_pre {g2p} pre_to_gt {p2g}");
    let scale = m["scale"].as_f64().unwrap();
    let g2p_mm = m["original_units"]["gt_to_pre"].as_f64().unwrap();
    assert!((g2p_mm / (g2p * scale * scale) - 1.0).abs() < 1e-9);
}

#[test]
fn bad_arguments_and_files_fail_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.ply");
    std::fs::write(
        &bad,
        b"ply\nformat ascii 1.0\nelement vertex 1000000000000\n",
    )
    .unwrap();
    let cases: Vec<Vec<&str>> = vec![
        vec!["inspect", s(&bad)],
        vec!["inspect", "/definitely/not/here.ply"],
        vec!["convert", s(&bad), "out.xyz"],
        vec!["metrics", "--pred", s(&bad), "--gt", s(&bad)],
        vec!["synth", "--out", s(dir.path()), "--min-severity", "2"],
        vec!["synth", "--out", s(dir.path()), "--families", "teapot"],
        vec!["inspect"],
    ];
    for args in cases {
        let out = aranet(&args);
        assert!(!out.status.success(), "{args:?} should fail");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
        assert!(!err.trim().is_empty(), "{args:?} said nothing");
    }
    // Each of these fails for the reason it names.
    let xyz = dir.path().join("scan.xyz");
    std::fs::write(&xyz, "1 2 3\n4 5 6\n").unwrap();
    let d = s(dir.path());
    let named: Vec<(Vec<&str>, &str)> = vec![
        (
            vec![
                "train",
                "--arch",
                "pfnet",
                "--data",
                d,
                "--stream-seed",
                "3",
                "--out",
                d,
            ],
            "need --stream",
        ),
        (
            vec![
                "fit-familiarity",
                "--model",
                d,
                "--out",
                d,
                "--stream-of",
                d,
            ],
            "state.json",
        ),
        (
            vec![
                "fit-familiarity",
                "--model",
                d,
                "--out",
                d,
                "--stream-of",
                d,
                "--stream-pose",
                "so3",
            ],
            "leave out the stream arguments",
        ),
        (
            vec![
                "fit-familiarity",
                "--model",
                d,
                "--out",
                d,
                "--hint-canonical",
                "0.7",
                "--hint-up",
                "0.6",
            ],
            "sum to at most 1",
        ),
        (
            vec!["complete", s(&xyz), "--out", "o.ply", "--up", "0,1"],
            "`up` as three numbers",
        ),
        (
            vec![
                "complete",
                s(&xyz),
                "--out",
                "o.ply",
                "--up",
                "0,0,1",
                "--canonical-pose",
            ],
            "cannot be used with",
        ),
    ];
    for (args, reason) in named {
        let out = aranet(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(reason),
            "{args:?}: {err}"
        );
    }
    let out = aranet(&["inspect", "/definitely/not/here.ply"]);
    assert_eq!(
        String::from_utf8_lossy(&out.stderr).trim().lines().count(),
        1
    );
}

#[test]
fn inspect_arch_prints_the_published_parameter_totals() {
    for (arch, total) in [
        ("pfnet", 76_567_576u64),
        ("pfnet-discriminator", 197_505),
        ("pcn", 6_861_059),
    ] {
        let info = json(&["inspect", "--arch", arch, "--json"]);
        assert_eq!(info["total_params"], total, "{arch}");
        let layers: u64 = info["layers"]
            .as_array()
            .unwrap()
            .iter()
            .map(|l| l[1].as_u64().unwrap())
            .sum();
        assert_eq!(
            layers, total,
            "{arch}: per-layer counts add up to the total"
        );
    }
    assert!(!aranet(&["inspect", "--arch", "resnet"]).status.success());
}

#[test]
fn bench_prints_a_json_report() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("bench.json");
    let report = json(&[
        "bench",
        "--arch",
        "aranet-compact",
        "--batch",
        "1,2",
        "--workers",
        "2",
        "--reps",
        "2",
        "--warmup",
        "1",
        "--json",
        s(&file),
    ]);
    let written: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&file).unwrap()).unwrap();
    assert_eq!(report, written);
    assert_eq!(report["arch"], "aranet-compact");
    assert_eq!(report["backend"], "flex");
    assert_eq!(report["form"], "fused");
    assert_eq!(report["workers"], 2);
    let runs = report["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    for (run, batch) in runs.iter().zip([1, 2]) {
        assert_eq!(run["batch"], batch);
        assert_eq!(run["forwards"], 4, "2 workers × 2 reps");
        for key in ["median", "p90", "min", "max"] {
            assert!(run["ms_per_sample"][key].as_f64().unwrap() > 0.0, "{key}");
        }
        assert!(run["throughput_samples_per_s"].as_f64().unwrap() > 0.0);
        assert!(run["peak_rss_mib"].as_f64().unwrap() > 0.0);
    }

    // ndarray, fused form; PCN in the module form.
    let report = json(&[
        "bench",
        "--arch",
        "aranet-compact",
        "--batch",
        "1",
        "--backend",
        "ndarray",
        "--reps",
        "1",
        "--warmup",
        "0",
    ]);
    assert_eq!(report["backend"], "ndarray");
    let report = json(&[
        "bench", "--arch", "pcn", "--batch", "1", "--form", "module", "--reps", "1", "--warmup",
        "0",
    ]);
    assert_eq!(report["form"], "module");

    let out = aranet(&["bench", "--arch", "pfnet-discriminator", "--batch", "1"]);
    assert!(!out.status.success());
    let out = aranet(&["bench", "--arch", "pcn", "--batch", "0"]);
    assert!(!out.status.success());
}

#[test]
fn bench_times_a_model_directory_as_served() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let model = root.join("models/aranet-rail");
    let scan = root.join("tests/fixtures/aranet-rail/coupler/partial.bin");
    let bench = |extra: &[&str]| {
        let mut args = vec![
            "bench",
            "--model",
            s(&model),
            "--scan",
            s(&scan),
            "--reps",
            "2",
            "--warmup",
            "1",
        ];
        args.extend_from_slice(extra);
        json(&args)
    };
    let report = bench(&["--batch", "1,2"]);
    let manifest = std::fs::read_to_string(model.join("model.toml")).unwrap();
    let arch = report["arch"].as_str().unwrap();
    assert!(
        manifest.contains(&format!("arch = \"{arch}\"")),
        "{arch}: {manifest}"
    );
    assert_eq!(report["model"], s(&model));
    assert_eq!(report["form"], "as served");
    let points = std::fs::metadata(&scan).unwrap().len() / 12;
    assert_eq!(report["stages"]["points"], points);
    for stage in ["preprocess_ms", "postprocess_ms"] {
        assert!(
            report["stages"][stage]["median"].as_f64().unwrap() > 0.0,
            "{stage}"
        );
    }
    let runs = report["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    for run in runs {
        assert_eq!(run["forwards"], 2);
        assert!(run["ms_per_batch"]["median"].as_f64().unwrap() > 0.0);
    }

    // --whole-request times every step of the batch's requests short of the transport.
    let whole = bench(&["--batch", "2", "--whole-request"]);
    assert_eq!(whole["form"], "whole request");
    assert_eq!(whole["runs"][0]["forwards"], 2);
    assert!(
        whole["runs"][0]["ms_per_sample"]["median"]
            .as_f64()
            .unwrap()
            > 0.0
    );
    // It needs --model.
    let arch_whole = aranet(&["bench", "--arch", "pcn", "--whole-request"]);
    assert!(!arch_whole.status.success());

    // --model needs --scan and excludes --arch; a missing directory or scan is named.
    let model_only = aranet(&["bench", "--model", s(&model)]);
    assert!(!model_only.status.success());
    let both = aranet(&[
        "bench",
        "--arch",
        "pcn",
        "--model",
        s(&model),
        "--scan",
        s(&scan),
    ]);
    assert!(!both.status.success());
    let missing = aranet(&["bench", "--model", "/nonexistent", "--scan", s(&scan)]);
    let stderr = String::from_utf8_lossy(&missing.stderr);
    assert!(
        !missing.status.success() && stderr.contains("/nonexistent"),
        "{stderr}"
    );
    let no_scan = aranet(&["bench", "--model", s(&model), "--scan", "/nonexistent.ply"]);
    let stderr = String::from_utf8_lossy(&no_scan.stderr);
    assert!(
        !no_scan.status.success() && stderr.contains("nonexistent.ply"),
        "{stderr}"
    );
}
