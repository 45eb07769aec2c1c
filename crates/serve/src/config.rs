//! Service configuration, layered (docs/operations.md): command-line flags over `ARANET_*`
//! environment variables over a TOML file over the defaults. Every layer is a flat TOML table
//! of the same keys; they are merged key by key and deserialised once, so a key means the same
//! thing in every layer (`max_batch` in the file is `ARANET_MAX_BATCH` in the environment and
//! `--max-batch` on the command line).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::priority::{Level, Priorities};
use super::tls::TlsFiles;
use thiserror::Error;

/// Prefix of the environment variables that configure the service.
pub const ENV_PREFIX: &str = "ARANET_";

/// How log lines are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogFormat {
    /// Human-readable, for a terminal.
    Pretty,
    /// One JSON object per line, for a log collector.
    Json,
}

/// How the model set may change while the server runs (Triton's model control modes).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelControl {
    /// The models found at start, fixed.
    #[default]
    None,
    /// The folder is watched: new directories are loaded, changed ones reloaded, removed ones
    /// unloaded, every `poll_interval_s`.
    Poll,
    /// Models are loaded and unloaded by the repository calls (admin key).
    Explicit,
}

impl ModelControl {
    /// The mode's name in the configuration.
    pub fn as_str(self) -> &'static str {
        match self {
            ModelControl::None => "none",
            ModelControl::Poll => "poll",
            ModelControl::Explicit => "explicit",
        }
    }
}

/// The effective configuration of `aranet serve`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServeConfig {
    /// The model repository: a folder of model directories.
    pub models: PathBuf,
    /// Model answering `/v1/complete`; the first by name when unset.
    pub default_model: Option<String>,
    /// How the model set may change while serving (`none`, `poll`, `explicit`).
    pub model_control: ModelControl,
    /// Seconds between two looks at the folder under `poll` model control.
    pub poll_interval_s: f64,
    /// REST listen address.
    pub http: SocketAddr,
    /// gRPC listen address.
    pub grpc: SocketAddr,
    /// Plain-HTTP ops listener: `/metrics`, `/healthz`, `/readyz` (for probes and scrapes when
    /// the HTTP port speaks TLS); unset, `/metrics` is on the HTTP port.
    pub metrics: Option<SocketAddr>,
    /// Log line format.
    pub log_format: LogFormat,
    /// Largest request body accepted, in bytes.
    pub max_body_bytes: usize,
    /// Most points a scan (or reference) may have.
    pub max_points: usize,
    /// Remove the dominant support plane (the table or fixture the part rests on) from every
    /// scan before completion, unless the request sets `remove_plane` itself.
    pub remove_support_plane: bool,
    /// Most requests handled at once across all models; more are refused with 429.
    pub max_concurrency: usize,
    /// Most requests waiting in one model's queue; 0 = sized so that the budget-sized levels,
    /// full, cost at most `latency_budget_ms` at saturation, from the time of a full batch
    /// (measured at warm-up and on every full batch served); levels with a fixed limit and
    /// higher levels arriving ahead add to a request's wait.
    pub max_queue: usize,
    /// Queue wait plus inference a full queue may cost, in ms: sizes the queues (and priority
    /// levels) whose limit is 0.
    pub latency_budget_ms: u64,
    /// Most requests one inference call takes.
    pub max_batch: usize,
    /// How long the first request of a batch waits for company.
    pub max_queue_delay_ms: u64,
    /// Inference threads per model; 0 = one per two cores, at least one (each forward already
    /// spreads over the cores).
    pub workers: usize,
    /// Threads that parse requests, sample pyramids and score quality (the blocking pool);
    /// 0 = one per core.
    pub blocking_threads: usize,
    /// CPU backend of every model (`flex`, `ndarray`); unset: each model's `model.toml`.
    pub backend: Option<aranet_core::Backend>,
    /// Deadline of a request that names none, in ms (0 = none).
    pub default_timeout_ms: u64,
    /// Priority levels of every model's queue, 1 the highest (Triton's `priority_levels`).
    pub priority_levels: usize,
    /// Level of a request that names none (0 = the lowest level).
    pub default_priority_level: usize,
    /// Queue limit per level, level 1 first (a list, or commas in one string; 0 = sized from
    /// the latency budget, the budget-sized levels sharing it evenly); empty: every level
    /// `max_queue`.
    #[serde(deserialize_with = "list")]
    pub priority_max_queue: Vec<usize>,
    /// Default deadline per level in ms, level 1 first (0 = none); empty: every level
    /// `default_timeout_ms`.
    #[serde(deserialize_with = "list")]
    pub priority_timeout_ms: Vec<u64>,
    /// Wait after which a queued request moves up one priority level, in ms (0 = never).
    pub priority_aging_ms: u64,
    /// How long queued and running work may take to finish after SIGTERM.
    pub shutdown_grace_s: f64,
    /// File of API keys, one per line; keys also come from `ARANET_API_KEYS` (comma-separated).
    pub api_keys_file: Option<PathBuf>,
    /// File of admin keys for the model-control calls, one per line; also `ARANET_ADMIN_KEYS`.
    pub admin_keys_file: Option<PathBuf>,
    /// PEM certificate chain of the HTTP and gRPC listeners (with `tls_key`: TLS on both).
    pub tls_cert: Option<PathBuf>,
    /// PEM private key of `tls_cert`.
    pub tls_key: Option<PathBuf>,
    /// PEM CA certificates a client certificate must chain to (mTLS); unset: none asked for.
    pub tls_client_ca: Option<PathBuf>,
    /// Seconds between two reads of the TLS files (0 = only on SIGHUP).
    pub tls_reload_interval_s: f64,
    /// OTLP/gRPC collector the traces go to, e.g. `http://otel-collector:4317`; unset: no
    /// traces exported (`traceparent` is still echoed).
    pub otlp_endpoint: Option<String>,
    /// Share of new traces kept (0–1); a caller's sampled `traceparent` is always followed.
    pub otlp_sample_ratio: f64,
    /// Most connections open at once over the HTTP and gRPC listeners; over it a new one is
    /// reset at once (0 = no cap). The metrics listener has its own cap of 64.
    pub max_connections: usize,
    /// Time for a request head to arrive, on a new connection and between HTTP/1 requests
    /// (the HTTP/1 keep-alive idle time), in ms (0 = none).
    pub header_read_timeout_ms: u64,
    /// A connection with no request in flight this long is closed gracefully, in ms (0 = never).
    pub idle_timeout_ms: u64,
    /// Time for a whole REST request body to arrive after its head, in ms (0 = none); 408.
    pub body_read_timeout_ms: u64,
    /// Longest pause inside a gRPC request stream, in ms (0 = none); DEADLINE_EXCEEDED.
    pub grpc_body_idle_timeout_ms: u64,
    /// Connections older than this (±10 %) are closed gracefully, in s (0 = never): lets
    /// long-lived gRPC clients re-balance across replicas.
    pub max_connection_age_s: f64,
    /// How long a graceful close of one connection may take before it is cut, in s.
    pub connection_drain_grace_s: f64,
    /// Largest request head in bytes (HTTP/2 header list; HTTP/1 read buffer, at least 8192).
    pub max_header_bytes: u32,
    /// Most concurrent HTTP/2 streams per connection.
    pub http2_max_concurrent_streams: u32,
    /// Most HTTP/2 streams a client may reset before we accept them (rapid-reset guard).
    pub http2_max_pending_accept_reset_streams: usize,
    /// Most HTTP/2 streams we reset for a client's errors before closing its connection.
    pub http2_max_local_error_reset_streams: usize,
    /// HTTP/2 keep-alive ping interval, in ms (0 = no pings).
    pub http2_keepalive_interval_ms: u64,
    /// How long a keep-alive ping may go unanswered before the connection is closed, in ms.
    pub http2_keepalive_timeout_ms: u64,
    /// Request memory (bodies, parsed clouds, queued work, answers) allowed in total, in
    /// bytes; 0 = no budget; unset = `memory_budget_share` of what the cgroup limit (else the
    /// machine's memory) leaves above the process with its models loaded.
    pub memory_budget_bytes: Option<usize>,
    /// Share of the free memory the automatic budget takes, in (0, 1].
    pub memory_budget_share: f64,
    /// How long a request waits for memory before it is refused (429 / RESOURCE_EXHAUSTED),
    /// in ms (0 = refused at once).
    pub memory_wait_ms: u64,
}

impl Default for ServeConfig {
    fn default() -> Self {
        Self {
            models: PathBuf::from("models"),
            default_model: None,
            model_control: ModelControl::None,
            poll_interval_s: 5.0,
            http: SocketAddr::from(([0, 0, 0, 0], 8080)),
            grpc: SocketAddr::from(([0, 0, 0, 0], 50051)),
            metrics: None,
            log_format: LogFormat::Pretty,
            max_body_bytes: aranet_core::Limits::DEFAULT_MAX_BODY_BYTES,
            max_points: aranet_core::Limits::DEFAULT_MAX_POINTS,
            remove_support_plane: false,
            max_concurrency: 256,
            max_queue: 0,
            latency_budget_ms: 250,
            max_batch: 8,
            max_queue_delay_ms: 5,
            workers: 0,
            blocking_threads: 0,
            backend: None,
            default_timeout_ms: 0,
            priority_levels: 1,
            default_priority_level: 0,
            priority_max_queue: Vec::new(),
            priority_timeout_ms: Vec::new(),
            priority_aging_ms: 0,
            shutdown_grace_s: 30.0,
            api_keys_file: None,
            admin_keys_file: None,
            tls_cert: None,
            tls_key: None,
            tls_client_ca: None,
            tls_reload_interval_s: 10.0,
            otlp_endpoint: None,
            otlp_sample_ratio: 1.0,
            max_connections: 4096,
            header_read_timeout_ms: 30_000,
            idle_timeout_ms: 120_000,
            body_read_timeout_ms: 60_000,
            grpc_body_idle_timeout_ms: 0,
            max_connection_age_s: 0.0,
            connection_drain_grace_s: 30.0,
            max_header_bytes: 16 * 1024,
            http2_max_concurrent_streams: 200,
            http2_max_pending_accept_reset_streams: 20,
            http2_max_local_error_reset_streams: 1024,
            http2_keepalive_interval_ms: 30_000,
            http2_keepalive_timeout_ms: 20_000,
            memory_budget_bytes: None,
            memory_budget_share: 0.5,
            memory_wait_ms: 200,
        }
    }
}

/// Why the configuration could not be assembled.
#[derive(Debug, Error)]
pub enum ConfigError {
    /// The TOML file could not be read.
    #[error("config file {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The TOML file is not valid TOML.
    #[error("config file {}: {source}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parse error.
        source: toml::de::Error,
    },
    /// The merged layers do not make a valid configuration (unknown key, wrong type).
    #[error("configuration: {0}")]
    Invalid(#[from] toml::de::Error),
    /// A value is out of its range.
    #[error("configuration: {0}")]
    Range(String),
}

impl ServeConfig {
    /// Inference threads per model: `workers`, or one per two cores (at least one) when it is 0.
    pub fn worker_count(&self) -> usize {
        match self.workers {
            0 => (std::thread::available_parallelism().map_or(1, usize::from) / 2).max(1),
            n => n,
        }
    }

    /// Size of the blocking pool: `blocking_threads`, or one thread per core when it is 0.
    pub fn blocking_pool_size(&self) -> usize {
        match self.blocking_threads {
            0 => std::thread::available_parallelism().map_or(1, usize::from),
            n => n,
        }
    }

    /// The TLS files, when TLS is on.
    pub fn tls_files(&self) -> Option<TlsFiles> {
        Some(TlsFiles {
            cert: self.tls_cert.clone()?,
            key: self.tls_key.clone()?,
            client_ca: self.tls_client_ca.clone(),
        })
    }

    /// The priority levels these keys describe (checked by [`ServeConfig::load`]).
    pub fn priorities(&self) -> Priorities {
        let ms = |v: u64| (v > 0).then(|| Duration::from_millis(v));
        let levels = (0..self.priority_levels)
            .map(|i| Level {
                max_queue: self
                    .priority_max_queue
                    .get(i)
                    .copied()
                    .unwrap_or(self.max_queue),
                timeout: ms(self
                    .priority_timeout_ms
                    .get(i)
                    .copied()
                    .unwrap_or(self.default_timeout_ms)),
            })
            .collect();
        Priorities {
            levels,
            default_level: match self.default_priority_level {
                0 => self.priority_levels,
                level => level,
            },
            aging: ms(self.priority_aging_ms),
        }
    }

    /// Merges the layers: `flags` (a table built from the command line) over the `ARANET_*`
    /// variables among `env` over the TOML file at `file` over the defaults.
    pub fn load(
        file: Option<&Path>,
        env: impl IntoIterator<Item = (String, String)>,
        flags: toml::Table,
    ) -> Result<Self, ConfigError> {
        let mut merged = toml::Table::try_from(ServeConfig::default())
            .map_err(|e| ConfigError::Range(e.to_string()))?;
        // Every key, unset options included (TOML has no null, JSON keeps them).
        let known: Vec<String> = match serde_json::to_value(ServeConfig::default()) {
            Ok(serde_json::Value::Object(map)) => map.keys().cloned().collect(),
            _ => Vec::new(),
        };
        if let Some(path) = file {
            let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
                path: path.to_path_buf(),
                source,
            })?;
            let table: toml::Table =
                toml::from_str(&text).map_err(|source| ConfigError::Parse {
                    path: path.to_path_buf(),
                    source,
                })?;
            merged.extend(table);
        }
        merged.extend(env_table(env, &known));
        merged.extend(flags);
        let config: ServeConfig = merged.try_into()?;
        config.check()?;
        Ok(config)
    }

    /// Checks the values that serde's types do not bound.
    fn check(&self) -> Result<(), ConfigError> {
        let positive = [
            ("max_batch", self.max_batch),
            ("latency_budget_ms", self.latency_budget_ms as usize),
            ("max_concurrency", self.max_concurrency),
            ("max_points", self.max_points),
            ("max_body_bytes", self.max_body_bytes),
        ];
        if let Some((name, _)) = positive.iter().find(|(_, v)| *v == 0) {
            return Err(ConfigError::Range(format!("{name} must be at least 1")));
        }
        let seconds = [
            ("shutdown_grace_s", self.shutdown_grace_s),
            ("max_connection_age_s", self.max_connection_age_s),
            ("connection_drain_grace_s", self.connection_drain_grace_s),
        ];
        if let Some((name, _)) = seconds.iter().find(|(_, v)| !(v.is_finite() && *v >= 0.0)) {
            return Err(ConfigError::Range(format!(
                "{name} must be a non-negative number"
            )));
        }
        if !(self.poll_interval_s.is_finite() && self.poll_interval_s >= 0.1) {
            return Err(ConfigError::Range(
                "poll_interval_s must be at least 0.1".into(),
            ));
        }
        let levels = self.priority_levels;
        if levels == 0 || self.default_priority_level > levels {
            return Err(ConfigError::Range(format!(
                "priority_levels must be at least 1 and default_priority_level at most \
                 priority_levels ({levels})"
            )));
        }
        for (name, len) in [
            ("priority_max_queue", self.priority_max_queue.len()),
            ("priority_timeout_ms", self.priority_timeout_ms.len()),
        ] {
            if len != 0 && len != levels {
                return Err(ConfigError::Range(format!(
                    "{name} lists {len} values for {levels} priority levels"
                )));
            }
        }
        match (&self.tls_cert, &self.tls_key, &self.tls_client_ca) {
            (Some(_), None, _) | (None, Some(_), _) => {
                return Err(ConfigError::Range(
                    "tls_cert and tls_key go together".into(),
                ));
            }
            (None, None, Some(_)) => {
                return Err(ConfigError::Range(
                    "tls_client_ca needs tls_cert and tls_key".into(),
                ));
            }
            _ => {}
        }
        if !(self.tls_reload_interval_s.is_finite() && self.tls_reload_interval_s >= 0.0) {
            return Err(ConfigError::Range(
                "tls_reload_interval_s must be a non-negative number".into(),
            ));
        }
        if !(0.0..=1.0).contains(&self.otlp_sample_ratio) {
            return Err(ConfigError::Range(
                "otlp_sample_ratio must lie in [0, 1]".into(),
            ));
        }
        if let Some(endpoint) = &self.otlp_endpoint
            && !(endpoint.starts_with("http://") || endpoint.starts_with("https://"))
        {
            return Err(ConfigError::Range(format!(
                "otlp_endpoint {endpoint:?} must be an http:// or https:// URL"
            )));
        }
        if self.max_header_bytes < 1024 {
            return Err(ConfigError::Range(
                "max_header_bytes must be at least 1024".into(),
            ));
        }
        if self.http2_max_concurrent_streams == 0 {
            return Err(ConfigError::Range(
                "http2_max_concurrent_streams must be at least 1".into(),
            ));
        }
        if !(self.memory_budget_share > 0.0 && self.memory_budget_share <= 1.0) {
            return Err(ConfigError::Range(
                "memory_budget_share must lie in (0, 1]".into(),
            ));
        }
        if self.http2_keepalive_interval_ms > 0 && self.http2_keepalive_timeout_ms == 0 {
            return Err(ConfigError::Range(
                "http2_keepalive_timeout_ms must be at least 1 when pings are on".into(),
            ));
        }
        Ok(())
    }
}

/// A list key: a TOML array, or one string of comma-separated values (environment variables
/// and flags).
fn list<'de, D, T>(deserializer: D) -> Result<Vec<T>, D::Error>
where
    D: serde::Deserializer<'de>,
    T: Deserialize<'de> + std::str::FromStr,
    T::Err: std::fmt::Display,
{
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Form<T> {
        List(Vec<T>),
        Text(String),
    }
    match Form::<T>::deserialize(deserializer)? {
        Form::List(values) => Ok(values),
        Form::Text(text) => text
            .split(',')
            .map(str::trim)
            .filter(|v| !v.is_empty())
            .map(|v| v.parse().map_err(serde::de::Error::custom))
            .collect(),
    }
}

/// The `ARANET_<KEY>` variables whose lower-cased key is a configuration key, each value read
/// as a TOML value when it parses as one (numbers, booleans) and as a string otherwise.
fn env_table(env: impl IntoIterator<Item = (String, String)>, known: &[String]) -> toml::Table {
    env.into_iter()
        .filter_map(|(name, value)| {
            let key = name.strip_prefix(ENV_PREFIX)?.to_ascii_lowercase();
            known.contains(&key).then(|| (key, env_value(&value)))
        })
        .collect()
}

/// A TOML scalar from an environment variable's text.
fn env_value(text: &str) -> toml::Value {
    toml::from_str::<toml::Table>(&format!("v = {text}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .filter(|v| !v.is_table() && !v.is_array())
        .unwrap_or_else(|| toml::Value::String(text.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A flag table from TOML text.
    fn flags(text: &str) -> toml::Table {
        toml::from_str(text).unwrap()
    }

    /// Asserts that each TOML text is refused with an error that names its message.
    fn assert_refused(cases: &[(&str, &str)]) {
        for (text, message) in cases {
            let err = ServeConfig::load(None, vec![], flags(text)).unwrap_err();
            assert!(err.to_string().contains(message), "{text}: {err}");
        }
    }

    fn write_file(text: &str) -> tempfile::NamedTempFile {
        let f = tempfile::NamedTempFile::new().unwrap();
        std::fs::write(f.path(), text).unwrap();
        f
    }

    #[test]
    fn flags_beat_env_beat_file_beat_defaults() {
        let file = write_file("max_batch = 2\nmax_queue = 3\nworkers = 2\n");
        let env = vec![
            ("ARANET_MAX_QUEUE".to_string(), "30".to_string()),
            ("ARANET_WORKERS".to_string(), "4".to_string()),
            ("ARANET_PYTHON".to_string(), "/usr/bin/python3".to_string()),
            ("ARANET_HTTP".to_string(), "127.0.0.1:9000".to_string()),
        ];
        let mut flags = toml::Table::new();
        flags.insert("workers".into(), toml::Value::Integer(5));
        let c = ServeConfig::load(Some(file.path()), env, flags).unwrap();
        assert_eq!(c.max_batch, 2, "file over default");
        assert_eq!(c.max_queue, 30, "env over file");
        assert_eq!(c.workers, 5, "flag over env");
        assert_eq!(c.http, "127.0.0.1:9000".parse().unwrap());
        assert_eq!(
            c.max_queue_delay_ms,
            ServeConfig::default().max_queue_delay_ms
        );
        let env = vec![("ARANET_DEFAULT_MODEL".to_string(), "rail".to_string())];
        let c = ServeConfig::load(None, env, toml::Table::new()).unwrap();
        assert_eq!(
            c.default_model.as_deref(),
            Some("rail"),
            "unset options are keys too"
        );
    }

    #[test]
    fn backend_is_layered_like_every_key() {
        use aranet_core::Backend;
        let c = ServeConfig::load(None, vec![], toml::Table::new()).unwrap();
        assert_eq!(c.backend, None, "unset: each model.toml decides");
        let file = write_file("backend = \"ndarray\"\n");
        let c = ServeConfig::load(Some(file.path()), vec![], toml::Table::new()).unwrap();
        assert_eq!(c.backend, Some(Backend::Ndarray));
        let env = vec![("ARANET_BACKEND".to_string(), "flex".to_string())];
        let c = ServeConfig::load(Some(file.path()), env.clone(), toml::Table::new()).unwrap();
        assert_eq!(c.backend, Some(Backend::Flex), "env over file");
        let mut flags = toml::Table::new();
        flags.insert("backend".into(), toml::Value::String("ndarray".into()));
        let c = ServeConfig::load(Some(file.path()), env, flags).unwrap();
        assert_eq!(c.backend, Some(Backend::Ndarray), "flag over env");
        let env = vec![("ARANET_BACKEND".to_string(), "cuda".to_string())];
        assert!(ServeConfig::load(None, env, toml::Table::new()).is_err());
    }

    #[test]
    fn unknown_keys_and_bad_values_are_refused() {
        let file = write_file("max_bach = 2\n");
        assert!(ServeConfig::load(Some(file.path()), vec![], toml::Table::new()).is_err());
        let env = vec![("ARANET_MAX_BATCH".to_string(), "0".to_string())];
        let err = ServeConfig::load(None, env, toml::Table::new()).unwrap_err();
        assert!(err.to_string().contains("max_batch"), "{err}");
        let env = vec![("ARANET_LATENCY_BUDGET_MS".to_string(), "0".to_string())];
        let err = ServeConfig::load(None, env, toml::Table::new()).unwrap_err();
        assert!(err.to_string().contains("latency_budget_ms"), "{err}");
        // 0 queue limits and workers are the machine-sized defaults, not errors.
        let env = vec![
            ("ARANET_MAX_QUEUE".to_string(), "0".to_string()),
            ("ARANET_WORKERS".to_string(), "0".to_string()),
        ];
        let c = ServeConfig::load(None, env, toml::Table::new()).unwrap();
        assert!(c.worker_count() >= 1);
        assert!(c.priorities().has_auto_levels());
        let env = vec![("ARANET_LOG_FORMAT".to_string(), "xml".to_string())];
        assert!(ServeConfig::load(None, env, toml::Table::new()).is_err());
        let env = vec![("ARANET_BLOCKING_THREADS".to_string(), "-1".to_string())];
        let err = ServeConfig::load(None, env, toml::Table::new()).unwrap_err();
        assert!(err.to_string().contains("blocking_threads"), "{err}");
        for share in ["0", "1.5", "nan"] {
            let env = vec![("ARANET_MEMORY_BUDGET_SHARE".to_string(), share.to_string())];
            let err = ServeConfig::load(None, env, toml::Table::new()).unwrap_err();
            assert!(
                err.to_string().contains("memory_budget_share"),
                "{share}: {err}"
            );
        }
        let env = vec![("ARANET_MEMORY_BUDGET_BYTES".to_string(), "-1".to_string())];
        let err = ServeConfig::load(None, env, toml::Table::new()).unwrap_err();
        assert!(err.to_string().contains("memory_budget_bytes"), "{err}");
        let env = vec![("ARANET_MODEL_CONTROL".to_string(), "manual".to_string())];
        let err = ServeConfig::load(None, env, toml::Table::new()).unwrap_err();
        assert!(err.to_string().contains("model_control"), "{err}");
        for interval in ["0", "-2", "inf"] {
            let env = vec![("ARANET_POLL_INTERVAL_S".to_string(), interval.to_string())];
            let err = ServeConfig::load(None, env, toml::Table::new()).unwrap_err();
            assert!(
                err.to_string().contains("poll_interval_s"),
                "{interval}: {err}"
            );
        }
    }

    #[test]
    fn priority_levels_take_lists_from_every_layer_and_are_checked() {
        let c = ServeConfig::load(None, vec![], toml::Table::new()).unwrap();
        assert_eq!(
            c.priorities(),
            Priorities::single(0, None),
            "one level sized from the budget"
        );
        let file = write_file(
            "priority_levels = 2\npriority_max_queue = [4, 32]\ndefault_timeout_ms = 900\n\
             priority_aging_ms = 300\n",
        );
        let env = vec![(
            "ARANET_PRIORITY_TIMEOUT_MS".to_string(),
            "100, 0".to_string(),
        )];
        let c = ServeConfig::load(Some(file.path()), env, toml::Table::new()).unwrap();
        let p = c.priorities();
        assert_eq!(p.default_level, 2, "0 is the lowest level");
        assert_eq!(p.aging, Some(Duration::from_millis(300)));
        assert_eq!(
            p.levels,
            [
                Level {
                    max_queue: 4,
                    timeout: Some(Duration::from_millis(100))
                },
                Level {
                    max_queue: 32,
                    timeout: None
                }
            ]
        );
        for (key, value) in [
            ("ARANET_PRIORITY_LEVELS", "0"),
            ("ARANET_DEFAULT_PRIORITY_LEVEL", "3"),
            ("ARANET_PRIORITY_MAX_QUEUE", "1,2,3"),
            ("ARANET_PRIORITY_TIMEOUT_MS", "ten"),
        ] {
            let env = vec![(key.to_string(), value.to_string())];
            let err = ServeConfig::load(Some(file.path()), env, toml::Table::new()).unwrap_err();
            assert!(err.to_string().contains("priority"), "{key}={value}: {err}");
        }
        // A 0 in the list sizes that level from the budget.
        let env = vec![("ARANET_PRIORITY_MAX_QUEUE".to_string(), "0,4".to_string())];
        let c = ServeConfig::load(Some(file.path()), env, toml::Table::new()).unwrap();
        assert_eq!(c.priorities().limits(10), [10, 4]);
    }

    #[test]
    fn tls_keys_go_together() {
        assert_refused(&[
            ("tls_cert = \"c.pem\"", "tls_cert and tls_key go together"),
            ("tls_key = \"k.pem\"", "tls_cert and tls_key go together"),
            ("tls_client_ca = \"ca.pem\"", "tls_client_ca needs tls_cert"),
            (
                "tls_cert = \"c\"\ntls_key = \"k\"\ntls_reload_interval_s = -1",
                "tls_reload_interval_s",
            ),
        ]);
        let c =
            ServeConfig::load(None, vec![], flags("tls_cert = \"c\"\ntls_key = \"k\"")).unwrap();
        let files = c.tls_files().unwrap();
        assert_eq!((files.cert.to_str(), files.client_ca), (Some("c"), None));
        assert!(ServeConfig::default().tls_files().is_none());
    }

    #[test]
    fn otlp_keys_are_checked() {
        assert_refused(&[
            ("otlp_sample_ratio = 1.5", "otlp_sample_ratio"),
            ("otlp_sample_ratio = -0.1", "otlp_sample_ratio"),
            ("otlp_endpoint = \"collector:4317\"", "http:// or https://"),
        ]);
        let env = vec![(
            "ARANET_OTLP_ENDPOINT".to_string(),
            "http://127.0.0.1:4317".to_string(),
        )];
        let c = ServeConfig::load(None, env, flags("otlp_sample_ratio = 0.25")).unwrap();
        assert_eq!(c.otlp_endpoint.as_deref(), Some("http://127.0.0.1:4317"));
        assert_eq!(c.otlp_sample_ratio, 0.25);
        assert_eq!(ServeConfig::default().otlp_endpoint, None);
    }

    #[test]
    fn model_control_is_none_unless_set() {
        let c = ServeConfig::load(None, vec![], toml::Table::new()).unwrap();
        assert_eq!(c.model_control, ModelControl::None);
        let file = write_file("model_control = \"poll\"\npoll_interval_s = 0.5\n");
        let c = ServeConfig::load(Some(file.path()), vec![], toml::Table::new()).unwrap();
        assert_eq!(
            (c.model_control, c.poll_interval_s),
            (ModelControl::Poll, 0.5)
        );
        let flags: toml::Table = toml::from_str("model_control = \"explicit\"").unwrap();
        let c = ServeConfig::load(Some(file.path()), vec![], flags).unwrap();
        assert_eq!(c.model_control, ModelControl::Explicit);
    }

    #[test]
    fn remove_support_plane_is_off_unless_a_layer_turns_it_on() {
        let c = ServeConfig::load(None, vec![], toml::Table::new()).unwrap();
        assert!(!c.remove_support_plane);
        let file = write_file("remove_support_plane = true\n");
        let c = ServeConfig::load(Some(file.path()), vec![], toml::Table::new()).unwrap();
        assert!(c.remove_support_plane);
        let env = vec![(
            "ARANET_REMOVE_SUPPORT_PLANE".to_string(),
            "false".to_string(),
        )];
        let c = ServeConfig::load(Some(file.path()), env, toml::Table::new()).unwrap();
        assert!(!c.remove_support_plane, "env over file");
        let c = ServeConfig::load(None, vec![], flags("remove_support_plane = true")).unwrap();
        assert!(c.remove_support_plane);
        let env = vec![("ARANET_REMOVE_SUPPORT_PLANE".to_string(), "yes".to_string())];
        let err = ServeConfig::load(None, env, toml::Table::new()).unwrap_err();
        assert!(err.to_string().contains("remove_support_plane"), "{err}");
    }

    #[test]
    fn blocking_pool_is_one_thread_per_core_unless_set() {
        let c = ServeConfig::load(None, vec![], toml::Table::new()).unwrap();
        let cores = std::thread::available_parallelism().map_or(1, usize::from);
        assert_eq!(c.blocking_pool_size(), cores);
        let env = vec![("ARANET_BLOCKING_THREADS".to_string(), "3".to_string())];
        let c = ServeConfig::load(None, env, toml::Table::new()).unwrap();
        assert_eq!(c.blocking_pool_size(), 3);
    }
}
