//! The one error type of the service core, [`ServeError`], and its REST mapping: each variant
//! is one row of DESIGN §5's error table. The gRPC mapping lives beside the gRPC transport;
//! handlers never pick status codes themselves.

use std::time::Duration;

use axum::Json;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use thiserror::Error;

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
    /// Draining for shutdown, or no model loaded.
    #[error("{0}")]
    Unavailable(String),
    /// No API key, or a wrong one, while keys are configured.
    #[error("missing or invalid API key")]
    Unauthenticated,
    /// A fault of ours (a model that failed, a panic caught in a worker).
    #[error("internal error: {0}")]
    Internal(String),
}

impl ServeError {
    /// Stable machine-readable code of the error class (the `code` of the JSON body).
    pub fn code(&self) -> &'static str {
        match self {
            ServeError::InvalidArgument(_) => "invalid_argument",
            ServeError::TooLarge(_) => "too_large",
            ServeError::UnknownModel(_) => "not_found",
            ServeError::Overloaded { .. } => "overloaded",
            ServeError::DeadlineExceeded(_) => "deadline_exceeded",
            ServeError::Unavailable(_) => "unavailable",
            ServeError::Unauthenticated => "unauthenticated",
            ServeError::Internal(_) => "internal",
        }
    }

    /// Canonical gRPC status name of the error class.
    pub fn grpc_code_name(&self) -> &'static str {
        match self {
            ServeError::InvalidArgument(_) => "INVALID_ARGUMENT",
            ServeError::TooLarge(_) | ServeError::Overloaded { .. } => "RESOURCE_EXHAUSTED",
            ServeError::UnknownModel(_) => "NOT_FOUND",
            ServeError::DeadlineExceeded(_) => "DEADLINE_EXCEEDED",
            ServeError::Unavailable(_) => "UNAVAILABLE",
            ServeError::Unauthenticated => "UNAUTHENTICATED",
            ServeError::Internal(_) => "INTERNAL",
        }
    }

    /// HTTP status of the error class.
    pub fn http_status(&self) -> StatusCode {
        match self {
            ServeError::InvalidArgument(_) => StatusCode::BAD_REQUEST,
            ServeError::TooLarge(_) => StatusCode::PAYLOAD_TOO_LARGE,
            ServeError::UnknownModel(_) => StatusCode::NOT_FOUND,
            ServeError::Overloaded { .. } => StatusCode::TOO_MANY_REQUESTS,
            ServeError::DeadlineExceeded(_) => StatusCode::GATEWAY_TIMEOUT,
            ServeError::Unavailable(_) => StatusCode::SERVICE_UNAVAILABLE,
            ServeError::Unauthenticated => StatusCode::UNAUTHORIZED,
            ServeError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }
}

impl From<crate::io::IoError> for ServeError {
    fn from(e: crate::io::IoError) -> Self {
        use crate::io::IoError;
        match e {
            IoError::TooLarge { .. } | IoError::TooManyPoints { .. } => {
                ServeError::TooLarge(e.to_string())
            }
            other => ServeError::InvalidArgument(other.to_string()),
        }
    }
}

impl From<axum::extract::rejection::BytesRejection> for ServeError {
    /// A body axum could not read: over `max_body_bytes` (413), or otherwise malformed (400).
    fn from(e: axum::extract::rejection::BytesRejection) -> Self {
        match e.status() {
            StatusCode::PAYLOAD_TOO_LARGE => ServeError::TooLarge(e.body_text()),
            _ => ServeError::InvalidArgument(e.body_text()),
        }
    }
}

/// `{"error": {"code": …, "message": …}}`.
#[derive(Serialize)]
struct ErrorBody {
    error: ErrorDetail,
}

#[derive(Serialize)]
struct ErrorDetail {
    code: &'static str,
    message: String,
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
                code: self.code(),
                message: self.to_string(),
            },
        };
        let mut response = (status, Json(body)).into_response();
        if let Some(secs) = retry_after {
            response
                .headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(secs));
        }
        if matches!(self, ServeError::Unauthenticated) {
            response
                .headers_mut()
                .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        response
    }
}
