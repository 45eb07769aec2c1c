//! The memory budget (docs/operations.md "Memory", D-serve-14): request memory — bodies in
//! flight, parsed clouds, queued work and answers — is charged to one [`MemoryBudget`] before it
//! is allocated, so a burst of large requests waits briefly or is refused (429 /
//! RESOURCE_EXHAUSTED) instead of growing the process until it is killed.
//!
//! Each request holds one [`Reservation`] from its head until its answer is sent (the accept
//! loop puts it into the request's extensions and keeps it with the response body); whoever
//! learns a size first charges it: the body's `Content-Length` before a byte is read, a gRPC
//! message's length prefix, a PLY/PCD header's point count, the points of a JSON body counted as
//! they stream in. **Headroom rule**: a request holding more than an eighth of the budget may
//! fill it only up to seven eighths, so large requests never take the last eighth and normal
//! completions (a few hundred KiB) always find room; a request that needs more than seven
//! eighths can never fit and is refused as too large.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use prometheus::{IntCounterVec, IntGauge};
use tokio::sync::Notify;

use super::error::MemoryExhausted;
use super::protocol::Protocol;

/// Bytes charged per point of a parsed cloud, beyond the body: the parsed points (12 B), the
/// normalised copy and sampling of the pipeline, and the answer (points, sources, JSON text).
/// Measured in docs/decisions.md D-serve-14.
pub(crate) const CLOUD_BYTES_PER_POINT: usize = 160;
/// Bytes charged per number of an OIP JSON tensor: it is parsed through a `serde_json::Value`
/// tree (32 B a number plus the arrays' own growth) before it becomes `f32`s.
pub(crate) const OIP_JSON_BYTES_PER_NUMBER: usize = 64;

/// Every `reason` of `aranet_memory_refusals_total`.
pub(crate) const REFUSAL_REASONS: [&str; 2] = ["full", "too_large"];

/// The metrics a budget keeps.
#[derive(Clone)]
pub struct MemoryMetrics {
    /// Bytes reserved now.
    pub reserved: IntGauge,
    /// Refusals, by protocol and reason.
    pub refusals: IntCounterVec,
}

/// Request memory allowed in total, and what is reserved of it.
pub(crate) struct MemoryBudget {
    limit: usize,
    wait: Duration,
    used: AtomicUsize,
    freed: Notify,
    metrics: MemoryMetrics,
}

impl MemoryBudget {
    /// A budget of `limit` bytes; a request waits up to `wait` for memory to be freed.
    pub(crate) fn new(limit: usize, wait: Duration, metrics: MemoryMetrics) -> Arc<Self> {
        Arc::new(Self {
            limit,
            wait,
            used: AtomicUsize::new(0),
            freed: Notify::new(),
            metrics,
        })
    }

    /// Bytes reserved now.
    #[cfg(test)]
    pub(crate) fn used(&self) -> usize {
        self.used.load(Ordering::Acquire)
    }

    /// An empty reservation of a request that came in over `protocol`.
    pub(crate) fn reserve(self: &Arc<Self>, protocol: Protocol) -> Reservation {
        Reservation {
            budget: Arc::clone(self),
            held: AtomicUsize::new(0),
            protocol,
        }
    }

    /// The most a request's reservation may grow `used` to when it will hold `total` bytes.
    fn ceiling(&self, total: usize) -> usize {
        if total > self.limit / 8 {
            self.limit - self.limit / 8
        } else {
            self.limit
        }
    }

    fn take(&self, held: usize, n: usize) -> Result<(), MemoryExhausted> {
        let total = held.saturating_add(n);
        let ceiling = self.ceiling(total);
        let refused = |never| MemoryExhausted {
            needed: total,
            limit: self.limit,
            never,
        };
        if total > ceiling {
            return Err(refused(true));
        }
        self.used
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |used| {
                (used.saturating_add(n) <= ceiling).then_some(used + n)
            })
            .map(|_| self.metrics.reserved.add(n as i64))
            .map_err(|_| refused(false))
    }

    fn give_back(&self, n: usize) {
        if n > 0 {
            self.used.fetch_sub(n, Ordering::AcqRel);
            self.metrics.reserved.sub(n as i64);
            self.freed.notify_waiters();
        }
    }
}

/// Memory charged to one request (or one scan of a stream); all of it goes back to the budget
/// when the reservation drops.
pub struct Reservation {
    budget: Arc<MemoryBudget>,
    held: AtomicUsize,
    protocol: Protocol,
}

impl std::fmt::Debug for Reservation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Reservation")
            .field("held", &self.held())
            .finish()
    }
}

impl Reservation {
    /// An empty reservation of the same budget and protocol, for a part of the request with
    /// a lifetime of its own (a scan of a stream).
    pub fn sibling(&self) -> Reservation {
        self.budget.reserve(self.protocol)
    }

    /// Bytes held.
    pub fn held(&self) -> usize {
        self.held.load(Ordering::Acquire)
    }

    /// Charges `n` more bytes now, or refuses.
    pub fn try_grow(&self, n: usize) -> Result<(), MemoryExhausted> {
        self.attempt(n).inspect_err(|e| self.count_refusal(e))
    }

    /// Charges `n` more bytes, waiting up to the budget's wait for other requests to free
    /// memory; refuses after that.
    pub async fn grow(&self, n: usize) -> Result<(), MemoryExhausted> {
        let deadline = tokio::time::Instant::now() + self.budget.wait;
        loop {
            let freed = self.budget.freed.notified();
            tokio::pin!(freed);
            freed.as_mut().enable();
            match self.attempt(n) {
                Err(e) if !e.never => {
                    if tokio::time::timeout_at(deadline, freed).await.is_err() {
                        self.count_refusal(&e);
                        return Err(e);
                    }
                }
                done => return done.inspect_err(|e| self.count_refusal(e)),
            }
        }
    }

    fn attempt(&self, n: usize) -> Result<(), MemoryExhausted> {
        self.budget.take(self.held(), n)?;
        self.held.fetch_add(n, Ordering::AcqRel);
        Ok(())
    }

    /// Gives `n` bytes back (at most what is held).
    pub fn release(&self, n: usize) {
        let n = n.min(self.held());
        self.held.fetch_sub(n, Ordering::AcqRel);
        self.budget.give_back(n);
    }

    fn count_refusal(&self, e: &MemoryExhausted) {
        let reason = if e.never { "too_large" } else { "full" };
        self.budget
            .metrics
            .refusals
            .with_label_values(&[self.protocol.label(), reason])
            .inc();
    }
}

impl Drop for Reservation {
    fn drop(&mut self) {
        self.budget.give_back(*self.held.get_mut());
    }
}

/// The files the automatic budget reads, as text (`None`: absent or unreadable).
pub(crate) trait SystemFiles {
    /// The contents of `path`.
    fn read(&self, path: &str) -> Option<String>;
}

/// The machine's own files.
pub(crate) struct ProcFiles;

impl SystemFiles for ProcFiles {
    fn read(&self, path: &str) -> Option<String> {
        std::fs::read_to_string(path).ok()
    }
}

/// Where the automatic budget's memory limit came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum LimitSource {
    /// cgroup v2 `memory.max`.
    CgroupV2,
    /// cgroup v1 `memory.limit_in_bytes`.
    CgroupV1,
    /// No cgroup limit: the machine's `MemTotal`.
    MemTotal,
}

impl LimitSource {
    /// Its name in the start-up log line.
    pub(crate) fn label(self) -> &'static str {
        match self {
            LimitSource::CgroupV2 => "cgroup v2 memory.max",
            LimitSource::CgroupV1 => "cgroup v1 memory.limit_in_bytes",
            LimitSource::MemTotal => "MemTotal",
        }
    }
}

/// cgroup v1 writes "no limit" as a number near `i64::MAX`; anything this large is none.
const UNLIMITED: u64 = 1 << 60;

/// The process's memory limit: its cgroup's (v2, then v1; the smallest over the cgroup and
/// its ancestors, and the mount's root when the cgroup's own directory is not visible, as inside
/// a cgroup namespace), else the machine's memory. `None` only when nothing can be read.
pub(crate) fn memory_limit(files: &dyn SystemFiles) -> Option<(u64, LimitSource)> {
    let cgroups = files.read("/proc/self/cgroup").unwrap_or_default();
    for line in cgroups.lines() {
        let mut parts = line.splitn(3, ':');
        let (Some(_), Some(controllers), Some(path)) = (parts.next(), parts.next(), parts.next())
        else {
            continue;
        };
        let found = if controllers.is_empty() {
            smallest_limit(files, "/sys/fs/cgroup", path, "memory.max")
                .map(|b| (b, LimitSource::CgroupV2))
        } else if controllers.split(',').any(|c| c == "memory") {
            smallest_limit(
                files,
                "/sys/fs/cgroup/memory",
                path,
                "memory.limit_in_bytes",
            )
            .map(|b| (b, LimitSource::CgroupV1))
        } else {
            None
        };
        if found.is_some() {
            return found;
        }
    }
    let meminfo = files.read("/proc/meminfo")?;
    meminfo
        .lines()
        .find_map(|l| l.strip_prefix("MemTotal:"))
        .and_then(|v| v.trim().strip_suffix("kB"))
        .and_then(|kb| kb.trim().parse::<u64>().ok())
        .map(|kb| (kb * 1024, LimitSource::MemTotal))
}

/// The smallest limit in `file` over `root/path` and its ancestors up to `root`.
fn smallest_limit(files: &dyn SystemFiles, root: &str, path: &str, file: &str) -> Option<u64> {
    let path = path.trim().trim_end_matches('/');
    let mut dirs: Vec<String> = std::iter::successors(Some(path), |p| {
        p.rfind('/').map(|i| &p[..i]).filter(|_| !p.is_empty())
    })
    .map(|p| format!("{root}{p}"))
    .collect();
    dirs.push(root.to_string());
    dirs.iter()
        .filter_map(|d| files.read(&format!("{d}/{file}")))
        .filter_map(|text| text.trim().parse::<u64>().ok())
        .filter(|&b| b < UNLIMITED)
        .min()
}

/// The resident set size of this process in bytes (`VmRSS`), if readable.
pub(crate) fn resident_bytes(files: &dyn SystemFiles) -> Option<u64> {
    files
        .read("/proc/self/status")?
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().strip_suffix("kB"))
        .and_then(|kb| kb.trim().parse::<u64>().ok())
        .map(|kb| kb * 1024)
}

/// The automatic budget: `share` of what the limit leaves above `baseline` (the process's RSS
/// with its models loaded and warm).
pub(crate) fn automatic_budget(limit: u64, baseline: u64, share: f64) -> usize {
    (limit.saturating_sub(baseline) as f64 * share) as usize
}

/// A budget with unregistered metrics, for unit tests.
#[cfg(test)]
pub(crate) fn budget(limit: usize, wait_ms: u64) -> Arc<MemoryBudget> {
    let metrics = MemoryMetrics {
        reserved: IntGauge::new("reserved", "r").unwrap(),
        refusals: IntCounterVec::new(
            prometheus::Opts::new("refusals", "r"),
            &["protocol", "reason"],
        )
        .unwrap(),
    };
    MemoryBudget::new(limit, Duration::from_millis(wait_ms), metrics)
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;

    use super::*;

    #[test]
    fn grows_within_the_limit_and_drop_gives_everything_back() {
        let b = budget(8000, 0);
        let r = b.reserve(Protocol::Rest);
        r.try_grow(500).unwrap();
        r.try_grow(400).unwrap();
        assert_eq!((r.held(), b.used()), (900, 900));
        r.release(300);
        assert_eq!((r.held(), b.used()), (600, 600));
        assert_eq!(b.metrics.reserved.get(), 600);
        drop(r);
        assert_eq!((b.used(), b.metrics.reserved.get()), (0, 0));
    }

    #[test]
    fn large_requests_leave_the_last_eighth_to_small_ones() {
        let b = budget(8000, 0);
        let large = b.reserve(Protocol::Rest);
        large.try_grow(5000).unwrap();
        // A second large one may bring the total to 7,000, not past it: full, could fit later.
        let second = b.reserve(Protocol::Grpc);
        let e = second.try_grow(2001).unwrap_err();
        assert!(!e.never, "{e:?}");
        second.try_grow(2000).unwrap();
        // A small request (≤ 1,000 in all) may use the last eighth; one byte more makes it
        // large, and large ones are held back.
        let small = b.reserve(Protocol::Rest);
        small.try_grow(1000).unwrap();
        assert!(!small.try_grow(1).unwrap_err().never);
        assert_eq!(b.used(), 8000);
        // More than seven eighths can never fit.
        let huge = b.reserve(Protocol::Rest);
        assert!(huge.try_grow(7001).unwrap_err().never);
        let count = |p, r| b.metrics.refusals.with_label_values(&[p, r]).get();
        assert_eq!(count("rest", "too_large"), 1);
        assert_eq!((count("grpc", "full"), count("rest", "full")), (1, 1));
    }

    #[tokio::test]
    async fn a_waiter_gets_memory_freed_within_its_wait_and_is_refused_after_it() {
        let b = budget(8000, 500);
        let holder = b.reserve(Protocol::Rest);
        holder.try_grow(6500).unwrap();
        let waiter = b.reserve(Protocol::Rest);
        let freeing = tokio::spawn(async move {
            tokio::time::sleep(Duration::from_millis(50)).await;
            drop(holder);
        });
        waiter.grow(6500).await.unwrap();
        freeing.await.unwrap();
        let short = budget(8000, 30);
        let holder = short.reserve(Protocol::Grpc);
        holder.try_grow(6500).unwrap();
        let started = std::time::Instant::now();
        let e = short.reserve(Protocol::Grpc).grow(2000).await.unwrap_err();
        assert!(!e.never && started.elapsed() >= Duration::from_millis(30));
        let full = short.metrics.refusals.with_label_values(&["grpc", "full"]);
        assert_eq!(full.get(), 1);
    }

    #[tokio::test]
    async fn many_tasks_growing_and_releasing_end_at_zero() {
        let b = budget(1 << 20, 5);
        let mut tasks = Vec::new();
        for t in 0..64u64 {
            let b = Arc::clone(&b);
            tasks.push(tokio::spawn(async move {
                let r = b.reserve(Protocol::Rest);
                let mut x = t.wrapping_mul(6364136223846793005).wrapping_add(1);
                for _ in 0..1000 {
                    x = x
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    let n = (x >> 40) as usize % 4096;
                    if x & 1 == 0 {
                        let _ = r.grow(n).await;
                    } else {
                        r.release(n);
                    }
                }
            }));
        }
        for t in tasks {
            t.await.unwrap();
        }
        assert_eq!((b.used(), b.metrics.reserved.get()), (0, 0));
    }

    struct Files(HashMap<&'static str, &'static str>);

    impl SystemFiles for Files {
        fn read(&self, path: &str) -> Option<String> {
            self.0.get(path).map(|s| s.to_string())
        }
    }

    const MEMINFO: &str = "MemTotal:       24683532 kB\nMemFree: 1 kB\n";

    #[test]
    fn the_limit_comes_from_the_cgroup_then_the_machine() {
        let v2 = Files(HashMap::from([
            ("/proc/self/cgroup", "0::/kubepods/pod1/c1\n"),
            ("/sys/fs/cgroup/kubepods/pod1/c1/memory.max", "max\n"),
            ("/sys/fs/cgroup/kubepods/pod1/memory.max", "2147483648\n"),
            ("/sys/fs/cgroup/kubepods/memory.max", "8589934592\n"),
            ("/proc/meminfo", MEMINFO),
        ]));
        assert_eq!(memory_limit(&v2), Some((2147483648, LimitSource::CgroupV2)));
        // A cgroup namespace: only the mount's root is visible.
        let v1 = Files(HashMap::from([
            (
                "/proc/self/cgroup",
                "5:cpu:/\n4:memory:/process_api/f5c7\n0::/\n",
            ),
            (
                "/sys/fs/cgroup/memory/memory.limit_in_bytes",
                "1073741824\n",
            ),
            ("/proc/meminfo", MEMINFO),
        ]));
        assert_eq!(memory_limit(&v1), Some((1073741824, LimitSource::CgroupV1)));
        // v1's "unlimited", as on this project's build machine, and no cgroup at all.
        let unlimited = Files(HashMap::from([
            ("/proc/self/cgroup", "4:memory:/\n0::/\n"),
            (
                "/sys/fs/cgroup/memory/memory.limit_in_bytes",
                "9223372036854771712\n",
            ),
            ("/proc/meminfo", MEMINFO),
        ]));
        let total = Some((24683532 * 1024, LimitSource::MemTotal));
        assert_eq!(memory_limit(&unlimited), total);
        assert_eq!(
            memory_limit(&Files(HashMap::from([("/proc/meminfo", MEMINFO)]))),
            total
        );
        assert_eq!(memory_limit(&Files(HashMap::new())), None);
    }

    #[test]
    fn the_automatic_budget_is_a_share_of_what_the_baseline_leaves() {
        assert_eq!(automatic_budget(2048 << 20, 224 << 20, 0.5), 912 << 20);
        assert_eq!(automatic_budget(100, 200, 0.5), 0);
        let status = Files(HashMap::from([(
            "/proc/self/status",
            "Name: aranet\nVmRSS:\t  229376 kB\n",
        )]));
        assert_eq!(resident_bytes(&status), Some(224 << 20));
    }
}
