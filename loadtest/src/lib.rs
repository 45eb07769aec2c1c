//! Open-loop load generator for the aranet service.
//!
//! Requests are sent at a constant arrival rate whatever the server does, and each latency is
//! measured from the request's *intended* send time, so a stalled server (or a stalled
//! generator) shows up in the percentiles instead of silently lowering the offered load
//! (no coordinated omission). Rates can be stepped; every run is bounded in duration and
//! request count, and only loopback targets are accepted.

pub mod endpoint;
pub mod grpc;
pub mod payload;
pub mod plot;
pub mod report;
pub mod rest;
pub mod schedule;
pub mod server_metrics;
pub mod target;

use std::path::PathBuf;

/// Errors of the load generator.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The target URL could not be parsed or uses an unsupported scheme.
    #[error("bad target {url:?}: {reason}")]
    BadTarget {
        /// The URL as given.
        url: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The target resolves to an address outside 127.0.0.0/8 and ::1.
    #[error("refusing non-loopback target {url:?} ({addr}): only 127.0.0.0/8 and ::1 are allowed")]
    NotLoopback {
        /// The URL as given.
        url: String,
        /// The offending address.
        addr: std::net::IpAddr,
    },
    /// A run parameter is out of its allowed range.
    #[error("invalid {name}: {reason}")]
    Limit {
        /// The parameter.
        name: &'static str,
        /// The allowed range.
        reason: String,
    },
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Scraping the server's metrics failed.
    #[error("scraping {url}: {reason}")]
    Metrics {
        /// The metrics URL.
        url: String,
        /// What went wrong.
        reason: String,
    },
    /// Encoding the plot failed.
    #[error("writing PNG: {0}")]
    Png(#[from] png::EncodingError),
    /// Encoding the JSON report failed.
    #[error("writing JSON: {0}")]
    Json(#[from] serde_json::Error),
}
