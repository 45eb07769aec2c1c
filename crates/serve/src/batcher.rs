//! Dynamic batcher, one per model (as Triton's): a bounded queue feeding dedicated inference
//! threads. A worker takes the oldest request, waits up to `max_queue_delay` for more (up to
//! `max_batch`), drops those whose caller has gone or whose deadline has passed, and runs the
//! rest as one [`Completer::complete`] call. Nothing here runs on the async runtime; callers
//! await a oneshot reply.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tokio::sync::oneshot;

use aranet_core::{Completer, ItemPrediction, MultiScaleCloud};
use aranet_geometry::cloud::Point;

use super::error::ServeError;
use super::priority::{Priorities, PriorityQueue, queue_for_budget};
use super::stats::RequestStats;
use super::telemetry::Metrics;

/// Queue and batch sizes of one model's batcher.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchPolicy {
    /// The priority levels: their queue limits, deadlines and the aging bound.
    pub priorities: Arc<Priorities>,
    /// Most requests per inference call.
    pub max_batch: usize,
    /// How long the first request of a batch waits for company.
    pub max_queue_delay: Duration,
    /// Inference threads.
    pub workers: usize,
    /// The queue wait plus inference a full queue may cost at saturation: the levels whose
    /// `max_queue` is 0 are sized from it and the time of a full batch, measured at warm-up and
    /// then on every full batch served ([`queue_for_budget`]).
    pub latency_budget: Duration,
}

/// What a worker sends back for one request.
#[derive(Debug)]
pub struct Inferred {
    /// The request's predictions.
    pub prediction: ItemPrediction,
    /// Requests in the inference call.
    pub batch_size: usize,
    /// Time from enqueue to the start of inference.
    pub queue: Duration,
    /// Duration of the inference call.
    pub inference: Duration,
}

/// A queued request.
struct Job {
    input: MultiScaleCloud,
    deadline: Option<Instant>,
    enqueued: Instant,
    reply: oneshot::Sender<Result<Inferred, ServeError>>,
    /// The span of the request (the submitter's current span).
    request: tracing::Span,
    /// Open from submit to the start of its batch.
    queue: tracing::Span,
}

/// Queue state behind the lock.
struct State {
    jobs: PriorityQueue<Job>,
    closed: bool,
    /// Running mean of a full batch's inference time (sizes the budget-sized levels).
    full_batch: Option<Duration>,
}

/// What the workers share.
struct Shared {
    state: Mutex<State>,
    wake: Condvar,
    policy: BatchPolicy,
    completer: Arc<dyn Completer>,
    metrics: Metrics,
    /// The model's name.
    model: String,
    /// Its version.
    version: String,
    /// Whether the queue gauges go when the workers stop (a version no longer served).
    retired: std::sync::atomic::AtomicBool,
    /// The requests and inference calls of this version, for Triton's statistics.
    stats: RequestStats,
}

impl Shared {
    fn labels(&self) -> [&str; 2] {
        [&self.model, &self.version]
    }

    /// Folds a full batch's inference time into the running mean and, where levels are sized
    /// from the latency budget, resizes them (and the capacity gauge) from it.
    fn observe_full_batch(&self, took: Duration) {
        let policy = &self.policy;
        if !policy.priorities.has_auto_levels() {
            return;
        }
        let mut state = self.lock();
        let mean = match state.full_batch {
            Some(m) => m.mul_f64(0.8) + took.mul_f64(0.2),
            None => took,
        };
        state.full_batch = Some(mean);
        let total = queue_for_budget(
            policy.latency_budget,
            mean,
            policy.max_batch,
            policy.workers.max(1),
        );
        state.jobs.set_limits(policy.priorities.limits(total));
        let capacity = state.jobs.capacity();
        drop(state);
        // A retired version's gauges go with its last worker; a late batch must not bring
        // them back.
        if self.retired.load(std::sync::atomic::Ordering::SeqCst) {
            return;
        }
        self.metrics
            .queue_capacity
            .with_label_values(&self.labels())
            .set(i64::try_from(capacity).unwrap_or(i64::MAX));
    }

    /// Requests every level may hold together now.
    fn capacity(&self) -> usize {
        self.lock().jobs.capacity()
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// A model's queue and its inference threads.
pub struct Batcher {
    shared: Arc<Shared>,
    workers: Mutex<Vec<JoinHandle<()>>>,
}

impl Batcher {
    /// Starts `policy.workers` inference threads for `completer`, labelled `model` and `version`
    /// in metrics.
    pub fn start(
        model: &str,
        version: &str,
        completer: Arc<dyn Completer>,
        policy: BatchPolicy,
        metrics: Metrics,
    ) -> std::io::Result<Self> {
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                jobs: PriorityQueue::new(&policy.priorities),
                closed: false,
                full_batch: None,
            }),
            wake: Condvar::new(),
            policy,
            completer,
            metrics,
            model: model.to_string(),
            version: version.to_string(),
            retired: std::sync::atomic::AtomicBool::new(false),
            stats: RequestStats::default(),
        });
        let count = shared.policy.workers.max(1);
        // Until a full batch is timed, a budget-sized level holds one batch per worker.
        let first = shared
            .policy
            .priorities
            .limits(shared.policy.max_batch * count);
        shared.lock().jobs.set_limits(first);
        let (warm_tx, warm_rx) = std::sync::mpsc::channel();
        let workers = (0..count)
            .map(|i| {
                let shared = Arc::clone(&shared);
                let warm = warm_tx.clone();
                std::thread::Builder::new()
                    .name(format!("infer-{model}-{i}"))
                    .spawn(move || {
                        warm_up(&shared);
                        let _ = warm.send(());
                        drop(warm);
                        worker(&shared);
                    })
            })
            .collect::<std::io::Result<Vec<_>>>()?;
        drop(warm_tx);
        // Every worker is warm (or gone: its sender dropped) before the model is served.
        for _ in 0..count {
            if warm_rx.recv().is_err() {
                break;
            }
        }
        Ok(Self {
            shared,
            workers: Mutex::new(workers),
        })
    }

    /// Queues `input` at queue index `level` ([`Priorities::index_of`]); the receiver yields
    /// its predictions. Refused when that level is full (429) or the batcher is closing (503).
    /// The caller's current span is taken as the request's: `queue` and `inference` open in it.
    pub fn submit(
        &self,
        input: MultiScaleCloud,
        deadline: Option<Instant>,
        level: usize,
    ) -> Result<oneshot::Receiver<Result<Inferred, ServeError>>, ServeError> {
        let (reply, rx) = oneshot::channel();
        let mut state = self.shared.lock();
        if state.closed {
            return Err(ServeError::Unavailable(
                "the server is shutting down".into(),
            ));
        }
        let now = Instant::now();
        let request = tracing::Span::current();
        let job = Job {
            input,
            deadline,
            enqueued: now,
            reply,
            queue: tracing::info_span!(parent: &request, "queue"),
            request,
        };
        if state.jobs.push(level, job, now).is_err() {
            return Err(queue_full());
        }
        set_depth(&self.shared, state.jobs.len());
        drop(state);
        self.shared.wake.notify_one();
        Ok(rx)
    }

    /// Requests waiting.
    pub fn depth(&self) -> usize {
        self.shared.lock().jobs.len()
    }

    /// Whether every level of the queue is full now, so a request can be refused before its
    /// body is parsed and sampled (work a refusal would waste at overload);
    /// [`Batcher::submit`] still decides for the request's level.
    pub fn is_full(&self) -> bool {
        self.shared.lock().jobs.is_full()
    }

    /// The priority levels of this queue (limits 0: sized from the latency budget).
    pub fn priorities(&self) -> &Priorities {
        &self.shared.policy.priorities
    }

    /// The policy this queue batches by.
    pub fn policy(&self) -> &BatchPolicy {
        &self.shared.policy
    }

    /// The statistics of this version's requests and inference calls.
    pub(crate) fn stats(&self) -> &RequestStats {
        &self.shared.stats
    }

    /// Requests every level may hold together now (the budget-sized levels as last resized).
    pub fn capacity(&self) -> usize {
        self.shared.capacity()
    }

    /// Stops accepting work; the workers finish what is queued, then exit.
    pub fn close(&self) {
        self.shared.lock().closed = true;
        self.shared.wake.notify_all();
    }

    /// Marks this batcher's version as no longer served: its queue gauges are removed once its
    /// workers have finished what is queued (the queue closes when the batcher is dropped).
    pub fn retire(&self) {
        self.shared
            .retired
            .store(true, std::sync::atomic::Ordering::SeqCst);
    }

    /// Closes the queue and waits for the workers to finish it.
    pub fn join(&self) {
        self.close();
        let handles =
            std::mem::take(&mut *self.workers.lock().unwrap_or_else(PoisonError::into_inner));
        for h in handles {
            let _ = h.join();
        }
    }
}

impl Drop for Batcher {
    fn drop(&mut self) {
        self.close();
    }
}

/// The refusal of a request that finds its model's queue full (429 / RESOURCE_EXHAUSTED).
pub(crate) fn queue_full() -> ServeError {
    ServeError::Overloaded {
        what: "the model's queue",
        retry_after: Duration::from_secs(1),
    }
}

/// Publishes a model's queue depth.
fn set_depth(shared: &Shared, depth: usize) {
    shared
        .metrics
        .queue_depth
        .with_label_values(&shared.labels())
        .set(i64::try_from(depth).unwrap_or(i64::MAX));
}

/// Completes batches of a synthetic scan (a sphere at each input scale) at every batch size
/// this worker will serve, 1 to `max_batch`, before it serves, so the first requests do not pay
/// for first-call allocations, buffers sized by the batch and lazy set-up (≈ 2× a warm forward
/// otherwise), then, where levels are sized from the budget, one more full batch, whose time
/// sizes them. Not counted
/// in the metrics; a failure is logged and the worker serves anyway (requests will then report
/// the error).
fn warm_up(shared: &Shared) {
    let scales = shared.completer.input_scales();
    let input = MultiScaleCloud {
        scales: scales.iter().map(|&n| sphere(n)).collect(),
    };
    let started = Instant::now();
    for size in 1..=shared.policy.max_batch.max(1) {
        let batch = vec![input.clone(); size];
        let result = catch_unwind(AssertUnwindSafe(|| shared.completer.complete(&batch)));
        let failure = match result {
            Ok(Ok(_)) => continue,
            Ok(Err(e)) => e.to_string(),
            Err(_) => "panicked".to_string(),
        };
        tracing::warn!(model = %shared.model, version = %shared.version, size, error = %failure, "warm-up failed");
        return;
    }
    let ms = started.elapsed().as_secs_f64() * 1e3;
    // A second full batch, warm now, is what sizes the budget-sized levels.
    if shared.policy.priorities.has_auto_levels() {
        let batch = vec![input; shared.policy.max_batch.max(1)];
        let call = Instant::now();
        if let Ok(Ok(_)) = catch_unwind(AssertUnwindSafe(|| shared.completer.complete(&batch))) {
            shared.observe_full_batch(call.elapsed());
        }
    }
    tracing::debug!(model = %shared.model, version = %shared.version, ms, "worker warm");
}

/// `n` points spread evenly over the unit sphere (a golden-angle spiral).
fn sphere(n: usize) -> Vec<Point> {
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    (0..n)
        .map(|i| {
            let y = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
            let r = (1.0 - y * y).max(0.0).sqrt();
            let t = golden * i as f32;
            [r * t.cos(), y, r * t.sin()]
        })
        .collect()
}

/// An inference thread: batches until the queue is closed and empty.
fn worker(shared: &Shared) {
    while let Some(batch) = next_batch(shared) {
        run_batch(shared, batch);
    }
    if shared.retired.load(std::sync::atomic::Ordering::SeqCst) {
        let labels = shared.labels();
        let _ = shared.metrics.queue_depth.remove_label_values(&labels);
        let _ = shared.metrics.queue_capacity.remove_label_values(&labels);
    }
}

/// Waits for the next batch: the oldest job plus whatever arrives within the queue delay, up
/// to `max_batch`, without the jobs that can no longer be answered. `None` once closed and
/// drained.
fn next_batch(shared: &Shared) -> Option<Vec<Job>> {
    let policy = &shared.policy;
    let mut state = shared.lock();
    loop {
        while state.jobs.is_empty() {
            if state.closed {
                return None;
            }
            state = shared
                .wake
                .wait(state)
                .unwrap_or_else(PoisonError::into_inner);
        }
        let fill_by = state.jobs.oldest()? + policy.max_queue_delay;
        while state.jobs.len() < policy.max_batch && !state.closed {
            let now = Instant::now();
            if now >= fill_by {
                break;
            }
            state = shared
                .wake
                .wait_timeout(state, fill_by - now)
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
        let now = Instant::now();
        let taken: Vec<Job> = std::iter::from_fn(|| state.jobs.pop(now))
            .take(policy.max_batch)
            .collect();
        set_depth(shared, state.jobs.len());
        let live = drop_stale(taken);
        if !live.is_empty() {
            return Some(live);
        }
    }
}

/// Answers expired jobs with `DeadlineExceeded`, forgets those whose caller has gone, and
/// returns the rest.
fn drop_stale(jobs: Vec<Job>) -> Vec<Job> {
    let now = Instant::now();
    jobs.into_iter()
        .filter_map(|job| {
            if job.reply.is_closed() {
                return None;
            }
            match job.deadline {
                Some(d) if d <= now => {
                    let ms = now.duration_since(job.enqueued).as_millis();
                    let _ = job.reply.send(Err(ServeError::DeadlineExceeded(ms as u64)));
                    None
                }
                _ => Some(job),
            }
        })
        .collect()
}

/// Runs one inference call and sends every job its share (or the error). The call is a root
/// span `forward` linked to each job's request; each job's `queue` span ends as it starts and
/// an `inference` span in its request lasts until its answer is sent.
fn run_batch(shared: &Shared, jobs: Vec<Job>) {
    let started = Instant::now();
    let forward = tracing::info_span!(
        parent: None,
        "forward",
        model = %shared.model,
        version = %shared.version,
        batch_size = jobs.len(),
    );
    let (inputs, waiting): (Vec<MultiScaleCloud>, Vec<_>) = jobs
        .into_iter()
        .map(|j| {
            drop(j.queue);
            crate::trace::link_to(&forward, &j.request);
            let inference = tracing::info_span!(parent: &j.request, "inference");
            let queued = started.duration_since(j.enqueued);
            (j.input, (j.reply, queued, inference))
        })
        .unzip();
    let result =
        forward.in_scope(|| catch_unwind(AssertUnwindSafe(|| shared.completer.complete(&inputs))));
    let inference = started.elapsed();
    let batch_size = inputs.len();
    if batch_size == shared.policy.max_batch && matches!(result, Ok(Ok(_))) {
        shared.observe_full_batch(inference);
    }
    let m = &shared.metrics;
    m.inference_duration
        .with_label_values(&shared.labels())
        .observe(inference.as_secs_f64());
    shared.stats.record_execution();
    m.batch_size
        .with_label_values(&shared.labels())
        .observe(batch_size as f64);
    let items = match result {
        Ok(Ok(p)) => p.into_items(batch_size).map_err(|e| e.to_string()),
        Ok(Err(e)) => Err(format!("inference failed: {e}")),
        Err(_) => Err("inference panicked".to_string()),
    };
    match items {
        Ok(items) => {
            for ((reply, queue, _inference), prediction) in waiting.into_iter().zip(items) {
                m.queue_duration
                    .with_label_values(&shared.labels())
                    .observe(queue.as_secs_f64());
                let _ = reply.send(Ok(Inferred {
                    prediction,
                    batch_size,
                    queue,
                    inference,
                }));
            }
        }
        Err(e) => {
            tracing::error!(model = %shared.model, version = %shared.version, error = %e, "batch failed");
            for (reply, _, _inference) in waiting {
                let _ = reply.send(Err(ServeError::Internal(e.clone())));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use aranet_core::{InferenceError, Predictions};
    use aranet_geometry::cloud::Point;

    /// A completer that records the batches it is given; each input's single point comes back
    /// as its prediction, so answers can be matched to requests.
    struct Recording {
        batches: Mutex<Vec<Vec<Point>>>,
        delay: Duration,
    }

    impl Completer for Recording {
        fn input_scales(&self) -> &[usize] {
            &[1]
        }

        fn complete(&self, batch: &[MultiScaleCloud]) -> Result<Predictions, InferenceError> {
            std::thread::sleep(self.delay);
            let ids: Vec<Point> = batch.iter().map(|c| c.scales[0][0]).collect();
            self.batches.lock().unwrap().push(ids.clone());
            Ok(Predictions {
                fine: ids.iter().map(|&p| vec![p]).collect(),
                coarse: ids.iter().map(|&p| vec![p]).collect(),
                medium: None,
                refined: None,
                plausibility: None,
                ..Default::default()
            })
        }
    }

    impl Recording {
        /// The batches of requests, without the warm-up batches (`max_batch` per worker).
        fn served(&self, policy: BatchPolicy) -> Vec<Vec<Point>> {
            self.batches.lock().unwrap()[policy.workers * policy.max_batch..].to_vec()
        }
    }

    fn input(id: f32) -> MultiScaleCloud {
        MultiScaleCloud {
            scales: vec![vec![[id, 0.0, 0.0]]],
        }
    }

    fn batcher(policy: BatchPolicy, delay: Duration) -> (Batcher, Arc<Recording>) {
        let completer = Arc::new(Recording {
            batches: Mutex::new(Vec::new()),
            delay,
        });
        let b =
            Batcher::start("m", "1", completer.clone(), policy, Metrics::new().unwrap()).unwrap();
        (b, completer)
    }

    fn policy(max_queue: usize, max_batch: usize, delay_ms: u64) -> BatchPolicy {
        BatchPolicy {
            priorities: Arc::new(Priorities::single(max_queue, None)),
            max_batch,
            max_queue_delay: Duration::from_millis(delay_ms),
            workers: 1,
            latency_budget: Duration::from_millis(250),
        }
    }

    #[test]
    fn a_budget_sized_queue_holds_what_the_measured_batch_time_drains_within_the_budget() {
        // A full batch of 4 takes ≥ 40 ms: 250 ms less two batches leaves ≤ 4.25 batches.
        let (b, _rec) = batcher(policy(0, 4, 0), Duration::from_millis(40));
        let held = b.capacity();
        assert!((10..=17).contains(&held), "{held}");
        // Submitted at once, the queue takes its limit plus what the worker has taken out.
        let receivers: Vec<_> = (0..2 * held)
            .filter_map(|i| b.submit(input(i as f32), None, 0).ok())
            .collect();
        let accepted = receivers.len();
        assert!(
            (held..=held + 8).contains(&accepted),
            "{accepted} accepted, limit {held}"
        );
        // A fixed limit is kept as configured.
        let (fixed, _) = batcher(policy(3, 4, 0), Duration::from_millis(40));
        assert_eq!(fixed.capacity(), 3);
    }

    #[test]
    fn start_returns_once_every_worker_has_completed_its_warm_up_scan() {
        let policy = BatchPolicy {
            workers: 3,
            ..policy(4, 4, 0)
        };
        let (_b, rec) = batcher(policy, Duration::from_millis(50));
        // Nothing submitted yet: every batch is a warm-up, each worker's of sizes 1 to 4.
        let mut sizes: Vec<usize> = rec.batches.lock().unwrap().iter().map(Vec::len).collect();
        sizes.sort_unstable();
        assert_eq!(sizes, [1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4]);
        assert!(
            rec.batches
                .lock()
                .unwrap()
                .iter()
                .flatten()
                .all(|p| *p == sphere(1)[0])
        );
    }

    #[test]
    fn requests_arriving_within_the_delay_share_a_batch_of_at_most_max_batch() {
        let p = policy(16, 4, 200);
        let (b, rec) = batcher(p.clone(), Duration::ZERO);
        let rxs: Vec<_> = (0..6)
            .map(|i| b.submit(input(i as f32), None, 0).unwrap())
            .collect();
        let answers: Vec<Inferred> = rxs
            .into_iter()
            .map(|rx| rx.blocking_recv().unwrap().unwrap())
            .collect();
        for (i, a) in answers.iter().enumerate() {
            assert_eq!(
                a.prediction.fine,
                vec![[i as f32, 0.0, 0.0]],
                "answers match requests"
            );
        }
        let batches = rec.served(p);
        assert_eq!(batches.iter().map(Vec::len).collect::<Vec<_>>(), [4, 2]);
        assert_eq!(answers[0].batch_size, 4);
        assert_eq!(answers[5].batch_size, 2);
    }

    #[test]
    fn higher_levels_are_batched_first_and_each_level_has_its_own_limit() {
        let levels = |max_queue| crate::priority::Level {
            max_queue,
            timeout: None,
        };
        let p = BatchPolicy {
            priorities: Arc::new(Priorities {
                levels: vec![levels(2), levels(8)],
                default_level: 2,
                aging: None,
            }),
            ..policy(0, 2, 0)
        };
        let (b, rec) = batcher(p.clone(), Duration::from_millis(100));
        // The worker is busy with the first request while the rest queue up.
        let first = b.submit(input(0.0), None, 1).unwrap();
        while b.depth() > 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
        let low: Vec<_> = (1..4)
            .map(|i| b.submit(input(i as f32), None, 1).unwrap())
            .collect();
        let high: Vec<_> = (10..12)
            .map(|i| b.submit(input(i as f32), None, 0).unwrap())
            .collect();
        assert!(b.submit(input(12.0), None, 0).is_err(), "level 1 holds 2");
        assert!(!b.is_full(), "level 2 has room");
        for rx in std::iter::once(first).chain(low).chain(high) {
            rx.blocking_recv().unwrap().unwrap();
        }
        let ids: Vec<Vec<f32>> = rec
            .served(p)
            .iter()
            .map(|batch| batch.iter().map(|p| p[0]).collect())
            .collect();
        assert_eq!(
            ids,
            [vec![0.0], vec![10.0, 11.0], vec![1.0, 2.0], vec![3.0]]
        );
    }

    #[test]
    fn gone_callers_and_expired_deadlines_never_reach_the_model() {
        let p = policy(16, 8, 150);
        let (b, rec) = batcher(p.clone(), Duration::ZERO);
        let kept = b.submit(input(1.0), None, 0).unwrap();
        let gone = b.submit(input(2.0), None, 0).unwrap();
        drop(gone);
        let expired = b
            .submit(
                input(3.0),
                Some(Instant::now() + Duration::from_millis(10)),
                0,
            )
            .unwrap();
        let in_time = b
            .submit(
                input(4.0),
                Some(Instant::now() + Duration::from_secs(30)),
                0,
            )
            .unwrap();
        assert!(kept.blocking_recv().unwrap().is_ok());
        assert!(in_time.blocking_recv().unwrap().is_ok());
        let err = expired.blocking_recv().unwrap().unwrap_err();
        assert!(matches!(err, ServeError::DeadlineExceeded(_)), "{err}");
        assert_eq!(rec.served(p), vec![vec![[1.0, 0.0, 0.0], [4.0, 0.0, 0.0]]]);
    }

    #[test]
    fn a_full_queue_refuses_with_overloaded_and_a_closed_one_with_unavailable() {
        let (b, _rec) = batcher(policy(2, 1, 0), Duration::from_millis(300));
        let first = b.submit(input(0.0), None, 0).unwrap();
        // Wait until the worker holds the first job, so the queue itself is empty again.
        let until = Instant::now() + Duration::from_secs(5);
        while b.depth() > 0 && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert!(!b.is_full());
        let queued: Vec<_> = (1..3)
            .map(|i| b.submit(input(i as f32), None, 0).unwrap())
            .collect();
        assert!(b.is_full(), "two queued of max_queue 2");
        let refused = b.submit(input(9.0), None, 0).unwrap_err();
        assert!(
            matches!(refused, ServeError::Overloaded { .. }),
            "{refused}"
        );
        b.close();
        let closed = b.submit(input(10.0), None, 0).unwrap_err();
        assert!(matches!(closed, ServeError::Unavailable(_)), "{closed}");
        // Closing still answers everything already accepted.
        assert!(first.blocking_recv().unwrap().is_ok());
        for rx in queued {
            assert!(rx.blocking_recv().unwrap().is_ok());
        }
        b.join();
    }
}
