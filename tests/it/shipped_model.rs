//! The shipped default model through the server: the README's run command serves
//! `models/aranet-rail`, and one held-out synthetic scan per part family
//! (`tests/fixtures/aranet-rail/FAMILY/`, the first test-split part of each family of the
//! dataset in the model card) completes with a Gt→Pre below the model card's value for its
//! family, and with the calibrated `expected_gt_to_pre`.

use std::path::Path;

use crate::serve_support::Server;
use aranet_geometry::io::{ReadLimits, read_path};
use serde_json::{Value, json};

/// Margin over the model card's per-family mean Gt→Pre: a single scan spreads around its
/// family's mean, so the bound is the family's mean times this, or its largest test value
/// (with [`SLACK`]), whichever is larger.
const MARGIN: f64 = 1.5;

/// Slack on the family's largest test value: the fixture is one of the card's test scans and
/// may be the largest itself, recomputed here by another build (summation order in parallel
/// reductions may differ in the last bits).
const SLACK: f64 = 1.01;

/// The first ```sh block after the README's "Run" paragraph.
fn readme_run_command() -> String {
    let readme = std::fs::read_to_string("README.md").unwrap();
    let after = &readme[readme.find("\nRun ").expect("a Run paragraph")..];
    let block = &after[after.find("```sh\n").expect("a sh block") + 6..];
    block[..block.find("```").unwrap()].trim().to_string()
}

fn points(path: &Path) -> Vec<[f32; 3]> {
    read_path(path, &ReadLimits::default()).unwrap().points
}

#[test]
fn the_readme_serves_aranet_rail_and_held_out_scans_meet_the_model_card() {
    assert_eq!(
        readme_run_command(),
        "cargo run --release -- serve --models models"
    );
    let card: Value = serde_json::from_slice(
        &std::fs::read("models/aranet-rail/calibration.json").expect("the shipped calibration"),
    )
    .unwrap();
    let server = Server::start(Path::new("models"), &[], &[]);
    let list = server.get_json("/v1/models");
    let default: Vec<&Value> = list["models"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["default"] == true)
        .collect();
    assert_eq!(default.len(), 1, "{list}");
    assert_eq!(default[0]["name"], "aranet-rail");
    assert_eq!(default[0]["calibrated"], true);
    assert!(list["failed"].as_array().unwrap().is_empty(), "{list}");

    let mut families = 0;
    for entry in std::fs::read_dir("tests/fixtures/aranet-rail").unwrap() {
        let dir = entry.unwrap().path();
        let family = dir.file_name().unwrap().to_str().unwrap().to_string();
        let row = card["test_families"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["family"] == family.as_str())
            .unwrap_or_else(|| panic!("the model card has no row for {family}"));
        let bound =
            (MARGIN * row["mean"].as_f64().unwrap()).max(SLACK * row["max"].as_f64().unwrap());
        let answer = server.post_json(
            "/v1/complete",
            &json!({
                "points": points(&dir.join("partial.bin")),
                "reference": points(&dir.join("complete.bin")),
            }),
        );
        assert_eq!(answer["model"], "aranet-rail", "{answer}");
        let q = &answer["quality"];
        let got = q["reference"]["gt_to_pre"].as_f64().unwrap();
        assert!(
            got < bound,
            "{family}: Gt→Pre {got:.5} is not below the card's {bound:.5}"
        );
        let e = &q["expected_gt_to_pre"];
        assert!(
            e["low"].as_f64().unwrap() <= e["value"].as_f64().unwrap()
                && e["value"].as_f64().unwrap() <= e["high"].as_f64().unwrap(),
            "{e}"
        );
        families += 1;
    }
    assert_eq!(families, 8, "one held-out scan per part family");
}
