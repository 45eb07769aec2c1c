//! The transport-independent core: one [`Service`] holds the repository, the limits and the
//! metrics, and runs a completion from a body parser to the answer — parsing and
//! pre-processing on the blocking pool, inference in the model's batcher, post-processing on
//! the blocking pool again — so REST and gRPC handlers only translate.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use aranet_core::completion::{
    Completion, CompletionRequest, Limits, Timing, finish_request, ms, prepare_request,
};
use tokio::sync::{Notify, Semaphore, SemaphorePermit};

use super::batcher::queue_full;
use super::error::ServeError;
use super::protocol::Protocol;
use super::repository::{IndexEntry, ModelEntry, ModelRepository};
use super::telemetry::Metrics;

/// A model as a request names it.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ModelRef {
    /// Model name; the default model when `None`.
    pub name: Option<String>,
    /// Model version; its latest served version when `None`.
    pub version: Option<String>,
}

impl ModelRef {
    /// The model `name` (the default one when empty) at `version` (the latest when empty), as
    /// gRPC and the OIP paths carry them.
    pub fn of(name: &str, version: &str) -> Self {
        let given = |s: &str| (!s.is_empty()).then(|| s.to_string());
        Self {
            name: given(name),
            version: given(version),
        }
    }
}

/// Where a request came from and what it asked for, outside its body.
#[derive(Debug, Clone)]
pub struct Call {
    /// The model asked for.
    pub model: ModelRef,
    /// The transport (the `protocol` label).
    pub protocol: Protocol,
    /// The request id (`x-request-id`).
    pub request_id: String,
    /// Deadline from the transport (`X-Request-Timeout-Ms`, `grpc-timeout`).
    pub timeout: Option<Duration>,
    /// When the request arrived.
    pub started: Instant,
}

/// The service core shared by every transport.
pub struct Service {
    repo: ModelRepository,
    metrics: Metrics,
    limits: Limits,
    permits: Semaphore,
    draining: AtomicBool,
    /// Woken whenever the last request in flight finishes.
    idle: Notify,
    /// Whether a request that does not set `remove_plane` loses its support plane.
    remove_support_plane: bool,
}

impl Service {
    /// A service over `repo`, admitting `max_concurrency` requests at once.
    pub fn new(
        repo: ModelRepository,
        metrics: Metrics,
        limits: Limits,
        max_concurrency: usize,
    ) -> Self {
        metrics.ready.set(i64::from(!repo.is_empty()));
        Self {
            repo,
            metrics,
            limits,
            permits: Semaphore::new(max_concurrency),
            draining: AtomicBool::new(false),
            idle: Notify::new(),
            remove_support_plane: false,
        }
    }

    /// The service with `remove_plane` defaulting to `on` for requests that do not set it (the
    /// server's `remove_support_plane`).
    pub fn with_remove_support_plane(mut self, on: bool) -> Self {
        self.remove_support_plane = on;
        self
    }

    /// The model repository.
    pub fn repository(&self) -> &ModelRepository {
        &self.repo
    }

    /// The metrics.
    pub fn metrics(&self) -> &Metrics {
        &self.metrics
    }

    /// The limits.
    pub fn limits(&self) -> Limits {
        self.limits
    }

    /// Ready: models loaded and not draining.
    pub fn ready(&self) -> bool {
        !self.repo.is_empty() && !self.draining.load(Ordering::SeqCst)
    }

    /// Starts draining: readiness goes false and new work is refused with 503.
    pub fn drain(&self) {
        self.draining.store(true, Ordering::SeqCst);
        self.metrics.ready.set(0);
    }

    /// Returns once no request is in flight (at once when none is).
    pub async fn drained(&self) {
        loop {
            // Registered before the check, so a finish between the two still wakes it.
            let finished = self.idle.notified();
            if self.metrics.inflight.get() == 0 {
                return;
            }
            finished.await;
        }
    }

    /// The repository index (every model directory and served model, or only the served).
    pub async fn index(self: &Arc<Self>, ready_only: bool) -> Result<Vec<IndexEntry>, ServeError> {
        let service = Arc::clone(self);
        blocking(move || Ok(service.repo.index(ready_only))).await
    }

    /// Loads or reloads a model (`load`; the old version serves until the new one is warm) or
    /// unloads it (requests that hold it finish on it): explicit model control. `parameters`
    /// are the names of the call's parameters: only `unload_dependents` is accepted (no model
    /// has dependents); overriding a model's configuration or files (Triton's `config` and
    /// `file:…`) is refused.
    pub async fn change_model(
        self: &Arc<Self>,
        name: String,
        parameters: impl IntoIterator<Item = &String>,
        load: bool,
    ) -> Result<(), ServeError> {
        if let Some(key) = parameters
            .into_iter()
            .find(|k| k.as_str() != "unload_dependents")
        {
            return Err(ServeError::InvalidArgument(format!(
                "the parameter `{key}` is not supported: a model is loaded from its directory as \
                 it is (overriding its configuration or files is not offered)"
            )));
        }
        if load {
            self.control(move |repo| repo.load_model(&name)).await
        } else {
            self.control(move |repo| repo.unload_model(&name)).await
        }
    }

    /// Looks at the model folder every `every` (poll model control), until the task is dropped.
    pub async fn poll_models(self: Arc<Self>, every: Duration) {
        let mut ticks = tokio::time::interval(every);
        ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        ticks.tick().await;
        loop {
            ticks.tick().await;
            if self.draining.load(Ordering::SeqCst) {
                return;
            }
            let _ = self
                .control(|repo| {
                    repo.poll();
                    Ok(())
                })
                .await;
        }
    }

    /// Runs a change of the model set on the blocking pool (loading is CPU work), refused
    /// while draining; the ready gauge follows the result.
    async fn control(
        self: &Arc<Self>,
        change: impl FnOnce(&ModelRepository) -> Result<(), ServeError> + Send + 'static,
    ) -> Result<(), ServeError> {
        if self.draining.load(Ordering::SeqCst) {
            return Err(ServeError::Unavailable(
                "the server is shutting down".into(),
            ));
        }
        let service = Arc::clone(self);
        let result = blocking(move || change(&service.repo)).await;
        self.metrics.ready.set(i64::from(self.ready()));
        result
    }

    /// Runs one completion: `parse` turns the body into a request on the blocking pool, with
    /// whatever the transport needs back for its answer (`X`), returned beside the completion.
    /// Counts the outcome in `aranet_requests_total` whatever it is.
    pub async fn complete<F, X>(&self, call: Call, parse: F) -> Result<(Completion, X), ServeError>
    where
        F: FnOnce(Limits) -> Result<(CompletionRequest, X), ServeError> + Send + 'static,
        X: Send + 'static,
    {
        let protocol = call.protocol;
        let started = call.started;
        self.metrics.inflight.inc();
        let (model, result) = match self.admit(&call) {
            Ok((permit, entry)) => {
                let result = self.run(&entry, call, parse).await;
                drop(permit);
                entry
                    .batcher
                    .stats()
                    .record(result.as_ref().ok().map(|(c, _)| c), started.elapsed());
                (
                    (entry.info.name.clone(), entry.info.version.clone()),
                    result,
                )
            }
            Err(e @ ServeError::UnknownModel(_)) => ((String::new(), String::new()), Err(e)),
            Err(e) => ((call.model.name.unwrap_or_default(), String::new()), Err(e)),
        };
        self.metrics.inflight.dec();
        if self.metrics.inflight.get() == 0 {
            self.idle.notify_waiters();
        }
        let (model, version) = (model.0.as_str(), model.1.as_str());
        // D-ops-2: numeric HTTP status for REST, canonical status name for gRPC.
        let code = match &result {
            Ok(_) => protocol.ok_label(),
            Err(e) => e.class().label(protocol),
        };
        self.metrics
            .requests
            .with_label_values(&[model, version, protocol.label(), code])
            .inc();
        self.metrics
            .request_duration
            .with_label_values(&[model, version, protocol.label()])
            .observe(started.elapsed().as_secs_f64());
        if let Err(e) = &result {
            tracing::info!(code = e.code(), error = %e, "request failed");
        }
        result
    }

    /// Lets a request in: not draining, a concurrency permit free, its model served.
    fn admit(&self, call: &Call) -> Result<(SemaphorePermit<'_>, Arc<ModelEntry>), ServeError> {
        if self.draining.load(Ordering::SeqCst) {
            return Err(ServeError::Unavailable(
                "the server is shutting down".into(),
            ));
        }
        let permit = self
            .permits
            .try_acquire()
            .map_err(|_| ServeError::Overloaded {
                what: "the server's concurrency limit",
                retry_after: Duration::from_secs(1),
            })?;
        let entry = self
            .repo
            .get(call.model.name.as_deref(), call.model.version.as_deref())?;
        Ok((permit, entry))
    }

    /// The completion itself on an admitted model, refused when its queue is full.
    async fn run<F, X>(
        &self,
        entry: &ModelEntry,
        call: Call,
        parse: F,
    ) -> Result<(Completion, X), ServeError>
    where
        F: FnOnce(Limits) -> Result<(CompletionRequest, X), ServeError> + Send + 'static,
        X: Send + 'static,
    {
        if entry.batcher.is_full() {
            return Err(queue_full());
        }
        let model = entry.info.name.clone();
        let labels = [model.as_str(), entry.info.version.as_str()];
        let limits = self.limits;
        let remove_plane = self.remove_support_plane;
        let spec = entry.spec.clone();
        let pre_start = Instant::now();
        let span = tracing::info_span!("preprocess");
        let (request, mut prepared, back) = blocking(move || {
            span.in_scope(|| {
                let (mut request, back) = parse(limits)?;
                request.options.remove_plane.get_or_insert(remove_plane);
                let (request, prepared) = prepare_request(request, &spec, limits)?;
                Ok((request, prepared, back))
            })
        })
        .await?;
        let preprocess = pre_start.elapsed();
        self.metrics
            .preprocess_duration
            .with_label_values(&labels)
            .observe(preprocess.as_secs_f64());
        self.metrics
            .points
            .with_label_values(&["in"])
            .inc_by(request.points.len() as u64);

        let priorities = entry.batcher.priorities();
        let level = priorities.index_of(request.options.priority)?;
        let timeout = [
            call.timeout,
            request.options.timeout_ms.map(Duration::from_millis),
            priorities.levels[level].timeout,
        ]
        .into_iter()
        .flatten()
        .min();
        let deadline = timeout.map(|t| call.started + t);
        let input = prepared.take_input();
        let rx = entry.batcher.submit(input, deadline, level)?;
        let expired = || ServeError::DeadlineExceeded(timeout.map_or(0, |t| t.as_millis() as u64));
        let inferred = match deadline {
            Some(d) => tokio::time::timeout_at(d.into(), rx)
                .await
                .map_err(|_| expired())?,
            None => rx.await,
        }
        .map_err(|_| ServeError::Internal("the inference worker stopped".into()))??;

        let post_start = Instant::now();
        let card = entry.card.clone();
        let prediction = inferred.prediction;
        let span = tracing::info_span!("postprocess");
        let (request, prepared, done) = blocking(move || {
            let done = span.in_scope(|| finish_request(&request, &prepared, &prediction, &card))?;
            Ok((request, prepared, done))
        })
        .await?;
        drop(request);
        let postprocess = post_start.elapsed();
        self.metrics
            .postprocess_duration
            .with_label_values(&labels)
            .observe(postprocess.as_secs_f64());
        self.metrics
            .points
            .with_label_values(&["out"])
            .inc_by(done.points.len() as u64);
        self.metrics.observe_quality(labels, &done.quality);
        let completion = Completion::new(
            (&model, &entry.info.version),
            call.request_id,
            prepared.sampling,
            done,
            Timing {
                queue: ms(inferred.queue),
                preprocess: ms(preprocess),
                inference: ms(inferred.inference),
                postprocess: ms(postprocess),
                total: ms(call.started.elapsed()),
            },
            inferred.batch_size,
        );
        Ok((completion, back))
    }
}

/// Runs CPU work on the blocking pool; a panic there becomes an internal error.
async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, ServeError> + Send + 'static,
) -> Result<T, ServeError> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| ServeError::Internal(format!("a processing task failed: {e}")))?
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ModelControl;
    use crate::testing::{line_scan, text_service, write_model};
    use aranet_core::RequestOptions;

    /// A service over one model whose forward takes 300 ms.
    fn slow_service(root: &std::path::Path) -> Arc<Service> {
        write_model(root, "slow", "slow 1 slow");
        text_service(root, ModelControl::None)
    }

    fn call() -> Call {
        Call {
            model: ModelRef::default(),
            protocol: Protocol::Rest,
            request_id: "test".into(),
            timeout: None,
            started: Instant::now(),
        }
    }

    /// A scan of 100 points, and `tag` handed back to the caller beside the completion.
    fn parse(tag: u32) -> impl FnOnce(Limits) -> Result<(CompletionRequest, u32), ServeError> {
        move |_| {
            let request = CompletionRequest {
                points: line_scan(),
                reference: None,
                options: RequestOptions::default(),
            };
            Ok((request, tag))
        }
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn drained_waits_for_the_request_in_flight_and_draining_refuses_new_ones() {
        let root = tempfile::tempdir().unwrap();
        let service = slow_service(root.path());
        // Nothing in flight: drained at once.
        tokio::time::timeout(Duration::from_millis(50), service.drained())
            .await
            .expect("idle is drained");
        let running = tokio::spawn({
            let service = Arc::clone(&service);
            async move { service.complete(call(), parse(7)).await }
        });
        while service.metrics().inflight.get() == 0 {
            tokio::task::yield_now().await;
        }
        service.drain();
        assert!(!service.ready());
        let refused = service.complete(call(), parse(8)).await.unwrap_err();
        assert!(matches!(refused, ServeError::Unavailable(_)), "{refused}");
        tokio::time::timeout(Duration::from_secs(5), service.drained())
            .await
            .expect("drained once the request finishes");
        // Drained: the request has its answer (only its bookkeeping may still be running).
        assert_eq!(service.metrics().inflight.get(), 0);
        let (completion, tag) = tokio::time::timeout(Duration::from_secs(1), running)
            .await
            .expect("the answer follows the drain")
            .unwrap()
            .unwrap();
        assert_eq!(tag, 7, "the parse step's value comes back with the answer");
        assert_eq!(
            (completion.model.as_str(), completion.points.len()),
            ("slow", 101)
        );
        // The forward took its 300 ms: the drain waited for it.
        assert!(
            completion.timing_ms.inference >= 250.0,
            "{:?}",
            completion.timing_ms
        );
    }
}
