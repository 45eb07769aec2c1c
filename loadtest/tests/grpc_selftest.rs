//! Self-test of the gRPC target against a tiny tonic server on 127.0.0.1 started inside the
//! test (a test of the load generator, not of aranet): every scheduled call arrives with the
//! scan, and outcomes are counted by status name.

use aranet_loadtest::endpoint::Endpoint;
use aranet_loadtest::grpc::GrpcTarget;
use aranet_loadtest::grpc::proto::completion_service_server::{
    CompletionService, CompletionServiceServer,
};
use aranet_loadtest::grpc::proto::{
    CompleteRequest, CompleteResponse, ListModelsRequest, ListModelsResponse, ScanChunk,
    StreamResult,
};
use aranet_loadtest::payload::{Encoding, Payload};
use aranet_loadtest::schedule::{Limits, Schedule, run_step};
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;
use tonic::{Request, Response, Status, Streaming};

/// Answers OK to scans of the expected size, RESOURCE_EXHAUSTED to every third call.
struct Stub {
    expect_len: usize,
    calls: Arc<AtomicU64>,
    bad: Arc<AtomicU64>,
}

#[tonic::async_trait]
impl CompletionService for Stub {
    async fn complete(
        &self,
        request: Request<CompleteRequest>,
    ) -> Result<Response<CompleteResponse>, Status> {
        let n = self.calls.fetch_add(1, Ordering::SeqCst) + 1;
        if request.get_ref().points.len() != self.expect_len {
            self.bad.fetch_add(1, Ordering::SeqCst);
            return Err(Status::invalid_argument("wrong size"));
        }
        if n.is_multiple_of(3) {
            return Err(Status::resource_exhausted("queue full"));
        }
        tokio::time::sleep(Duration::from_millis(2)).await;
        Ok(Response::new(CompleteResponse::default()))
    }

    type CompleteStreamStream =
        Pin<Box<dyn tokio_stream::Stream<Item = Result<StreamResult, Status>> + Send>>;

    async fn complete_stream(
        &self,
        _: Request<Streaming<ScanChunk>>,
    ) -> Result<Response<Self::CompleteStreamStream>, Status> {
        Err(Status::unimplemented("not in the stub"))
    }

    async fn list_models(
        &self,
        _: Request<ListModelsRequest>,
    ) -> Result<Response<ListModelsResponse>, Status> {
        Ok(Response::new(ListModelsResponse::default()))
    }
}

#[tokio::test]
async fn every_scheduled_call_arrives_and_is_counted_by_status_name() {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    let (calls, bad) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
    let stub = Stub {
        expect_len: 64 * 12,
        calls: Arc::clone(&calls),
        bad: Arc::clone(&bad),
    };
    tokio::spawn(
        tonic::transport::Server::builder()
            .add_service(CompletionServiceServer::new(stub))
            .serve_with_incoming(tokio_stream::wrappers::TcpListenerStream::new(listener)),
    );
    let points = Payload::synthetic(64, Encoding::F32le).body;
    let target = Arc::new(GrpcTarget::new(&Endpoint::parse(&url).unwrap(), "", points).unwrap());
    let limits = Limits::new(Duration::from_millis(500), 1000, Duration::from_secs(5), 64).unwrap();
    let r = run_step(target, Schedule::new(60.0).unwrap(), limits).await;
    assert_eq!(r.scheduled, 30);
    assert_eq!(calls.load(Ordering::SeqCst), 30);
    assert_eq!(bad.load(Ordering::SeqCst), 0);
    let codes = &r.codes;
    assert_eq!(codes.get("OK").copied(), Some(20), "{codes:?}");
    assert_eq!(
        codes.get("RESOURCE_EXHAUSTED").copied(),
        Some(10),
        "{codes:?}"
    );
    assert_eq!(r.ok(), 20);
}

#[tokio::test]
async fn a_closed_port_counts_as_connect_failures() {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    drop(listener);
    let points = Payload::synthetic(64, Encoding::F32le).body;
    let target = Arc::new(GrpcTarget::new(&Endpoint::parse(&url).unwrap(), "", points).unwrap());
    let limits = Limits::new(Duration::from_millis(200), 1000, Duration::from_secs(5), 16).unwrap();
    let r = run_step(target, Schedule::new(20.0).unwrap(), limits).await;
    assert_eq!(r.ok(), 0);
    assert_eq!(
        r.codes.get("connect").copied(),
        Some(r.scheduled),
        "{:?}",
        r.codes
    );
}
