//! Per-version request statistics in the shape of Triton's statistics extension
//! (`GET /v2/models/{m}/stats`, gRPC `ModelStatistics`): counts and summed durations of the
//! successful and failed requests, of their queue waits and of the three compute phases, and
//! the number of inference calls. The Prometheus histograms carry the same times by label; these
//! counters exist so that a statistics call reads them without creating series.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use aranet_core::Completion;

/// A count and the summed duration of what it counts, in ns.
#[derive(Debug, Default)]
struct Counter {
    count: AtomicU64,
    ns: AtomicU64,
}

impl Counter {
    fn add(&self, ns: u64) {
        self.count.fetch_add(1, Ordering::Relaxed);
        self.ns.fetch_add(ns, Ordering::Relaxed);
    }

    fn read(&self) -> Duration64 {
        Duration64 {
            count: self.count.load(Ordering::Relaxed),
            ns: self.ns.load(Ordering::Relaxed),
        }
    }
}

/// A count and summed nanoseconds (Triton's `StatisticDuration`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct Duration64 {
    /// How many.
    pub count: u64,
    /// Their summed duration, ns.
    pub ns: u64,
}

/// One served version's statistics, updated by every request it answers.
#[derive(Debug, Default)]
pub(crate) struct RequestStats {
    success: Counter,
    fail: Counter,
    queue: Counter,
    compute_input: Counter,
    compute_infer: Counter,
    compute_output: Counter,
    executions: AtomicU64,
    inferences: AtomicU64,
    last_inference_ms: AtomicU64,
}

/// What [`RequestStats`] hold at one moment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct StatsSnapshot {
    /// Answered requests, and their time from arrival to answer.
    pub success: Duration64,
    /// Failed requests (after admission to the model), and their time.
    pub fail: Duration64,
    /// Waits in the batch queue.
    pub queue: Duration64,
    /// Parsing, validation, normalisation and sampling.
    pub compute_input: Duration64,
    /// The inference call each request was part of.
    pub compute_infer: Duration64,
    /// Post-processing.
    pub compute_output: Duration64,
    /// Inference calls (batches).
    pub executions: u64,
    /// Requests inferred.
    pub inferences: u64,
    /// When the last answer left, ms since the Unix epoch (0: none yet).
    pub last_inference_ms: u64,
}

fn ns_of_ms(ms: f64) -> u64 {
    (ms * 1e6).max(0.0) as u64
}

impl RequestStats {
    /// Counts one request the model was asked for: its completion, or that it failed, and
    /// the time from its arrival.
    pub(crate) fn record(&self, completion: Option<&Completion>, took: Duration) {
        let ns = u64::try_from(took.as_nanos()).unwrap_or(u64::MAX);
        let Some(c) = completion else {
            self.fail.add(ns);
            return;
        };
        self.success.add(ns);
        let t = &c.timing_ms;
        self.queue.add(ns_of_ms(t.queue));
        self.compute_input.add(ns_of_ms(t.preprocess));
        self.compute_infer.add(ns_of_ms(t.inference));
        self.compute_output.add(ns_of_ms(t.postprocess));
        self.inferences.fetch_add(1, Ordering::Relaxed);
        let now = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| u64::try_from(d.as_millis()).unwrap_or(u64::MAX));
        self.last_inference_ms.fetch_max(now, Ordering::Relaxed);
    }

    /// Counts one inference call (a batch).
    pub(crate) fn record_execution(&self) {
        self.executions.fetch_add(1, Ordering::Relaxed);
    }

    /// The counts now.
    pub(crate) fn snapshot(&self) -> StatsSnapshot {
        StatsSnapshot {
            success: self.success.read(),
            fail: self.fail.read(),
            queue: self.queue.read(),
            compute_input: self.compute_input.read(),
            compute_infer: self.compute_infer.read(),
            compute_output: self.compute_output.read(),
            executions: self.executions.load(Ordering::Relaxed),
            inferences: self.inferences.load(Ordering::Relaxed),
            last_inference_ms: self.last_inference_ms.load(Ordering::Relaxed),
        }
    }
}
