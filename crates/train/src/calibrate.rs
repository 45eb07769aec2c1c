//! `aranet calibrate`: fits a model's `expected_gt_to_pre` on the val split of an
//! `aranet synth` dataset and reports its error on the test split.
//!
//! The held-out scans of a split are the dataset's own scan of each part plus, with
//! `recorrupt`, each part's complete cloud corrupted afresh by the resilience patterns of
//! `aranet eval` (5 patterns × 10–50 % missing), so 40 val parts give 1,040 fitting points.
//! Every scan goes through the one completion pipeline ([`complete_offline`]) with the complete
//! part as reference, so the signals and the Gt→Pre are exactly those an answer carries: the
//! completed cloud (every point sent, then the prediction) against the complete part, in the
//! scan's normalised frame. The fit is [`Calibration::fit`]; the report also gives the served
//! Gt→Pre per part family on the test split's dataset scans, which the model card quotes.
//!
//! [`calibrate_answers`] fits the same map on the answers `aranet eval --answers` wrote (any
//! table: turned, single-view, real shapes) and reports, per table, how often the interval
//! holds the truth and how wide it is beside the constant interval.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::TrainError;
use super::data::{SplitName, SynthDataset};
use super::eval::{AnswerRecord, RATIOS, ResilienceKind, resilience_scan};
use super::io_err;
use aranet_core::calibration::{Calibration, Expected, LOG_OFFSET, log_gt, quantile};
use aranet_core::{CompletionRequest, Limits, LoadedModel, RequestOptions, complete_offline};
use aranet_geometry::cloud::PointCloud;
use aranet_geometry::metrics::quality::FreeSignals;
use aranet_models::package::{Manifest, ModelPackage};

/// Base seed of the re-corruptions (cells differ by part and ratio, see `resilience_scan`).
const RECORRUPT_SEED: u64 = 0xca1;

/// One held-out completion: its family, signals and true Gt→Pre.
#[derive(Debug, Clone, Serialize)]
pub struct HeldOut {
    /// Sample id.
    pub id: String,
    /// Part family.
    pub family: String,
    /// `dataset` for the dataset's own scan, else `PATTERN@RATIO` of a re-corruption.
    pub scan: String,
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
    /// Median of |ln(expected + ε) − ln(actual + ε)| (ε = `LOG_OFFSET`).
    pub median_abs_log_error: f64,
    /// Median of |expected − actual| / (actual + ε).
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
    /// The signal map on every test scan.
    pub test: ExpectationError,
    /// The constant interval (no signals) on every test scan, for comparison.
    pub test_constant: ExpectationError,
    /// The signal map on the test split's dataset scans only.
    pub test_dataset: ExpectationError,
    /// The constant interval on the test split's dataset scans only.
    pub test_dataset_constant: ExpectationError,
    /// The signal map on the val scans it was fitted on.
    pub val: ExpectationError,
    /// Served Gt→Pre per family on the test split's dataset scans, then `all`.
    pub test_families: Vec<FamilyGtToPre>,
    /// The test split's dataset scans.
    pub test_samples: Vec<HeldOut>,
}

impl CalibrationReport {
    /// The report as Markdown.
    pub fn markdown(&self) -> String {
        let c = &self.calibration;
        let mut s = format!(
            "# Calibration of expected_gt_to_pre\n\nFitted on {} val completions; constant \
             interval: median {:.5}, [{:.5}, {:.5}]. Errors in ln(Gt→Pre + 1e-5).\n\n| split | map | samples | median \
             abs ln error | median rel. error | interval coverage |\n|---|---|---:|---:|---:|---:|\n",
            c.samples, c.gt_to_pre, c.gt_to_pre_low, c.gt_to_pre_high
        );
        for (split, map, e) in [
            ("val, all scans", "signals", &self.val),
            ("test, all scans", "signals", &self.test),
            ("test, all scans", "constant", &self.test_constant),
            ("test, dataset scans", "signals", &self.test_dataset),
            (
                "test, dataset scans",
                "constant",
                &self.test_dataset_constant,
            ),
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

/// Completes every held-out scan of `split` (see the module docs) through the core's pipeline
/// with the complete part as reference.
pub fn held_out(
    model: &LoadedModel,
    dataset: &SynthDataset,
    split: SplitName,
    recorrupt: bool,
) -> Result<Vec<HeldOut>, TrainError> {
    let limits = Limits {
        max_body_bytes: usize::MAX,
        ..Limits::default()
    };
    let complete = |id: &str, family: &str, scan: String, points, reference| {
        let request = CompletionRequest {
            points,
            reference: Some(reference),
            options: RequestOptions::default(),
        };
        let answer = complete_offline(model, request, limits)?;
        let gt_to_pre = answer
            .quality
            .reference
            .as_ref()
            .map(|r| r.gt_to_pre)
            .ok_or_else(|| {
                TrainError::Data(format!("{id}: the answer has no reference metrics"))
            })?;
        Ok::<_, TrainError>(HeldOut {
            id: id.to_string(),
            family: family.to_string(),
            scan,
            signals: answer.quality.signals,
            gt_to_pre,
        })
    };
    let mut out = Vec::new();
    for (index, id) in dataset.split(split).iter().enumerate() {
        let s = dataset.load(id)?;
        out.push(complete(
            id,
            &s.family,
            "dataset".into(),
            s.partial,
            s.complete.clone(),
        )?);
        if !recorrupt {
            continue;
        }
        let cloud = PointCloud::from_points(s.complete.clone());
        for kind in ResilienceKind::ALL {
            for ratio in RATIOS {
                let scan = resilience_scan(kind, ratio, &cloud, index, RECORRUPT_SEED)?;
                let name = format!("{}@{:.0}%", kind.name(), 100.0 * ratio);
                out.push(complete(
                    id,
                    &s.family,
                    name,
                    scan.partial.points,
                    s.complete.clone(),
                )?);
            }
        }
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
        log_err.push((log_gt(e.value) - log_gt(h.gt_to_pre)).abs());
        rel_err.push((e.value - h.gt_to_pre).abs() / (h.gt_to_pre.max(0.0) + LOG_OFFSET));
        covered += usize::from(e.covers(h.gt_to_pre));
    }
    ExpectationError {
        samples: samples.len(),
        median_abs_log_error: quantile(&mut log_err, 0.5),
        median_relative_error: quantile(&mut rel_err, 0.5),
        coverage: covered as f64 / samples.len().max(1) as f64,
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

/// Fits the calibration of the model in `model_dir` on `data`'s val split (with `recorrupt`,
/// also on its parts corrupted afresh), scores it on the test split, and with `write` stores it
/// in the model's `model.toml`.
pub fn calibrate(
    model_dir: &Path,
    data: &Path,
    recorrupt: bool,
    write: bool,
) -> Result<CalibrationReport, TrainError> {
    let model = ModelPackage::open(model_dir, None)?.loaded()?;
    let dataset = SynthDataset::open(data)?;
    let val = held_out(&model, &dataset, SplitName::Val, recorrupt)?;
    let test = held_out(&model, &dataset, SplitName::Test, recorrupt)?;
    let pairs: Vec<(FreeSignals, f64)> = val.iter().map(|h| (h.signals, h.gt_to_pre)).collect();
    let calibration = Calibration::fit(&pairs)
        .map_err(|e| TrainError::Data(format!("{}: {e}", data.display())))?;
    if write {
        store(model_dir, &calibration)?;
    }
    let dataset_scans: Vec<HeldOut> = test
        .iter()
        .filter(|h| h.scan == "dataset")
        .cloned()
        .collect();
    Ok(CalibrationReport {
        val: score(&val, |s| calibration.expect(s)),
        test: score(&test, |s| calibration.expect(s)),
        test_constant: score(&test, |_| calibration.constant()),
        test_dataset: score(&dataset_scans, |s| calibration.expect(s)),
        test_dataset_constant: score(&dataset_scans, |_| calibration.constant()),
        test_families: families(&dataset_scans),
        calibration,
        test_samples: dataset_scans,
    })
}

/// Stores `calibration` in the model's `model.toml`.
fn store(model_dir: &Path, calibration: &Calibration) -> Result<(), TrainError> {
    let mut manifest = Manifest::read(model_dir)?;
    manifest.calibration = Some(calibration.clone());
    manifest.write(model_dir)?;
    Ok(())
}

/// One table's answers under a calibration: how often the interval holds the truth, how wide
/// it is, and the same for the constant interval.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TableCoverage {
    /// The answers file the table came from (its name without the extension).
    pub source: String,
    /// The table's name.
    pub table: String,
    /// Answers.
    pub samples: usize,
    /// Share of answers whose interval holds their true Gt→Pre.
    pub coverage: f64,
    /// Median width of the intervals.
    pub median_width: f64,
    /// Share the constant interval holds.
    pub constant_coverage: f64,
}

/// What `aranet calibrate --answers` measured.
#[derive(Debug, Clone, Serialize)]
pub struct AnswersCalibrationReport {
    /// The fitted calibration (written into model.toml with `--write`).
    pub calibration: Calibration,
    /// The signal map on every answer it was fitted on.
    pub fitted: ExpectationError,
    /// The constant interval on the same answers.
    pub constant: ExpectationError,
    /// The constant interval's width.
    pub constant_width: f64,
    /// Per table of every file.
    pub tables: Vec<TableCoverage>,
}

impl AnswersCalibrationReport {
    /// The report as Markdown.
    pub fn markdown(&self) -> String {
        let c = &self.calibration;
        let mut s = format!(
            "# Calibration of expected_gt_to_pre on evaluation answers\n\nFitted on {} answers; \
             the interval holds the truth on {:.0} % of them (constant interval {:.0} %, width \
             {:.5}). Median relative error {:.1} % (constant {:.1} %).\n\n| source | table | \
             answers | coverage | median width | constant's coverage |\n|---|---|---:|---:|---:|---:|\n",
            c.samples,
            100.0 * self.fitted.coverage,
            100.0 * self.constant.coverage,
            self.constant_width,
            100.0 * self.fitted.median_relative_error,
            100.0 * self.constant.median_relative_error,
        );
        for t in &self.tables {
            s += &format!(
                "| {} | {} | {} | {:.0} % | {:.5} | {:.0} % |\n",
                t.source,
                t.table,
                t.samples,
                100.0 * t.coverage,
                t.median_width,
                100.0 * t.constant_coverage
            );
        }
        s
    }
}

/// Reads the answers of an `aranet eval --answers` file.
pub fn read_answers(path: &Path) -> Result<Vec<AnswerRecord>, TrainError> {
    let text = std::fs::read_to_string(path).map_err(|e| io_err(path, e))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l)
                .map_err(|e| TrainError::Data(format!("{} line {}: {e}", path.display(), i + 1)))
        })
        .collect()
}

/// Fits the calibration of the model in `model_dir` on every answer of `files` (written by
/// `aranet eval --answers` on val parts), reports coverage and width per table, and with
/// `write` stores it in the model's `model.toml`.
pub fn calibrate_answers(
    model_dir: &Path,
    files: &[PathBuf],
    write: bool,
) -> Result<AnswersCalibrationReport, TrainError> {
    // The model must open: a calibration is only written into a model it can serve.
    ModelPackage::open(model_dir, None)?;
    // Every eval run on the same parts repeats the training-mix table: an answer read twice
    // (the same table, scan and outcome) counts once, under the file that gave it first.
    let mut seen = std::collections::HashSet::new();
    let mut sources = Vec::new();
    for path in files {
        let source = path.file_stem().map_or_else(
            || path.display().to_string(),
            |s| s.to_string_lossy().into(),
        );
        let mut answers = read_answers(path)?;
        answers.retain(|a| seen.insert(serde_json::to_string(a).unwrap_or_default()));
        sources.push((source, answers));
    }
    let samples: Vec<HeldOut> = sources
        .iter()
        .flat_map(|(source, answers)| {
            answers.iter().map(move |a| HeldOut {
                id: source.clone(),
                family: a.family.clone(),
                scan: a.table.clone(),
                signals: a.quality.signals,
                gt_to_pre: a.completed_gt_to_pre,
            })
        })
        .collect();
    let pairs: Vec<(FreeSignals, f64)> = samples.iter().map(|h| (h.signals, h.gt_to_pre)).collect();
    let calibration = Calibration::fit(&pairs).map_err(|e| TrainError::Data(e.to_string()))?;
    if write {
        store(model_dir, &calibration)?;
    }
    let mut by_table: BTreeMap<(&str, &str), Vec<&HeldOut>> = BTreeMap::new();
    for h in &samples {
        by_table.entry((&h.id, &h.scan)).or_default().push(h);
    }
    let constant = calibration.constant();
    let tables = by_table
        .into_iter()
        .map(|((source, table), answers)| {
            let mut widths: Vec<f64> = answers
                .iter()
                .map(|h| {
                    let e = calibration.expect(&h.signals);
                    e.high - e.low
                })
                .collect();
            let share = |holds: &dyn Fn(&HeldOut) -> bool| {
                answers.iter().filter(|h| holds(h)).count() as f64 / answers.len() as f64
            };
            TableCoverage {
                source: source.to_string(),
                table: table.to_string(),
                samples: answers.len(),
                coverage: share(&|h| calibration.expect(&h.signals).covers(h.gt_to_pre)),
                median_width: quantile(&mut widths, 0.5),
                constant_coverage: share(&|h| constant.covers(h.gt_to_pre)),
            }
        })
        .collect();
    Ok(AnswersCalibrationReport {
        fitted: score(&samples, |s| calibration.expect(s)),
        constant: score(&samples, |_| constant),
        constant_width: constant.high - constant.low,
        tables,
        calibration,
    })
}
