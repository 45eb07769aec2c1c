//! The Python client examples of `examples/python/` against our own server with the shipped
//! models: REST with the standard library, OIP with tritonclient over HTTP and gRPC,
//! and the `aranet.v1` stream with grpcio. Each prints JSON; the test checks what came back.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};

use crate::common::python;
use crate::serve_support::Server;
use serde_json::Value;

fn example(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/python")
        .join(name)
}

/// Runs an example; its standard output, one JSON value per line.
fn run(name: &str, args: &[&OsStr]) -> Vec<Value> {
    let out = python().arg(example(name)).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "{name}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{name}: {e}: {l}")))
        .collect()
}

#[test]
fn the_python_examples_complete_over_rest_oip_and_the_grpc_stream() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let server = Server::start(&root.join("models"), &[], &[]);
    let fixture = root.join("tests/fixtures/aranet-rail/coupler");
    let (scan, complete) = (fixture.join("partial.bin"), fixture.join("complete.bin"));
    let scan_points = std::fs::metadata(&scan).unwrap().len() / 12;
    let http = server.url("");
    let dir = tempfile::tempdir().unwrap();
    let ply = dir.path().join("answer.ply");

    // REST: the default model, the reference scored, the completed cloud written as PLY.
    let rest = &run(
        "complete_rest.py",
        &[
            http.as_ref(),
            scan.as_os_str(),
            OsStr::new("--reference"),
            complete.as_os_str(),
            OsStr::new("--out"),
            ply.as_os_str(),
        ],
    )[0];
    assert_eq!(rest["model"], "aranet-rail", "{rest}");
    let predicted = rest["predicted"].as_u64().unwrap();
    assert!((1..=512).contains(&predicted), "{rest}");
    assert_eq!(rest["points"].as_u64().unwrap(), scan_points + predicted);
    assert!(
        rest["reference"]["gt_to_pre"].as_f64().unwrap() > 0.0,
        "{rest}"
    );
    assert!(rest["failure_risk"].is_number(), "{rest}");
    let written = std::fs::read(&ply).unwrap();
    assert!(written.starts_with(b"ply\n"), "a PLY answer");
    // A named model, and one the server does not have: a clear error, a failed exit.
    let fixture_model = &run(
        "complete_rest.py",
        &[
            http.as_ref(),
            scan.as_os_str(),
            OsStr::new("--model"),
            OsStr::new("aranet-rail-fixture"),
        ],
    )[0];
    assert_eq!(fixture_model["model"], "aranet-rail-fixture");
    let unknown = python()
        .arg(example("complete_rest.py"))
        .args([http.as_ref(), scan.as_os_str()])
        .args(["--model", "absent"])
        .output()
        .unwrap();
    assert!(!unknown.status.success());
    assert!(
        String::from_utf8_lossy(&unknown.stderr).contains("404 not_found"),
        "{}",
        String::from_utf8_lossy(&unknown.stderr)
    );

    // OIP with tritonclient, over HTTP and over gRPC: the same completion.
    let strip = |u: &str| u.trim_start_matches("http://").to_string();
    let grpc = strip(&server.grpc);
    let oip_http = &run(
        "complete_oip.py",
        &[strip(&http).as_ref(), scan.as_os_str()],
    )[0];
    let oip_grpc = &run(
        "complete_oip.py",
        &[grpc.as_ref(), scan.as_os_str(), OsStr::new("--grpc")],
    )[0];
    for oip in [oip_http, oip_grpc] {
        assert_eq!(oip["ready"], true, "{oip}");
        assert_eq!(oip["predicted"].as_u64().unwrap(), predicted, "{oip}");
        assert_eq!(
            oip["completed"].as_u64().unwrap(),
            scan_points + predicted,
            "{oip}"
        );
    }

    // The stream: two scans in chunks of 500 points and a scan too small to complete, whose
    // error leaves the stream open for the others.
    let tiny = dir.path().join("tiny.bin");
    std::fs::write(&tiny, &std::fs::read(&scan).unwrap()[..12 * 10]).unwrap();
    let (coupler, wheelset) = (
        dir.path().join("coupler.bin"),
        dir.path().join("wheelset.bin"),
    );
    std::fs::copy(&scan, &coupler).unwrap();
    std::fs::copy(
        root.join("tests/fixtures/aranet-rail/wheelset/partial.bin"),
        &wheelset,
    )
    .unwrap();
    let results = run(
        "stream_grpc.py",
        &[
            grpc.as_ref(),
            coupler.as_os_str(),
            tiny.as_os_str(),
            wheelset.as_os_str(),
            OsStr::new("--chunk"),
            OsStr::new("500"),
        ],
    );
    assert_eq!(results.len(), 3, "{results:?}");
    let by_id = |id: &str| {
        results
            .iter()
            .find(|r| r["scan_id"] == id)
            .unwrap_or_else(|| panic!("no result for {id}: {results:?}"))
    };
    for id in ["coupler.bin", "wheelset.bin"] {
        let streamed = by_id(id);
        assert!(streamed["predicted"].as_u64().unwrap() >= 1, "{streamed}");
        assert_eq!(streamed["model"], "aranet-rail", "{streamed}");
    }
    assert_eq!(
        by_id("coupler.bin")["predicted"].as_u64().unwrap(),
        predicted
    );
    assert_eq!(
        by_id("tiny.bin")["error"],
        "invalid_argument",
        "{results:?}"
    );
}
