//! `aranet bench --arch NAME --batch 1,2,4,8 [--workers K] [--backend B] [--form F] [--precision P]
//! [--json FILE]`: forward time per sample (median and p90 over repetitions after warm-up) and
//! peak memory of an architecture with seeded weights; with `--workers K`, K threads each run
//! their own inference loop on one shared model and the throughput is reported too.
//!
//! `aranet bench --model DIR --scan FILE` times a model directory as it is served instead: its
//! own config and weights (and discriminator), and the batcher's whole inference call
//! (`Completer::complete`: tensors from the prepared scans, forward, plausibility, clouds back)
//! on `FILE` prepared by the service's pre-processing; the request's pre- and post-processing
//! stages are timed too, apart. With `--whole-request` the timed call is every step the
//! service runs for a batch of that scan short of the transport: each request's
//! pre-processing, the inference call, each request's post-processing (quality block included).
//!
//! Peak memory is the process's resident high-water mark (`VmHWM` in /proc/self/status), reset
//! before each batch size by writing `5` to /proc/self/clear_refs (Linux ≥ 4.0), so each run's
//! peak is its own: weights + the largest set of live activations and buffers during the run.

use std::path::{Path, PathBuf};
use std::sync::Barrier;
use std::time::Instant;

use aranet_core::completion::{
    CompletionRequest, Limits, RequestOptions, finish_request, prepare_request,
};
use aranet_core::{Arch, Backend, LoadedModel, MultiScaleCloud};
use aranet_geometry::io::{ReadLimits, read_path};
use aranet_models::package::ModelPackage;
use aranet_models::{BackendDevice, Kernel, LayerForm, ModelError, Precision, SeededModel};
use serde::Serialize;
use thiserror::Error;

/// Arguments of `aranet bench`.
#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Architecture: pfnet, pcn, aranet-full, aranet-compact (seeded weights, the forward
    /// alone).
    #[arg(long, required_unless_present = "model", conflicts_with = "model")]
    arch: Option<Arch>,
    /// A model directory, timed as it is served (its config and weights, the whole inference
    /// call of the batcher) on `--scan`.
    #[arg(long, requires = "scan")]
    model: Option<PathBuf>,
    /// The scan `--model` is timed on (any input format of `aranet complete`).
    #[arg(long, requires = "model")]
    scan: Option<PathBuf>,
    /// With `--model`: time each batch's requests end to end short of the transport (pre-
    /// processing, inference call, post-processing) instead of the inference call alone.
    #[arg(long, requires = "model")]
    whole_request: bool,
    /// Batch sizes, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
    batch: Vec<usize>,
    /// Inference threads sharing the model, each with its own loop.
    #[arg(long, default_value_t = 1)]
    workers: usize,
    /// CPU backend: flex or ndarray (default: flex; for `--model`, the one model.toml names).
    #[arg(long)]
    backend: Option<Backend>,
    /// Layer form of `--arch`: fused (BN folded, 1×1 convolutions as matmuls; what the service
    /// runs) or module (the modules as trained).
    #[arg(long, default_value = "fused", conflicts_with = "model")]
    form: LayerForm,
    /// Arithmetic of the fused layers: f32 or bf16 (f32 where the CPU has no AVX512-BF16;
    /// default: f32, for `--model` the one model.toml names).
    #[arg(long)]
    precision: Option<Precision>,
    /// Timed forwards per worker and batch size.
    #[arg(long, default_value_t = 20)]
    reps: usize,
    /// Untimed forwards per worker before timing.
    #[arg(long, default_value_t = 3)]
    warmup: usize,
    /// Seed of the weights and inputs.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also write the JSON report to this file.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// Why a benchmark could not run.
#[derive(Debug, Error)]
enum BenchError {
    #[error("{0}")]
    Model(#[from] ModelError),
    #[error("model {path}: {message}")]
    Package { path: PathBuf, message: String },
    #[error("scan {path}: {message}")]
    Scan { path: PathBuf, message: String },
    #[error("{0}")]
    Pipeline(#[from] aranet_core::CompletionError),
    #[error("{0}")]
    Inference(#[from] aranet_core::InferenceError),
    #[error("--batch, --workers and --reps must be at least 1")]
    Zero,
    #[error("an inference thread panicked")]
    Worker,
    #[error("writing {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// Order statistics of a sample, in ms.
#[derive(Debug, Serialize)]
struct Stats {
    median: f64,
    p90: f64,
    min: f64,
    max: f64,
}

impl Stats {
    fn of(mut v: Vec<f64>) -> Self {
        v.sort_by(f64::total_cmp);
        let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
        Self {
            median: at(0.5),
            p90: at(0.9),
            min: v[0],
            max: v[v.len() - 1],
        }
    }
}

/// One batch size's measurement.
#[derive(Debug, Serialize)]
struct Run {
    batch: usize,
    /// Timed forwards (all workers together).
    forwards: usize,
    /// Forward time divided by the batch size.
    ms_per_sample: Stats,
    /// Forward time of the whole batch.
    ms_per_batch: Stats,
    /// Samples per second over the timed wall clock, all workers together.
    throughput_samples_per_s: f64,
    /// Resident high-water mark during this run (weights included), MiB.
    peak_rss_mib: Option<f64>,
    /// Resident set before the run (weights loaded), MiB.
    rss_before_mib: Option<f64>,
}

/// A request's stages around the inference call (`--model`), per request, in ms.
#[derive(Debug, Serialize)]
struct RequestStages {
    /// Points of the scan.
    points: usize,
    /// Validation, normalisation, sampling and the input pyramid.
    preprocess_ms: Stats,
    /// Surface filter, back to caller units, union and quality signals.
    postprocess_ms: Stats,
}

/// The whole report.
#[derive(Debug, Serialize)]
struct Report {
    arch: String,
    /// The model directory, with `--model`.
    #[serde(skip_serializing_if = "Option::is_none")]
    model: Option<PathBuf>,
    /// The stages of one request around the inference call, with `--model`.
    #[serde(skip_serializing_if = "Option::is_none")]
    stages: Option<RequestStages>,
    backend: String,
    form: String,
    /// The precision the layers ran in (f32 when bf16 was asked for on a CPU without it).
    precision: String,
    workers: usize,
    warmup: usize,
    reps: usize,
    seed: u64,
    /// Whether the high-water mark could be reset between runs (else it is cumulative).
    peak_rss_reset: bool,
    /// `/proc/loadavg`'s 1, 5 and 15 minute load averages at the start.
    load_average: Option<[f64; 3]>,
    cpu: Option<String>,
    cores: usize,
    runs: Vec<Run>,
}

/// A `kB` field of /proc/self/status, in MiB.
fn status_mib(field: &str) -> Option<f64> {
    let text = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = text.lines().find(|l| l.starts_with(field))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Resets VmHWM to the current RSS.
fn reset_peak() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

fn load_average() -> Option<[f64; 3]> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    let mut it = text.split_whitespace().map(|v| v.parse::<f64>().ok());
    Some([it.next()??, it.next()??, it.next()??])
}

fn cpu_model() -> Option<String> {
    let text = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("model name"))?;
    Some(line.split_once(':')?.1.trim().to_string())
}

/// What is timed: an architecture's bare forward, or a model directory's inference call.
enum Subject {
    /// `--arch`: seeded weights, inputs already stacked as tensors.
    Arch {
        model: SeededModel,
        backend: Backend,
    },
    /// `--model`: the served completer on the prepared scan.
    Served {
        model: Box<LoadedModel>,
        backend: Backend,
        precision: Precision,
        input: MultiScaleCloud,
        /// With `--whole-request`: the scan's points and the limits its requests are held to.
        whole_request: Option<(Vec<[f32; 3]>, Limits)>,
    },
}

/// One worker's timed call, its inputs made once.
type Call<'a> = Box<dyn FnMut() -> Result<(), BenchError> + 'a>;

impl Subject {
    /// The timed call of worker `worker` at `batch` (inputs seeded from `seed` and the worker).
    fn call(&self, batch: usize, worker: usize, seed: u64) -> Call<'_> {
        match self {
            Subject::Arch { model, backend } => {
                let device = backend.device();
                let inputs = model.inputs(batch, seed.wrapping_add(worker as u64 + 1), &device);
                Box::new(move || Ok(model.run(&inputs).map(drop)?))
            }
            Subject::Served {
                model,
                whole_request: Some((points, limits)),
                ..
            } => {
                let spec = model.input_spec();
                Box::new(move || {
                    let mut requests = (0..batch)
                        .map(|_| prepare_request(request_of(points), &spec, *limits))
                        .collect::<Result<Vec<_>, _>>()?;
                    let inputs: Vec<MultiScaleCloud> = requests
                        .iter_mut()
                        .map(|(_, prepared)| prepared.take_input())
                        .collect();
                    let items = model.completer.complete(&inputs)?.into_items(batch)?;
                    for ((request, prepared), item) in requests.iter().zip(&items) {
                        finish_request(request, prepared, item, &model.card)?;
                    }
                    Ok(())
                })
            }
            Subject::Served { model, input, .. } => {
                let inputs = vec![input.clone(); batch];
                Box::new(move || Ok(model.completer.complete(&inputs).map(drop)?))
            }
        }
    }
}

/// Times one batch size: every worker warms up, then all start together and run `reps`
/// calls each.
fn measure(subject: &Subject, args: &Args, batch: usize) -> Result<(Vec<f64>, f64), BenchError> {
    let barrier = Barrier::new(args.workers + 1);
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..args.workers)
            .map(|w| {
                let barrier = &barrier;
                scope.spawn(move || -> Result<Vec<f64>, BenchError> {
                    let mut call = subject.call(batch, w, args.seed);
                    let warm = (0..args.warmup).try_for_each(|_| call());
                    // Every worker reaches the barrier, so a failed one cannot hang the rest.
                    barrier.wait();
                    warm?;
                    let mut times = Vec::with_capacity(args.reps);
                    for _ in 0..args.reps {
                        let started = Instant::now();
                        call()?;
                        times.push(started.elapsed().as_secs_f64() * 1e3);
                    }
                    Ok(times)
                })
            })
            .collect();
        barrier.wait();
        let started = Instant::now();
        let mut times = Vec::new();
        for h in handles {
            times.extend(h.join().map_err(|_| BenchError::Worker)??);
        }
        Ok((times, started.elapsed().as_secs_f64()))
    })
}

/// The request of `points` as the service builds it from a file body (default options).
fn request_of(points: &[[f32; 3]]) -> CompletionRequest {
    CompletionRequest {
        points: points.to_vec(),
        reference: None,
        options: RequestOptions::default(),
    }
}

/// Loads `--model` and prepares `--scan` for it; times the request's pre- and post-processing
/// (`reps` after `warmup`, on this thread).
fn served(dir: &Path, scan: &Path, args: &Args) -> Result<(Subject, RequestStages), BenchError> {
    let package_error = |e: aranet_models::package::PackageError| BenchError::Package {
        path: dir.to_path_buf(),
        message: e.to_string(),
    };
    let package =
        ModelPackage::open_as(dir, args.backend, args.precision).map_err(package_error)?;
    let backend = package.manifest.backend;
    let precision = Kernel::detect().effective(package.manifest.precision);
    let model = package.loaded().map_err(package_error)?;
    // The service's default point limit, as `aranet complete` applies it.
    let max_points = aranet_serve::config::ServeConfig::default().max_points;
    let read_limits = ReadLimits {
        max_points,
        ..ReadLimits::default()
    };
    let points = read_path(scan, &read_limits)
        .map_err(|e| BenchError::Scan {
            path: scan.to_path_buf(),
            message: e.to_string(),
        })?
        .points;
    let limits = Limits {
        max_body_bytes: usize::MAX,
        max_points,
    };
    let spec = model.input_spec();
    let (request, mut prepared) = prepare_request(request_of(&points), &spec, limits)?;
    let input = prepared.take_input();
    let prediction = model
        .completer
        .complete(std::slice::from_ref(&input))?
        .into_items(1)?
        .remove(0);
    let (mut pre, mut post) = (Vec::new(), Vec::new());
    for rep in 0..args.warmup + args.reps {
        let started = Instant::now();
        prepare_request(request_of(&points), &spec, limits)?;
        let between = Instant::now();
        finish_request(&request, &prepared, &prediction, &model.card)?;
        if rep >= args.warmup {
            pre.push((between - started).as_secs_f64() * 1e3);
            post.push(between.elapsed().as_secs_f64() * 1e3);
        }
    }
    let stages = RequestStages {
        points: points.len(),
        preprocess_ms: Stats::of(pre),
        postprocess_ms: Stats::of(post),
    };
    Ok((
        Subject::Served {
            model: Box::new(model),
            backend,
            precision,
            input,
            whole_request: args.whole_request.then_some((points, limits)),
        },
        stages,
    ))
}

fn bench(args: &Args) -> Result<Report, BenchError> {
    if args.batch.contains(&0) || args.workers == 0 || args.reps == 0 {
        return Err(BenchError::Zero);
    }
    let load = load_average();
    let (subject, stages) = match (&args.model, &args.scan, args.arch) {
        (Some(dir), Some(scan), _) => {
            let (subject, stages) = served(dir, scan, args)?;
            (subject, Some(stages))
        }
        (_, _, Some(arch)) => {
            let backend = args.backend.unwrap_or(Backend::Flex);
            let model = SeededModel::new(arch, backend, args.form, args.seed)?
                .with_precision(args.precision.unwrap_or_default());
            (Subject::Arch { model, backend }, None)
        }
        _ => unreachable!("clap requires --arch or --model with --scan"),
    };
    let (arch, backend, form, precision) = match &subject {
        Subject::Arch { model, backend } => {
            (args.arch, *backend, args.form.name(), model.precision())
        }
        Subject::Served {
            model,
            backend,
            precision,
            whole_request,
            ..
        } => {
            let form = if whole_request.is_some() {
                "whole request"
            } else {
                "as served"
            };
            (Some(model.card.arch), *backend, form, *precision)
        }
    };
    let arch = arch.map_or("", Arch::name);
    let mut runs = Vec::new();
    let mut reset = true;
    for &batch in &args.batch {
        let before = status_mib("VmRSS:");
        reset &= reset_peak();
        let (times, wall) = measure(&subject, args, batch)?;
        let peak = status_mib("VmHWM:");
        let per_sample: Vec<f64> = times.iter().map(|t| t / batch as f64).collect();
        let run = Run {
            batch,
            forwards: times.len(),
            throughput_samples_per_s: (times.len() * batch) as f64 / wall,
            ms_per_sample: Stats::of(per_sample),
            ms_per_batch: Stats::of(times),
            peak_rss_mib: peak,
            rss_before_mib: before,
        };
        eprintln!(
            "{arch} {backend} {form} {precision} workers {} batch {batch}: {:.2} ms/sample median, {:.2} p90, {:.1} samples/s, peak RSS {:.0} MiB",
            args.workers,
            run.ms_per_sample.median,
            run.ms_per_sample.p90,
            run.throughput_samples_per_s,
            run.peak_rss_mib.unwrap_or(f64::NAN),
        );
        runs.push(run);
    }
    if let Some(s) = &stages {
        eprintln!(
            "request of {} points: preprocess {:.2} ms median, postprocess {:.2} ms median",
            s.points, s.preprocess_ms.median, s.postprocess_ms.median
        );
    }
    Ok(Report {
        arch: arch.into(),
        model: args.model.clone(),
        stages,
        backend: backend.name().into(),
        form: form.into(),
        precision: precision.name().into(),
        workers: args.workers,
        warmup: args.warmup,
        reps: args.reps,
        seed: args.seed,
        peak_rss_reset: reset,
        load_average: load,
        cpu: cpu_model(),
        cores: std::thread::available_parallelism().map_or(1, usize::from),
        runs,
    })
}

/// Runs the benchmark and prints the JSON report on stdout.
pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let report = bench(&args)?;
    let text = serde_json::to_string_pretty(&report)?;
    if let Some(path) = &args.json {
        std::fs::write(path, &text).map_err(|source| BenchError::Write {
            path: path.clone(),
            source,
        })?;
    }
    println!("{text}");
    Ok(())
}
