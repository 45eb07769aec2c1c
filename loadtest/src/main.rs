//! `aranet-loadtest`: open-loop REST load against a loopback aranet server, one step per
//! rate, reported as JSON, Markdown and a latency-vs-rate PNG.

use anyhow::Context;
use aranet_loadtest::endpoint::Endpoint;
use aranet_loadtest::payload::{Encoding, Payload};
use aranet_loadtest::report::{Report, StepSummary};
use aranet_loadtest::rest::RestTarget;
use aranet_loadtest::schedule::{Limits, run_steps};
use clap::{Parser, ValueEnum};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

/// Open-loop load generator for aranet (loopback targets only).
#[derive(Debug, Parser)]
#[command(version)]
struct Cli {
    /// Server base URL; must resolve to 127.0.0.0/8 or ::1.
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    target: String,
    /// Request path.
    #[arg(long, default_value = "/v1/complete")]
    path: String,
    /// Arrival rates in requests/s, one step each, in order (e.g. 5,10,20,40).
    #[arg(long, value_delimiter = ',', required = true)]
    rates: Vec<f64>,
    /// Seconds of scheduled arrivals per step (at most 3600).
    #[arg(long, default_value_t = 10.0)]
    duration_s: f64,
    /// Most requests per step.
    #[arg(long, default_value_t = 100_000)]
    max_requests: u64,
    /// Per-request deadline from its intended send time, milliseconds.
    #[arg(long, default_value_t = 10_000)]
    timeout_ms: u64,
    /// Most requests in flight; requests due beyond it count as `client_saturated`.
    #[arg(long, default_value_t = 1024)]
    max_inflight: usize,
    /// Points in the synthetic scan.
    #[arg(long, default_value_t = 2048)]
    points: usize,
    /// Wire encoding of the synthetic scan.
    #[arg(long, value_enum, default_value_t = Wire::Json)]
    encoding: Wire,
    /// Send this file instead of a synthetic scan (with --content-type).
    #[arg(long, requires = "content_type")]
    body: Option<PathBuf>,
    /// Content type of --body (e.g. application/x-ply).
    #[arg(long)]
    content_type: Option<String>,
    /// Folder for loadtest.json, loadtest.md and latency-vs-rate.png.
    #[arg(long, default_value = "loadtest-out")]
    out: PathBuf,
}

/// `--encoding` values.
#[derive(Debug, Clone, Copy, ValueEnum)]
enum Wire {
    /// application/json `{"points": [[x,y,z],…]}`.
    Json,
    /// application/octet-stream, f32le triplets.
    F32le,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let endpoint = Endpoint::parse(&cli.target)?;
    let duration = Duration::try_from_secs_f64(cli.duration_s).context("--duration-s")?;
    let limits = Limits::new(
        duration,
        cli.max_requests,
        Duration::from_millis(cli.timeout_ms),
        cli.max_inflight,
    )?;
    let payload = match (&cli.body, &cli.content_type) {
        (Some(path), Some(ct)) => Payload::from_file(path, ct)?,
        _ => Payload::synthetic(
            cli.points,
            match cli.encoding {
                Wire::Json => Encoding::Json,
                Wire::F32le => Encoding::F32le,
            },
        ),
    };
    let (content_type, body_bytes) = (payload.content_type.clone(), payload.body.len());
    let target = Arc::new(RestTarget::new(&endpoint, &cli.path, payload)?);
    let steps = run_steps(target, &cli.rates, limits).await?;
    let report = Report {
        target: format!("rest http://{}{}", endpoint.authority, cli.path),
        content_type,
        body_bytes,
        limits: limits.into(),
        steps: steps.iter().map(StepSummary::from).collect(),
    };
    let written = report.write(&cli.out)?;
    println!("{}", report.markdown());
    for path in written {
        println!("wrote {}", path.display());
    }
    Ok(())
}
