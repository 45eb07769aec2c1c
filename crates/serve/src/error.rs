//! The one error type of the service, [`ServeError`], and the one table of its classes
//! ([`ErrorClass`]): the JSON `code`, the HTTP status, the gRPC code and the metric label of
//! every class come from [`ErrorClass::row`] (docs/api.md "Errors"). Handlers never pick status
//! codes themselves.

use std::time::Duration;

use aranet_core::CompletionError;
use aranet_geometry::io::IoError;
use axum::Json;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use thiserror::Error;
use tonic::Code;

use super::memory::MemoryExhausted;
use super::telemetry::Protocol;
use super::wire::{ErrorBody, ErrorDetail};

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
    /// The HTTP status.
    pub http: StatusCode,
    /// The gRPC status code.
    pub grpc: Code,
    /// Its canonical name: the `code` label of gRPC requests in the metrics.
    pub grpc_name: &'static str,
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
            ErrorClass::InvalidArgument => (
                "invalid_argument",
                StatusCode::BAD_REQUEST,
                Code::InvalidArgument,
                "INVALID_ARGUMENT",
            ),
            ErrorClass::TooLarge => (
                "too_large",
                StatusCode::PAYLOAD_TOO_LARGE,
                Code::ResourceExhausted,
                "RESOURCE_EXHAUSTED",
            ),
            ErrorClass::NotFound => (
                "not_found",
                StatusCode::NOT_FOUND,
                Code::NotFound,
                "NOT_FOUND",
            ),
            ErrorClass::Overloaded => (
                "overloaded",
                StatusCode::TOO_MANY_REQUESTS,
                Code::ResourceExhausted,
                "RESOURCE_EXHAUSTED",
            ),
            ErrorClass::DeadlineExceeded => (
                "deadline_exceeded",
                StatusCode::GATEWAY_TIMEOUT,
                Code::DeadlineExceeded,
                "DEADLINE_EXCEEDED",
            ),
            ErrorClass::RequestTimeout => (
                "request_timeout",
                StatusCode::REQUEST_TIMEOUT,
                Code::DeadlineExceeded,
                "DEADLINE_EXCEEDED",
            ),
            ErrorClass::Unavailable => (
                "unavailable",
                StatusCode::SERVICE_UNAVAILABLE,
                Code::Unavailable,
                "UNAVAILABLE",
            ),
            ErrorClass::Unauthenticated => (
                "unauthenticated",
                StatusCode::UNAUTHORIZED,
                Code::Unauthenticated,
                "UNAUTHENTICATED",
            ),
            ErrorClass::Internal => (
                "internal",
                StatusCode::INTERNAL_SERVER_ERROR,
                Code::Internal,
                "INTERNAL",
            ),
        };
        ClassRow {
            code,
            http,
            grpc,
            grpc_name,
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
fn http_label(status: StatusCode) -> &'static str {
    match status.as_u16() {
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
pub const NO_API_KEY: ServeError = ServeError::Unauthenticated("missing or invalid API key");
/// The refusal of a model-control call without an admin key.
pub const NO_ADMIN_KEY: ServeError =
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

    /// HTTP status of the error class.
    pub fn http_status(&self) -> StatusCode {
        self.class().row().http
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

impl IntoResponse for ServeError {
    fn into_response(self) -> Response {
        let status = self.http_status();
        let retry_after = match &self {
            ServeError::Overloaded { retry_after, .. } => Some(retry_after.as_secs().max(1)),
            _ => None,
        };
        let body = ErrorBody {
            error: ErrorDetail {
                code: self.code().into(),
                message: self.to_string(),
            },
        };
        let mut response = (status, Json(body)).into_response();
        if let Some(secs) = retry_after {
            response
                .headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(secs));
        }
        if matches!(self, ServeError::BodyTimeout(_)) {
            // The rest of the body is still on its way: this connection cannot carry another
            // request (HTTP/2 drops the header; its stream is simply reset).
            response
                .headers_mut()
                .insert(header::CONNECTION, HeaderValue::from_static("close"));
        }
        if matches!(self, ServeError::Unauthenticated(_)) {
            response
                .headers_mut()
                .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        response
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
            assert_eq!(class.label(Protocol::Rest), row.http.as_str());
            assert_eq!(class.label(Protocol::Grpc), row.grpc_name);
            // The canonical name is tonic's code name in upper snake case.
            assert_eq!(
                format!("{:?}", row.grpc).to_uppercase(),
                row.grpc_name.replace('_', "")
            );
        }
    }
}
