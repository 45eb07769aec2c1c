//! `aranet-loadtest`: open-loop REST or gRPC load against a loopback aranet server, one step
//! per rate, reported as JSON, Markdown and a latency-vs-rate PNG.

use anyhow::Context;
use aranet_loadtest::endpoint::Endpoint;
use aranet_loadtest::grpc::GrpcTarget;
use aranet_loadtest::payload::{Encoding, Payload};
use aranet_loadtest::report::{Report, StepSummary};
use aranet_loadtest::rest::RestTarget;
use aranet_loadtest::schedule::{Limits, run_steps};
use aranet_loadtest::server_metrics::MetricsProbe;
use clap::{Parser, ValueEnum};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

/// Open-loop load generator for aranet (loopback targets only).
#[derive(Debug, Parser)]
#[command(version)]
struct Cli {
    /// Server base URL (the HTTP port for REST, the gRPC port for gRPC); must resolve to
    /// 127.0.0.0/8 or ::1.
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    target: String,
    /// `rest` (POST to --path) or `grpc` (aranet.v1.CompletionService/Complete).
    #[arg(long, value_enum, default_value_t = Protocol::Rest)]
    protocol: Protocol,
    /// gRPC: the model to ask for (empty: the server's default).
    #[arg(long, default_value = "")]
    model: String,
    /// REST request path.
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
    /// The server's Prometheus endpoint (e.g. http://127.0.0.1:8080/metrics), scraped before
    /// and after each step for the batch sizes it formed and its resident memory; loopback only.
    #[arg(long)]
    metrics: Option<String>,
    /// Folder for loadtest.json, loadtest.md and latency-vs-rate.png.
    #[arg(long, default_value = "loadtest-out")]
    out: PathBuf,
}

/// `--protocol` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Protocol {
    /// HTTP/1.1 POST of the body.
    Rest,
    /// gRPC unary Complete with the points as f32le bytes.
    Grpc,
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
    // gRPC carries raw f32le points whatever --encoding says.
    let encoding = match (cli.protocol, cli.encoding) {
        (Protocol::Grpc, _) | (_, Wire::F32le) => Encoding::F32le,
        (Protocol::Rest, Wire::Json) => Encoding::Json,
    };
    let payload = match (&cli.body, &cli.content_type) {
        (Some(path), Some(ct)) => Payload::from_file(path, ct)?,
        _ => Payload::synthetic(cli.points, encoding),
    };
    let (content_type, body_bytes) = (payload.content_type.clone(), payload.body.len());
    let probe = cli.metrics.as_deref().map(MetricsProbe::new).transpose()?;
    let (steps, target) = match cli.protocol {
        Protocol::Rest => {
            let target = Arc::new(RestTarget::new(&endpoint, &cli.path, payload)?);
            let steps = run_steps(target, &cli.rates, limits, probe.as_ref()).await?;
            (
                steps,
                format!("rest http://{}{}", endpoint.authority, cli.path),
            )
        }
        Protocol::Grpc => {
            anyhow::ensure!(
                payload.content_type == "application/octet-stream",
                "gRPC sends f32le points: give --body with --content-type application/octet-stream"
            );
            let target = Arc::new(GrpcTarget::new(&endpoint, &cli.model, payload.body)?);
            let steps = run_steps(target, &cli.rates, limits, probe.as_ref()).await?;
            (
                steps,
                format!(
                    "grpc http://{}/aranet.v1.CompletionService/Complete",
                    endpoint.authority
                ),
            )
        }
    };
    let report = Report {
        target,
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
