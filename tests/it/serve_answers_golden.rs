//! Golden test of the answers themselves: the shipped model, one batch at a time, completes the
//! held-out scan of each of the eight part families (`tests/fixtures/aranet-rail/FAMILY/`) over
//! REST and gRPC, and every number of the answer — the points, their source mask, the
//! prediction, the sampling and the quality block — matches `tests/golden/answers/FAMILY.json`.
//! Timings and the request id are left out. Refactors of the pipeline keep these answers.
//!
//! Bit for bit on the machine that took the file; elsewhere (another CPU's vector paths in the
//! matrix products) within [`TOLERANCE`]. `ARANET_GOLDEN_EXACT=1` asks for bit-identical
//! answers (the check to run before and after a refactor on one machine);
//! `ARANET_BLESS=1 cargo test --workspace --test it serve_answers_golden` rewrites the files
//! when a change of answers is deliberate (new weights, a new filter).

use std::path::{Path, PathBuf};

use crate::serve_support::Server;
use aranet_geometry::io::{ReadLimits, read_path};
use aranet_serve::grpc::proto::aranet::{CompleteRequest, CompleteResponse, Options};
use aranet_serve::grpc::{decode_points, encode_points};
use serde_json::{Map, Value, json};

/// Relative tolerance on every number (coordinates relative to the answer's largest
/// coordinate) where bit-identical answers are not asked for.
const TOLERANCE: f64 = 1e-4;

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/answers")
}

/// The REST answer without what changes from run to run (timings, request id, batch size).
fn stable(mut answer: Value) -> Value {
    let o = answer.as_object_mut().unwrap();
    for key in ["request_id", "timing_ms", "batch_size"] {
        o.remove(key);
    }
    answer
}

/// A gRPC answer in the REST answer's shape, for the fields both carry.
fn grpc_as_json(r: &CompleteResponse) -> Value {
    let points = |bytes: &[u8]| -> Vec<[f32; 3]> { decode_points(bytes, "points").unwrap() };
    let s = r.sampling.as_ref().unwrap();
    let q = r.quality.as_ref().unwrap();
    let e = q.expected_gt_to_pre.as_ref().unwrap();
    let (surface, hole) = (q.surface.as_ref().unwrap(), q.hole.as_ref().unwrap());
    let mut answer = json!({
        "model": r.model,
        "version": r.version,
        "points": points(&r.points),
        "source": r.source,
        "predicted": points(&r.predicted),
        "sampling": {
            "input_points": s.input_points,
            "model_points": s.model_points,
            "method": s.method,
            "support_plane_points": s.support_plane_points,
        },
        "quality": {
            "basis": q.basis,
            "reference": null,
            "seam_gap": q.seam_gap,
            "density_cv": q.density_cv,
            "missing_ratio_estimate": q.missing_ratio_estimate,
            "coarse_fine_consistency": q.coarse_fine_consistency,
            "plausibility": q.plausibility,
            "expected_gt_to_pre": { "value": e.value, "low": e.low, "high": e.high },
            "surface": { "k": surface.k, "kept": surface.kept, "dropped": surface.dropped },
            "hole": {
                "probability": hole.probability,
                "threshold": hole.threshold,
                "dropped": hole.dropped,
            },
        },
    });
    // The optional parts of the quality block, where the model has what makes them.
    let quality = answer["quality"].as_object_mut().unwrap();
    if let Some(f) = q.familiarity {
        quality.insert("familiarity".into(), json!(f));
    }
    if let Some(r) = q.failure_risk {
        quality.insert("failure_risk".into(), json!(r));
    }
    answer
}

/// The largest absolute coordinate of an answer's points: the scale of its coordinates.
fn extent(answer: &Value) -> f64 {
    answer["points"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|p| p.as_array().unwrap())
        .map(|c| c.as_f64().unwrap().abs())
        .fold(1.0, f64::max)
}

/// Where `got` differs from `want` beyond `tol` (relative, `scale` for the coordinates);
/// `path` names the place.
fn differences(got: &Value, want: &Value, tol: f64, scale: f64, path: &str, out: &mut Vec<String>) {
    match (got, want) {
        (Value::Number(g), Value::Number(w)) => {
            let (g, w) = (g.as_f64().unwrap(), w.as_f64().unwrap());
            // An f32 on the wire reads back as the nearest f64 of its decimal text over REST
            // and as its exact value over gRPC: compare it as the f32 it is.
            if is_f32(path) && g as f32 == w as f32 {
                return;
            }
            // serde_json (without `float_roundtrip`) may read an f64 one unit in the last place
            // off the text the server wrote: that much is still the same bits on the server.
            if (g.to_bits() as i64 - w.to_bits() as i64).abs() <= 1 {
                return;
            }
            let unit = if path.starts_with(".points") || path.starts_with(".predicted") {
                scale
            } else {
                w.abs().max(1e-9)
            };
            if (g - w).abs() > tol * unit {
                out.push(format!("{path}: {g} against {w}"));
            }
        }
        (Value::Array(g), Value::Array(w)) if g.len() == w.len() => {
            for (i, (g, w)) in g.iter().zip(w).enumerate() {
                differences(g, w, tol, scale, &format!("{path}[{i}]"), out);
            }
        }
        (Value::Object(g), Value::Object(w)) if keys(g) == keys(w) => {
            for (k, w) in w {
                differences(&g[k], w, tol, scale, &format!("{path}.{k}"), out);
            }
        }
        _ if got == want => {}
        _ => out.push(format!("{path}: {} against {}", brief(got), brief(want))),
    }
}

fn keys(o: &Map<String, Value>) -> Vec<&String> {
    let mut k: Vec<_> = o.keys().collect();
    k.sort();
    k
}

/// The answer's fields that are f32 on the wire.
fn is_f32(path: &str) -> bool {
    path.starts_with(".points")
        || path.starts_with(".predicted")
        || [
            ".quality.hole.probability",
            ".quality.hole.threshold",
            ".quality.surface.k",
            ".quality.familiarity",
            ".quality.failure_risk",
        ]
        .contains(&path)
}

fn brief(v: &Value) -> String {
    match v {
        Value::Array(a) => format!("{} items", a.len()),
        other => other.to_string(),
    }
}

/// Asserts `got` matches `want`: bit for bit when `exact`, else within [`TOLERANCE`].
fn assert_same(got: &Value, want: &Value, exact: bool, what: &str) {
    let mut out = Vec::new();
    let tol = if exact { 0.0 } else { TOLERANCE };
    differences(got, want, tol, extent(want), "", &mut out);
    assert!(
        out.is_empty(),
        "{what}: {} differences from the golden answer (ARANET_BLESS=1 rewrites it if the \
         change is deliberate), the first: {:#?}",
        out.len(),
        &out[..out.len().min(8)]
    );
}

#[test]
fn the_shipped_model_answers_the_fixtures_as_the_golden_files_say() {
    let bless = std::env::var("ARANET_BLESS").as_deref() == Ok("1");
    let exact = std::env::var("ARANET_GOLDEN_EXACT").as_deref() == Ok("1");
    let server = Server::start(Path::new("models"), &["--max-batch", "1"], &[]);
    let mut families: Vec<PathBuf> = std::fs::read_dir("tests/fixtures/aranet-rail")
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    families.sort();
    assert_eq!(families.len(), 8, "one fixture per part family");
    for dir in families {
        let family = dir.file_name().unwrap().to_str().unwrap().to_string();
        let scan = read_path(&dir.join("partial.bin"), &ReadLimits::default())
            .unwrap()
            .points;
        let rest = stable(server.post_json("/v1/complete", &json!({ "points": scan })));
        assert_eq!(rest["model"], "aranet-rail", "{family}: {rest}");
        let grpc = server.with_grpc(async |mut c| {
            c.complete(CompleteRequest {
                points: encode_points(&scan),
                options: Some(Options::default()),
                ..Default::default()
            })
            .await
            .unwrap()
            .into_inner()
        });
        // gRPC answers what REST answers, bit for bit: the same pipeline behind both.
        assert_same(
            &grpc_as_json(&grpc),
            &rest,
            true,
            &format!("{family} gRPC vs REST"),
        );
        let file = golden_dir().join(format!("{family}.json"));
        if bless {
            std::fs::create_dir_all(golden_dir()).unwrap();
            std::fs::write(&file, serde_json::to_string(&rest).unwrap() + "\n").unwrap();
            continue;
        }
        let want: Value = serde_json::from_slice(
            &std::fs::read(&file)
                .unwrap_or_else(|e| panic!("{}: {e} (ARANET_BLESS=1 writes it)", file.display())),
        )
        .unwrap();
        assert_same(&rest, &want, exact, &format!("{family} REST"));
    }
}
