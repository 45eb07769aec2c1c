//! aranet-serve, the inference service: a model repository with one dynamic batcher per model,
//! a transport-independent core ([`service::Service`]) and the transports over it (REST, gRPC and
//! the Open Inference Protocol v2), with telemetry, API keys and graceful shutdown. Models come
//! in through aranet-core's [`ModelLoader`]; this crate never sees Burn (docs/architecture.md).
//!
//! [`run`] is `aranet serve`: it loads the repository, binds the listeners, prints one JSON
//! line naming the bound addresses on stdout (tests bind port 0 and read it), and serves until
//! SIGTERM/SIGINT, then drains.

#![forbid(unsafe_code)]

pub mod auth;
mod batcher;
pub mod config;
mod error;
#[cfg(any(test, feature = "fuzzing"))]
pub mod fuzzing;
pub mod grpc;
mod http;
mod listener;
mod memory;
mod oip;
pub mod priority;
mod protocol;
mod repository;
mod service;
mod shutdown;
mod stats;
mod telemetry;
#[cfg(test)]
mod testing;
mod tls;
pub mod trace;
mod wire;

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use thiserror::Error;
use tokio::net::TcpListener;
use tokio::sync::{Semaphore, watch};

use crate::http::AppState;
use aranet_core::{Limits, ModelLoader};
use auth::{Access, KeysFromEnv};
use batcher::BatchPolicy;
use config::ServeConfig;
use listener::{ConnectionMetrics, ConnectionPolicy, Resources};
use memory::{MemoryBudget, ProcFiles, automatic_budget, memory_limit, resident_bytes};
use repository::ModelRepository;
use service::Service;
use telemetry::Metrics;

/// Why the service could not start.
#[derive(Debug, Error)]
pub enum StartError {
    /// The metrics registry refused a metric (a bug).
    #[error("metrics: {0}")]
    Metrics(#[from] prometheus::Error),
    /// The model repository folder could not be read.
    #[error("model repository {dir}: {source}")]
    Models {
        /// The folder.
        dir: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The API key file could not be read.
    #[error("API keys: {0}")]
    Keys(std::io::Error),
    /// The reflection service could not read the descriptor set (a build fault).
    #[error("gRPC reflection: {0}")]
    Reflection(#[from] tonic_reflection::server::Error),
    /// The TLS certificate, key or client CA could not be used.
    #[error("TLS: {0}")]
    Tls(#[from] tls::TlsError),
    /// A listener could not be bound.
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
}

/// Connections the ops listener keeps open at most (scrapers and probes).
const METRICS_CONNECTIONS: usize = 64;

/// A random 128-bit request id in hex, for requests that bring none.
pub fn new_request_id() -> String {
    format!("{:032x}", rand::random::<u128>())
}

/// The gRPC services: aranet's and OIP's behind the API key check (with the body limit, plus
/// room for the message envelope), health and reflection (v1 and v1alpha) open. Served by axum (HTTP/2) rather
/// than tonic's transport server, so that our handlers, not tonic's timeout layer, answer an
/// expired `grpc-timeout` with DEADLINE_EXCEEDED (D-serve-9). Returns the health reporter, which
/// drain flips to NOT_SERVING.
async fn grpc_router(
    service: &Arc<Service>,
    state: &AppState,
    max_body_bytes: usize,
) -> Result<(tonic_health::server::HealthReporter, axum::Router), StartError> {
    use tonic::service::interceptor::InterceptedService;
    let (health, health_service) = tonic_health::server::health_reporter();
    health
        .set_serving::<grpc::CompletionServiceServer<grpc::Completions>>()
        .await;
    health
        .set_serving::<grpc::oip::GrpcInferenceServiceServer<grpc::oip::Inference>>()
        .await;
    // Reflection in both versions: grpcurl speaks v1, Python's grpcio-reflection and older
    // tools still v1alpha.
    let reflection = || {
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(grpc::proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
    };
    let reflection_v1 = reflection().build_v1()?;
    let reflection_v1alpha = reflection().build_v1alpha()?;
    let max_message = listener::grpc_max_message(max_body_bytes);
    let access = Arc::clone(&state.access);
    let auth = move |request| grpc::authorize(&access, request);
    let completions =
        grpc::CompletionServiceServer::new(grpc::Completions::new(Arc::clone(service)))
            .max_decoding_message_size(max_message);
    let inference = grpc::oip::GrpcInferenceServiceServer::new(grpc::oip::Inference::new(
        Arc::clone(service),
        Arc::clone(&state.access),
    ))
    .max_decoding_message_size(max_message);
    let routes = tonic::service::Routes::new(health_service)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(InterceptedService::new(completions, auth.clone()))
        .add_service(InterceptedService::new(inference, auth));
    let router = routes.prepare().into_axum_router();
    Ok((
        health,
        router.layer(axum::middleware::from_fn(trace::traced)),
    ))
}

/// The memory budget `config` asks for (`None`: no budget), logged once and exported; the
/// automatic one is measured now, with the models loaded and warm.
fn memory_budget(config: &ServeConfig, metrics: &Metrics) -> Option<Arc<MemoryBudget>> {
    let limit = match config.memory_budget_bytes {
        Some(0) => None,
        Some(bytes) => {
            tracing::info!(bytes, "memory budget (memory_budget_bytes)");
            Some(bytes)
        }
        None => match (memory_limit(&ProcFiles), resident_bytes(&ProcFiles)) {
            (Some((limit, source)), Some(baseline)) => {
                let bytes = automatic_budget(limit, baseline, config.memory_budget_share);
                tracing::info!(
                    bytes,
                    share = config.memory_budget_share,
                    limit,
                    source = source.label(),
                    baseline,
                    "memory budget = share × (limit − resident after load)"
                );
                Some(bytes)
            }
            _ => {
                tracing::warn!("no memory limit or resident size readable: no memory budget");
                None
            }
        },
    }?;
    metrics.memory_budget.set(limit as i64);
    if config.max_body_bytes > limit - limit / 8 {
        tracing::warn!(
            max_body_bytes = config.max_body_bytes,
            budget = limit,
            "bodies over 7/8 of the memory budget will be refused as too large"
        );
    }
    Some(MemoryBudget::new(
        limit,
        Duration::from_millis(config.memory_wait_ms),
        metrics.memory(),
    ))
}

/// Binds `addr`.
async fn bind(addr: SocketAddr) -> Result<TcpListener, StartError> {
    TcpListener::bind(addr)
        .await
        .map_err(|source| StartError::Bind { addr, source })
}

/// Runs the service with `config` until SIGTERM/SIGINT; `keys_env` holds the values of
/// [`auth::KEYS_ENV`] and [`auth::ADMIN_KEYS_ENV`]; `loader` opens the model directories. Returns once queued work has
/// finished (or the grace period ran out).
pub async fn run(
    config: ServeConfig,
    keys_env: KeysFromEnv,
    loader: Arc<dyn ModelLoader>,
) -> Result<(), StartError> {
    let state = build(&config, &keys_env, loader).await?;
    let tls = match config.tls_files() {
        Some(files) => Some(Arc::new(tls::Tls::load(files)?)),
        None => None,
    };
    // Listening for SIGHUP before the start line, so that one sent from then on reloads the
    // certificates rather than ends the process.
    let hangups = tls.as_ref().map(|_| shutdown::Hangups::listen());
    let listeners = Listeners::bind(&config).await?;
    listeners.announce(&config, &state.service);
    let serving = serve(&config, &state, listeners, tls.clone()).await?;
    let tls_watch = tls.zip(hangups).map(|(tls, hangups)| {
        let every = Duration::from_secs_f64(config.tls_reload_interval_s);
        tokio::spawn(tls.watch(every, hangups, state.service.metrics().tls_reloads.clone()))
    });
    let poller = (config.model_control == config::ModelControl::Poll).then(|| {
        let every = Duration::from_secs_f64(config.poll_interval_s);
        tokio::spawn(Arc::clone(&state.service).poll_models(every))
    });
    shutdown::signal().await;
    for task in [poller, tls_watch].into_iter().flatten() {
        task.abort();
    }
    drain(
        serving,
        &state.service,
        Duration::from_secs_f64(config.shutdown_grace_s),
    )
    .await;
    Ok(())
}

/// The service `config` describes, its models loaded, with the API keys every transport checks.
async fn build(
    config: &ServeConfig,
    keys_env: &KeysFromEnv,
    loader: Arc<dyn ModelLoader>,
) -> Result<AppState, StartError> {
    let metrics = Metrics::new()?;
    let access = Access::load(
        keys_env,
        config.api_keys_file.as_deref(),
        config.admin_keys_file.as_deref(),
    )
    .map_err(StartError::Keys)?;
    let policy = BatchPolicy {
        priorities: Arc::new(config.priorities()),
        max_batch: config.max_batch,
        max_queue_delay: Duration::from_millis(config.max_queue_delay_ms),
        workers: config.worker_count(),
        latency_budget: Duration::from_millis(config.latency_budget_ms),
    };
    let models = config.models.clone();
    let default = config.default_model.clone();
    let repo_metrics = metrics.clone();
    let backend = config.backend;
    let control = config.model_control;
    let models_error = |source| StartError::Models {
        dir: config.models.display().to_string(),
        source,
    };
    let repo = tokio::task::spawn_blocking(move || {
        ModelRepository::load(
            loader,
            &models,
            default.as_deref(),
            policy,
            &repo_metrics,
            backend,
            control,
        )
    })
    .await
    .map_err(|e| models_error(std::io::Error::other(e.to_string())))?
    .map_err(models_error)?;
    let limits = Limits {
        max_body_bytes: config.max_body_bytes,
        max_points: config.max_points,
    };
    let service = Arc::new(
        Service::new(repo, metrics, limits, config.max_concurrency)
            .with_remove_support_plane(config.remove_support_plane),
    );
    Ok(AppState {
        service,
        access: Arc::new(access),
    })
}

/// The bound sockets: HTTP, gRPC and the optional ops listener, with the addresses bound.
struct Listeners {
    http: TcpListener,
    grpc: TcpListener,
    metrics: Option<TcpListener>,
    http_addr: SocketAddr,
    grpc_addr: SocketAddr,
}

impl Listeners {
    /// Binds every address `config` names.
    async fn bind(config: &ServeConfig) -> Result<Self, StartError> {
        let bound = |l: &TcpListener, addr| {
            l.local_addr()
                .map_err(|source| StartError::Bind { addr, source })
        };
        let http = bind(config.http).await?;
        let grpc = bind(config.grpc).await?;
        Ok(Self {
            http_addr: bound(&http, config.http)?,
            grpc_addr: bound(&grpc, config.grpc)?,
            http,
            grpc,
            metrics: match config.metrics {
                Some(addr) => Some(bind(addr).await?),
                None => None,
            },
        })
    }

    /// The start line on stdout (the addresses actually bound, for port 0) and the log's.
    fn announce(&self, config: &ServeConfig, service: &Service) {
        let (http_addr, grpc_addr) = (self.http_addr, self.grpc_addr);
        let metrics_addr = match &self.metrics {
            Some(l) => l.local_addr().ok(),
            None => Some(http_addr),
        };
        println!(
            "{}",
            serde_json::json!({"event": "listening", "http": http_addr.to_string(),
                               "grpc": grpc_addr.to_string(),
                               "metrics": metrics_addr.map(|a| a.to_string())})
        );
        tracing::info!(%http_addr, %grpc_addr, models = service.repository().list().len(),
            model_control = config.model_control.as_str(),
            failed = service.repository().failures().len(), "serving");
    }
}

/// The listeners' servers, running, and what drain needs to stop them.
struct Serving {
    servers: tokio::task::JoinSet<()>,
    health: tonic_health::server::HealthReporter,
    stop: watch::Sender<bool>,
}

/// Starts serving `state` on every listener: REST + OIP (and the ops routes unless they have
/// their own listener), the ops listener, gRPC.
async fn serve(
    config: &ServeConfig,
    state: &AppState,
    listeners: Listeners,
    tls: Option<Arc<tls::Tls>>,
) -> Result<Serving, StartError> {
    let service = &state.service;
    let memory = memory_budget(config, service.metrics());
    let (stop, stop_rx) = watch::channel(false);
    let app = crate::http::router(state.clone(), config.metrics.is_none());
    let connection_metrics = ConnectionMetrics::from(service.metrics());
    let cap =
        (config.max_connections > 0).then(|| Arc::new(Semaphore::new(config.max_connections)));
    let mut servers = tokio::task::JoinSet::new();
    servers.spawn(listener::serve(
        listeners.http,
        app,
        ConnectionPolicy::rest(config),
        cap.clone(),
        connection_metrics.clone(),
        Resources {
            memory: memory.clone(),
            tls: tls.clone(),
        },
        stop_rx.clone(),
    ));
    if let Some(l) = listeners.metrics {
        servers.spawn(listener::serve(
            l,
            crate::http::ops_router(state.clone()),
            ConnectionPolicy::metrics(config),
            Some(Arc::new(Semaphore::new(METRICS_CONNECTIONS))),
            connection_metrics.clone(),
            Resources::default(),
            stop_rx.clone(),
        ));
    }
    let (health, grpc_server) = grpc_router(service, state, config.max_body_bytes).await?;
    servers.spawn(listener::serve(
        listeners.grpc,
        grpc_server,
        ConnectionPolicy::grpc(config),
        cap,
        connection_metrics,
        Resources { memory, tls },
        stop_rx,
    ));
    Ok(Serving {
        servers,
        health,
        stop,
    })
}

/// Drains: health to NOT_SERVING, new work refused, queued work finished (until it is done or
/// `grace` runs out), then the listeners stopped and the models shut down.
async fn drain(serving: Serving, service: &Arc<Service>, grace: Duration) {
    let Serving {
        mut servers,
        health,
        stop,
    } = serving;
    health
        .set_service_status("", tonic_health::ServingStatus::NotServing)
        .await;
    health
        .set_not_serving::<grpc::CompletionServiceServer<grpc::Completions>>()
        .await;
    health
        .set_not_serving::<grpc::oip::GrpcInferenceServiceServer<grpc::oip::Inference>>()
        .await;
    tracing::info!(grace_s = grace.as_secs_f64(), "draining");
    service.drain();
    let until = Instant::now() + grace;
    let _ = tokio::time::timeout(grace, service.drained()).await;
    let _ = stop.send(true);
    let remaining = until.saturating_duration_since(Instant::now());
    if tokio::time::timeout(remaining, async {
        while servers.join_next().await.is_some() {}
    })
    .await
    .is_err()
    {
        tracing::warn!("grace period over with connections still open");
        servers.shutdown().await;
    }
    let svc = Arc::clone(service);
    let _ = tokio::task::spawn_blocking(move || svc.repository().shutdown()).await;
    tracing::info!("stopped");
}
