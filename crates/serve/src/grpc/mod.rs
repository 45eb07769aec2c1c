//! The gRPC transport (tonic): `aranet.v1.CompletionService` (unary `Complete`, `ListModels`,
//! and the bidirectional `CompleteStream` of scanner gateways), the Open Inference Protocol's
//! `inference.GRPCInferenceService` (in [`oip`]), the standard `grpc.health.v1` service
//! and server reflection. Handlers translate messages to the core's types; errors map to
//! status codes in one place ([`From<ServeError> for Status`]).

use std::pin::Pin;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::mpsc;
use tokio::task::JoinSet;
use tokio_stream::Stream;
use tokio_stream::wrappers::ReceiverStream;
use tonic::Extensions;
use tonic::metadata::{MetadataMap, MetadataValue};
use tonic::{Code, Request, Response, Status, Streaming};

use super::auth::Access;
use super::error::ServeError;
use super::memory::{CLOUD_BYTES_PER_POINT, Reservation};
use super::protocol::Protocol;
use super::repository::ModelInfo;
use super::service::{Call, ModelRef, Service};
use super::wire;
use aranet_core::pipeline::Sampling;
use aranet_core::{Completion, CompletionRequest, RequestOptions};
use aranet_geometry::cloud::Point;

/// Code generated from `proto/` by `build.rs`.
pub mod proto {
    /// `aranet.v1`: the completion service.
    #[allow(missing_docs, clippy::all, clippy::pedantic)]
    pub mod aranet {
        tonic::include_proto!("aranet.v1");
    }
    /// `inference`: the Open Inference Protocol v2.
    #[allow(missing_docs, clippy::all, clippy::pedantic)]
    pub mod inference {
        tonic::include_proto!("inference");
    }
    /// Descriptor set of every proto above, for server reflection.
    pub const FILE_DESCRIPTOR_SET: &[u8] =
        include_bytes!(concat!(env!("OUT_DIR"), "/aranet_descriptor.bin"));
}

pub mod assembly;
pub mod control;
pub mod metered;
pub mod oip;

use assembly::{Step, StreamAssembler};
use proto::aranet::completion_service_server::CompletionService;
pub use proto::aranet::completion_service_server::CompletionServiceServer;
use proto::aranet::{
    CompleteRequest, CompleteResponse, ListModelsRequest, ListModelsResponse, ScanChunk, ScanError,
    StreamResult, stream_result,
};

/// Metadata key carrying the request id, in and out.
const REQUEST_ID: &str = "x-request-id";

/// Scans one `CompleteStream` may hold open (partially received or running) at once.
pub const MAX_SCANS_PER_STREAM: usize = 64;

impl From<ServeError> for Status {
    fn from(e: ServeError) -> Self {
        let mut status = Status::new(Code::from_i32(e.class().row().grpc), e.to_string());
        if let Some(after) = e.retry_after() {
            status
                .metadata_mut()
                .insert("retry-after", MetadataValue::from(after.as_secs().max(1)));
        }
        status
    }
}

/// The call's memory reservation, put into its extensions by the accept loop (none without a
/// budget).
pub(crate) fn reservation_of(extensions: &Extensions) -> Option<Arc<Reservation>> {
    extensions.get::<Arc<Reservation>>().cloned()
}

/// Charges the cloud that `bytes` of packed `f32` triplets become to `memory`, waiting for
/// memory as a REST body does.
pub(crate) async fn charge_cloud(
    memory: Option<&Arc<Reservation>>,
    bytes: usize,
) -> Result<(), ServeError> {
    match memory {
        Some(r) => Ok(r.grow(bytes / 12 * CLOUD_BYTES_PER_POINT).await?),
        None => Ok(()),
    }
}

/// The API key check of every aranet and OIP call (health and reflection stay open; the OIP
/// repository calls check for an admin key themselves).
pub fn authorize(access: &Access, request: Request<()>) -> Result<Request<()>, Status> {
    let presented = request
        .metadata()
        .get("authorization")
        .and_then(|v| v.to_str().ok());
    if access.admits_inference(presented) {
        Ok(request)
    } else {
        Err(crate::error::NO_API_KEY.into())
    }
}

/// Parses a `grpc-timeout` value (`<digits><unit>`, unit one of H M S m u n).
pub fn parse_grpc_timeout(value: &str) -> Option<Duration> {
    let (digits, unit) = value.split_at(value.len().checked_sub(1)?);
    if digits.is_empty() || digits.len() > 8 {
        return None;
    }
    let n: u64 = digits.parse().ok()?;
    Some(match unit {
        "H" => Duration::from_secs(n * 3600),
        "M" => Duration::from_secs(n * 60),
        "S" => Duration::from_secs(n),
        "m" => Duration::from_millis(n),
        "u" => Duration::from_micros(n),
        "n" => Duration::from_nanos(n),
        _ => return None,
    })
}

/// Who is calling: the model and version asked for (empty: the default, the latest), the
/// request id from metadata (or a new one) and the call's deadline.
pub fn call_of(metadata: &MetadataMap, model: &str, version: &str) -> Call {
    let request_id = metadata
        .get(REQUEST_ID)
        .and_then(|v| v.to_str().ok())
        .filter(|v| !v.is_empty() && v.len() <= 128)
        .map_or_else(super::new_request_id, str::to_string);
    tracing::Span::current().record("request_id", request_id.as_str());
    Call {
        model: ModelRef::of(model, version),
        protocol: Protocol::Grpc,
        request_id,
        timeout: metadata
            .get("grpc-timeout")
            .and_then(|v| v.to_str().ok())
            .and_then(parse_grpc_timeout),
        started: Instant::now(),
    }
}

/// Decodes packed f32le triplets.
pub fn decode_points(bytes: &[u8], what: &str) -> Result<Vec<Point>, ServeError> {
    if !bytes.len().is_multiple_of(12) {
        return Err(ServeError::InvalidArgument(format!(
            "{what}: {} bytes is not a whole number of f32le x, y, z triplets",
            bytes.len()
        )));
    }
    Ok(bytes
        .chunks_exact(12)
        .map(|c| {
            let f = |i: usize| f32::from_le_bytes([c[i], c[i + 1], c[i + 2], c[i + 3]]);
            [f(0), f(4), f(8)]
        })
        .collect())
}

/// Encodes points as packed f32le triplets.
pub fn encode_points(points: &[Point]) -> Vec<u8> {
    points
        .iter()
        .flat_map(|p| p.iter().flat_map(|c| c.to_le_bytes()))
        .collect()
}

/// Request options from their message.
fn options_of(options: Option<proto::aranet::Options>) -> Result<RequestOptions, ServeError> {
    let Some(o) = options else {
        return Ok(RequestOptions::default());
    };
    let sampling = match o.sampling.as_str() {
        "" => None,
        "fps" => Some(Sampling::Fps),
        "random" => Some(Sampling::Random),
        other => {
            return Err(ServeError::InvalidArgument(format!(
                "unknown sampling `{other}` (fps or random)"
            )));
        }
    };
    Ok(RequestOptions {
        timeout_ms: o.timeout_ms,
        sampling,
        seed: o.seed,
        surface_k: o.surface_k,
        stray_factor: o.stray_factor,
        hole_threshold: o.hole_threshold,
        priority: o.priority,
        remove_plane: o.remove_plane,
        pose_hint: wire::pose_hint(
            (!o.pose.is_empty())
                .then(|| wire::pose_name(&o.pose))
                .transpose()?,
            match o.up.as_slice() {
                [] => None,
                &[x, y, z] => Some([x, y, z].map(f64::from)),
                other => {
                    return Err(ServeError::InvalidArgument(format!(
                        "`up` needs 3 numbers, got {}",
                        other.len()
                    )));
                }
            },
        )?,
    })
}

/// The body parser of a gRPC completion: points, reference and options from their fields.
fn parse_scan(
    points: &[u8],
    reference: &[u8],
    options: Option<proto::aranet::Options>,
) -> Result<CompletionRequest, ServeError> {
    Ok(CompletionRequest {
        points: decode_points(points, "points")?,
        reference: if reference.is_empty() {
            None
        } else {
            Some(decode_points(reference, "reference")?)
        },
        options: options_of(options)?,
    })
}

/// The answer message of a completion.
fn response_of(c: Completion) -> CompleteResponse {
    use proto::aranet::{
        Expected, HoleGate, Quality, ReferenceMetrics, Sampling, StrayFilter, SurfaceFilter, Timing,
    };
    let q = c.quality;
    CompleteResponse {
        model: c.model,
        version: c.version,
        request_id: c.request_id,
        points: encode_points(&c.points),
        source: c.source,
        predicted: encode_points(&c.predicted),
        sampling: Some(Sampling {
            input_points: c.sampling.input_points as u64,
            model_points: c.sampling.model_points as u64,
            method: c.sampling.method.name().to_string(),
            support_plane_points: c.sampling.support_plane_points.map(|n| n as u64),
        }),
        timing_ms: Some(Timing {
            queue: c.timing_ms.queue,
            preprocess: c.timing_ms.preprocess,
            inference: c.timing_ms.inference,
            postprocess: c.timing_ms.postprocess,
            total: c.timing_ms.total,
        }),
        batch_size: c.batch_size as u32,
        quality: Some(Quality {
            basis: q.basis.name().to_string(),
            reference: q.reference.map(|r| ReferenceMetrics {
                gt_to_pre: r.gt_to_pre,
                pre_to_gt: r.pre_to_gt,
                chamfer_l2: r.chamfer_l2,
                chamfer_l1: r.chamfer_l1,
                f_score: r.f_score,
                hausdorff: r.hausdorff,
            }),
            seam_gap: q.signals.seam_gap,
            density_cv: q.signals.density_cv,
            missing_ratio_estimate: q.signals.missing_ratio_estimate,
            coarse_fine_consistency: q.signals.coarse_fine_consistency,
            plausibility: q.plausibility.map(f64::from),
            expected_gt_to_pre: q.expected_gt_to_pre.map(|e| Expected {
                value: e.value,
                low: e.low,
                high: e.high,
            }),
            surface: Some(SurfaceFilter {
                k: q.surface.k,
                kept: q.surface.kept as u64,
                dropped: q.surface.dropped as u64,
            }),
            hole: Some(HoleGate {
                probability: q.hole.probability,
                threshold: q.hole.threshold,
                dropped: q.hole.dropped as u64,
            }),
            familiarity: q.familiarity,
            failure_risk: q.failure_risk,
            strays: q.strays.map(|s| StrayFilter {
                factor: s.factor,
                dropped: s.dropped as u64,
            }),
        }),
    }
}

/// The serde name of a unit enum value (`resample`, `missing_region`, …).
pub fn serde_name<T: serde::Serialize>(value: &T) -> String {
    serde_json::to_value(value)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

/// A model's description as a message.
fn model_info_of(info: ModelInfo) -> proto::aranet::ModelInfo {
    proto::aranet::ModelInfo {
        input_mode: serde_name(&info.input_mode),
        output_mode: serde_name(&info.output_mode),
        input_points: info.input_points.iter().map(|&n| n as u64).collect(),
        output_points: info.output_points as u64,
        calibrated: info.calibrated,
        discriminator: info.discriminator,
        default: info.default,
        hole_gate: info.hole_gate,
        hole_threshold: info.hole_threshold,
        surface_k: info.surface_k,
        stray_factor: info.stray_factor,
        pose_frame: serde_name(&info.pose_frame),
        name: info.name,
        arch: info.arch.name().to_string(),
        version: info.version,
    }
}

/// `aranet.v1.CompletionService` over the core.
#[derive(Clone)]
pub struct Completions {
    service: Arc<Service>,
}

impl Completions {
    /// The service over `service`.
    pub fn new(service: Arc<Service>) -> Self {
        Self { service }
    }
}

/// The error result of one scan on a stream.
fn scan_error(scan_id: String, e: ServeError) -> StreamResult {
    let error_code = e.code().to_string();
    let status = Status::from(e);
    StreamResult {
        scan_id,
        outcome: Some(stream_result::Outcome::Error(ScanError {
            code: status.code() as i32,
            error_code,
            message: status.message().to_string(),
        })),
    }
}

/// Reads one `CompleteStream`: assembles chunks per `scan_id`, runs each finished scan as its
/// own task, and sends results as they complete. Stops (aborting running scans) when the
/// client goes away.
async fn pump_stream(
    service: Arc<Service>,
    metadata: MetadataMap,
    memory: Option<Arc<Reservation>>,
    mut inbound: Streaming<ScanChunk>,
    tx: mpsc::Sender<Result<StreamResult, Status>>,
) {
    let mut scans = StreamAssembler::with_memory(service.limits().max_body_bytes, memory);
    let mut running: JoinSet<()> = JoinSet::new();
    loop {
        let chunk = tokio::select! {
            chunk = inbound.message() => chunk,
            () = tx.closed() => return,
            Some(_) = running.join_next(), if !running.is_empty() => continue,
        };
        let chunk = match chunk {
            Ok(Some(c)) => c,
            Ok(None) => break,
            Err(status) => {
                // The client's own end, or our accept loop's (a body deadline, the memory
                // budget): the client learns which.
                tracing::info!(%status, "stream ended");
                let _ = tx.send(Err(status)).await;
                return;
            }
        };
        let (scan_id, scan) = match scans.push(chunk, running.len()) {
            Step::Pending => continue,
            Step::Refused(scan_id, e) => {
                let _ = tx.send(Ok(scan_error(scan_id, e))).await;
                continue;
            }
            Step::Whole(scan_id, scan) => (scan_id, scan),
        };
        let (service, tx) = (Arc::clone(&service), tx.clone());
        let call = call_of(&metadata, &scan.model, "");
        running.spawn(tracing::Instrument::in_current_span(async move {
            let mut scan = scan;
            // The scan's memory, held until its answer is sent.
            let memory = scan.memory.take().map(Arc::new);
            let result = match charge_cloud(memory.as_ref(), scan.len()).await {
                Ok(()) => service
                    .complete(call, move |_| Ok((scan.parse()?, ())))
                    .await
                    .map(|(c, ())| c),
                Err(e) => Err(e),
            };
            let message = match result {
                Ok(c) => StreamResult {
                    scan_id,
                    outcome: Some(stream_result::Outcome::Completion(response_of(c))),
                },
                Err(e) => scan_error(scan_id, e),
            };
            let _ = tx.send(Ok(message)).await;
        }));
    }
    for (scan_id, e) in scans.finish() {
        let _ = tx.send(Ok(scan_error(scan_id, e))).await;
    }
    loop {
        tokio::select! {
            done = running.join_next() => if done.is_none() { break },
            () = tx.closed() => return,
        }
    }
}

/// Echoes the request id on a response.
fn with_request_id<T>(mut response: Response<T>, id: &str) -> Response<T> {
    if let Ok(v) = MetadataValue::try_from(id) {
        response.metadata_mut().insert(REQUEST_ID, v);
    }
    response
}

#[tonic::async_trait]
impl CompletionService for Completions {
    async fn complete(
        &self,
        request: Request<CompleteRequest>,
    ) -> Result<Response<CompleteResponse>, Status> {
        let (metadata, extensions, message) = request.into_parts();
        let call = call_of(&metadata, &message.model, &message.version);
        let id = call.request_id.clone();
        let packed = message.points.len() + message.reference.len();
        charge_cloud(reservation_of(&extensions).as_ref(), packed).await?;
        let (completion, ()) = self
            .service
            .complete(call, move |_| {
                let request = parse_scan(&message.points, &message.reference, message.options)?;
                Ok((request, ()))
            })
            .await?;
        Ok(with_request_id(Response::new(response_of(completion)), &id))
    }

    type CompleteStreamStream =
        Pin<Box<dyn Stream<Item = Result<StreamResult, Status>> + Send + 'static>>;

    async fn complete_stream(
        &self,
        request: Request<Streaming<ScanChunk>>,
    ) -> Result<Response<Self::CompleteStreamStream>, Status> {
        let (metadata, extensions, inbound) = request.into_parts();
        let (tx, rx) = mpsc::channel(MAX_SCANS_PER_STREAM);
        tokio::spawn(tracing::Instrument::in_current_span(pump_stream(
            Arc::clone(&self.service),
            metadata,
            reservation_of(&extensions),
            inbound,
            tx,
        )));
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    async fn list_models(
        &self,
        _request: Request<ListModelsRequest>,
    ) -> Result<Response<ListModelsResponse>, Status> {
        let models = self
            .service
            .repository()
            .list()
            .into_iter()
            .map(model_info_of)
            .collect();
        Ok(Response::new(ListModelsResponse { models }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tonic::Code;

    #[test]
    fn the_repositorys_descriptor_set_is_the_servers() {
        // proto/aranet.binpb lets clients without generated stubs build the messages (the
        // Python streaming example): it must be what the server was built from.
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../proto/aranet.binpb");
        if std::env::var("ARANET_BLESS").as_deref() == Ok("1") {
            std::fs::write(&path, proto::FILE_DESCRIPTOR_SET).unwrap();
            return;
        }
        assert!(
            std::fs::read(&path).unwrap() == proto::FILE_DESCRIPTOR_SET,
            "proto/aranet.binpb is stale (ARANET_BLESS=1 cargo test -p aranet-serve --lib rewrites it)"
        );
    }

    /// `pose` and `up` of the options message make one hint; a short `up`, an unknown pose and
    /// both at once are refused.
    #[test]
    fn the_pose_hint_comes_from_two_option_fields() {
        use aranet_core::PoseHint;
        let hint = |pose: &str, up: Vec<f32>| {
            options_of(Some(proto::aranet::Options {
                pose: pose.into(),
                up,
                ..Default::default()
            }))
            .map(|o| o.pose_hint)
        };
        assert_eq!(hint("", vec![]).unwrap(), PoseHint::None);
        assert_eq!(hint("any", vec![]).unwrap(), PoseHint::None);
        assert_eq!(hint("canonical", vec![]).unwrap(), PoseHint::Canonical);
        assert_eq!(
            hint("", vec![0.0, 1.0, 0.0]).unwrap(),
            PoseHint::Up([0.0, 1.0, 0.0])
        );
        for (pose, up) in [
            ("", vec![0.0, 1.0]),
            ("", vec![0.0; 3]),
            ("tilted", vec![]),
            ("canonical", vec![0.0, 0.0, 1.0]),
        ] {
            let err = hint(pose, up.clone()).unwrap_err();
            assert_eq!(
                Status::from(err).code(),
                Code::InvalidArgument,
                "{pose} {up:?}"
            );
        }
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_completion_service_answers_in_process() {
        use crate::config::ModelControl;
        use crate::testing::{line_scan, text_service, write_model};
        let root = tempfile::tempdir().unwrap();
        write_model(root.path(), "echo", "echo 1");
        let completions = Completions::new(text_service(root.path(), ModelControl::None));
        let listed = completions
            .list_models(Request::new(ListModelsRequest {}))
            .await
            .unwrap()
            .into_inner();
        assert_eq!(listed.models.len(), 1);
        assert_eq!(listed.models[0].name, "echo");
        // The text loader's models read the scan's own axes.
        assert_eq!(listed.models[0].pose_frame, "scan");
        let scan = line_scan();
        let request = |model: &str| {
            Request::new(CompleteRequest {
                model: model.into(),
                points: encode_points(&scan),
                ..Default::default()
            })
        };
        let answer = completions.complete(request("")).await.unwrap();
        assert!(answer.metadata().contains_key(REQUEST_ID));
        let answer = answer.into_inner();
        assert_eq!(answer.model, "echo");
        let points = decode_points(&answer.points, "points").unwrap();
        assert_eq!(&points[..scan.len()], &scan[..], "every point sent, first");
        assert_eq!(answer.source.len(), points.len());
        let status = completions.complete(request("other")).await.unwrap_err();
        assert_eq!(status.code(), Code::NotFound, "{status}");
    }

    #[test]
    fn grpc_timeout_units_parse_and_junk_is_refused() {
        assert_eq!(parse_grpc_timeout("250m"), Some(Duration::from_millis(250)));
        assert_eq!(parse_grpc_timeout("2S"), Some(Duration::from_secs(2)));
        assert_eq!(parse_grpc_timeout("1H"), Some(Duration::from_secs(3600)));
        assert_eq!(parse_grpc_timeout("10u"), Some(Duration::from_micros(10)));
        assert_eq!(parse_grpc_timeout("m"), None);
        assert_eq!(parse_grpc_timeout(""), None);
        assert_eq!(parse_grpc_timeout("123456789S"), None);
        assert_eq!(parse_grpc_timeout("5x"), None);
    }

    #[test]
    fn points_round_trip_and_ragged_bytes_are_refused() {
        let points = vec![[1.0, -2.5, 3.25], [0.0, f32::MIN_POSITIVE, 7.0]];
        let bytes = encode_points(&points);
        assert_eq!(bytes.len(), 24);
        assert_eq!(decode_points(&bytes, "points").unwrap(), points);
        let err = decode_points(&bytes[..23], "points").unwrap_err();
        assert!(matches!(err, ServeError::InvalidArgument(_)), "{err}");
    }

    #[test]
    fn every_error_class_maps_to_its_table_code() {
        let cases = [
            (
                ServeError::InvalidArgument("x".into()),
                Code::InvalidArgument,
            ),
            (ServeError::TooLarge("x".into()), Code::ResourceExhausted),
            (ServeError::UnknownModel("m".into()), Code::NotFound),
            (
                ServeError::Overloaded {
                    what: "q",
                    retry_after: Duration::from_secs(1),
                },
                Code::ResourceExhausted,
            ),
            (ServeError::DeadlineExceeded(5), Code::DeadlineExceeded),
            (ServeError::Unavailable("x".into()), Code::Unavailable),
            (crate::error::NO_API_KEY, Code::Unauthenticated),
            (ServeError::Internal("x".into()), Code::Internal),
        ];
        for (e, code) in cases {
            let status = Status::from(e);
            assert_eq!(status.code(), code);
        }
    }
}
