//! [`CompletionError`]: how the pipeline fails, in classes the transports map to their own
//! status codes (aranet-serve's error table).

use thiserror::Error;

/// Everything the completion pipeline can fail with.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CompletionError {
    /// A scan or reference the pipeline cannot use: too few points, a non-finite coordinate,
    /// a degenerate cloud.
    #[error("{0}")]
    InvalidArgument(String),
    /// A scan or reference with more points than the limit.
    #[error("{0}")]
    TooLarge(String),
    /// A fault of ours: the model failed or answered wrongly.
    #[error("internal error: {0}")]
    Internal(String),
}

impl From<crate::InferenceError> for CompletionError {
    fn from(e: crate::InferenceError) -> Self {
        CompletionError::Internal(format!("inference failed: {e}"))
    }
}
