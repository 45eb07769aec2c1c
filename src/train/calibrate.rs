//! `aranet calibrate`: fits a model's `expected_gt_to_pre` on the val split of an
//! `aranet synth` dataset and reports its error on the test split.
//!
//! Every held-out scan goes through the service's own pipeline ([`complete_offline`]) with the
//! complete part as reference, so the signals and the Gt→Pre are exactly those an answer
//! carries: the completed cloud (every point sent, then the prediction) against the complete
//! part, in the scan's normalised frame. The fit is [`Calibration::fit`]; the report also gives
//! the served Gt→Pre per part family on the test split, which the model card quotes.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use super::TrainError;
use super::data::{SplitName, SynthDataset};
use crate::metrics::calibration::{Calibration, Expected};
use crate::metrics::quality::FreeSignals;
use crate::model::package::{Manifest, ModelPackage};
use crate::serve::config::ServeConfig;
use crate::serve::service::{CompletionRequest, Limits, RequestOptions, complete_offline};

/// One held-out completion: its family, signals and true Gt→Pre.
#[derive(Debug, Clone, Serialize)]
pub struct HeldOut {
    /// Sample id.
    pub id: String,
    /// Part family.
    pub family: String,
    /// The answer's reference-free signals.
    pub signals: FreeSignals,
    /// The answer's Gt→Pre against the complete part.
    pub gt_to_pre: f64,
}

/// How well expectations match the truth on a split.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct ExpectationError {
    /// Completions scored.
    pub samples: usize,
    /// Median of |ln expected − ln actual|.
    pub median_abs_log_error: f64,
    /// Median of |expected − actual| / actual.
    pub median_relative_error: f64,
    /// Share of actual values inside the interval.
    pub coverage: f64,
}

/// Served Gt→Pre of one part family on the test split.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FamilyGtToPre {
    /// Part family; `all` for every sample.
    pub family: String,
    /// Samples.
    pub samples: usize,
    /// Mean Gt→Pre.
    pub mean: f64,
    /// Largest Gt→Pre.
    pub max: f64,
}

/// What `aranet calibrate` measured.
#[derive(Debug, Clone, Serialize)]
pub struct CalibrationReport {
    /// The fitted calibration (written into model.toml with `--write`).
    pub calibration: Calibration,
    /// The signal map on the test split.
    pub test: ExpectationError,
    /// The constant interval (no signals) on the test split, for comparison.
    pub test_constant: ExpectationError,
    /// The signal map on the val split it was fitted on.
    pub val: ExpectationError,
    /// Served Gt→Pre per family on the test split, then `all`.
    pub test_families: Vec<FamilyGtToPre>,
    /// Every test completion.
    pub test_samples: Vec<HeldOut>,
}

impl CalibrationReport {
    /// The report as Markdown.
    pub fn markdown(&self) -> String {
        let c = &self.calibration;
        let mut s = format!(
            "# Calibration of expected_gt_to_pre\n\nFitted on {} val completions; constant \
             interval: median {:.5}, [{:.5}, {:.5}].\n\n| split | map | samples | median \
             abs ln error | median rel. error | interval coverage |\n|---|---|---:|---:|---:|---:|\n",
            c.samples, c.gt_to_pre, c.gt_to_pre_low, c.gt_to_pre_high
        );
        for (split, map, e) in [
            ("val", "signals", &self.val),
            ("test", "signals", &self.test),
            ("test", "constant", &self.test_constant),
        ] {
            s += &format!(
                "| {split} | {map} | {} | {:.3} | {:.1} % | {:.0} % |\n",
                e.samples,
                e.median_abs_log_error,
                100.0 * e.median_relative_error,
                100.0 * e.coverage
            );
        }
        s += "\n## Served Gt→Pre per family (test split, ×1000)\n\n| family | samples | mean | max |\n|---|---:|---:|---:|\n";
        for f in &self.test_families {
            s += &format!(
                "| {} | {} | {:.3} | {:.3} |\n",
                f.family,
                f.samples,
                1e3 * f.mean,
                1e3 * f.max
            );
        }
        s
    }
}

/// Completes every scan of `split` through the service pipeline with the complete part as
/// reference.
pub fn held_out(
    package: &ModelPackage,
    dataset: &SynthDataset,
    split: SplitName,
) -> Result<Vec<HeldOut>, TrainError> {
    let max_points = ServeConfig::default().max_points;
    let limits = Limits {
        max_body_bytes: usize::MAX,
        max_points,
    };
    let mut out = Vec::new();
    for id in dataset.split(split) {
        let s = dataset.load(id)?;
        let request = CompletionRequest {
            points: s.partial,
            reference: Some(s.complete),
            options: RequestOptions::default(),
        };
        let answer = complete_offline(package, request, limits)?;
        let gt_to_pre = answer
            .quality
            .reference
            .as_ref()
            .map(|r| r.gt_to_pre)
            .ok_or_else(|| {
                TrainError::Data(format!("{id}: the answer has no reference metrics"))
            })?;
        out.push(HeldOut {
            id: id.clone(),
            family: s.family,
            signals: answer.quality.signals,
            gt_to_pre,
        });
    }
    if out.is_empty() {
        return Err(TrainError::Data(format!("the {split:?} split is empty")));
    }
    Ok(out)
}

/// Scores `expect` on `samples`.
fn score(samples: &[HeldOut], expect: impl Fn(&FreeSignals) -> Expected) -> ExpectationError {
    let mut log_err = Vec::with_capacity(samples.len());
    let mut rel_err = Vec::with_capacity(samples.len());
    let mut covered = 0;
    for h in samples {
        let e = expect(&h.signals);
        let actual = h.gt_to_pre.max(f64::MIN_POSITIVE);
        log_err.push((e.value.ln() - actual.ln()).abs());
        rel_err.push((e.value - actual).abs() / actual);
        covered += usize::from(e.covers(h.gt_to_pre));
    }
    ExpectationError {
        samples: samples.len(),
        median_abs_log_error: median(&mut log_err),
        median_relative_error: median(&mut rel_err),
        coverage: covered as f64 / samples.len().max(1) as f64,
    }
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}

fn families(samples: &[HeldOut]) -> Vec<FamilyGtToPre> {
    let mut by: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
    for h in samples {
        by.entry(&h.family).or_default().push(h.gt_to_pre);
    }
    let all: Vec<f64> = samples.iter().map(|h| h.gt_to_pre).collect();
    by.into_iter()
        .chain([("all", all)])
        .map(|(family, v)| FamilyGtToPre {
            family: family.to_string(),
            samples: v.len(),
            mean: v.iter().sum::<f64>() / v.len() as f64,
            max: v.iter().copied().fold(0.0, f64::max),
        })
        .collect()
}

/// Fits the calibration of the model in `model_dir` on `data`'s val split, scores it on the
/// test split, and with `write` stores it in the model's `model.toml`.
pub fn calibrate(
    model_dir: &Path,
    data: &Path,
    write: bool,
) -> Result<CalibrationReport, TrainError> {
    let package = ModelPackage::open(model_dir, None)?;
    let dataset = SynthDataset::open(data)?;
    let val = held_out(&package, &dataset, SplitName::Val)?;
    let test = held_out(&package, &dataset, SplitName::Test)?;
    let pairs: Vec<(FreeSignals, f64)> = val.iter().map(|h| (h.signals, h.gt_to_pre)).collect();
    let calibration = Calibration::fit(&pairs)
        .map_err(|e| TrainError::Data(format!("{}: {e}", data.display())))?;
    if write {
        let mut manifest = Manifest::read(model_dir)?;
        manifest.calibration = Some(calibration.clone());
        manifest.write(model_dir)?;
    }
    Ok(CalibrationReport {
        val: score(&val, |s| calibration.expect(s)),
        test: score(&test, |s| calibration.expect(s)),
        test_constant: score(&test, |_| calibration.constant()),
        test_families: families(&test),
        calibration,
        test_samples: test,
    })
}
