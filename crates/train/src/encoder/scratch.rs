//! Buffers for the host encoder's `(B, C, N)` maps, kept from one step to the next.
//!
//! A step's tapes are a few hundred MB of maps that the next step needs again in the same
//! sizes. Allocated afresh, every one of them was zeroed first (`memset` was 6 % of a step)
//! although every map is written whole before it is read. A [`Buffer`] goes back to a shared
//! free list when dropped, and [`Buffer::reused`] hands out one of the same length without
//! clearing it.

use std::ops::{Deref, DerefMut};
use std::sync::Mutex;

/// Buffers shorter than this are not worth keeping.
const MIN_KEPT: usize = 4096;
/// At most this many buffers wait in the free list (a step's tapes hold about a hundred).
const MAX_KEPT: usize = 256;

/// Dropped buffers, waiting for the next step.
static FREE: Mutex<Vec<Vec<f32>>> = Mutex::new(Vec::new());

/// A map of `f32` values that returns its memory to the free list when dropped.
#[derive(Debug, Default)]
pub(super) struct Buffer(Vec<f32>);

impl Buffer {
    /// `len` values with unspecified contents (a kept buffer's old values): for a map that
    /// the caller writes in full before reading it.
    pub(super) fn reused(len: usize) -> Self {
        let kept = FREE.lock().ok().and_then(|mut free| {
            let best = free
                .iter()
                .enumerate()
                .filter(|(_, v)| v.len() >= len)
                .min_by_key(|(_, v)| v.len())
                .map(|(i, _)| i)?;
            Some(free.swap_remove(best))
        });
        match kept {
            Some(mut v) => {
                v.truncate(len);
                Self(v)
            }
            None => Self(vec![0.0; len]),
        }
    }

    /// `len` zeros.
    pub(super) fn zeroed(len: usize) -> Self {
        let mut b = Self::reused(len);
        b.fill(0.0);
        b
    }
}

impl Deref for Buffer {
    type Target = [f32];

    fn deref(&self) -> &[f32] {
        &self.0
    }
}

impl DerefMut for Buffer {
    fn deref_mut(&mut self) -> &mut [f32] {
        &mut self.0
    }
}

impl Drop for Buffer {
    fn drop(&mut self) {
        let v = std::mem::take(&mut self.0);
        if v.len() < MIN_KEPT {
            return;
        }
        if let Ok(mut free) = FREE.lock()
            && free.len() < MAX_KEPT
        {
            free.push(v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reused_buffer_has_the_asked_length_and_zeroed_means_zeros() {
        let len = MIN_KEPT + 17;
        drop(Buffer(vec![f32::NAN; 3 * len]));
        let b = Buffer::reused(len);
        assert_eq!(b.len(), len);
        drop(b);
        let z = Buffer::zeroed(2 * len);
        assert_eq!(z.len(), 2 * len);
        assert!(z.iter().all(|&v| v == 0.0));
    }
}
