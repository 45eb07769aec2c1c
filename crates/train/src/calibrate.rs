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
use super::latent_map::{self, LatentSample};
use aranet_core::calibration::{Calibration, Expected, LOG_OFFSET, log_gt, quantile};
use aranet_core::{
    CompletionRequest, LatentTerms, Limits, LoadedModel, RequestOptions, complete_offline,
};
use aranet_geometry::cloud::PointCloud;
use aranet_geometry::metrics::quality::FreeSignals;
use aranet_models::LatentHeads;
use aranet_models::package::{LatentFileEntry, Manifest, ModelPackage};

/// The latent heads' file in a model directory.
pub const HEADS_FILE: &str = "latent-heads.bin";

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

/// Scores each expectation against its truth.
fn score(pairs: impl IntoIterator<Item = (Expected, f64)>) -> ExpectationError {
    let mut log_err = Vec::new();
    let mut rel_err = Vec::new();
    let mut covered = 0;
    for (e, truth) in pairs {
        log_err.push((log_gt(e.value) - log_gt(truth)).abs());
        rel_err.push((e.value - truth).abs() / (truth.max(0.0) + LOG_OFFSET));
        covered += usize::from(e.covers(truth));
    }
    ExpectationError {
        samples: log_err.len(),
        median_abs_log_error: quantile(&mut log_err, 0.5),
        median_relative_error: quantile(&mut rel_err, 0.5),
        coverage: covered as f64 / log_err.len().max(1) as f64,
    }
}

/// `expect` of every held-out completion beside its truth.
fn expected<'a>(
    samples: &'a [HeldOut],
    expect: impl Fn(&FreeSignals) -> Expected + 'a,
) -> impl Iterator<Item = (Expected, f64)> + 'a {
    samples
        .iter()
        .map(move |h| (expect(&h.signals), h.gt_to_pre))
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
        store(model_dir, &calibration, None, &[])?;
    }
    let dataset_scans: Vec<HeldOut> = test
        .iter()
        .filter(|h| h.scan == "dataset")
        .cloned()
        .collect();
    let map = |s: &FreeSignals| calibration.expect(s, None);
    let constant = |_: &FreeSignals| calibration.constant();
    Ok(CalibrationReport {
        val: score(expected(&val, map)),
        test: score(expected(&test, map)),
        test_constant: score(expected(&test, constant)),
        test_dataset: score(expected(&dataset_scans, map)),
        test_dataset_constant: score(expected(&dataset_scans, constant)),
        test_families: families(&dataset_scans),
        calibration,
        test_samples: dataset_scans,
    })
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
    /// Share of answers whose interval, as the model now answers it, holds their true Gt→Pre.
    pub coverage: f64,
    /// The same share with each answer's interval from the folds that did not see it (with
    /// a latent map).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub out_of_fold_coverage: Option<f64>,
    /// Median width of the intervals.
    pub median_width: f64,
    /// Share the constant interval holds.
    pub constant_coverage: f64,
    /// Completions worse than copying the scan.
    pub worse_than_copy: usize,
    /// AUROC of the out-of-fold failure risk for them (with a latent map; NaN without both
    /// kinds of answer).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub out_of_fold_failure_auroc: Option<f64>,
}

/// What `aranet calibrate --answers` measured.
#[derive(Debug, Clone, Serialize)]
pub struct AnswersCalibrationReport {
    /// The fitted calibration (written into model.toml with `--write`).
    pub calibration: Calibration,
    /// The penalties the folds chose for the latent map's Gt→Pre and failure heads, where the
    /// answers carry latents.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latent_penalties: Option<(f64, f64)>,
    /// The calibration as the model answers on every answer it was fitted on.
    pub fitted: ExpectationError,
    /// The latent map out of fold on the same answers.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub out_of_fold: Option<ExpectationError>,
    /// The constant interval on the same answers.
    pub constant: ExpectationError,
    /// The constant interval's width.
    pub constant_width: f64,
    /// AUROC of the out-of-fold failure risk over every answer, with a latent map.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub out_of_fold_failure_auroc: Option<f64>,
    /// Per table of every file.
    pub tables: Vec<TableCoverage>,
}

impl AnswersCalibrationReport {
    /// The report as Markdown.
    pub fn markdown(&self) -> String {
        let c = &self.calibration;
        let pct = |v: Option<f64>| v.map_or("—".into(), |v| format!("{:.0} %", 100.0 * v));
        let mut s = format!(
            "# Calibration of expected_gt_to_pre on evaluation answers\n\nFitted on {} answers; \
             the interval holds the truth on {:.0} % of them (constant interval {:.0} %, width \
             {:.5}). Median relative error {:.1} % (constant {:.1} %).\n\n",
            c.samples,
            100.0 * self.fitted.coverage,
            100.0 * self.constant.coverage,
            self.constant_width,
            100.0 * self.fitted.median_relative_error,
            100.0 * self.constant.median_relative_error,
        );
        if let (Some(oof), Some((gt, failure))) = (&self.out_of_fold, self.latent_penalties) {
            s += &format!(
                "The latent map (penalties {gt} and {failure}, chosen on {} folds): out of fold \
                 the interval holds {:.0} % (median relative error {:.1} %); the failure risk \
                 tells the completions worse than copying the scan with AUROC {:.3}.\n\n",
                crate::latent_map::FOLDS,
                100.0 * oof.coverage,
                100.0 * oof.median_relative_error,
                self.out_of_fold_failure_auroc.unwrap_or(f64::NAN),
            );
        }
        s += "| source | table | answers | coverage | out of fold | median width | constant's \
              coverage | worse than copy | failure AUROC (out of fold) |\n\
              |---|---|---:|---:|---:|---:|---:|---:|---:|\n";
        for t in &self.tables {
            s += &format!(
                "| {} | {} | {} | {:.0} % | {} | {:.5} | {:.0} % | {} | {} |\n",
                t.source,
                t.table,
                t.samples,
                100.0 * t.coverage,
                pct(t.out_of_fold_coverage),
                t.median_width,
                100.0 * t.constant_coverage,
                t.worse_than_copy,
                t.out_of_fold_failure_auroc
                    .map_or("—".into(), |a| format!("{a:.3}")),
            );
        }
        s
    }
}

/// One answer read for a calibration: its file, its place in its table and the record.
struct SourcedAnswer {
    source: String,
    index: usize,
    record: AnswerRecord,
}

/// Reads the answers of an `aranet eval --answers` file.
pub fn read_answers(path: &Path) -> Result<Vec<AnswerRecord>, TrainError> {
    Ok(read_lines(path)?.into_iter().map(|(_, a)| a).collect())
}

/// Every answer of `path` with its line.
fn read_lines(path: &Path) -> Result<Vec<(String, AnswerRecord)>, TrainError> {
    let text = std::fs::read_to_string(path).map_err(|e| io_err(path, e))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l)
                .map(|a| (l.trim().to_string(), a))
                .map_err(|e| TrainError::Data(format!("{} line {}: {e}", path.display(), i + 1)))
        })
        .collect()
}

/// The answers of every file: an answer read twice (the same line: every eval run on the same
/// parts repeats the training-mix table) counts once, under the file that gave it first.
fn read_sourced(files: &[PathBuf]) -> Result<Vec<SourcedAnswer>, TrainError> {
    use std::hash::{DefaultHasher, Hash, Hasher};
    let mut seen = std::collections::HashSet::new();
    let mut out = Vec::new();
    for path in files {
        let source = path.file_stem().map_or_else(
            || path.display().to_string(),
            |s| s.to_string_lossy().into(),
        );
        let mut in_table: BTreeMap<String, usize> = BTreeMap::new();
        for (line, record) in read_lines(path)? {
            let mut h = DefaultHasher::new();
            line.hash(&mut h);
            if !seen.insert(h.finish()) {
                continue;
            }
            let index = in_table.entry(record.table.clone()).or_default();
            out.push(SourcedAnswer {
                source: source.clone(),
                index: *index,
                record,
            });
            *index += 1;
        }
    }
    Ok(out)
}

/// Fits the calibration of the model in `model_dir` on every answer of `files` (written by
/// `aranet eval --answers` on val parts), reports coverage and width per table, and with
/// `write` stores it in the model's `model.toml`. Where every answer carries the model's
/// latent, the latent map and the model's latent heads are fitted too
/// ([`crate::latent_map`]).
pub fn calibrate_answers(
    model_dir: &Path,
    files: &[PathBuf],
    write: bool,
) -> Result<AnswersCalibrationReport, TrainError> {
    // The model must open: a calibration is only written into a model it can serve.
    let package = ModelPackage::open(model_dir, None)?;
    let latent_dim = package.manifest.generator_config()?.map(|c| c.latent_dim());
    let answers = read_sourced(files)?;
    let pairs: Vec<(FreeSignals, f64)> = answers
        .iter()
        .map(|a| (a.record.quality.signals, a.record.completed_gt_to_pre))
        .collect();
    let mut calibration = Calibration::fit(&pairs).map_err(|e| TrainError::Data(e.to_string()))?;
    let carries_latents =
        latent_dim.is_some_and(|d| answers.iter().all(|a| a.record.latent.len() == d));
    let fit = if carries_latents {
        let samples: Vec<LatentSample> = answers
            .iter()
            .map(|a| LatentSample {
                latent: a.record.latent.clone(),
                signals: a.record.quality.signals,
                gt_to_pre: a.record.completed_gt_to_pre,
                answer: a.record.answer[0] + a.record.answer[1],
                copy: a.record.copy[0] + a.record.copy[1],
                fold: a.index,
            })
            .collect();
        Some(latent_map::fit(&samples)?)
    } else {
        None
    };
    calibration.latent_map = fit.as_ref().map(|f| f.map.clone());
    if write {
        store(
            model_dir,
            &calibration,
            fit.as_ref().map(|f| &f.heads),
            files,
        )?;
    }
    // Each answer as the model now answers it: its latent terms where it has heads.
    let terms: Vec<Option<LatentTerms>> = answers
        .iter()
        .map(|a| match &fit {
            Some(f) => f.heads.terms(&a.record.latent).map(Some),
            None => Ok(None),
        })
        .collect::<Result<_, _>>()?;
    let served: Vec<Expected> = answers
        .iter()
        .zip(&terms)
        .map(|(a, t)| calibration.expect(&a.record.quality.signals, t.as_ref()))
        .collect();
    let truth = |i: usize| answers[i].record.completed_gt_to_pre;
    let mut by_table: BTreeMap<(&str, &str), Vec<usize>> = BTreeMap::new();
    for (i, a) in answers.iter().enumerate() {
        by_table
            .entry((&a.source, &a.record.table))
            .or_default()
            .push(i);
    }
    let constant = calibration.constant();
    let oof_auroc = |rows: &[usize]| {
        fit.as_ref().map(|f| {
            let ranked: Vec<(f32, bool)> = rows
                .iter()
                .map(|&i| {
                    (
                        f.out_of_fold_risk[i] as f32,
                        answers[i].record.worse_than_copy(),
                    )
                })
                .collect();
            crate::hole_gate::auc(&ranked)
        })
    };
    let out_of_fold = |i: usize| {
        fit.as_ref().map(|f| {
            let (value, low, high) = f.out_of_fold[i];
            Expected { value, low, high }
        })
    };
    let tables = by_table
        .into_iter()
        .map(|((source, table), rows)| {
            let mut widths: Vec<f64> = rows
                .iter()
                .map(|&i| served[i].high - served[i].low)
                .collect();
            let share = |holds: &dyn Fn(usize) -> bool| {
                rows.iter().filter(|&&i| holds(i)).count() as f64 / rows.len() as f64
            };
            TableCoverage {
                source: source.to_string(),
                table: table.to_string(),
                samples: rows.len(),
                coverage: share(&|i| served[i].covers(truth(i))),
                out_of_fold_coverage: fit
                    .as_ref()
                    .map(|_| share(&|i| out_of_fold(i).is_some_and(|e| e.covers(truth(i))))),
                median_width: quantile(&mut widths, 0.5),
                constant_coverage: share(&|i| constant.covers(truth(i))),
                worse_than_copy: rows
                    .iter()
                    .filter(|&&i| answers[i].record.worse_than_copy())
                    .count(),
                out_of_fold_failure_auroc: oof_auroc(&rows),
            }
        })
        .collect();
    let all: Vec<usize> = (0..answers.len()).collect();
    Ok(AnswersCalibrationReport {
        latent_penalties: fit.as_ref().map(|f| f.penalties),
        fitted: score(served.iter().enumerate().map(|(i, &e)| (e, truth(i)))),
        out_of_fold: fit
            .as_ref()
            .map(|_| score((0..answers.len()).filter_map(|i| Some((out_of_fold(i)?, truth(i)))))),
        constant: score((0..answers.len()).map(|i| (constant, truth(i)))),
        constant_width: constant.high - constant.low,
        out_of_fold_failure_auroc: oof_auroc(&all),
        tables,
        calibration,
    })
}

/// Stores `calibration` in the model's `model.toml` and, where given, the latent heads beside
/// the weights ([`HEADS_FILE`], `[latent_heads]`); without heads a former `[latent_heads]`
/// entry goes, as the calibration no longer reads it.
fn store(
    model_dir: &Path,
    calibration: &Calibration,
    heads: Option<&LatentHeads>,
    files: &[PathBuf],
) -> Result<(), TrainError> {
    let mut manifest = Manifest::read(model_dir)?;
    manifest.calibration = Some(calibration.clone());
    manifest.latent_heads = match heads {
        Some(h) => {
            h.write(&model_dir.join(HEADS_FILE))?;
            let names: Vec<String> = files
                .iter()
                .filter_map(|f| f.file_name().map(|n| n.to_string_lossy().into_owned()))
                .collect();
            Some(LatentFileEntry {
                file: PathBuf::from(HEADS_FILE),
                fitted_on: format!(
                    "aranet calibrate --answers: {} answers of {}",
                    calibration.samples,
                    names.join(", ")
                ),
            })
        }
        None => None,
    };
    manifest.write(model_dir)?;
    Ok(())
}
