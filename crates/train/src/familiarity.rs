//! `aranet fit-familiarity`: fits a PF-Net/ARaNet model's familiarity reference
//! ([`Familiarity`]) on the val scans of a sample stream — the training stream's distribution:
//! its pose, its corruption mix, its real shapes' val split — and stores it beside the weights.
//! The first `reference` val scans' latents are the neighbours; the next `held_out` scans'
//! scores turn a distance into a familiarity (docs/decisions.md, D-train-24).

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;

use super::TrainError;
use super::hole_gate::LatentReader;
use aranet_core::MultiScaleCloud;
use aranet_core::pipeline::{Sampling, prepare};
use aranet_geometry::synth::stream::{SampleStream, StreamSplit};
use aranet_models::Familiarity;
use aranet_models::package::LatentFileEntry;

/// The familiarity file written beside the weights.
pub const FAMILIARITY_FILE: &str = "familiarity.bin";

/// Scans per inference batch.
const BATCH: usize = 16;

/// What to fit on.
#[derive(Debug, Clone)]
pub struct FamiliarityOptions {
    /// The stream whose val scans are in distribution (the model's training stream).
    pub stream: SampleStream,
    /// Val scans whose latents are the reference.
    pub reference: usize,
    /// Further val scans whose scores calibrate the familiarity.
    pub held_out: usize,
    /// Which neighbour's distance is the score.
    pub k: usize,
    /// Store the file and `[familiarity]` in the model directory.
    pub write: bool,
}

/// What was fitted.
#[derive(Debug, Clone, Serialize)]
pub struct FamiliarityReport {
    /// The model directory.
    pub model: PathBuf,
    /// The stream's identity.
    pub stream: String,
    /// Reference scans.
    pub reference: usize,
    /// Held-out scans.
    pub held_out: usize,
    /// The neighbour rank.
    pub k: usize,
    /// Latent channels.
    pub latent: usize,
    /// Whether the model directory was written.
    pub written: bool,
}

impl FamiliarityReport {
    /// The report as Markdown.
    pub fn markdown(&self) -> String {
        format!(
            "# Familiarity of {}\n\nReference: the latents of {} val scans of `{}`; the score is the distance of a scan's unit-length latent ({} channels) to its {}-th nearest reference latent, and its familiarity the share of {} further val scans whose score is at least as large.{}\n",
            self.model.display(),
            self.reference,
            self.stream,
            self.latent,
            self.k,
            self.held_out,
            if self.written {
                " Written to the model directory."
            } else {
                ""
            }
        )
    }
}

/// Fits the familiarity of the model in `model_dir` on `options.stream`'s val scans (each read
/// in the model's pose frame as its hint picks), and with `options.write` stores it there
/// ([`FAMILIARITY_FILE`], `[familiarity]` of model.toml).
pub fn fit_familiarity(
    model_dir: &Path,
    options: &FamiliarityOptions,
) -> Result<FamiliarityReport, TrainError> {
    options.stream.validate()?;
    let LatentReader {
        mut manifest,
        completer,
        spec,
        ..
    } = LatentReader::open(model_dir, "familiarity")?;
    let n = (options.reference + options.held_out) as u64;
    let inputs: Vec<MultiScaleCloud> = (0..n)
        .into_par_iter()
        .map(|i| -> Result<_, TrainError> {
            let s = options.stream.sample(StreamSplit::Val, 0, i)?;
            let p = prepare(&s.partial.points, &spec, s.hint, Sampling::Fps, 0)
                .map_err(|e| TrainError::Data(e.to_string()))?;
            Ok(p.input)
        })
        .collect::<Result<_, _>>()?;
    let mut latents = Vec::with_capacity(inputs.len());
    for batch in inputs.chunks(BATCH) {
        latents.extend(
            completer
                .encode_and_predict(batch)?
                .into_iter()
                .map(|(l, _)| l),
        );
    }
    let (reference, held_out) = latents.split_at(options.reference);
    let familiarity = Familiarity::fit(reference, held_out, options.k)?;
    let stream = options.stream.fingerprint();
    if options.write {
        familiarity.write(&model_dir.join(FAMILIARITY_FILE))?;
        manifest.familiarity = Some(LatentFileEntry {
            file: PathBuf::from(FAMILIARITY_FILE),
            fitted_on: format!(
                "aranet fit-familiarity: {} reference and {} held-out val scans of {stream}, k {}",
                options.reference, options.held_out, options.k
            ),
        });
        manifest.write(model_dir)?;
    }
    Ok(FamiliarityReport {
        model: model_dir.to_path_buf(),
        stream,
        reference: options.reference,
        held_out: options.held_out,
        k: options.k,
        latent: familiarity.dim(),
        written: options.write,
    })
}
