//! `aranet train` and `aranet eval` end to end on tiny models and a tiny synthetic dataset:
//! the loss falls, resume is exact, SIGINT leaves a loadable checkpoint, the reports have the
//! right rows, and bad input fails with one line.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::{aranet, ok};
use aranet_core::MultiScaleCloud;
use aranet_models::HoleGate;
use aranet_models::package::{Manifest, ModelPackage};
use burn::tensor::Device;

const TINY_ARANET: &str = r#"
[generator]
point_scales = [256, 128, 64]
encoder_channels = [8, 8, 16, 16, 32, 32]
attention_reduction = 2
trunk_channels = [64, 32, 32]
medium_channels = 8
fine_channels = [16, 8]
decoder_bn = true
refinement_channels = [8, 16]
coarse_points = 16
medium_points = 32
fine_points = 64
"#;

const TINY_PCN: &str = r#"
[pcn]
first_channels = [16, 32]
second_channels = [32, 64]
mlp_channels = [64]
folding_channels = [32]
num_coarse = 32
grid_size = 2
grid_scale = 0.05
"#;

/// The JSON file at `path`.
fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// The string field `key` of every object in the JSON array `rows`.
fn strings<'a>(rows: &'a serde_json::Value, key: &str) -> Vec<&'a str> {
    rows.as_array()
        .unwrap()
        .iter()
        .map(|r| r[key].as_str().unwrap())
        .collect()
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// `aranet CMD --model MODEL --data DATA --out OUT` (`eval`, `calibrate`).
fn model_job<'a>(cmd: &'a str, model: &'a Path, data: &'a Path, out: &'a Path) -> Vec<&'a str> {
    vec![cmd, "--model", s(model), "--data", s(data), "--out", s(out)]
}

/// 20 parts of 256 points (16 train, 2 val, 2 test) and a tiny config file.
fn fixture(dir: &Path, config: &str) -> (PathBuf, PathBuf) {
    let data = dir.join("data");
    ok(&[
        "synth",
        "--out",
        s(&data),
        "--per-family",
        "10",
        "--points",
        "256",
        "--families",
        "i_beam,bracket",
        "--corruptions",
        "viewpoint_crop,sparsity",
        "--previews",
        "0",
        "--seed",
        "5",
    ]);
    let cfg = dir.join("tiny.toml");
    std::fs::write(&cfg, config).unwrap();
    (data, cfg)
}

fn log_lines(out: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(out.join("train_log.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn train_args<'a>(data: &'a Path, cfg: &'a Path, out: &'a Path, epochs: &'a str) -> Vec<&'a str> {
    vec![
        "train",
        "--arch",
        "aranet-compact",
        "--config",
        s(cfg),
        "--data",
        s(data),
        "--out",
        s(out),
        "--epochs",
        epochs,
        "--batch",
        "4",
        "--seed",
        "3",
        "--lr",
        "1e-3",
    ]
}

/// Runs `args` with `--max-steps steps` and asserts it stopped early with a checkpoint to
/// resume.
fn stopped_early(args: &[&str], steps: &str) {
    let mut args = args.to_vec();
    args.extend(["--max-steps", steps]);
    let out = aranet(&args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("--resume"),
        "{stderr}"
    );
}

/// The learning rate of every step in a run's log.
fn learning_rates(out: &Path) -> Vec<f64> {
    log_lines(out)
        .iter()
        .filter(|v| v["type"] == "step")
        .map(|v| v["lr"].as_f64().unwrap())
        .collect()
}

fn predict(model: &Path) -> Vec<[f32; 3]> {
    let pkg = ModelPackage::load(model, &Device::flex()).expect("loadable model directory");
    let scales = pkg
        .completer
        .input_scales()
        .iter()
        .map(|&n| {
            (0..n)
                .map(|i| {
                    let t = i as f32 * 0.37;
                    [t.sin() * 0.8, t.cos() * 0.6, (t * 0.3).sin() * 0.4]
                })
                .collect()
        })
        .collect();
    pkg.completer
        .complete(&[MultiScaleCloud { scales }])
        .unwrap()
        .fine
        .remove(0)
}

#[test]
fn loss_decreases_and_resume_is_exact() {
    let dir = tempfile::tempdir().unwrap();
    let (data, cfg) = fixture(dir.path(), TINY_ARANET);
    let straight = dir.path().join("straight");
    ok(&train_args(&data, &cfg, &straight, "6"));
    for f in [
        "model.toml",
        "weights.bpk",
        "discriminator.bpk",
        "loss.png",
        "checkpoint/state.json",
    ] {
        assert!(straight.join(f).exists(), "{f} missing");
    }
    let log = log_lines(&straight);
    let cd: Vec<(u64, f64)> = log
        .iter()
        .filter(|v| v["type"] == "step")
        .map(|v| {
            (
                v["epoch"].as_u64().unwrap(),
                v["losses"]["cd_fine"].as_f64().unwrap(),
            )
        })
        .collect();
    let mean = |e: u64| {
        let v: Vec<f64> = cd.iter().filter(|c| c.0 == e).map(|c| c.1).collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    assert_eq!(cd.len(), 6 * 4);
    assert!(
        mean(5) < 0.8 * mean(0),
        "CD did not fall: {} → {}",
        mean(0),
        mean(5)
    );
    assert_eq!(log.iter().filter(|v| v["type"] == "epoch").count(), 6);

    // A run cut after 3 of its 6 epochs continues exactly.
    let resumed = dir.path().join("resumed");
    stopped_early(&train_args(&data, &cfg, &resumed, "6"), "12");
    ok(&[
        "train",
        "--resume",
        "--data",
        s(&data),
        "--out",
        s(&resumed),
    ]);
    let a: Vec<_> = log.iter().map(|v| v["losses"].clone()).collect();
    let b: Vec<_> = log_lines(&resumed)
        .iter()
        .map(|v| v["losses"].clone())
        .collect();
    assert_eq!(a, b, "the resumed run's losses differ");
    assert_eq!(predict(&straight), predict(&resumed));

    // A run started from the trained model's weights (at a rate too small to move them) scores
    // on the first epoch's batches what the trained model scores, not what a fresh one does.
    let continued = dir.path().join("continued");
    let mut args = train_args(&data, &cfg, &continued, "1");
    let lr = args.iter().position(|a| *a == "--lr").unwrap();
    args[lr + 1] = "1e-12";
    args.extend(["--init-from", s(&straight)]);
    ok(&args);
    let first: Vec<f64> = log_lines(&continued)
        .iter()
        .filter(|v| v["type"] == "step")
        .map(|v| v["losses"]["cd_fine"].as_f64().unwrap())
        .collect();
    let first = first.iter().sum::<f64>() / first.len() as f64;
    assert!(
        first < 0.5 * (mean(0) + mean(5)),
        "the continuation starts at {first}, a fresh run at {} and the trained one ends at {}",
        mean(0),
        mean(5)
    );
    let state = read_json(&continued.join("checkpoint/state.json"));
    assert_eq!(state["config"]["init_from"], s(&straight));
}

/// `aranet train --stream` on 256-point parts: `epochs` epochs of two batches of 4.
fn stream_args<'a>(cfg: &'a Path, out: &'a Path, epochs: &'a str) -> Vec<&'a str> {
    let mut args = train_args(Path::new(""), cfg, out, epochs);
    let data = args.iter().position(|a| *a == "--data").unwrap();
    args.drain(data..data + 2);
    args.extend([
        "--stream",
        "--stream-seed",
        "4",
        "--stream-points",
        "256",
        "--epoch-samples",
        "8",
        "--val-samples",
        "4",
    ]);
    args
}

/// A one-epoch stream run of the tiny ARaNet at `dir/name`: a model directory to evaluate.
fn tiny_stream_run(dir: &Path, name: &str) -> PathBuf {
    let cfg = dir.join("tiny.toml");
    std::fs::write(&cfg, TINY_ARANET).unwrap();
    let run = dir.join(name);
    ok(&stream_args(&cfg, &run, "1"));
    run
}

#[test]
fn a_stream_run_trains_on_fresh_samples_and_resumes_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("tiny.toml");
    std::fs::write(&cfg, TINY_ARANET).unwrap();
    let schedule = ["--lr-decay-at", "0.5", "--lr-gamma", "0.1"];
    let straight = dir.path().join("straight");
    ok(&[stream_args(&cfg, &straight, "3"), schedule.to_vec()].concat());
    // The decay sits at half of the 6 steps.
    let lr = learning_rates(&straight);
    assert_eq!(lr.len(), 6);
    assert!(lr[..3].iter().all(|&r| r == 1e-3), "{lr:?}");
    assert!(lr[3..].iter().all(|&r| (r - 1e-4).abs() < 1e-12), "{lr:?}");
    let log = log_lines(&straight);
    let steps: Vec<_> = log.iter().filter(|v| v["type"] == "step").collect();
    assert_eq!(steps.len(), 3 * 2);
    assert!(steps.iter().all(|v| v["data_ms"].as_f64().unwrap() > 0.0));
    // Each epoch also scores the fixed 25 % and 50 % PF-Net crops of the val parts.
    for epoch in log.iter().filter(|v| v["type"] == "epoch") {
        for key in ["val", "val_pfnet_25", "val_pfnet_50"] {
            assert_eq!(epoch[key]["samples"], 4, "{key}: {epoch}");
            assert!(epoch[key]["gt_to_pre"].as_f64().unwrap() > 0.0, "{key}");
        }
    }
    // The chosen epoch: the lowest mean Chamfer over the two crops, its model in best/.
    let epochs: Vec<_> = log.iter().filter(|v| v["type"] == "epoch").collect();
    let chamfer = |v: &serde_json::Value| v["selection_chamfer"].as_f64().unwrap();
    for e in &epochs {
        let crops = ["val_pfnet_25", "val_pfnet_50"]
            .map(|k| e[k]["gt_to_pre"].as_f64().unwrap() + e[k]["pre_to_gt"].as_f64().unwrap());
        assert!(
            (chamfer(e) - (crops[0] + crops[1]) / 2.0).abs() < 1e-12,
            "{e}"
        );
    }
    let chosen = epochs
        .iter()
        .min_by(|a, b| chamfer(a).total_cmp(&chamfer(b)))
        .unwrap();
    assert_eq!(epochs[0]["best"], true);
    let state = read_json(&straight.join("checkpoint/state.json"));
    assert_eq!(state["best"]["epoch"], chosen["epoch"], "{state}");
    let best = std::fs::read_to_string(straight.join("best/model.toml")).unwrap();
    let done = chosen["epoch"].as_u64().unwrap() + 1;
    assert!(
        best.contains(&format!("version = \"epoch-{done}\"")),
        "{best}"
    );
    predict(&straight.join("best"));
    let manifest = std::fs::read_to_string(straight.join("model.toml")).unwrap();
    assert!(
        manifest.contains("training_data_hash = \"aranet-synth-stream/2 seed 4 "),
        "{manifest}"
    );

    let resumed = dir.path().join("resumed");
    stopped_early(
        &[stream_args(&cfg, &resumed, "3"), schedule.to_vec()].concat(),
        "2",
    );
    ok(&["train", "--resume", "--out", s(&resumed)]);
    let a: Vec<_> = log.iter().map(|v| v["losses"].clone()).collect();
    let b: Vec<_> = log_lines(&resumed)
        .iter()
        .map(|v| v["losses"].clone())
        .collect();
    assert_eq!(a, b, "the resumed stream run's losses differ");
    assert_eq!(predict(&straight), predict(&resumed));

    // Re-planned on resume: 4 epochs (8 steps), the default factor 0.2 from a quarter on
    // (and the α stages moved).
    // This run also reads a `[stream]` table: its families replace the default eight.
    let replanned = dir.path().join("replanned");
    let weighted = dir.path().join("weighted.toml");
    let families = r#"[stream]
families = ["i_beam", "i_beam", "bracket"]
"#;
    std::fs::write(&weighted, format!("{TINY_ARANET}\n{families}")).unwrap();
    stopped_early(&stream_args(&weighted, &replanned, "3"), "2");
    ok(&[
        "train",
        "--resume",
        "--out",
        s(&replanned),
        "--epochs",
        "4",
        "--lr-decay-at",
        "0.25",
        "--alpha-at",
        "0.5,0.75",
    ]);
    let lr = learning_rates(&replanned);
    assert_eq!(lr.len(), 8);
    assert!(lr[2..].iter().all(|&r| (r - 2e-4).abs() < 1e-12), "{lr:?}");
    let state = read_json(&replanned.join("checkpoint/state.json"));
    assert_eq!(
        state["config"]["stream"]["families"],
        serde_json::json!(["i_beam", "i_beam", "bracket"])
    );
}

#[test]
fn a_hole_head_trains_with_the_generator_resumes_exactly_and_becomes_the_gate() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("halves.toml");
    // Half whole scans, half crops: both labels in every epoch.
    let mix = r#"[stream.mix]
holes = [{ hole = "pfnet_crop", share = 0.5 }, { hole = "whole", share = 0.5 }]
crop_ratio = [0.1, 0.5]
severity = [0.4, 1.0]
noise_share = 0.0
noise_severity = [0.1, 0.5]
"#;
    std::fs::write(&cfg, format!("{TINY_ARANET}\n{mix}")).unwrap();
    let head = ["--hole-weight", "0.5"];
    let straight = dir.path().join("straight");
    ok(&[stream_args(&cfg, &straight, "3"), head.to_vec()].concat());
    let log = log_lines(&straight);
    let steps: Vec<_> = log.iter().filter(|v| v["type"] == "step").collect();
    assert!(
        steps
            .iter()
            .all(|v| v["losses"]["hole"].as_f64().unwrap() > 0.0),
        "every batch has labelled samples: {steps:?}"
    );
    let epochs: Vec<_> = log.iter().filter(|v| v["type"] == "epoch").collect();
    assert!(
        epochs.iter().any(|e| e["val"]["hole_auc"].is_number()),
        "{epochs:?}"
    );
    // The head is the model's gate, at threshold 0, in the run's directory and in best/.
    for model in [straight.clone(), straight.join("best")] {
        let manifest = Manifest::read(&model).unwrap();
        let entry = manifest.hole_gate.expect("the head is written as the gate");
        assert_eq!(entry.threshold, 0.0);
        let gate = HoleGate::read(&model.join(&entry.file)).unwrap();
        let latent = manifest.generator.unwrap().latent_dim();
        assert_eq!(gate.weights.len(), latent);
        assert!(gate.weights.iter().any(|&w| w != 0.0));
        predict(&model);
    }

    // Stopped after 2 steps and resumed: the same losses, the head's BCE included.
    let resumed = dir.path().join("resumed");
    stopped_early(
        &[stream_args(&cfg, &resumed, "3"), head.to_vec()].concat(),
        "2",
    );
    ok(&["train", "--resume", "--out", s(&resumed)]);
    let losses =
        |out: &Path| -> Vec<_> { log_lines(out).iter().map(|v| v["losses"].clone()).collect() };
    assert_eq!(losses(&straight), losses(&resumed));
    let gate = |m: &Path| HoleGate::read(&m.join("hole-gate.toml")).unwrap();
    assert_eq!(gate(&straight).weights, gate(&resumed).weights);

    // fit-gate keeps the trained head and chooses only its threshold.
    let report_dir = dir.path().join("gate-report");
    ok(&[
        "fit-gate",
        "--model",
        s(&straight),
        "--out",
        s(&report_dir),
        "--samples",
        "64",
        "--threshold-only",
        "--write",
    ]);
    let report = read_json(&report_dir.join("hole-gate.json"));
    assert_eq!(report["train_scans"], 0, "{report}");
    assert_eq!(gate(&straight).weights, gate(&resumed).weights);
    let threshold = Manifest::read(&straight)
        .unwrap()
        .hole_gate
        .unwrap()
        .threshold;
    assert_eq!(threshold, report["threshold"].as_f64().unwrap() as f32);
    // Without a gate to keep, --threshold-only fails with one line.
    let plain = dir.path().join("plain");
    ok(&stream_args(&cfg, &plain, "1"));
    let out = aranet(&[
        "fit-gate",
        "--model",
        s(&plain),
        "--out",
        s(&report_dir),
        "--threshold-only",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("no hole gate"),
        "{stderr}"
    );
}

#[test]
fn sigint_leaves_a_loadable_checkpoint_that_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let (data, cfg) = fixture(dir.path(), TINY_ARANET);
    let out = dir.path().join("run");
    let child = Command::new(env!("CARGO_BIN_EXE_aranet"))
        .args(train_args(&data, &cfg, &out, "100000"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !out.join("train_log.jsonl").exists()
        || std::fs::read_to_string(out.join("train_log.jsonl"))
            .unwrap()
            .lines()
            .count()
            < 3
    {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "training did not start"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let result = child.wait_with_output().unwrap();
    assert!(!result.status.success());
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(stderr.contains("--resume"), "{stderr}");
    predict(&out);
    let state = read_json(&out.join("checkpoint/state.json"));
    let epoch = state["progress"]["epoch"].as_u64().unwrap();
    let step = state["progress"]["step"].as_u64().unwrap();
    assert!(step >= 3);
    let next = (epoch + 1).to_string();
    ok(&[
        "train",
        "--resume",
        "--data",
        s(&data),
        "--out",
        s(&out),
        "--epochs",
        &next,
    ]);
    let steps = log_lines(&out)
        .iter()
        .filter(|v| v["type"] == "step")
        .count() as u64;
    assert_eq!(steps, (epoch + 1) * 4);
}

#[test]
fn eval_writes_table1_resilience_and_criteria() {
    let dir = tempfile::tempdir().unwrap();
    let (data, cfg) = fixture(dir.path(), TINY_ARANET);
    let model = dir.path().join("model");
    ok(&train_args(&data, &cfg, &model, "1"));
    let out = dir.path().join("eval");
    let mut args = model_job("eval", &model, &data, &out);
    args.extend(["--resilience-samples", "2"]);
    ok(&args);
    let report = read_json(&out.join("report.json"));
    let families = strings(&report["tables"][0]["rows"], "family");
    assert_eq!(families, ["bracket", "i_beam", "all"]);
    let cells = report["resilience"].as_array().unwrap();
    assert_eq!(cells.len(), 25);
    assert!(
        cells
            .iter()
            .all(|c| c["samples"] == 2 && c["chamfer_l2"].as_f64().unwrap() > 0.0)
    );
    let names = strings(&report["criteria"], "name");
    assert_eq!(names, ["cd_at_30_50", "latency", "degradation"]);
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for row in ["| i_beam |", "| occlusion |", "| combined |", "| latency |"] {
        assert!(md.contains(row), "{row} missing from report.md");
    }
    assert!(out.join("figures/error_vs_missing_ratio.png").exists());
    assert!(out.join("figures/i_beam.png").exists());
}

#[test]
fn calibrate_fits_on_val_scores_test_and_answers_vary_with_the_signals() {
    let dir = tempfile::tempdir().unwrap();
    let (data, cfg) = fixture(dir.path(), TINY_ARANET);
    let model = dir.path().join("model");
    ok(&train_args(&data, &cfg, &model, "1"));
    let out = dir.path().join("cal");
    // Two val parts alone are fewer than the map has terms: one clear line, nothing written.
    let few_out = dir.path().join("few");
    let mut few_args = model_job("calibrate", &model, &data, &few_out);
    few_args.extend(["--no-recorrupt", "--write"]);
    let few = aranet(&few_args);
    assert!(!few.status.success());
    let stderr = String::from_utf8_lossy(&few.stderr);
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("at least 6 held-out completions"),
        "{stderr}"
    );
    let untouched = aranet_models::package::Manifest::read(&model).unwrap();
    assert!(untouched.calibration.is_none());
    let mut args = model_job("calibrate", &model, &data, &out);
    args.push("--write");
    let line = ok(&args);
    assert!(line.contains("coverage"), "{line}");
    let report = read_json(&out.join("calibration.json"));
    let manifest = read_json(&data.join("manifest.json"));
    let (val, test) = (
        manifest["splits"]["val"].as_array().unwrap().len(),
        manifest["splits"]["test"].as_array().unwrap().len(),
    );
    assert!(val >= 2, "{val} val samples");
    // Each part's dataset scan and its 25 fresh corruptions (5 patterns × 5 ratios).
    assert_eq!(report["calibration"]["samples"], val * 26);
    assert_eq!(report["test"]["samples"], test * 26);
    assert_eq!(report["test_dataset"]["samples"], test);
    assert_eq!(report["test_samples"].as_array().unwrap().len(), test);
    let coverage = report["test"]["coverage"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&coverage));
    let families = strings(&report["test_families"], "family");
    assert_eq!(families, ["bracket", "i_beam", "all"]);
    let md = std::fs::read_to_string(out.join("calibration.md")).unwrap();
    assert!(md.contains("| test, dataset scans | constant |"), "{md}");
    let written = aranet_models::package::Manifest::read(&model).unwrap();
    assert!(written.calibration.unwrap().signal_map.is_some());

    // The served answer carries the calibrated expectation, and the recorded Gt→Pre of each
    // test scan is the one `aranet complete` gives for it.
    let mut values = Vec::new();
    for sample in report["test_samples"].as_array().unwrap().iter().take(2) {
        let id = sample["id"].as_str().unwrap();
        let json = dir.path().join("answer.json");
        ok(&[
            "complete",
            s(&data.join(id).join("partial.bin")),
            "--out",
            s(&dir.path().join("answer.ply")),
            "--model",
            s(&model),
            "--reference",
            s(&data.join(id).join("complete.bin")),
            "--json",
            s(&json),
        ]);
        let answer = read_json(&json);
        let q = &answer["quality"];
        assert_eq!(q["reference"]["gt_to_pre"], sample["gt_to_pre"], "{id}");
        let e = &q["expected_gt_to_pre"];
        let (lo, v, hi) = (
            e["low"].as_f64().unwrap(),
            e["value"].as_f64().unwrap(),
            e["high"].as_f64().unwrap(),
        );
        assert!(lo <= v && v <= hi && v > 0.0, "{e}");
        values.push(v);
    }
    assert_ne!(values[0], values[1], "the expectation follows the signals");
}

/// `aranet eval` of `model` on two generated parts per family at 256 points, `extra` flags
/// added; the report it writes to `out`.
fn stream_eval(model: &Path, out: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec![
        "eval",
        "--model",
        s(model),
        "--dataset",
        "stream",
        "--stream-points",
        "256",
        "--parts-per-family",
        "2",
        "--out",
        s(out),
    ];
    args.extend_from_slice(extra);
    ok(&args);
    read_json(&out.join("report.json"))
}

#[test]
fn eval_on_generated_parts_follows_pfnet_protocol_in_both_frames() {
    let dir = tempfile::tempdir().unwrap();
    let model = tiny_stream_run(dir.path(), "model");
    let eval = |out: &Path, extra: &[&str]| stream_eval(&model, out, extra);
    let out = dir.path().join("eval");
    let report = eval(&out, &["--resilience-samples", "8"]);
    let tables = report["tables"].as_array().unwrap();
    assert_eq!(
        strings(&report["tables"], "name"),
        ["pfnet_25", "pfnet_50", "mixed"]
    );
    for t in tables {
        let rows = t["rows"].as_array().unwrap();
        assert_eq!(rows.len(), 9, "8 families and all");
        assert_eq!(rows[8]["family"], "all");
        assert_eq!(rows[8]["samples"], 16);
        for r in rows {
            for frame in ["scan", "part"] {
                let f = &r[frame];
                assert!(f["gt_to_pre_x1000"].as_f64().unwrap() > 0.0, "{r}");
                assert!(f["pre_to_gt_sem_x1000"].as_f64().unwrap() >= 0.0, "{r}");
                let fs: Vec<f64> = f["f_score"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_f64().unwrap())
                    .collect();
                // F-score cannot fall as τ grows (0.01, 0.02, 0.05).
                assert!(fs.len() == 3 && fs[0] <= fs[1] && fs[1] <= fs[2], "{r}");
            }
            // The scan covers less than the part: its frame is smaller, distances larger.
            assert_ne!(r["scan"]["gt_to_pre_x1000"], r["part"]["gt_to_pre_x1000"]);
        }
    }
    // Half cut: fewer points seen and more to find than a quarter.
    let all = |t: usize| {
        tables[t]["rows"][8]["part"]["gt_to_pre_x1000"]
            .as_f64()
            .unwrap()
    };
    assert!(all(1) > all(0), "{} vs {}", all(1), all(0));
    // Resilience covers every family once (8 parts) and carries the oracle's floor.
    let cells = report["resilience"].as_array().unwrap();
    assert_eq!(cells.len(), 25);
    for c in cells {
        assert_eq!(c["samples"], 8);
        let (cd, floor) = (
            c["chamfer_l2"].as_f64().unwrap(),
            c["floor_chamfer_l2"].as_f64().unwrap(),
        );
        assert!(floor >= 0.0 && floor < cd, "{c}");
    }
    // One figure per family, two views stacked.
    let figures: Vec<_> = std::fs::read_dir(out.join("figures"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert_eq!(
        figures
            .iter()
            .filter(|f| f != &"error_vs_missing_ratio.png")
            .count(),
        8,
        "{figures:?}"
    );
    let png = std::fs::read(out.join("figures/coupler.png")).unwrap();
    let height = u32::from_be_bytes(png[20..24].try_into().unwrap());
    assert_eq!(
        height,
        44 + 2 * 256,
        "a 44-pixel header above two 256-pixel views"
    );
    // The surface sweep: k = 0 keeps everything; larger factors keep no more.
    let sweep = report["surface"].as_array().unwrap();
    assert_eq!(sweep.len(), 7);
    assert_eq!(sweep[0]["k"], 0.0);
    assert_eq!(sweep[0]["complete_kept"], 1.0);
    assert_eq!(sweep[0]["crop_kept"], 1.0);
    for w in sweep.windows(2) {
        for key in ["complete_kept", "crop_kept", "complete_far"] {
            assert!(
                w[1][key].as_f64().unwrap() <= w[0][key].as_f64().unwrap(),
                "{key}: {w:?}"
            );
        }
    }
    // The far kept points over all predicted points: at most their share of the kept ones,
    // and at most the kept share itself.
    for row in sweep {
        let [far, of_kept, kept] =
            ["complete_far", "complete_blob", "complete_kept"].map(|k| row[k].as_f64().unwrap());
        assert!(far <= of_kept + 1e-12 && far <= kept + 1e-12, "{row}");
    }
    // At k = 0 nothing is dropped: the sweep's crop row is the pfnet_25 table's part frame.
    let table = report["tables"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["name"] == "pfnet_25")
        .unwrap();
    let all = &table["rows"][8];
    assert_eq!(all["family"], "all");
    let (want, got) = (
        all["part"]["gt_to_pre_x1000"].as_f64().unwrap(),
        sweep[0]["crop_gt_to_pre_x1000"].as_f64().unwrap(),
    );
    assert!(
        (want - got).abs() <= 1e-6 * want.abs().max(1.0),
        "{want} vs {got}"
    );
    // The answer as served holds the scan too: the cut lies nearer to it than to the
    // prediction alone, and dropping points can only move it farther.
    assert_eq!(sweep[0]["crop_answer_rise_se_x1000"], 0.0);
    for w in sweep.windows(2) {
        let answer = |r: &serde_json::Value| r["crop_answer_gt_to_pre_x1000"].as_f64().unwrap();
        assert!(answer(&w[0]) <= answer(&w[1]) + 1e-9, "{w:?}");
        assert!(answer(&w[0]) <= w[0]["crop_gt_to_pre_x1000"].as_f64().unwrap() + 1e-9);
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("the complete part's unit sphere"), "{md}");
    assert!(md.contains("## Surface filter"), "{md}");

    // Eval scores the answer as the service gives it: with the model's `surface_k` at 2 the
    // PF-Net table reads the sweep's row of k = 2.
    let mut manifest = Manifest::read(&model).unwrap();
    manifest.surface_k = Some(2.0);
    manifest.write(&model).unwrap();
    let report = eval(
        &dir.path().join("eval-k2"),
        &["--resilience-samples", "0", "--no-figures"],
    );
    let row = report["surface"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["k"] == 2.0)
        .unwrap()
        .clone();
    let pfnet_25 = |r: &serde_json::Value| {
        r["tables"]
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["name"] == "pfnet_25")
            .unwrap()["rows"][8]["part"]["gt_to_pre_x1000"]
            .as_f64()
            .unwrap()
    };
    let (want, got) = (
        row["crop_gt_to_pre_x1000"].as_f64().unwrap(),
        pfnet_25(&report),
    );
    assert!(
        (want - got).abs() <= 1e-4 * want.abs().max(1.0),
        "{want} vs {got}"
    );
    assert!(
        row["crop_kept"].as_f64().unwrap() < 1.0,
        "k = 2 drops some points: {row}"
    );
}

#[test]
fn eval_on_a_shapenet_part_fixture_and_pcn_training() {
    let dir = tempfile::tempdir().unwrap();
    let (data, cfg) = fixture(dir.path(), TINY_PCN);
    let model = dir.path().join("pcn");
    ok(&[
        "train",
        "--arch",
        "pcn",
        "--config",
        s(&cfg),
        "--data",
        s(&data),
        "--out",
        s(&model),
        "--epochs",
        "1",
        "--batch",
        "4",
        "--input-points",
        "256",
    ]);
    assert_eq!(predict(&model).len(), 128);

    let root = dir.path().join("shapenet");
    std::fs::create_dir_all(root.join("train_test_split")).unwrap();
    std::fs::write(
        root.join("synsetoffset2category.txt"),
        "Chair\t03001627\nAirplane\t02691156\n",
    )
    .unwrap();
    let mut entries = Vec::new();
    for (synset, ids) in [("02691156", ["a1", "a2"]), ("03001627", ["c1", "c2"])] {
        std::fs::create_dir_all(root.join(synset).join("points")).unwrap();
        for (k, id) in ids.iter().enumerate() {
            let pts: String = (0..300)
                .map(|i| {
                    let t = i as f32 * 0.21 + k as f32;
                    format!("{} {} {}\n", t.sin(), t.cos() * 0.5, (t * 0.7).sin() * 0.3)
                })
                .collect();
            std::fs::write(
                root.join(synset).join("points").join(format!("{id}.pts")),
                pts,
            )
            .unwrap();
            entries.push(format!("\"shape_data/{synset}/{id}\""));
        }
    }
    std::fs::write(
        root.join("train_test_split/shuffled_test_file_list.json"),
        format!("[{}]", entries.join(",")),
    )
    .unwrap();
    let aranet_model = dir.path().join("aranet");
    std::fs::write(&cfg, TINY_ARANET).unwrap();
    ok(&train_args(&data, &cfg, &aranet_model, "1"));
    let out = dir.path().join("eval");
    ok(&[
        "eval",
        "--model",
        s(&aranet_model),
        "--dataset",
        "shapenet-part",
        "--root",
        s(&root),
        "--out",
        s(&out),
    ]);
    let report = read_json(&out.join("report.json"));
    let rows = report["tables"][0]["rows"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["family"].as_str().unwrap()).collect();
    assert_eq!(names, ["Airplane", "Chair", "all"]);
    assert_eq!(rows[2]["samples"], 4);
}

#[test]
fn eval_scores_every_scan_protocol_beside_the_copy_baseline_in_millimetres() {
    let dir = tempfile::tempdir().unwrap();
    let model = tiny_stream_run(dir.path(), "model");
    // A constant quality interval wide enough to hold every answer.
    let calibrate = |low: f64, high: f64| {
        let mut manifest = Manifest::read(&model).unwrap();
        manifest.calibration = Some(aranet_core::calibration::Calibration {
            gt_to_pre: 0.5 * (low + high),
            gt_to_pre_low: low,
            gt_to_pre_high: high,
            samples: 10,
            signal_map: None,
            latent_map: None,
        });
        manifest.write(&model).unwrap();
    };
    calibrate(0.0, 10.0);
    let eval = |out: &Path, extra: &[&str]| {
        stream_eval(
            &model,
            out,
            &[&["--resilience-samples", "0"], extra].concat(),
        )
    };
    let out = dir.path().join("eval");
    let report = eval(
        &out,
        &["--pose", "canonical,so3", "--cut", "viewpoints,random"],
    );
    let names = strings(&report["tables"], "name");
    assert_eq!(
        names,
        [
            "pfnet_25",
            "pfnet_50",
            "canonical_random_25",
            "canonical_random_50",
            "so3_viewpoints_25",
            "so3_viewpoints_50",
            "so3_random_25",
            "so3_random_50",
            "mixed"
        ]
    );
    for t in report["tables"].as_array().unwrap() {
        let (rows, baseline) = (
            t["rows"].as_array().unwrap(),
            t["baseline"].as_array().unwrap(),
        );
        assert_eq!(baseline.len(), 9, "{}", t["name"]);
        assert_eq!(baseline[8]["samples"], rows[8]["samples"]);
        for r in rows.iter().chain(baseline) {
            let mm = &r["mm"];
            let v = |k: &str| mm[k].as_f64().unwrap();
            assert!(v("points") > 0.0, "{r}");
            assert!(
                v("pred_to_surface_p95") >= 0.0 && v("floor_rms") > 0.0,
                "{r}"
            );
            // A 95th percentile is no smaller than a typical distance of the same pool.
            assert!(v("surface_to_pred_p95") >= v("floor_rms"), "{r}");
        }
        // The scan's own points lie off the missing surface: farther than its resolution.
        let b = &baseline[8]["mm"];
        assert!(
            b["pred_to_surface_rms"].as_f64().unwrap() > b["floor_rms"].as_f64().unwrap(),
            "{b}"
        );
        // The wide constant interval holds every answer; its width is the constant's.
        let interval = &rows[8]["interval"];
        assert_eq!(interval["coverage"], 1.0, "{interval}");
        assert_eq!(interval["answers"], rows[8]["samples"]);
        assert!((interval["median_width_x1000"].as_f64().unwrap() - 1e4).abs() < 1e-6);
        assert!(baseline[8].get("interval").is_none());
    }
    // The turned part's scan is not the canonical one: the tables differ.
    let part_g2p = |t: usize| report["tables"][t]["rows"][8]["part"]["gt_to_pre_x1000"].clone();
    assert_ne!(part_g2p(0), part_g2p(6));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for needle in [
        "| copy-observed, all |",
        "pred→surface RMS mm",
        "a random rotation in SO(3), cut nearest to a random direction",
        "The constant interval's width ×1000: 10000.000",
    ] {
        assert!(md.contains(needle), "{needle}: {md}");
    }
    // Figures of each protocol's 25 % table, the canonical one at the top as before.
    for f in [
        "coupler.png",
        "so3_random/coupler.png",
        "canonical_random/i_beam.png",
    ] {
        assert!(out.join("figures").join(f).is_file(), "{f}");
    }
    assert!(!out.join("figures/pfnet_50").exists());

    // An interval that holds nothing, and the noise in the table's name.
    calibrate(0.0, 0.0);
    let report = eval(
        &dir.path().join("eval-noise"),
        &[
            "--pose",
            "yaw",
            "--cut",
            "random",
            "--noise",
            "0.005",
            "--no-figures",
        ],
    );
    assert_eq!(
        strings(&report["tables"], "name"),
        [
            "yaw_random_noise0.005_25",
            "yaw_random_noise0.005_50",
            "mixed"
        ]
    );
    assert_eq!(report["tables"][0]["rows"][8]["interval"]["coverage"], 0.0);
    // A negative noise is refused with one line.
    let bad_out = dir.path().join("bad");
    let bad = aranet(&[
        "eval",
        "--model",
        s(&model),
        "--dataset",
        "stream",
        "--noise=-0.1",
        "--out",
        s(&bad_out),
    ]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("noise"));
}

#[test]
fn eval_answers_refit_the_calibration_and_eval_sees_the_same_coverage() {
    let dir = tempfile::tempdir().unwrap();
    let model = tiny_stream_run(dir.path(), "model");
    let answers = dir.path().join("val.jsonl");
    let eval = |out: &str, extra: &[&str]| {
        let flags = [
            "--pose",
            "so3",
            "--cut",
            "random",
            "--split",
            "val",
            "--resilience-samples",
            "0",
            "--no-figures",
        ];
        stream_eval(&model, &dir.path().join(out), &[&flags, extra].concat())
    };
    let report = eval("eval", &["--answers", s(&answers)]);
    // One line per scored answer of every table, each with its truth and the copy's.
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&answers)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let tables = report["tables"].as_array().unwrap();
    let scored: u64 = tables
        .iter()
        .map(|t| t["rows"][8]["samples"].as_u64().unwrap())
        .sum();
    assert_eq!(lines.len() as u64, scored);
    for a in &lines {
        assert!(strings(&report["tables"], "name").contains(&a["table"].as_str().unwrap()));
        assert!(a["completed_gt_to_pre"].as_f64().unwrap() >= 0.0, "{a}");
        assert!(a["copy"][1].as_f64().unwrap() >= 0.0, "{a}");
        assert!(a["quality"]["seam_gap"].as_f64().unwrap() >= 0.0, "{a}");
        // The fused latent the latent heads are fitted on.
        assert!(!a["latent"].as_array().unwrap().is_empty(), "{a}");
    }

    // Fitted on those answers, the interval holds about its nominal 80 % of them; the same
    // file given twice counts each answer once.
    let out = dir.path().join("calibration");
    let twice = format!("{},{}", s(&answers), s(&answers));
    ok(&[
        "calibrate",
        "--model",
        s(&model),
        "--answers",
        &twice,
        "--out",
        s(&out),
        "--write",
    ]);
    let fitted = read_json(&out.join("calibration.json"));
    assert_eq!(fitted["calibration"]["samples"], scored);
    let pooled = fitted["fitted"]["coverage"].as_f64().unwrap();
    assert!((0.7..=0.9).contains(&pooled), "{pooled}");
    let per_table = fitted["tables"].as_array().unwrap();
    assert_eq!(per_table.len(), tables.len());
    // The answers carry latents, so the latent map and the model's latent heads are fitted,
    // with their out-of-fold coverage and failure ranking.
    let oof = fitted["out_of_fold"]["coverage"].as_f64().unwrap();
    assert!((0.5..=1.0).contains(&oof), "{oof}");
    assert!(fitted["latent_penalties"][0].as_f64().unwrap() > 0.0);
    let written = aranet_models::package::Manifest::read(&model).unwrap();
    let heads = written.latent_heads.expect("[latent_heads] written");
    assert!(model.join(&heads.file).is_file());
    assert!(written.calibration.unwrap().latent_map.is_some());
    // The model now carries it: eval on the same parts holds the truth as often, table by
    // table, and every answer says its failure risk.
    let again = eval("eval-again", &[]);
    for t in again["tables"].as_array().unwrap() {
        let risk = &t["failure_risk"];
        assert_eq!(risk["answers"], t["rows"][8]["samples"], "{risk}");
        assert!(
            (0.0..=1.0).contains(&risk["mean"].as_f64().unwrap()),
            "{risk}"
        );
    }
    for t in per_table {
        let name = t["table"].as_str().unwrap();
        let row = again["tables"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["name"] == name)
            .unwrap();
        let interval = &row["rows"][8]["interval"];
        assert_eq!(interval["answers"], t["samples"], "{name}");
        let (a, b) = (
            interval["coverage"].as_f64().unwrap(),
            t["coverage"].as_f64().unwrap(),
        );
        assert!((a - b).abs() < 1e-9, "{name}: eval {a}, calibrate {b}");
    }

    // A truncated answers file is refused with its line.
    let broken = dir.path().join("broken.jsonl");
    let text = std::fs::read_to_string(&answers).unwrap();
    let first = text.lines().next().unwrap();
    std::fs::write(&broken, format!("{first}\n{}\n", &first[..first.len() / 2])).unwrap();
    let bad = aranet(&[
        "calibrate",
        "--model",
        s(&model),
        "--answers",
        s(&broken),
        "--out",
        s(&out),
    ]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("line 2"));
}

#[test]
fn bad_input_fails_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope");
    let stream_table = dir.path().join("stream.toml");
    std::fs::write(&stream_table, "[stream]\nfamilies = [\"i_beam\"]\n").unwrap();
    let bad_mix = dir.path().join("mix.toml");
    let mix = r#"[stream.mix]
holes = [{ hole = "whole", share = 0.5 }]
crop_ratio = [0.1, 0.5]
severity = [0.4, 1.0]
noise_share = 0.3
noise_severity = [0.1, 0.5]
"#;
    std::fs::write(&bad_mix, mix).unwrap();
    for args in [
        vec![
            "train",
            "--arch",
            "aranet-compact",
            "--data",
            s(&missing),
            "--out",
            s(dir.path()),
        ],
        // A hole head needs a stream's labels; a negative weight is refused.
        vec![
            "train",
            "--arch",
            "aranet-compact",
            "--data",
            s(dir.path()),
            "--hole-weight",
            "0.5",
            "--out",
            s(dir.path()),
        ],
        vec![
            "train",
            "--arch",
            "aranet-compact",
            "--stream",
            "--hole-weight=-1",
            "--out",
            s(dir.path()),
        ],
        vec![
            "train",
            "--arch",
            "resnet",
            "--data",
            s(dir.path()),
            "--out",
            s(dir.path()),
        ],
        vec![
            "train",
            "--resume",
            "--data",
            s(dir.path()),
            "--out",
            s(&missing),
        ],
        // A continuation of no model, and of a model of another architecture.
        vec![
            "train",
            "--stream",
            "--init-from",
            s(&missing),
            "--out",
            s(dir.path()),
        ],
        vec![
            "train",
            "--arch",
            "pcn",
            "--stream",
            "--init-from",
            concat!(env!("CARGO_MANIFEST_DIR"), "/models/aranet-rail"),
            "--out",
            s(dir.path()),
        ],
        // A schedule with one α fraction, and one out of order.
        vec![
            "train",
            "--arch",
            "aranet-compact",
            "--stream",
            "--alpha-at",
            "0.5",
            "--out",
            s(dir.path()),
        ],
        vec![
            "train",
            "--arch",
            "aranet-compact",
            "--stream",
            "--lr-decay-at",
            "0.8,0.4",
            "--out",
            s(dir.path()),
        ],
        // A stream's epoch shorter than a batch, and parts of no points.
        vec![
            "train",
            "--arch",
            "aranet-compact",
            "--stream",
            "--epoch-samples",
            "2",
            "--out",
            s(dir.path()),
        ],
        vec![
            "train",
            "--arch",
            "aranet-compact",
            "--stream",
            "--stream-points",
            "0",
            "--out",
            s(dir.path()),
        ],
        // A `[stream]` table without --stream, and a mix whose shares do not sum to 1.
        vec![
            "train",
            "--arch",
            "aranet-compact",
            "--data",
            s(dir.path()),
            "--config",
            s(&stream_table),
            "--out",
            s(dir.path()),
        ],
        vec![
            "train",
            "--arch",
            "aranet-compact",
            "--stream",
            "--config",
            s(&bad_mix),
            "--out",
            s(dir.path()),
        ],
        model_job("eval", &missing, dir.path(), dir.path()),
        model_job("calibrate", &missing, dir.path(), dir.path()),
        // A calibration with neither val data nor answers to fit on.
        vec![
            "calibrate",
            "--model",
            concat!(env!("CARGO_MANIFEST_DIR"), "/models/aranet-rail"),
            "--out",
            s(dir.path()),
        ],
    ] {
        let out = aranet(&args);
        assert!(!out.status.success(), "{args:?} succeeded");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(stderr.trim().lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.starts_with("aranet: "), "{stderr}");
    }
}

#[test]
fn the_ship_script_takes_a_run_to_a_model_directory_with_familiarity_and_calibration() {
    let dir = tempfile::tempdir().unwrap();
    let run = tiny_stream_run(dir.path(), "run");
    let out = dir.path().join("shipped");
    // The card's prose, as a person writes it for a real run.
    let notes = dir.path().join("notes.json");
    let prose = |k: &str| {
        (
            k.to_string(),
            serde_json::json!(format!("the {k} of the tiny run")),
        )
    };
    let mut fields: serde_json::Map<String, serde_json::Value> = [
        "run",
        "architecture",
        "config",
        "commands",
        "plan",
        "pictures",
        "hole_gate",
        "control",
    ]
    .into_iter()
    .map(prose)
    .collect();
    fields.insert("step".into(), serde_json::json!(4));
    fields.insert("limits".into(), serde_json::json!(["tiny"]));
    std::fs::write(&notes, serde_json::Value::Object(fields).to_string()).unwrap();
    let ship = |out: &Path| {
        Command::new("bash")
            .arg("scripts/ship-model.sh")
            .args(["--run", s(&run), "--out", s(out), "--name", "tiny-shipped"])
            .args(["--version", "v7", "--parts", "2", "--stream-points", "256"])
            .args([
                "--aranet",
                env!("CARGO_BIN_EXE_aranet"),
                "--notes",
                s(&notes),
            ])
            .env("CARD_PARTS", "1")
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap()
    };
    let shipped = ship(&out);
    assert!(
        shipped.status.success(),
        "{}",
        String::from_utf8_lossy(&shipped.stderr)
    );
    // The run's weights under the new name, with a familiarity reference, the latent heads
    // and a calibration fitted on every val answer the script asked for.
    let manifest = Manifest::read(&out).unwrap();
    assert_eq!(
        (manifest.name.as_str(), manifest.version.as_str()),
        ("tiny-shipped", "v7")
    );
    assert_eq!(
        std::fs::read(out.join(&manifest.weights)).unwrap(),
        std::fs::read(run.join("best").join(&manifest.weights)).unwrap()
    );
    assert!(
        out.join(manifest.familiarity.expect("[familiarity]").file)
            .is_file()
    );
    assert!(
        out.join(manifest.latent_heads.expect("[latent_heads]").file)
            .is_file()
    );
    let calibration = manifest.calibration.expect("[calibration]");
    assert!(calibration.latent_map.is_some());
    let work = dir.path().join("shipped.work");
    // Both evaluations score the training mix on the same parts: its answers count once.
    let answers: std::collections::HashSet<String> = ["val-so3.jsonl", "val-canonical.jsonl"]
        .iter()
        .flat_map(|f| {
            let text = std::fs::read_to_string(work.join(f)).unwrap();
            text.lines().map(str::to_string).collect::<Vec<_>>()
        })
        .collect();
    assert_eq!(calibration.samples, answers.len());
    let report = read_json(&out.join("calibration.json"));
    let tables = strings(&report["tables"], "table");
    assert!(
        tables.contains(&"so3_random_noise0.005_25_hint_up"),
        "{tables:?}"
    );
    assert!(tables.contains(&"single_view_hint_canonical"), "{tables:?}");
    // The card: written from the reports of this directory's weights, naming the script that
    // built it, with the calibration's tables from the val answers.
    let card = std::fs::read_to_string(out.join("MODEL_CARD.md")).unwrap();
    // The card's inputs stay beside it, so it can be regenerated from the directory alone.
    for kept in ["card-notes.json", "eval-val.json", "eval-latency.json"] {
        assert!(
            out.join(kept).is_file(),
            "{kept} is not in the model directory"
        );
    }
    assert!(card.starts_with("# Model card: `tiny-shipped`"), "{card}");
    assert!(card.contains("by `scripts/ship-model.sh --run"), "{card}");
    assert!(
        card.contains("`so3_random_noise0.005_25_hint_up`"),
        "{card}"
    );
    assert!(out.join("eval.json").is_file());
    // The directory serves: it loads and completes a scan.
    assert!(!predict(&out).is_empty());
    // A second ship into the same directory is refused, and leaves it as it was.
    let again = ship(&out);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("not empty"));
    assert_eq!(Manifest::read(&out).unwrap().name, "tiny-shipped");
}
