//! The `CompleteStream` assembler: a scanner gateway sends each scan as chunks tagged with a
//! `scan_id`, interleaved with other scans; the assembler gathers them into whole scans within
//! the stream's limits (bytes per scan, scans open at once) and says what each chunk did.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;

use super::proto::aranet::{Options, ScanChunk};
use super::{MAX_SCANS_PER_STREAM, parse_scan};
use crate::error::ServeError;
use crate::memory::Reservation;
use aranet_core::CompletionRequest;

/// A scan being received, or whole.
#[derive(Debug, Default)]
pub struct Assembly {
    /// The model named by its first chunk that named one.
    pub model: String,
    /// The scan's own memory reservation (with a budget): its buffers while it is received;
    /// whoever runs the whole scan adds its cloud and holds it until the answer is sent.
    pub memory: Option<Reservation>,
    options: Option<Options>,
    points: Vec<u8>,
    reference: Vec<u8>,
}

impl Assembly {
    /// Bytes of points and reference received.
    pub fn len(&self) -> usize {
        self.points.len() + self.reference.len()
    }

    /// Whether nothing was received yet.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Capacity of the scan's buffers.
    fn capacity(&self) -> usize {
        self.points.capacity() + self.reference.capacity()
    }

    /// The completion request the scan's bytes make (the body parser of a stream's scan).
    pub fn parse(self) -> Result<CompletionRequest, ServeError> {
        parse_scan(&self.points, &self.reference, self.options)
    }
}

/// What one chunk did.
#[derive(Debug)]
pub enum Step {
    /// Its scan waits for more chunks.
    Pending,
    /// Its scan is whole (the chunk had `last`).
    Whole(String, Box<Assembly>),
    /// Its scan was refused and dropped.
    Refused(String, ServeError),
}

/// The scans of one stream being received.
#[derive(Debug)]
pub struct StreamAssembler {
    open: HashMap<String, Assembly>,
    max_bytes: usize,
    memory: Option<Arc<Reservation>>,
}

impl StreamAssembler {
    /// An assembler refusing scans whose points and reference pass `max_bytes` together.
    pub fn new(max_bytes: usize) -> Self {
        Self {
            open: HashMap::new(),
            max_bytes,
            memory: None,
        }
    }

    /// Also charges every open scan's buffers to a reservation of its own on the budget of
    /// the stream's `memory`; a scan that does not fit is refused, the stream goes on.
    pub fn with_memory(max_bytes: usize, memory: Option<Arc<Reservation>>) -> Self {
        Self {
            memory,
            ..Self::new(max_bytes)
        }
    }

    /// Adds one chunk; `running` scans of the stream are being completed and count against
    /// [`MAX_SCANS_PER_STREAM`] with the open ones.
    pub fn push(&mut self, chunk: ScanChunk, running: usize) -> Step {
        let ScanChunk {
            scan_id,
            model,
            points,
            reference,
            options,
            last,
        } = chunk;
        if !self.open.contains_key(&scan_id) && self.open.len() + running >= MAX_SCANS_PER_STREAM {
            let e = ServeError::Overloaded {
                what: "this stream's scans in flight",
                retry_after: Duration::from_secs(1),
            };
            return Step::Refused(scan_id, e);
        }
        let memory = &self.memory;
        let scan = self
            .open
            .entry(scan_id.clone())
            .or_insert_with(|| Assembly {
                memory: memory.as_ref().map(|m| m.sibling()),
                ..Assembly::default()
            });
        if scan.model.is_empty() {
            scan.model = model;
        }
        if options.is_some() {
            scan.options = options;
        }
        if scan.len() + points.len() + reference.len() > self.max_bytes {
            self.open.remove(&scan_id);
            let e = ServeError::TooLarge(format!(
                "scan `{scan_id}` is over the {}-byte limit",
                self.max_bytes
            ));
            return Step::Refused(scan_id, e);
        }
        // The chunk's bytes are charged before they are copied, the buffers' spare capacity
        // after.
        let needed = (scan.len() + points.len() + reference.len()).saturating_sub(scan.capacity());
        if let Some(Err(e)) = scan.memory.as_ref().map(|m| m.try_grow(needed)) {
            self.open.remove(&scan_id);
            return Step::Refused(scan_id, e.into());
        }
        scan.points.extend_from_slice(&points);
        scan.reference.extend_from_slice(&reference);
        if let Some(m) = &scan.memory {
            let spare = scan.capacity().saturating_sub(m.held());
            if let Err(e) = m.try_grow(spare) {
                self.open.remove(&scan_id);
                return Step::Refused(scan_id, e.into());
            }
        }
        match last {
            false => Step::Pending,
            true => match self.open.remove(&scan_id) {
                Some(scan) => Step::Whole(scan_id, Box::new(scan)),
                None => Step::Pending,
            },
        }
    }

    /// The stream ended: every scan still open, each with the error its client gets.
    pub fn finish(self) -> impl Iterator<Item = (String, ServeError)> {
        self.open.into_keys().map(|scan_id| {
            let e = ServeError::InvalidArgument(format!(
                "scan `{scan_id}` ended with the stream before a chunk with `last`"
            ));
            (scan_id, e)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunk(id: &str, points: usize, last: bool) -> ScanChunk {
        ScanChunk {
            scan_id: id.into(),
            points: vec![0; points],
            last,
            ..ScanChunk::default()
        }
    }

    #[test]
    fn interleaved_scans_are_assembled_and_limits_hold() {
        let mut a = StreamAssembler::new(48);
        assert!(matches!(a.push(chunk("a", 12, false), 0), Step::Pending));
        assert!(matches!(a.push(chunk("b", 24, false), 0), Step::Pending));
        match a.push(chunk("a", 12, true), 0) {
            Step::Whole(id, scan) => {
                assert_eq!(id, "a");
                assert_eq!(scan.parse().unwrap().points.len(), 2);
            }
            other => panic!("{other:?}"),
        }
        // 24 + 36 bytes pass the 48-byte limit: refused before it is copied, and dropped.
        assert!(matches!(
            a.push(chunk("b", 36, false), 0),
            Step::Refused(id, ServeError::TooLarge(_)) if id == "b"
        ));
        // A full stream refuses a new scan but not one already open.
        assert!(matches!(a.push(chunk("c", 0, false), 0), Step::Pending));
        assert!(matches!(
            a.push(chunk("d", 0, false), MAX_SCANS_PER_STREAM - 1),
            Step::Refused(_, ServeError::Overloaded { .. })
        ));
        assert!(matches!(
            a.push(chunk("c", 0, false), MAX_SCANS_PER_STREAM - 1),
            Step::Pending
        ));
        let left: Vec<String> = a.finish().map(|(id, _)| id).collect();
        assert_eq!(left, ["c"]);
    }

    #[test]
    fn each_open_scan_holds_its_buffers_on_the_budget() {
        let budget = crate::memory::budget(8000, 0);
        let stream = Arc::new(budget.reserve(crate::protocol::Protocol::Grpc));
        let mut a = StreamAssembler::with_memory(1 << 20, Some(stream));
        assert!(matches!(a.push(chunk("a", 1200, false), 0), Step::Pending));
        assert!(matches!(a.push(chunk("b", 3000, false), 0), Step::Pending));
        assert!(budget.used() >= 4200, "{}", budget.used());
        // b cannot grow past the budget's large-request ceiling: refused, its bytes released.
        assert!(matches!(
            a.push(chunk("b", 4000, false), 0),
            Step::Refused(id, ServeError::Overloaded { .. }) if id == "b"
        ));
        let held_by_a = budget.used();
        assert!((1200..4200).contains(&held_by_a), "{held_by_a}");
        // A whole scan hands its reservation to whoever runs it.
        let Step::Whole(_, mut scan) = a.push(chunk("a", 0, true), 0) else {
            panic!("a is whole");
        };
        let memory = scan.memory.take().unwrap();
        assert_eq!(memory.held(), held_by_a);
        drop(scan);
        assert_eq!(budget.used(), held_by_a);
        drop(memory);
        assert_eq!(budget.used(), 0);
    }
}
