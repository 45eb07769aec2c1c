//! The shipped models through the server: the README's run command serves `models/`, whose
//! default `aranet-rail` reads every scan in its principal frame and `aranet-rail-fixture`
//! reads scans in the generator's canonical pose. One held-out synthetic scan per part family
//! (`tests/fixtures/aranet-rail/FAMILY/`, the first test-split part of each family of the
//! dataset in the fixture model's card, in the generator's pose) checks both:
//! - the fixture model completes it with a Gt→Pre below its card's value for the family, and
//!   with its calibrated `expected_gt_to_pre`;
//! - the default model, sent the scan turned by ten random rotations, answers the same
//!   completion each time (turned back, the predictions agree), and on a turned scan its answer
//!   lies nearer to the whole part than the fixture model's answer to the same scan (which,
//!   turned, mostly gates its prediction away and answers the scan alone).

use std::path::Path;

use crate::serve_support::Server;
use aranet_geometry::io::{ReadLimits, read_path};
use aranet_geometry::metrics::NearestDistances;
use aranet_geometry::synth::protocol::Rotation;
use rand::SeedableRng;
use serde_json::{Value, json};

/// Margin over the fixture model's card per-family mean Gt→Pre: a single scan spreads around
/// its family's mean, so the bound is the family's mean times this, or its largest test value
/// (with [`SLACK`]), whichever is larger.
const MARGIN: f64 = 1.5;

/// Slack on the family's largest test value: the fixture is one of the card's test scans and
/// may be the largest itself, recomputed here by another build (summation order in parallel
/// reductions may differ in the last bits).
const SLACK: f64 = 1.01;

/// Turns of each fixture scan sent to the any-pose model.
const TURNS: u64 = 10;

/// The largest Chamfer-L2 between two turned answers' predictions, turned back, as a share of
/// the scan's squared radius: the principal frame makes the completion independent of the
/// pose, up to rounding (a model in the scan's own axes scores about 0.2 in its unit sphere).
const SAME_COMPLETION: f64 = 1e-5;

/// Slack on "no farther than the fixture model's answer": both may answer the scan alone.
const NO_WORSE: f64 = 1.01;

/// The largest mean, over the families, of the default model's Gt→Pre on a turned scan as a
/// share of the fixture model's on the same scan: the reason the default is the any-pose model
/// (0.75 on the shipped weights).
const BETTER_TURNED: f64 = 0.9;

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

fn answer_points(answer: &Value, key: &str) -> Vec<[f32; 3]> {
    serde_json::from_value(answer[key].clone()).unwrap_or_else(|e| panic!("{key}: {e}"))
}

fn centroid(cloud: &[[f32; 3]]) -> [f64; 3] {
    let n = cloud.len() as f64;
    [0, 1, 2].map(|k| cloud.iter().map(|p| f64::from(p[k])).sum::<f64>() / n)
}

fn turned(cloud: &[[f32; 3]], rotation: &Rotation, centre: [f64; 3]) -> Vec<[f32; 3]> {
    cloud
        .iter()
        .map(|&p| rotation.apply_about(p, centre))
        .collect()
}

/// Gt→Pre of `answer` against `complete`, in the clouds' units squared.
fn gt_to_pre(answer: &[[f32; 3]], complete: &[[f32; 3]]) -> f64 {
    NearestDistances::compute(answer, complete)
        .unwrap()
        .gt_to_pre()
}

/// One held-out scan and its complete part.
struct Fixture {
    family: String,
    scan: Vec<[f32; 3]>,
    complete: Vec<[f32; 3]>,
}

/// The fixtures, one per family, in name order.
fn fixtures() -> Vec<Fixture> {
    let mut all: Vec<Fixture> = std::fs::read_dir("tests/fixtures/aranet-rail")
        .unwrap()
        .map(|entry| {
            let dir = entry.unwrap().path();
            Fixture {
                family: dir.file_name().unwrap().to_str().unwrap().to_string(),
                scan: points(&dir.join("partial.bin")),
                complete: points(&dir.join("complete.bin")),
            }
        })
        .collect();
    all.sort_by(|a, b| a.family.cmp(&b.family));
    assert_eq!(all.len(), 8, "one held-out scan per part family");
    all
}

#[test]
fn the_readme_serves_both_shipped_models_and_held_out_scans_meet_their_cards() {
    assert_eq!(
        readme_run_command(),
        "cargo run --release -- serve --models models"
    );
    let server = Server::start(Path::new("models"), &[], &[]);
    let list = server.get_json("/v1/models");
    assert!(list["failed"].as_array().unwrap().is_empty(), "{list}");
    let listed = |name: &str| -> Value {
        let found: Vec<&Value> = list["models"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|m| m["name"] == name)
            .collect();
        assert_eq!(found.len(), 1, "{name}: {list}");
        found[0].clone()
    };
    let default = listed("aranet-rail");
    assert_eq!(default["default"], true, "{list}");
    assert_eq!(default["calibrated"], true);
    assert_eq!(default["pose_frame"], "principal");
    let fixture = listed("aranet-rail-fixture");
    assert_eq!(fixture["default"], false, "{list}");
    assert_eq!(fixture["calibrated"], true);
    assert_eq!(fixture["pose_frame"], "scan");

    let card: Value = serde_json::from_slice(
        &std::fs::read("models/aranet-rail-fixture/calibration.json")
            .expect("the fixture model's calibration"),
    )
    .unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(39);
    let mut shares = Vec::new();
    for Fixture {
        family,
        scan,
        complete,
    } in fixtures()
    {
        // The fixture model in its own pose, against its card.
        let row = card["test_families"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["family"] == family.as_str())
            .unwrap_or_else(|| panic!("the fixture model's card has no row for {family}"));
        let bound =
            (MARGIN * row["mean"].as_f64().unwrap()).max(SLACK * row["max"].as_f64().unwrap());
        let answer = server.post_json(
            "/v1/models/aranet-rail-fixture/complete",
            &json!({ "points": scan, "reference": complete }),
        );
        assert_eq!(answer["model"], "aranet-rail-fixture", "{answer}");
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

        // The default model, the scan turned ten times: one completion, nearer the part than
        // the fixture model's answer.
        let centre = centroid(&scan);
        let radius_sq = scan
            .iter()
            .map(|p| {
                (0..3)
                    .map(|k| (f64::from(p[k]) - centre[k]).powi(2))
                    .sum::<f64>()
            })
            .fold(0.0, f64::max);
        let mut first: Option<Vec<[f32; 3]>> = None;
        for turn in 0..TURNS {
            let rotation = Rotation::uniform(&mut rng);
            let body = json!({ "points": turned(&scan, &rotation, centre) });
            let answer = server.post_json("/v1/complete", &body);
            assert_eq!(answer["model"], "aranet-rail", "{answer}");
            let back = rotation.inverse();
            let predicted = turned(&answer_points(&answer, "predicted"), &back, centre);
            match &first {
                None => {
                    let fixture =
                        server.post_json("/v1/models/aranet-rail-fixture/complete", &body);
                    let score = |a: &Value| {
                        gt_to_pre(
                            &turned(&answer_points(a, "points"), &back, centre),
                            &complete,
                        )
                    };
                    let share = score(&answer) / score(&fixture);
                    assert!(
                        share <= NO_WORSE,
                        "{family}: turned, the default's answer scores {share:.3} of the \
                         fixture model's Gt→Pre"
                    );
                    shares.push(share);
                    first = Some(predicted);
                }
                Some(first) => {
                    let apart = NearestDistances::compute(&predicted, first)
                        .unwrap()
                        .chamfer_l2()
                        / radius_sq;
                    assert!(
                        apart < SAME_COMPLETION,
                        "{family}, turn {turn}: turned back, the prediction lies {apart:.2e} \
                         (Chamfer over the squared radius) from the first turn's"
                    );
                }
            }
        }
    }
    let mean = shares.iter().sum::<f64>() / shares.len() as f64;
    assert!(
        mean < BETTER_TURNED,
        "turned, the default's answers score {mean:.3} of the fixture model's Gt→Pre on average \
         ({shares:.3?})"
    );
}

/// Every shipped model card is what its directory's reports say: benches/model_card.py,
/// run on the model directory alone (its eval reports, calibration, manifest and the card's
/// notes), writes the card in git byte for byte.
#[test]
fn every_model_card_is_regenerated_from_its_reports() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = tempfile::tempdir().unwrap();
    let mut cards = 0;
    for entry in std::fs::read_dir(root.join("models")).unwrap() {
        let dir = entry.unwrap().path();
        let card = dir.join("MODEL_CARD.md");
        if !card.exists() {
            continue;
        }
        let written = out.path().join(format!("{cards}.md"));
        let run = crate::common::python()
            .arg(root.join("benches/model_card.py"))
            .arg(&dir)
            .arg("--out")
            .arg(&written)
            .output()
            .unwrap();
        assert!(
            run.status.success(),
            "{}: {}",
            dir.display(),
            String::from_utf8_lossy(&run.stderr)
        );
        assert!(
            std::fs::read(&written).unwrap() == std::fs::read(&card).unwrap(),
            "{}: the card differs from what its reports say (benches/model_card.py {} rewrites it)",
            card.display(),
            dir.display()
        );
        cards += 1;
    }
    assert!(
        cards >= 2,
        "the default and the fixture-pose model carry cards"
    );
}

/// The README's accuracy table is what benches/readme_accuracy.py makes of the shipped
/// models' eval.json.
#[test]
fn the_readmes_accuracy_table_is_the_models_eval() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let run = crate::common::python()
        .arg(root.join("benches/readme_accuracy.py"))
        .arg(root.join("models"))
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let table = String::from_utf8(run.stdout).unwrap();
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let begin =
        "<!-- accuracy: generated by benches/readme_accuracy.py from the models' eval.json -->\n";
    let start = readme.find(begin).expect("the README's accuracy markers") + begin.len();
    let end = readme.find("<!-- end of accuracy -->").unwrap();
    assert_eq!(
        readme[start..end],
        table,
        "the README's accuracy table is stale: paste benches/readme_accuracy.py's output"
    );
}
