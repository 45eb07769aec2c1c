//! gRPC target: unary `aranet.v1.CompletionService/Complete` of one scan over one multiplexed
//! HTTP/2 connection to a checked loopback endpoint; outcomes are counted by canonical gRPC
//! status name (`OK`, `RESOURCE_EXHAUSTED`, …).

use crate::endpoint::Endpoint;
use crate::target::{Outcome, Target};
use bytes::Bytes;
use tonic::Code;
use tonic::transport::Channel;

/// Code generated from `proto/aranet/v1/completion.proto`.
#[allow(missing_docs, clippy::all, clippy::pedantic)]
pub mod proto {
    tonic::include_proto!("aranet.v1");
}

use proto::CompleteRequest;
use proto::completion_service_client::CompletionServiceClient;

/// Sends the same scan on every call.
#[derive(Debug, Clone)]
pub struct GrpcTarget {
    client: CompletionServiceClient<Channel>,
    request: CompleteRequest,
}

impl GrpcTarget {
    /// A target completing `points` (f32le x, y, z triplets) with `model` (empty: the default)
    /// on `endpoint`. Connects lazily, on the first request.
    pub fn new(endpoint: &Endpoint, model: &str, points: Bytes) -> Result<Self, crate::LoadError> {
        let url = format!("http://{}", endpoint.addr);
        let channel = Channel::from_shared(url.clone())
            .map_err(|e| crate::LoadError::BadTarget {
                url,
                reason: e.to_string(),
            })?
            .tcp_nodelay(true)
            .connect_lazy();
        Ok(Self {
            client: CompletionServiceClient::new(channel)
                .max_decoding_message_size(usize::MAX)
                .max_encoding_message_size(usize::MAX),
            request: CompleteRequest {
                model: model.to_string(),
                points: points.to_vec(),
                ..Default::default()
            },
        })
    }
}

/// The canonical name of a gRPC status code, as the service's metrics label it.
pub fn code_name(code: Code) -> &'static str {
    match code {
        Code::Ok => "OK",
        Code::Cancelled => "CANCELLED",
        Code::Unknown => "UNKNOWN",
        Code::InvalidArgument => "INVALID_ARGUMENT",
        Code::DeadlineExceeded => "DEADLINE_EXCEEDED",
        Code::NotFound => "NOT_FOUND",
        Code::AlreadyExists => "ALREADY_EXISTS",
        Code::PermissionDenied => "PERMISSION_DENIED",
        Code::ResourceExhausted => "RESOURCE_EXHAUSTED",
        Code::FailedPrecondition => "FAILED_PRECONDITION",
        Code::Aborted => "ABORTED",
        Code::OutOfRange => "OUT_OF_RANGE",
        Code::Unimplemented => "UNIMPLEMENTED",
        Code::Internal => "INTERNAL",
        Code::Unavailable => "UNAVAILABLE",
        Code::DataLoss => "DATA_LOSS",
        Code::Unauthenticated => "UNAUTHENTICATED",
    }
}

impl Target for GrpcTarget {
    async fn send(&self) -> Outcome {
        let mut client = self.client.clone();
        match client.complete(self.request.clone()).await {
            Ok(_) => Outcome::grpc("OK"),
            // A refused or dropped connection surfaces as UNAVAILABLE with a transport source.
            Err(status)
                if status.code() == Code::Unavailable
                    && std::error::Error::source(&status).is_some() =>
            {
                Outcome::failed("connect")
            }
            Err(status) => Outcome::grpc(code_name(status.code())),
        }
    }
}
