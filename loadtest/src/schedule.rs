//! Open-loop scheduling. Request `i` of a step at rate `r` is due at `start + i / r`, computed
//! from the index (no accumulated drift), whatever happened to earlier requests. Its latency
//! runs from that intended time to the end of its answer, so when the server or the generator
//! itself stalls, the requests that should have gone out during the stall carry the stall in
//! their latency instead of being quietly sent later (no coordinated omission).

use crate::LoadError;
use crate::server_metrics::{MetricsProbe, ServerStep};
use crate::target::{Outcome, Target};
use hdrhistogram::Histogram;
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::Semaphore;
use tokio::task::JoinSet;
use tokio::time::Instant;

/// Longest step a run may ask for.
pub const MAX_DURATION: Duration = Duration::from_secs(3600);
/// Most requests one step may send.
pub const MAX_REQUESTS: u64 = 10_000_000;
/// Highest arrival rate, requests per second.
pub const MAX_RATE: f64 = 100_000.0;
/// Largest latency the histogram resolves, in microseconds (longer ones saturate).
const HIST_MAX_US: u64 = 3_600_000_000;

/// Constant-rate arrival times.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    rate: f64,
}

impl Schedule {
    /// A schedule of `rate` requests per second, 0 < rate ≤ [`MAX_RATE`].
    pub fn new(rate: f64) -> Result<Self, LoadError> {
        if !(rate > 0.0 && rate <= MAX_RATE) {
            return Err(LoadError::Limit {
                name: "rate",
                reason: format!("{rate} is not in (0, {MAX_RATE}] requests/s"),
            });
        }
        Ok(Self { rate })
    }

    /// The arrival rate, requests per second.
    pub fn rate(&self) -> f64 {
        self.rate
    }

    /// Intended send time of request `i`, as an offset from the step's start.
    pub fn offset(&self, i: u64) -> Duration {
        Duration::from_secs_f64(i as f64 / self.rate)
    }

    /// Number of requests whose intended time falls within `duration`, at most `max_requests`.
    pub fn count(&self, duration: Duration, max_requests: u64) -> u64 {
        ((duration.as_secs_f64() * self.rate).ceil() as u64).min(max_requests)
    }
}

/// Bounds of one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// How long requests keep being scheduled.
    pub duration: Duration,
    /// Most requests sent in the step.
    pub max_requests: u64,
    /// Per-request deadline, counted from the intended send time.
    pub timeout: Duration,
    /// Most requests in flight at once; a request due while all are busy is counted as
    /// `client_saturated` and not sent.
    pub max_inflight: usize,
}

impl Limits {
    /// Checks every bound: duration in (0, 1 h], requests in [1, 10⁷], timeout in (0, 10 min],
    /// in-flight at least 1.
    pub fn new(
        duration: Duration,
        max_requests: u64,
        timeout: Duration,
        max_inflight: usize,
    ) -> Result<Self, LoadError> {
        let check = |ok: bool, name: &'static str, reason: &str| {
            if ok {
                Ok(())
            } else {
                Err(LoadError::Limit {
                    name,
                    reason: reason.to_string(),
                })
            }
        };
        check(
            !duration.is_zero() && duration <= MAX_DURATION,
            "duration",
            "must be in (0, 3600] s",
        )?;
        check(
            (1..=MAX_REQUESTS).contains(&max_requests),
            "max_requests",
            "must be in [1, 10000000]",
        )?;
        check(
            !timeout.is_zero() && timeout <= Duration::from_secs(600),
            "timeout",
            "must be in (0, 600] s",
        )?;
        check(max_inflight >= 1, "max_inflight", "must be at least 1")?;
        Ok(Self {
            duration,
            max_requests,
            timeout,
            max_inflight,
        })
    }
}

/// What one step measured.
#[derive(Debug, Clone)]
pub struct StepResult {
    /// Offered arrival rate, requests per second.
    pub rate: f64,
    /// Requests scheduled (sent or counted as `client_saturated`).
    pub scheduled: u64,
    /// Outcome counts by code.
    pub codes: BTreeMap<String, u64>,
    /// Latency of successful requests from their intended send time, microseconds.
    pub latency_us: Histogram<u64>,
    /// From the step's start to the last answer.
    pub elapsed: Duration,
    /// Largest delay between a request's intended and actual send time (generator lag).
    pub max_send_lag: Duration,
    /// The server's side of the step, when its metrics were scraped around it.
    pub server: Option<ServerStep>,
}

impl StepResult {
    /// Successful requests.
    pub fn ok(&self) -> u64 {
        self.latency_us.len()
    }

    /// Successful requests per second of the step's wall time.
    pub fn throughput(&self) -> f64 {
        self.ok() as f64 / self.elapsed.as_secs_f64().max(f64::EPSILON)
    }

    /// Latency quantile `q` in [0, 1] of successful requests, milliseconds.
    pub fn latency_ms(&self, q: f64) -> f64 {
        self.latency_us.value_at_quantile(q) as f64 / 1000.0
    }
}

struct Recorder {
    codes: BTreeMap<String, u64>,
    latency_us: Histogram<u64>,
}

impl Recorder {
    fn record(&mut self, outcome: &Outcome, latency: Duration) {
        *self.codes.entry(outcome.code.clone()).or_default() += 1;
        if outcome.ok {
            let us = u64::try_from(latency.as_micros()).unwrap_or(u64::MAX);
            self.latency_us.saturating_record(us.max(1));
        }
    }
}

/// Runs one constant-rate step against `target` and waits for every answer (each bounded by
/// `limits.timeout`).
pub async fn run_step<T: Target>(target: Arc<T>, schedule: Schedule, limits: Limits) -> StepResult {
    let recorder = Arc::new(Mutex::new(Recorder {
        codes: BTreeMap::new(),
        latency_us: Histogram::new_with_bounds(1, HIST_MAX_US, 3)
            .expect("static histogram bounds are valid"),
    }));
    let slots = Arc::new(Semaphore::new(limits.max_inflight));
    let scheduled = schedule.count(limits.duration, limits.max_requests);
    let mut tasks = JoinSet::new();
    let mut max_send_lag = Duration::ZERO;
    let start = Instant::now();
    for i in 0..scheduled {
        let due = start + schedule.offset(i);
        tokio::time::sleep_until(due).await;
        max_send_lag = max_send_lag.max(Instant::now().saturating_duration_since(due));
        while tasks.try_join_next().is_some() {}
        let Ok(slot) = Arc::clone(&slots).try_acquire_owned() else {
            lock(&recorder).record(&Outcome::failed("client_saturated"), Duration::ZERO);
            continue;
        };
        let target = Arc::clone(&target);
        let recorder = Arc::clone(&recorder);
        tasks.spawn(async move {
            let outcome = tokio::time::timeout_at(due + limits.timeout, target.send())
                .await
                .unwrap_or_else(|_| Outcome::failed("timeout"));
            lock(&recorder).record(&outcome, due.elapsed());
            drop(slot);
        });
    }
    while tasks.join_next().await.is_some() {}
    let elapsed = start.elapsed();
    let Recorder { codes, latency_us } = std::mem::replace(
        &mut *lock(&recorder),
        Recorder {
            codes: BTreeMap::new(),
            latency_us: Histogram::new(1).expect("valid precision"),
        },
    );
    StepResult {
        rate: schedule.rate(),
        scheduled,
        codes,
        latency_us,
        elapsed,
        max_send_lag,
        server: None,
    }
}

/// Runs one step per rate, in order, each to completion before the next starts; with a
/// `probe`, the server's metrics are scraped before and after each step.
pub async fn run_steps<T: Target>(
    target: Arc<T>,
    rates: &[f64],
    limits: Limits,
    probe: Option<&MetricsProbe>,
) -> Result<Vec<StepResult>, LoadError> {
    let schedules = rates
        .iter()
        .map(|&r| Schedule::new(r))
        .collect::<Result<Vec<_>, _>>()?;
    let mut results = Vec::with_capacity(schedules.len());
    for schedule in schedules {
        let before = match probe {
            Some(p) => Some(p.sample().await?),
            None => None,
        };
        let mut result = run_step(Arc::clone(&target), schedule, limits).await;
        if let (Some(p), Some(before)) = (probe, before) {
            result.server = Some(ServerStep::between(&before, &p.sample().await?));
        }
        results.push(result);
    }
    Ok(results)
}

fn lock(recorder: &Mutex<Recorder>) -> std::sync::MutexGuard<'_, Recorder> {
    recorder
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicU64, Ordering};

    #[test]
    fn intended_times_come_from_the_index_without_drift() {
        let s = Schedule::new(300.0).unwrap();
        assert_eq!(s.offset(0), Duration::ZERO);
        assert_eq!(s.offset(3), Duration::from_millis(10));
        // One million periods later the offset is still exact to the nanosecond.
        let far = s.offset(1_000_000);
        assert!(
            (far.as_secs_f64() - 1_000_000.0 / 300.0).abs() < 1e-9,
            "{far:?}"
        );
    }

    #[test]
    fn count_is_bounded_by_duration_and_requests() {
        let s = Schedule::new(100.0).unwrap();
        assert_eq!(s.count(Duration::from_secs(2), u64::MAX), 200);
        assert_eq!(s.count(Duration::from_millis(15), u64::MAX), 2);
        assert_eq!(s.count(Duration::from_secs(60), 7), 7);
    }

    #[test]
    fn out_of_range_parameters_are_refused() {
        for r in [0.0, -1.0, f64::NAN, f64::INFINITY, MAX_RATE * 2.0] {
            assert!(Schedule::new(r).is_err(), "{r}");
        }
        let s = Duration::from_secs(1);
        assert!(Limits::new(Duration::ZERO, 1, s, 1).is_err());
        assert!(Limits::new(MAX_DURATION + s, 1, s, 1).is_err());
        assert!(Limits::new(s, 0, s, 1).is_err());
        assert!(Limits::new(s, MAX_REQUESTS + 1, s, 1).is_err());
        assert!(Limits::new(s, 1, Duration::ZERO, 1).is_err());
        assert!(Limits::new(s, 1, s, 0).is_err());
        assert!(Limits::new(s, 1, s, 1).is_ok());
    }

    /// Answers at once, except that the `stall_at`-th call blocks the whole (single-threaded)
    /// runtime for `stall`, as a generator thread descheduled or stuck in a GC pause would be.
    struct StallingTarget {
        calls: AtomicU64,
        stall_at: u64,
        stall: Duration,
    }

    impl Target for StallingTarget {
        async fn send(&self) -> Outcome {
            if self.calls.fetch_add(1, Ordering::SeqCst) == self.stall_at {
                std::thread::sleep(self.stall);
            }
            Outcome::http(200)
        }
    }

    #[tokio::test(flavor = "current_thread")]
    async fn a_stall_shows_in_the_latency_of_requests_due_during_it() {
        // 200 req/s for 1 s; request 40 (t = 200 ms) stalls everything for 200 ms, so the
        // ~40 requests due in 200–400 ms go out late: their latencies, counted from their
        // intended times, fall from ~200 ms down to ~0, i.e. about 20 of them are ≥ 100 ms.
        // A generator that timed from the actual send would record them all near 0.
        let target = Arc::new(StallingTarget {
            calls: AtomicU64::new(0),
            stall_at: 40,
            stall: Duration::from_millis(200),
        });
        let limits =
            Limits::new(Duration::from_secs(1), 1000, Duration::from_secs(5), 1000).unwrap();
        let r = run_step(target, Schedule::new(200.0).unwrap(), limits).await;
        assert_eq!(r.scheduled, 200);
        assert_eq!(r.codes.get("200"), Some(&200));
        let ge = |ms: u64| r.latency_us.count_between(ms * 1000, HIST_MAX_US);
        assert!(
            r.latency_us.max() >= 190_000,
            "max {} us",
            r.latency_us.max()
        );
        assert!(ge(100) >= 15, "only {} requests saw ≥ 100 ms", ge(100));
        assert!(ge(50) >= 25, "only {} requests saw ≥ 50 ms", ge(50));
        // The stall is real time lost by the generator, and is reported as such.
        assert!(
            r.max_send_lag >= Duration::from_millis(150),
            "{:?}",
            r.max_send_lag
        );
        // Outside the stall the target answers at once: the median stays small.
        assert!(r.latency_ms(0.5) < 50.0, "p50 {} ms", r.latency_ms(0.5));
    }

    /// Never answers.
    struct SilentTarget;

    impl Target for SilentTarget {
        async fn send(&self) -> Outcome {
            std::future::pending().await
        }
    }

    #[tokio::test]
    async fn timeouts_and_saturation_are_counted_not_dropped() {
        let limits = Limits::new(
            Duration::from_millis(100),
            100,
            Duration::from_millis(150),
            3,
        )
        .unwrap();
        let begun = std::time::Instant::now();
        let r = run_step(
            Arc::new(SilentTarget),
            Schedule::new(100.0).unwrap(),
            limits,
        )
        .await;
        assert!(
            begun.elapsed() < Duration::from_secs(2),
            "step must end by itself"
        );
        assert_eq!(r.scheduled, 10);
        assert_eq!(r.codes.get("timeout"), Some(&3));
        assert_eq!(r.codes.get("client_saturated"), Some(&7));
        assert_eq!(r.ok(), 0);
    }
}
