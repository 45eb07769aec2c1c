//! The system under test as the scheduler sees it: something that takes one request and
//! says how it ended, over REST or gRPC.

use std::future::Future;

/// How one request ended: a protocol status code (`"200"`, `"429"`, `"RESOURCE_EXHAUSTED"`, …)
/// or a client-side
/// failure (`"connect"`, `"transport"`, `"timeout"`, `"client_saturated"`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Outcome {
    /// The label the report counts by.
    pub code: String,
    /// Whether the request succeeded; only successes enter the latency histogram.
    pub ok: bool,
}

impl Outcome {
    /// An HTTP answer; 2xx counts as success.
    pub fn http(status: u16) -> Self {
        Self {
            code: status.to_string(),
            ok: (200..300).contains(&status),
        }
    }

    /// A gRPC answer by canonical status name; `OK` counts as success.
    pub fn grpc(name: &str) -> Self {
        Self {
            code: name.to_string(),
            ok: name == "OK",
        }
    }

    /// A failure on the client side, before or instead of an answer.
    pub fn failed(kind: &str) -> Self {
        Self {
            code: kind.to_string(),
            ok: false,
        }
    }
}

/// One request to the system under test.
pub trait Target: Send + Sync + 'static {
    /// Sends one request and waits for its complete answer.
    fn send(&self) -> impl Future<Output = Outcome> + Send;
}
