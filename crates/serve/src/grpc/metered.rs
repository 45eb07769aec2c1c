//! Memory metering of gRPC request bodies: each message is charged to the request's
//! [`Reservation`] from its length prefix, before tonic reads it (docs/operations.md "Memory").

use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll, ready};

use axum::body::Bytes;
use http_body::{Frame, SizeHint};

use crate::error::{MemoryExhausted, ServeError};
use crate::memory::Reservation;

/// A charge waiting for memory.
type Growth = Pin<Box<dyn Future<Output = Result<(), MemoryExhausted>> + Send>>;

/// A gRPC request body that charges each message to the request's reservation from its
/// 5-byte length prefix, before tonic reads the message: `2 × length` (tonic's buffer and the
/// decoded copy), the largest message's charge kept for a stream's life (tonic keeps that
/// buffer). A message over `max_message` is not charged: tonic refuses it (OUT_OF_RANGE)
/// before reserving anything.
pub struct MeteredMessages<B> {
    inner: B,
    reservation: Arc<Reservation>,
    max_message: usize,
    prefix: [u8; 5],
    prefix_len: usize,
    /// Bytes of the current message still to pass.
    remaining: usize,
    charged: usize,
    /// A frame held back while its charge waits for memory.
    held: Option<Frame<Bytes>>,
    waiting: Option<Growth>,
}

impl<B> MeteredMessages<B> {
    /// Meters `inner` against `reservation`.
    pub fn new(inner: B, reservation: Arc<Reservation>, max_message: usize) -> Self {
        Self {
            inner,
            reservation,
            max_message,
            prefix: [0; 5],
            prefix_len: 0,
            remaining: 0,
            charged: 0,
            held: None,
            waiting: None,
        }
    }

    /// Walks `data` through the message framing; returns the bytes to charge more.
    fn scan(&mut self, mut data: &[u8]) -> usize {
        let mut more = 0;
        while !data.is_empty() {
            if self.remaining > 0 {
                let skip = self.remaining.min(data.len());
                self.remaining -= skip;
                data = &data[skip..];
                continue;
            }
            let take = (5 - self.prefix_len).min(data.len());
            self.prefix[self.prefix_len..self.prefix_len + take].copy_from_slice(&data[..take]);
            self.prefix_len += take;
            data = &data[take..];
            if self.prefix_len == 5 {
                self.prefix_len = 0;
                let [_, a, b, c, d] = self.prefix;
                let len = u32::from_be_bytes([a, b, c, d]) as usize;
                self.remaining = len;
                let charge = 2 * len;
                if len <= self.max_message && charge > self.charged + more {
                    more = charge - self.charged;
                }
            }
        }
        self.charged += more;
        more
    }
}

impl<B> http_body::Body for MeteredMessages<B>
where
    B: http_body::Body<Data = Bytes, Error = axum::BoxError> + Unpin,
{
    type Data = Bytes;
    type Error = axum::BoxError;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, axum::BoxError>>> {
        let this = &mut *self;
        loop {
            if let Some(waiting) = this.waiting.as_mut() {
                let charged = ready!(waiting.as_mut().poll(cx));
                this.waiting = None;
                return match charged {
                    Ok(()) => Poll::Ready(this.held.take().map(Ok)),
                    Err(e) => {
                        this.held = None;
                        let status = tonic::Status::from(ServeError::from(e));
                        Poll::Ready(Some(Err(Box::new(status))))
                    }
                };
            }
            let frame = ready!(Pin::new(&mut this.inner).poll_frame(cx));
            let more = match &frame {
                Some(Ok(f)) => f.data_ref().map_or(0, |d| this.scan(d)),
                _ => 0,
            };
            if more == 0 {
                return Poll::Ready(frame);
            }
            this.held = frame.and_then(Result::ok);
            let reservation = Arc::clone(&this.reservation);
            this.waiting = Some(Box::pin(async move { reservation.grow(more).await }));
        }
    }

    fn is_end_stream(&self) -> bool {
        self.held.is_none() && self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}
