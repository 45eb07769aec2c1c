//! Priority levels of a model's queue, as Triton's: levels 1 (highest) to N, each with its own
//! queue limit and default deadline. A worker takes the highest level first, first come first
//! served within a level; with an aging bound, a request moves up one level each time it has
//! waited the bound, and joins that level as if it had arrived there then, so a low level is
//! never starved and a request already waiting higher up keeps its place (D-serve-16).

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use super::error::ServeError;

/// Most requests a queue sized from the latency budget holds.
pub const MAX_AUTO_QUEUE: usize = 4096;

/// One priority level.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Level {
    /// Most requests waiting at this level; 0: sized from the latency budget
    /// ([`Priorities::limits`]).
    pub max_queue: usize,
    /// Deadline of a request at this level that names none.
    pub timeout: Option<Duration>,
}

/// The priority levels of every model's queue.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Priorities {
    /// Level 1 first.
    pub levels: Vec<Level>,
    /// The level of a request that names none (1-based).
    pub default_level: usize,
    /// How long a request may wait before it is taken ahead of every younger one.
    pub aging: Option<Duration>,
}

impl Priorities {
    /// One level: today's single FIFO queue.
    pub fn single(max_queue: usize, timeout: Option<Duration>) -> Self {
        Self {
            levels: vec![Level { max_queue, timeout }],
            default_level: 1,
            aging: None,
        }
    }

    /// The queue index (0 = level 1) of a requested `priority`: 0 or none is the default level.
    pub fn index_of(&self, priority: Option<u32>) -> Result<usize, ServeError> {
        let level = match priority.unwrap_or(0) {
            0 => self.default_level,
            p => p as usize,
        };
        if (1..=self.levels.len()).contains(&level) {
            Ok(level - 1)
        } else {
            Err(ServeError::InvalidArgument(format!(
                "priority {level} is outside the server's levels 1 to {} (1 the highest; 0 or \
                 none: level {})",
                self.levels.len(),
                self.default_level
            )))
        }
    }

    /// Each level's queue limit, the levels sized from the budget (`max_queue` 0) sharing
    /// `auto_total` evenly (at least 1 each), so that all of them together hold no more than
    /// one budget's worth of work.
    pub fn limits(&self, auto_total: usize) -> Vec<usize> {
        let auto = self
            .levels
            .iter()
            .filter(|l| l.max_queue == 0)
            .count()
            .max(1);
        self.levels
            .iter()
            .map(|l| match l.max_queue {
                0 => (auto_total / auto).max(1),
                n => n,
            })
            .collect()
    }

    /// Whether any level is sized from the latency budget.
    pub fn has_auto_levels(&self) -> bool {
        self.levels.iter().any(|l| l.max_queue == 0)
    }
}

/// Requests a queue may hold so that, with `workers` threads each taking `max_batch` requests
/// per `full_batch`, the last one queued has its batch done within `budget` — after the batch
/// running when it arrived, and with one more batch time left for what happens outside the
/// queue (parsing, sampling, quality, the transport) — at least one batch, at most
/// [`MAX_AUTO_QUEUE`].
pub fn queue_for_budget(
    budget: Duration,
    full_batch: Duration,
    max_batch: usize,
    workers: usize,
) -> usize {
    let batch = full_batch.as_secs_f64().max(1e-6);
    let waits = (budget.as_secs_f64() - 2.0 * batch).max(0.0) / batch;
    let per_wait = (workers.max(1) * max_batch.max(1)) as f64;
    // A hair above the product, so an exact quotient is not lost to rounding.
    let floor = max_batch.max(1);
    ((waits * per_wait + 1e-9).floor() as usize).clamp(floor, MAX_AUTO_QUEUE.max(floor))
}

/// Queued items by level, each level first in, first out.
#[derive(Debug)]
pub struct PriorityQueue<T> {
    levels: Vec<VecDeque<(Instant, T)>>,
    limits: Vec<usize>,
    aging: Option<Duration>,
    len: usize,
}

impl<T> PriorityQueue<T> {
    /// An empty queue for `priorities`.
    pub fn new(priorities: &Priorities) -> Self {
        Self {
            levels: priorities
                .levels
                .iter()
                .map(|l| VecDeque::with_capacity(l.max_queue.min(1024)))
                .collect(),
            limits: priorities.limits(0),
            aging: priorities.aging,
            len: 0,
        }
    }

    /// Queues `item` at queue index `level`, enqueued at `now`; gives it back when that level
    /// is full.
    pub fn push(&mut self, level: usize, item: T, now: Instant) -> Result<(), T> {
        match self.levels.get_mut(level) {
            Some(queue) if queue.len() < self.limits[level] => {
                queue.push_back((now, item));
                self.len += 1;
                Ok(())
            }
            _ => Err(item),
        }
    }

    /// Sets every level's limit (queued items above a lowered limit stay queued).
    pub fn set_limits(&mut self, limits: Vec<usize>) {
        self.limits = limits;
    }

    /// Requests all levels may hold together.
    pub fn capacity(&self) -> usize {
        self.limits.iter().sum()
    }

    /// Takes the next item at `now`: the one at the highest level once aging has moved every
    /// item up, the earliest to arrive at that level first. Within a level the oldest item
    /// is ahead of the others, so only each level's front competes.
    pub fn pop(&mut self, now: Instant) -> Option<T> {
        let level = self
            .levels
            .iter()
            .enumerate()
            .filter_map(|(i, q)| {
                q.front()
                    .map(|(enqueued, _)| (self.rank(i, *enqueued, now), i))
            })
            .min()
            .map(|(_, i)| i)?;
        let (_, item) = self.levels[level].pop_front()?;
        self.len -= 1;
        Some(item)
    }

    /// Where an item queued at index `level` since `enqueued` stands at `now`: the level it has
    /// aged up to and when it arrived there.
    fn rank(&self, level: usize, enqueued: Instant, now: Instant) -> (usize, Instant) {
        let Some(bound) = self.aging.filter(|b| !b.is_zero()) else {
            return (level, enqueued);
        };
        let waited = now.saturating_duration_since(enqueued);
        let steps = (waited.as_nanos() / bound.as_nanos()).min(level as u128) as u32;
        (level - steps as usize, enqueued + bound * steps)
    }

    /// When the oldest queued item was enqueued.
    pub fn oldest(&self) -> Option<Instant> {
        self.levels
            .iter()
            .filter_map(|q| q.front().map(|(t, _)| *t))
            .min()
    }

    /// Items queued at every level.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is queued.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Whether every level is full.
    pub fn is_full(&self) -> bool {
        self.levels
            .iter()
            .zip(&self.limits)
            .all(|(q, limit)| q.len() >= *limit)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_levels(aging_ms: Option<u64>) -> Priorities {
        Priorities {
            levels: vec![
                Level {
                    max_queue: 2,
                    timeout: Some(Duration::from_millis(100)),
                },
                Level {
                    max_queue: 3,
                    timeout: None,
                },
            ],
            default_level: 2,
            aging: aging_ms.map(Duration::from_millis),
        }
    }

    #[test]
    fn the_highest_level_goes_first_and_each_level_in_order() {
        let mut q = PriorityQueue::new(&two_levels(None));
        let t = Instant::now();
        for (level, item) in [(1, "low-a"), (0, "high-a"), (1, "low-b"), (0, "high-b")] {
            q.push(level, item, t).unwrap();
        }
        assert_eq!(q.len(), 4);
        let order: Vec<_> = std::iter::from_fn(|| q.pop(t)).collect();
        assert_eq!(order, ["high-a", "high-b", "low-a", "low-b"]);
        assert!(q.is_empty());
    }

    #[test]
    fn each_level_has_its_own_limit() {
        let mut q = PriorityQueue::new(&two_levels(None));
        let t = Instant::now();
        assert!(q.push(0, 1, t).is_ok() && q.push(0, 2, t).is_ok());
        assert_eq!(q.push(0, 3, t), Err(3), "level 1 holds 2");
        for i in 0..3 {
            q.push(1, 10 + i, t).unwrap();
        }
        assert!(q.is_full());
        assert_eq!(q.push(1, 13, t), Err(13), "level 2 holds 3");
        assert_eq!(q.push(2, 20, t), Err(20), "no level 3");
        q.pop(t);
        assert!(!q.is_full());
    }

    #[test]
    fn a_request_moves_up_a_level_each_aging_bound_and_queues_there_from_then() {
        let ms = |n| Duration::from_millis(n);
        let mut q = PriorityQueue::new(&two_levels(Some(50)));
        let t0 = Instant::now();
        q.push(1, "old-low", t0).unwrap();
        q.push(0, "high", t0 + ms(40)).unwrap();
        // Before the bound the high level goes first.
        assert_eq!(q.pop(t0 + ms(45)), Some("high"));
        // At the bound the low request joins level 1, behind what was already there ...
        q.push(0, "high-2", t0 + ms(46)).unwrap();
        assert_eq!(q.pop(t0 + ms(55)), Some("high-2"));
        // ... and ahead of what comes later.
        q.push(0, "high-3", t0 + ms(60)).unwrap();
        assert_eq!(q.pop(t0 + ms(61)), Some("old-low"));
        assert_eq!(q.pop(t0 + ms(62)), Some("high-3"));
        assert_eq!(q.oldest(), None);
        // Three levels: two bounds take a level-3 request to the top.
        let three = Priorities {
            levels: vec![two_levels(None).levels[0]; 3],
            default_level: 3,
            aging: Some(ms(50)),
        };
        let mut q = PriorityQueue::new(&three);
        q.push(2, "lowest", t0).unwrap();
        q.push(1, "middle", t0 + ms(30)).unwrap();
        q.push(0, "top", t0 + ms(90)).unwrap();
        // At 95 ms "middle" has been at level 1 since 80 ms, before "top"; "lowest" is at 2.
        assert_eq!(q.pop(t0 + ms(95)), Some("middle"));
        assert_eq!(q.pop(t0 + ms(96)), Some("top"));
        // At 100 ms "lowest" reaches level 1, before "top-2" arrives there.
        q.push(0, "top-2", t0 + ms(105)).unwrap();
        assert_eq!(q.pop(t0 + ms(106)), Some("lowest"));
        assert_eq!(q.pop(t0 + ms(107)), Some("top-2"));
        // Without aging the low request waits for every high one.
        let mut q = PriorityQueue::new(&two_levels(None));
        q.push(1, "old-low", t0).unwrap();
        q.push(0, "high", t0).unwrap();
        assert_eq!(q.pop(t0 + Duration::from_secs(60)), Some("high"));
    }

    #[test]
    fn requested_priorities_map_to_levels() {
        let p = two_levels(None);
        assert_eq!(p.index_of(None).unwrap(), 1, "the default level 2");
        assert_eq!(p.index_of(Some(0)).unwrap(), 1);
        assert_eq!(p.index_of(Some(1)).unwrap(), 0);
        let err = p.index_of(Some(3)).unwrap_err();
        assert!(err.to_string().contains("levels 1 to 2"), "{err}");
        assert_eq!(PriorityQueue::<()>::new(&p).capacity(), 5);
    }

    #[test]
    fn budget_sized_levels_share_one_budget_of_queued_work() {
        let ms = Duration::from_millis;
        // 2 workers × 8 requests per 40 ms batch: a 250 ms budget less the running batch and
        // one batch of margin leaves 170 ms of waiting, 4.25 batch times, 68 requests.
        assert_eq!(queue_for_budget(ms(250), ms(40), 8, 2), 68);
        // A batch slower than the budget still queues one batch; a fast one is capped.
        assert_eq!(queue_for_budget(ms(250), ms(400), 8, 1), 8);
        assert_eq!(
            queue_for_budget(ms(250), Duration::from_micros(1), 8, 1),
            MAX_AUTO_QUEUE
        );
        // A batch larger than the cap is still one batch.
        assert_eq!(queue_for_budget(ms(250), ms(400), 5000, 1), 5000);
        let p = Priorities {
            levels: vec![
                Level {
                    max_queue: 0,
                    timeout: None,
                },
                Level {
                    max_queue: 5,
                    timeout: None,
                },
                Level {
                    max_queue: 0,
                    timeout: None,
                },
            ],
            default_level: 3,
            aging: None,
        };
        assert!(p.has_auto_levels());
        assert_eq!(p.limits(84), [42, 5, 42]);
        assert_eq!(p.limits(1), [1, 5, 1]);
        assert!(!two_levels(None).has_auto_levels());
        let mut q = PriorityQueue::new(&p);
        q.set_limits(p.limits(2));
        q.push(0, 'a', Instant::now()).unwrap();
        assert!(q.push(0, 'b', Instant::now()).is_err(), "level 1 holds one");
        assert_eq!(q.capacity(), 7);
    }
}
