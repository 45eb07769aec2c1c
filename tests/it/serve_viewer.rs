//! The web viewer at `/` in a real browser: headless Chromium, driven by Playwright
//! (tests/python/viewer_check.py), loads the page from the server, is refused the model list
//! without the API key and shows the API's message, submits a fixture scan, and draws it: the
//! test checks the pixels of each layer's colour, that every number shown is the API's, the
//! reference overlay, and a bad file's message; then that the API reference at `/docs` draws
//! every operation of `/openapi.json` from this server alone. `ARANET_VIEWER_SCREENSHOT=FILE` keeps the
//! screenshot (docs/images/viewer.png is made so).

use std::ffi::OsStr;
use std::path::Path;

use crate::serve_support::Server;

#[test]
fn the_viewer_draws_a_completion_and_shows_the_apis_numbers_and_errors() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let server = Server::start(
        &root.join("models"),
        &[],
        &[("ARANET_API_KEYS", "viewer-key")],
    );
    let fixture = root.join("tests/fixtures/aranet-rail/coupler");
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.ply");
    std::fs::write(
        &bad,
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n1\n",
    )
    .unwrap();
    let screenshot = dir.path().join("viewer.png");
    let report = server.python_report(
        "viewer_check.py",
        &[
            fixture.join("partial.bin").as_os_str(),
            fixture.join("complete.bin").as_os_str(),
            bad.as_os_str(),
            OsStr::new("viewer-key"),
            screenshot.as_os_str(),
            OsStr::new("200"),
        ],
    );
    assert_eq!(
        report["unauthorised"], "missing or invalid API key",
        "{report}"
    );
    // The holed fixture gets a prediction (at most the model's 512 points, fewer where the
    // surface filter drops some), and the answer is the scan and that prediction.
    let scan_points = std::fs::metadata(fixture.join("partial.bin"))
        .unwrap()
        .len()
        / 12;
    let predicted = report["answer"]["predicted"].as_u64().unwrap();
    assert!((1..=512).contains(&predicted), "{report}");
    assert_eq!(
        report["answer"]["points"].as_u64().unwrap(),
        scan_points + predicted,
        "{report}"
    );
    assert!(
        report["bad_file"].as_str().is_some_and(|m| !m.is_empty()),
        "{report}"
    );
    let docs = &report["docs"];
    assert!(
        docs["title"].as_str().unwrap().contains("aranet"),
        "{report}"
    );
    assert!(docs["operations"].as_u64().unwrap() >= 20, "{report}");
    // The page shows the shipped default model's name and version: the screenshot the README
    // carries (taken with ARANET_VIEWER_SCREENSHOT) is of the model that ships.
    let manifest: toml::Table = toml::from_str(
        &std::fs::read_to_string(root.join("models/aranet-rail/model.toml")).unwrap(),
    )
    .unwrap();
    assert_eq!(report["answer"]["model"], "aranet-rail", "{report}");
    assert_eq!(
        report["answer"]["version"].as_str(),
        manifest["version"].as_str(),
        "{report}"
    );
    let png = std::fs::read(&screenshot).unwrap();
    assert!(png.starts_with(b"\x89PNG"), "not a PNG screenshot");
    if let Some(keep) = std::env::var_os("ARANET_VIEWER_SCREENSHOT") {
        std::fs::write(keep, png).unwrap();
    }
}
