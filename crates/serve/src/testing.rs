//! Fakes the core's tests run the service on in process: a model loader that reads a line of
//! text instead of weights, and a completer that echoes its input.

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use crate::auth::{Access, ApiKeys};
use crate::batcher::BatchPolicy;
use crate::config::ModelControl;
use crate::priority::Priorities;
use crate::repository::ModelRepository;
use crate::service::Service;
use crate::telemetry::Metrics;

use aranet_core::pipeline::GateTerms;
use aranet_core::{
    Arch, Backend, InferenceError, InputMode, Limits, LoadedModel, ModelCard, ModelLoader,
    MultiScaleCloud, OutputKind, PoseFrame, Predictions,
};

/// Echoes each input's first point as its prediction, after `delay`.
pub(crate) struct Echo {
    delay: Duration,
}

impl aranet_core::Completer for Echo {
    fn input_scales(&self) -> &[usize] {
        &[1]
    }

    fn complete(&self, batch: &[MultiScaleCloud]) -> Result<Predictions, InferenceError> {
        std::thread::sleep(self.delay);
        let points: Vec<Vec<[f32; 3]>> = batch.iter().map(|c| vec![c.scales[0][0]]).collect();
        Ok(Predictions {
            fine: points.clone(),
            coarse: points,
            medium: None,
            refined: None,
            plausibility: None,
            ..Default::default()
        })
    }
}

/// Reads `model.toml` as `name version [slow]` on one line: `broken` anywhere fails the load,
/// `slow` makes each forward take 300 ms.
pub(crate) struct TextLoader;

impl ModelLoader for TextLoader {
    fn load(&self, dir: &Path, _: Option<Backend>) -> Result<LoadedModel, String> {
        let text = std::fs::read_to_string(dir.join("model.toml")).map_err(|e| e.to_string())?;
        if text.contains("broken") {
            return Err("weights are truncated".into());
        }
        let mut words = text.split_whitespace();
        let (name, version) = (words.next().unwrap_or(""), words.next().unwrap_or(""));
        let delay = Duration::from_millis(if text.contains("slow") { 300 } else { 0 });
        Ok(LoadedModel {
            card: ModelCard {
                name: name.into(),
                arch: Arch::Pcn,
                version: version.into(),
                input_mode: InputMode::Resample,
                pose_frame: PoseFrame::Scan,
                output_kind: OutputKind::MissingRegion,
                output_points: 1,
                calibration: None,
                discriminator: false,
                training_data_hash: None,
                surface_k: 0.0,
                stray_factor: 0.0,
                hole_gate: false,
                hole_threshold: 0.0,
                hole_terms: GateTerms::default(),
            },
            completer: Arc::new(Echo { delay }),
        })
    }
}

/// A scan of 100 points along a line, the input of the in-process completions.
pub(crate) fn line_scan() -> Vec<[f32; 3]> {
    (0..100).map(|i| [i as f32, (i % 7) as f32, 1.0]).collect()
}

/// Access with inference key `infer` and admin key `admin`.
pub(crate) fn keyed_access() -> Access {
    Access {
        inference: ApiKeys::load(Some("infer"), None).unwrap(),
        admin: ApiKeys::load(Some("admin"), None).unwrap(),
    }
}

/// Writes a model directory `dir` under `root` whose `model.toml` is `text`.
pub(crate) fn write_model(root: &Path, dir: &str, text: &str) {
    std::fs::create_dir_all(root.join(dir)).unwrap();
    std::fs::write(root.join(dir).join("model.toml"), text).unwrap();
}

/// A service over the [`TextLoader`] models under `root`: one request at a time per model, no
/// batching, four requests in flight.
pub(crate) fn text_service(root: &Path, control: ModelControl) -> Arc<Service> {
    text_service_with(root, control, Priorities::single(4, None))
}

/// [`text_service`] with the queue's `priorities`.
pub(crate) fn text_service_with(
    root: &Path,
    control: ModelControl,
    priorities: Priorities,
) -> Arc<Service> {
    let policy = BatchPolicy {
        priorities: Arc::new(priorities),
        max_batch: 1,
        max_queue_delay: Duration::ZERO,
        workers: 1,
        latency_budget: Duration::from_millis(250),
    };
    let metrics = Metrics::new().unwrap();
    let repo = ModelRepository::load(
        Arc::new(TextLoader),
        root,
        None,
        policy,
        &metrics,
        None,
        control,
    )
    .unwrap();
    Arc::new(Service::new(repo, metrics, Limits::default(), 4))
}

/// Checks that the section of `doc` (a path from the repository root) between the markers
/// `<!-- NAME: generated … -->` and `<!-- end of NAME -->` is `text`; `ARANET_BLESS=1`
/// rewrites it instead. The docs' generated references are kept true this way.
pub(crate) fn check_generated_section(doc: &str, name: &str, text: &str) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(doc);
    let content = std::fs::read_to_string(&path).unwrap();
    let begin = format!(
        "<!-- {name}: generated from the code; ARANET_BLESS=1 cargo test -p aranet-serve --lib rewrites it -->\n"
    );
    let end = format!("<!-- end of {name} -->\n");
    let start = content
        .find(&begin)
        .unwrap_or_else(|| panic!("{doc}: no {begin}"))
        + begin.len();
    let stop = content
        .find(&end)
        .unwrap_or_else(|| panic!("{doc}: no {end}"));
    if std::env::var("ARANET_BLESS").as_deref() == Ok("1") {
        std::fs::write(
            &path,
            format!("{}{text}{}", &content[..start], &content[stop..]),
        )
        .unwrap();
        return;
    }
    assert_eq!(
        content[start..stop],
        *text,
        "{doc}: {name} is stale (ARANET_BLESS=1 rewrites it)"
    );
}
