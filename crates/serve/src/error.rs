//! The one error type of the service, [`ServeError`], and the one table of its classes
//! ([`ErrorClass`]): the JSON `code`, the HTTP status, the gRPC code and the metric label of
//! every class come from [`ErrorClass::row`] (docs/api.md "Errors"). Handlers never pick status
//! codes themselves.

use std::time::Duration;

use aranet_core::CompletionError;
use aranet_geometry::io::IoError;
use thiserror::Error;

use super::protocol::Protocol;

/// A request's memory did not fit the budget.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
#[error("{needed} bytes of request memory do not fit the memory budget of {limit} bytes")]
pub struct MemoryExhausted {
    /// The request's total charge it asked for.
    pub needed: usize,
    /// The budget.
    pub limit: usize,
    /// True when the request could never fit (more than seven eighths of the budget): not
    /// worth retrying.
    pub never: bool,
}

/// The classes of error a request can end in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorClass {
    /// Malformed body, non-finite coordinate, too few points, bad shape or dtype.
    InvalidArgument,
    /// Body or cloud over the limits.
    TooLarge,
    /// No model of that name.
    NotFound,
    /// A full queue or concurrency limit.
    Overloaded,
    /// The deadline passed.
    DeadlineExceeded,
    /// The request body did not arrive in time.
    RequestTimeout,
    /// Draining, or no model loaded.
    Unavailable,
    /// No or a wrong API key.
    Unauthenticated,
    /// A fault of ours.
    Internal,
}

/// One row of the error table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClassRow {
    /// The JSON body's `code`.
    pub code: &'static str,
    /// The HTTP status code.
    pub http: u16,
    /// The gRPC status code (google.rpc.Code).
    pub grpc: i32,
    /// Its canonical name: the `code` label of gRPC requests in the metrics.
    pub grpc_name: &'static str,
    /// When a request ends in it (docs/api.md's error reference).
    pub when: &'static str,
    /// What the caller can do about it.
    pub remedy: &'static str,
}

impl ErrorClass {
    /// Every class, in table order.
    pub const ALL: [ErrorClass; 9] = [
        ErrorClass::InvalidArgument,
        ErrorClass::TooLarge,
        ErrorClass::NotFound,
        ErrorClass::Overloaded,
        ErrorClass::DeadlineExceeded,
        ErrorClass::RequestTimeout,
        ErrorClass::Unavailable,
        ErrorClass::Unauthenticated,
        ErrorClass::Internal,
    ];

    /// The error table: everything a transport or the metrics say about a class.
    pub const fn row(self) -> ClassRow {
        let (code, http, grpc, grpc_name) = match self {
            ErrorClass::InvalidArgument => ("invalid_argument", 400, 3, "INVALID_ARGUMENT"),
            ErrorClass::TooLarge => ("too_large", 413, 8, "RESOURCE_EXHAUSTED"),
            ErrorClass::NotFound => ("not_found", 404, 5, "NOT_FOUND"),
            ErrorClass::Overloaded => ("overloaded", 429, 8, "RESOURCE_EXHAUSTED"),
            ErrorClass::DeadlineExceeded => ("deadline_exceeded", 504, 4, "DEADLINE_EXCEEDED"),
            ErrorClass::RequestTimeout => ("request_timeout", 408, 4, "DEADLINE_EXCEEDED"),
            ErrorClass::Unavailable => ("unavailable", 503, 14, "UNAVAILABLE"),
            ErrorClass::Unauthenticated => ("unauthenticated", 401, 16, "UNAUTHENTICATED"),
            ErrorClass::Internal => ("internal", 500, 13, "INTERNAL"),
        };
        let (when, remedy) = match self {
            ErrorClass::InvalidArgument => (
                "malformed body, NaN/Inf, fewer than 64 points, bad shape or dtype, unsupported \
                 Content-Type, bad option",
                "fix the request: the message names the field, the option or the point",
            ),
            ErrorClass::TooLarge => (
                "body over `max_body_bytes` (from `Content-Length`, before it is read), points \
                 over `max_points` (from a PLY/PCD header or counted while a JSON body arrives), \
                 more memory than the budget allows one request",
                "send fewer points (thin the scan) or raise the limit",
            ),
            ErrorClass::NotFound => (
                "unknown model or version",
                "list the served models (`GET /v1/models`) and name one of them",
            ),
            ErrorClass::Overloaded => (
                "queue full, concurrency limit, the memory budget full after `memory_wait_ms` \
                 (before the body is read); REST adds `Retry-After`",
                "retry after `Retry-After` with backoff; if it persists, add capacity \
                 (docs/operations.md \"Capacity per core\")",
            ),
            ErrorClass::DeadlineExceeded => (
                "the request's deadline (`timeout_ms`, `X-Request-Timeout-Ms`, `grpc-timeout` or \
                 `default_timeout_ms`) passed before its answer",
                "allow a longer deadline, or send when the queue is shorter",
            ),
            ErrorClass::RequestTimeout => (
                "the body did not arrive within `body_read_timeout_ms` (the connection is then \
                 closed)",
                "send the body at once; check the network path",
            ),
            ErrorClass::Unavailable => (
                "draining (shutting down) or no model loaded",
                "retry on another instance; `/readyz` says when this one is ready",
            ),
            ErrorClass::Unauthenticated => (
                "missing or wrong API key",
                "send `Authorization: Bearer KEY` (gRPC: `authorization` metadata) with a \
                 configured key",
            ),
            ErrorClass::Internal => (
                "a fault of the service",
                "report it with the answer's `x-request-id`",
            ),
        };
        ClassRow {
            code,
            http,
            grpc,
            grpc_name,
            when,
            remedy,
        }
    }

    /// The `code` label of `aranet_requests_total` (D-ops-2): the numeric HTTP status for REST,
    /// the canonical status name for gRPC.
    pub fn label(self, protocol: Protocol) -> &'static str {
        let row = self.row();
        match protocol {
            Protocol::Rest => http_label(row.http),
            Protocol::Grpc => row.grpc_name,
        }
    }
}

/// The numeric text of the statuses the table uses (and of 200).
fn http_label(status: u16) -> &'static str {
    match status {
        200 => "200",
        400 => "400",
        401 => "401",
        404 => "404",
        408 => "408",
        413 => "413",
        429 => "429",
        503 => "503",
        504 => "504",
        _ => "500",
    }
}

/// Everything a request can fail with.
#[derive(Debug, Error)]
pub enum ServeError {
    /// Malformed body, non-finite coordinate, too few points, bad shape or dtype.
    #[error("{0}")]
    InvalidArgument(String),
    /// Body over `max_body_bytes` or points over `max_points`.
    #[error("{0}")]
    TooLarge(String),
    /// No model of that name.
    #[error("unknown model `{0}`")]
    UnknownModel(String),
    /// The model's queue (or the service's concurrency limit) is full.
    #[error("{what} is full; retry later")]
    Overloaded {
        /// What is full.
        what: &'static str,
        /// When to retry.
        retry_after: Duration,
    },
    /// The request's deadline passed before its answer was ready.
    #[error("deadline of {0} ms exceeded")]
    DeadlineExceeded(u64),
    /// The request body did not arrive within `body_read_timeout_ms`.
    #[error("the request body did not arrive within {0} ms")]
    BodyTimeout(u64),
    /// Draining for shutdown, or no model loaded.
    #[error("{0}")]
    Unavailable(String),
    /// No API key, or a wrong one, while keys are configured: what was missing.
    #[error("{0}")]
    Unauthenticated(&'static str),
    /// A fault of ours (a model that failed, a panic caught in a worker).
    #[error("internal error: {0}")]
    Internal(String),
}

/// The refusal of an inference call without a valid key.
pub(crate) const NO_API_KEY: ServeError = ServeError::Unauthenticated("missing or invalid API key");
/// The refusal of a model-control call without an admin key.
pub(crate) const NO_ADMIN_KEY: ServeError =
    ServeError::Unauthenticated("model-control calls need an admin key");

impl ServeError {
    /// The class of the error: its row of the table.
    pub fn class(&self) -> ErrorClass {
        match self {
            ServeError::InvalidArgument(_) => ErrorClass::InvalidArgument,
            ServeError::TooLarge(_) => ErrorClass::TooLarge,
            ServeError::UnknownModel(_) => ErrorClass::NotFound,
            ServeError::Overloaded { .. } => ErrorClass::Overloaded,
            ServeError::DeadlineExceeded(_) => ErrorClass::DeadlineExceeded,
            ServeError::BodyTimeout(_) => ErrorClass::RequestTimeout,
            ServeError::Unavailable(_) => ErrorClass::Unavailable,
            ServeError::Unauthenticated(_) => ErrorClass::Unauthenticated,
            ServeError::Internal(_) => ErrorClass::Internal,
        }
    }

    /// Stable machine-readable code of the error class (the `code` of the JSON body).
    pub fn code(&self) -> &'static str {
        self.class().row().code
    }

    /// How long a client should wait before retrying, where the error says so.
    pub fn retry_after(&self) -> Option<Duration> {
        match self {
            ServeError::Overloaded { retry_after, .. } => Some(*retry_after),
            _ => None,
        }
    }
}

impl From<CompletionError> for ServeError {
    fn from(e: CompletionError) -> Self {
        match e {
            CompletionError::InvalidArgument(m) => ServeError::InvalidArgument(m),
            CompletionError::TooLarge(m) => ServeError::TooLarge(m),
            CompletionError::Internal(m) => ServeError::Internal(m),
        }
    }
}

impl From<IoError> for ServeError {
    fn from(e: IoError) -> Self {
        match e {
            IoError::TooLarge { .. } | IoError::TooManyPoints { .. } => {
                ServeError::TooLarge(e.to_string())
            }
            other => ServeError::InvalidArgument(other.to_string()),
        }
    }
}

impl From<MemoryExhausted> for ServeError {
    /// Memory that is in use now: retry (429); memory the budget can never give: too large.
    fn from(e: MemoryExhausted) -> Self {
        if e.never {
            ServeError::TooLarge(format!(
                "the request needs {} bytes of memory, more than the memory budget of {} bytes \
                 allows one request",
                e.needed, e.limit
            ))
        } else {
            ServeError::Overloaded {
                what: "the memory budget",
                retry_after: Duration::from_secs(1),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_gives_every_class_one_code_status_and_label() {
        let codes: std::collections::BTreeSet<_> =
            ErrorClass::ALL.iter().map(|c| c.row().code).collect();
        assert_eq!(codes.len(), ErrorClass::ALL.len(), "codes are unique");
        for class in ErrorClass::ALL {
            let row = class.row();
            assert_eq!(class.label(Protocol::Rest), row.http.to_string());
            assert_eq!(class.label(Protocol::Grpc), row.grpc_name);
            // The numbers are real statuses, and the name is tonic's code name in upper
            // snake case.
            assert!(axum::http::StatusCode::from_u16(row.http).is_ok());
            assert_eq!(
                format!("{:?}", tonic::Code::from_i32(row.grpc)).to_uppercase(),
                row.grpc_name.replace('_', "")
            );
        }
    }

    #[test]
    fn the_api_guide_carries_the_error_table() {
        let rows: Vec<String> = ErrorClass::ALL
            .iter()
            .map(|class| {
                let r = class.row();
                format!(
                    "| `{}` | {} | {} `{}` | {} | {} |",
                    r.code, r.http, r.grpc, r.grpc_name, r.when, r.remedy
                )
            })
            .collect();
        let table = format!(
            "| code | HTTP | gRPC | when | what to do |\n|---|---|---|---|---|\n{}\n",
            rows.join("\n")
        );
        crate::testing::check_generated_section("docs/api.md", "the error reference", &table);
    }
}
