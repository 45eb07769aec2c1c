//! `aranet bench --arch NAME --batch 1,2,4,8 [--workers K] [--backend B] [--form F]
//! [--json FILE]`: forward time per sample (median and p90 over repetitions after warm-up) and
//! peak memory of an architecture with seeded weights; with `--workers K`, K threads each run
//! their own inference loop on one shared model and the throughput is reported too.
//!
//! Peak memory is the process's resident high-water mark (`VmHWM` in /proc/self/status), reset
//! before each batch size by writing `5` to /proc/self/clear_refs (Linux ≥ 4.0), so each run's
//! peak is its own: weights + the largest set of live activations and buffers during the run.

use std::path::PathBuf;
use std::sync::{Arc, Barrier};
use std::time::Instant;

use aranet_core::{Arch, Backend};
use aranet_models::{BackendDevice, LayerForm, ModelError, SeededModel};
use serde::Serialize;
use thiserror::Error;

/// Arguments of `aranet bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Architecture: pfnet, pcn, aranet-full, aranet-compact.
    #[arg(long)]
    arch: Arch,
    /// Batch sizes, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
    batch: Vec<usize>,
    /// Inference threads sharing the model, each with its own loop.
    #[arg(long, default_value_t = 1)]
    workers: usize,
    /// CPU backend: flex or ndarray.
    #[arg(long, default_value = "flex")]
    backend: Backend,
    /// Layer form: fused (BN folded, 1×1 convolutions as matmuls; what the service runs) or
    /// module (the modules as trained).
    #[arg(long, default_value = "fused")]
    form: LayerForm,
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

/// The whole report.
#[derive(Debug, Serialize)]
struct Report {
    arch: String,
    backend: String,
    form: String,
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

/// Times one batch size: every worker warms up, then all start together and run `reps`
/// forwards each.
fn measure(
    model: &Arc<SeededModel>,
    args: &Args,
    batch: usize,
) -> Result<(Vec<f64>, f64), BenchError> {
    let barrier = Arc::new(Barrier::new(args.workers + 1));
    let handles: Vec<_> = (0..args.workers)
        .map(|w| {
            let (model, barrier) = (Arc::clone(model), Arc::clone(&barrier));
            let (warmup, reps, seed) = (args.warmup, args.reps, args.seed);
            let device = args.backend.device();
            std::thread::spawn(move || -> Result<Vec<f64>, ModelError> {
                let inputs = model.inputs(batch, seed.wrapping_add(w as u64 + 1), &device);
                for _ in 0..warmup {
                    model.run(&inputs)?;
                }
                barrier.wait();
                let mut times = Vec::with_capacity(reps);
                for _ in 0..reps {
                    let started = Instant::now();
                    model.run(&inputs)?;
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
}

fn bench(args: &Args) -> Result<Report, BenchError> {
    if args.batch.contains(&0) || args.workers == 0 || args.reps == 0 {
        return Err(BenchError::Zero);
    }
    let load = load_average();
    let model = Arc::new(SeededModel::new(
        args.arch,
        args.backend,
        args.form,
        args.seed,
    )?);
    let mut runs = Vec::new();
    let mut reset = true;
    for &batch in &args.batch {
        let before = status_mib("VmRSS:");
        reset &= reset_peak();
        let (times, wall) = measure(&model, args, batch)?;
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
            "{} {} {} workers {} batch {batch}: {:.2} ms/sample median, {:.2} p90, {:.1} samples/s, peak RSS {:.0} MiB",
            args.arch,
            args.backend,
            args.form,
            args.workers,
            run.ms_per_sample.median,
            run.ms_per_sample.p90,
            run.throughput_samples_per_s,
            run.peak_rss_mib.unwrap_or(f64::NAN),
        );
        runs.push(run);
    }
    Ok(Report {
        arch: args.arch.name().into(),
        backend: args.backend.name().into(),
        form: args.form.name().into(),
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
pub fn run(args: Args) -> anyhow::Result<()> {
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
