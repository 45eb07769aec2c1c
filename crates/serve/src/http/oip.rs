//! OIP's REST half: its routes under `/v2`, JSON tensors and the binary tensor extension
//! (`Inference-Header-Content-Length`), errors as `{"error": "message"}` (the tensors and
//! parameters are [`crate::oip`]'s).

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use axum::body::Body;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderName, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Extension, Json, Router};
use serde_json::Value;

use super::body::BodyKind;
use super::{AppState, RequestId};
use crate::error::ServeError;
use crate::memory::Reservation;
use crate::oip;
use crate::oip::{
    InputTensor, PLATFORM, Param, TensorSpec, f32_of_raw, invalid, model_at, outputs_of,
    request_of, tensor_metadata,
};
use crate::protocol::Protocol;
use crate::repository::ModelEntry;
use crate::service::{Call, ModelRef, Service};
use crate::wire::{
    self, Binary, OipErrorResponse, OipInferHeaders, OipInferRequest, OipInferResponse,
    OipInferResponses, OipOutputTensor, OipTensorMetadata,
};
use aranet_core::CompletionRequest;

/// Header giving the length of the JSON part of a binary-extension body.
pub(crate) const HEADER_LENGTH: HeaderName =
    HeaderName::from_static("inference-header-content-length");

/// The OIP REST routes (behind the same API key check as `/v1`, except health).
pub(crate) fn routes() -> Router<AppState> {
    Router::new()
        .route("/v2", get(server_metadata))
        .route("/v2/models/{name}", get(model_metadata))
        .route(
            "/v2/models/{name}/versions/{version}",
            get(model_metadata_versioned),
        )
        .route("/v2/models/stats", get(stats_all))
        .route("/v2/models/{name}/stats", get(stats_named))
        .route(
            "/v2/models/{name}/versions/{version}/stats",
            get(stats_versioned),
        )
        .route("/v2/models/{name}/config", get(model_config))
        .route(
            "/v2/models/{name}/versions/{version}/config",
            get(model_config_versioned),
        )
        .route("/v2/models/{name}/ready", get(model_ready))
        .route(
            "/v2/models/{name}/versions/{version}/ready",
            get(model_ready_versioned),
        )
        .route("/v2/models/{name}/infer", post(infer))
        .route(
            "/v2/models/{name}/versions/{version}/infer",
            post(infer_versioned),
        )
}

/// The open OIP health routes.
pub(crate) fn health_routes() -> Router<AppState> {
    Router::new()
        .route("/v2/health/live", get(server_live))
        .route("/v2/health/ready", get(server_ready))
}

/// An error in the OIP REST form: the table's status and headers (`Retry-After`,
/// `WWW-Authenticate`) with the body `{"error": "message"}` that OIP clients read.
pub(crate) fn oip_error(e: ServeError) -> Response {
    let body = wire::OipError {
        error: e.to_string(),
    };
    let mut response = e.into_response();
    *response.body_mut() = Body::from(serde_json::to_vec(&body).unwrap_or_default());
    response
}

#[utoipa::path(get, path = "/v2/health/live", summary = "OIP liveness",
    responses((status = 200, description = "Live", body = wire::OipLive)))]
async fn server_live() -> Json<wire::OipLive> {
    Json(wire::OipLive { live: true })
}

#[utoipa::path(get, path = "/v2/health/ready", summary = "OIP readiness",
    responses((status = 200, description = "Ready", body = wire::OipReady),
        (status = 503, description = "Not ready", body = wire::OipReady)))]
async fn server_ready(State(state): State<AppState>) -> Response {
    let ready = state.service.ready();
    let status = if ready {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    (status, Json(wire::OipReady { ready })).into_response()
}

#[utoipa::path(get, path = "/v2", summary = "OIP server metadata",
    responses((status = 200, description = "Server metadata", body = wire::OipServerMetadata)))]
async fn server_metadata() -> Json<wire::OipServerMetadata> {
    Json(wire::OipServerMetadata {
        extensions: vec!["binary_tensor_data".into()],
        name: "aranet".into(),
        version: env!("CARGO_PKG_VERSION").into(),
    })
}

fn model_metadata_of(service: &Service, entry: &ModelEntry) -> wire::OipModelMetadata {
    let (inputs, outputs) = tensor_metadata();
    let t = |v: Vec<TensorSpec>| -> Vec<OipTensorMetadata> {
        v.into_iter()
            .map(|(n, d, s)| OipTensorMetadata {
                datatype: d.into(),
                name: n.into(),
                shape: s,
            })
            .collect()
    };
    wire::OipModelMetadata {
        inputs: t(inputs),
        name: entry.info.name.clone(),
        outputs: t(outputs),
        platform: PLATFORM.into(),
        versions: service.repository().versions(&entry.info.name),
    }
}

#[utoipa::path(get, path = "/v2/models/{name}",
    summary = "OIP model metadata: tensors `points`, `reference` in; `completed`, `source`, `predicted`, `report` out",
    params(("name" = String, Path, description = "The model")),
    responses((status = 200, description = "Model metadata", body = wire::OipModelMetadata),
        (status = 404, response = OipErrorResponse)))]
async fn model_metadata(State(state): State<AppState>, Path(model): Path<String>) -> Response {
    match model_at(&state.service, &model, None) {
        Ok(entry) => Json(model_metadata_of(&state.service, &entry)).into_response(),
        Err(e) => oip_error(e),
    }
}

#[utoipa::path(get, path = "/v2/models/{name}/versions/{version}",
    summary = "OIP model metadata: tensors `points`, `reference` in; `completed`, `source`, `predicted`, `report` out",
    params(("name" = String, Path, description = "The model"),
        ("version" = String, Path, description = "Its version")),
    responses((status = 200, description = "Model metadata", body = wire::OipModelMetadata),
        (status = 404, response = OipErrorResponse)))]
async fn model_metadata_versioned(
    State(state): State<AppState>,
    Path((model, version)): Path<(String, String)>,
) -> Response {
    match model_at(&state.service, &model, Some(&version)) {
        Ok(entry) => Json(model_metadata_of(&state.service, &entry)).into_response(),
        Err(e) => oip_error(e),
    }
}

fn stats_response(state: &AppState, model: Option<&str>, version: Option<&str>) -> Response {
    match oip::model_stats(&state.service, model, version) {
        Ok(stats) => Json(wire::OipModelStats {
            model_stats: stats.into_iter().map(Into::into).collect(),
        })
        .into_response(),
        Err(e) => oip_error(e),
    }
}

#[utoipa::path(get, path = "/v2/models/stats",
    summary = "Triton's statistics of every served version: requests, queue and compute times, inference calls",
    responses((status = 200, description = "Statistics", body = wire::OipModelStats)))]
async fn stats_all(State(state): State<AppState>) -> Response {
    stats_response(&state, None, None)
}

#[utoipa::path(get, path = "/v2/models/{name}/stats",
    summary = "Triton's statistics of a model's latest version",
    params(("name" = String, Path, description = "The model")),
    responses((status = 200, description = "Statistics", body = wire::OipModelStats),
        (status = 404, response = OipErrorResponse)))]
async fn stats_named(State(state): State<AppState>, Path(model): Path<String>) -> Response {
    stats_response(&state, Some(&model), None)
}

#[utoipa::path(get, path = "/v2/models/{name}/versions/{version}/stats",
    summary = "Triton's statistics of one version",
    params(("name" = String, Path, description = "The model"),
        ("version" = String, Path, description = "Its version")),
    responses((status = 200, description = "Statistics", body = wire::OipModelStats),
        (status = 404, response = OipErrorResponse)))]
async fn stats_versioned(
    State(state): State<AppState>,
    Path((model, version)): Path<(String, String)>,
) -> Response {
    stats_response(&state, Some(&model), Some(&version))
}

/// Triton's model configuration in its REST (JSON) form.
fn config_json(c: oip::ModelConfig) -> wire::OipModelConfig {
    let count = |n: usize| u32::try_from(n).unwrap_or(u32::MAX);
    wire::OipModelConfig {
        platform: PLATFORM.into(),
        backend: "aranet".into(),
        version_policy: wire::OipVersionPolicy {
            latest: wire::OipLatestVersions {
                num_versions: count(c.versions),
            },
        },
        max_batch_size: 0,
        input: c
            .inputs
            .iter()
            .map(|(name, data_type, dims, optional)| wire::OipConfigInput {
                name: (*name).into(),
                data_type: (*data_type).into(),
                format: "FORMAT_NONE".into(),
                dims: dims.clone(),
                optional: *optional,
            })
            .collect(),
        output: c
            .outputs
            .iter()
            .map(|(name, data_type, dims)| wire::OipConfigOutput {
                name: (*name).into(),
                data_type: (*data_type).into(),
                dims: dims.clone(),
            })
            .collect(),
        dynamic_batching: wire::OipDynamicBatching {
            max_queue_delay_microseconds: c.max_queue_delay_us,
            priority_levels: c.priority_levels as u64,
            default_priority_level: c.default_priority_level as u64,
            default_queue_policy: wire::OipQueuePolicy {
                timeout_action: "REJECT".into(),
                default_timeout_microseconds: c.default_timeout_us,
                allow_timeout_override: true,
                max_queue_size: count(c.max_queue_size),
            },
        },
        instance_group: vec![wire::OipInstanceGroup {
            name: c.name.clone(),
            kind: "KIND_CPU".into(),
            count: i32::try_from(c.instances).unwrap_or(i32::MAX),
        }],
        parameters: c
            .parameters
            .into_iter()
            .map(|(k, v)| (k.to_string(), wire::OipModelParameter { string_value: v }))
            .collect(),
        name: c.name,
    }
}

fn config_response(state: &AppState, model: &str, version: Option<&str>) -> Response {
    match model_at(&state.service, model, version) {
        Ok(entry) => Json(config_json(oip::model_config(&state.service, &entry))).into_response(),
        Err(e) => oip_error(e),
    }
}

#[utoipa::path(get, path = "/v2/models/{name}/config",
    summary = "Triton's model configuration: tensors, the batcher in Triton's terms (`max_batch_size` 0: no batch dimension)",
    params(("name" = String, Path, description = "The model")),
    responses((status = 200, description = "Model configuration", body = wire::OipModelConfig),
        (status = 404, response = OipErrorResponse)))]
async fn model_config(State(state): State<AppState>, Path(model): Path<String>) -> Response {
    config_response(&state, &model, None)
}

#[utoipa::path(get, path = "/v2/models/{name}/versions/{version}/config",
    summary = "Triton's model configuration of one version",
    params(("name" = String, Path, description = "The model"),
        ("version" = String, Path, description = "Its version")),
    responses((status = 200, description = "Model configuration", body = wire::OipModelConfig),
        (status = 404, response = OipErrorResponse)))]
async fn model_config_versioned(
    State(state): State<AppState>,
    Path((model, version)): Path<(String, String)>,
) -> Response {
    config_response(&state, &model, Some(&version))
}

fn ready_response(state: &AppState, model: &str, version: Option<&str>) -> Response {
    match model_at(&state.service, model, version) {
        Ok(_) if state.service.ready() => Json(wire::OipModelReady {
            name: model.to_string(),
            ready: true,
        })
        .into_response(),
        Ok(_) => oip_error(ServeError::Unavailable("not ready".into())),
        Err(e) => oip_error(e),
    }
}

#[utoipa::path(get, path = "/v2/models/{name}/ready", summary = "OIP model readiness",
    params(("name" = String, Path, description = "The model")),
    responses((status = 200, description = "Ready", body = wire::OipModelReady),
        (status = 404, response = OipErrorResponse), (status = 503, response = OipErrorResponse)))]
async fn model_ready(State(state): State<AppState>, Path(model): Path<String>) -> Response {
    ready_response(&state, &model, None)
}

#[utoipa::path(get, path = "/v2/models/{name}/versions/{version}/ready",
    summary = "OIP model readiness",
    params(("name" = String, Path, description = "The model"),
        ("version" = String, Path, description = "Its version")),
    responses((status = 200, description = "Ready", body = wire::OipModelReady),
        (status = 404, response = OipErrorResponse), (status = 503, response = OipErrorResponse)))]
async fn model_ready_versioned(
    State(state): State<AppState>,
    Path((model, version)): Path<(String, String)>,
) -> Response {
    ready_response(&state, &model, Some(&version))
}

/// Flattens nested JSON arrays of numbers into f32 values.
fn flatten_numbers(v: &Value, out: &mut Vec<f32>) -> Result<(), ServeError> {
    match v {
        Value::Array(items) => items.iter().try_for_each(|i| flatten_numbers(i, out)),
        Value::Number(n) => {
            out.push(
                n.as_f64()
                    .ok_or_else(|| invalid("tensor data must be numbers"))? as f32,
            );
            Ok(())
        }
        _ => Err(invalid("FP32 tensor data must be numbers")),
    }
}

/// The parsed REST body: the JSON part, then the binary blobs.
struct ParsedRest {
    request: OipInferRequest,
    inputs: Vec<InputTensor>,
}

/// Parses a REST inference body (JSON, or JSON + binary tensors).
fn parse_rest(body: &[u8], header_length: Option<usize>) -> Result<ParsedRest, ServeError> {
    let json_len = header_length.unwrap_or(body.len());
    if json_len > body.len() {
        return Err(invalid(format!(
            "Inference-Header-Content-Length {json_len} is longer than the body ({} bytes)",
            body.len()
        )));
    }
    let (head, mut binary) = body.split_at(json_len);
    let mut request: OipInferRequest = serde_json::from_slice(head)
        .map_err(|e| invalid(format!("invalid inference request: {e}")))?;
    let mut inputs = Vec::with_capacity(request.inputs.len());
    for input in &mut request.inputs {
        let values = match input.parameters.get("binary_data_size") {
            Some(size) => {
                let size = size
                    .as_u64()
                    .and_then(|s| usize::try_from(s).ok())
                    .ok_or_else(|| invalid("binary_data_size must be a non-negative integer"))?;
                if size > binary.len() {
                    return Err(invalid(format!(
                        "input `{}` declares {size} binary bytes, {} remain in the body",
                        input.name,
                        binary.len()
                    )));
                }
                let (raw, rest) = binary.split_at(size);
                binary = rest;
                f32_of_raw(&input.name, raw)?
            }
            None => {
                let mut values = Vec::new();
                let data = input.data.take().ok_or_else(|| {
                    invalid(format!(
                        "input `{}` has neither data nor binary_data_size",
                        input.name
                    ))
                })?;
                flatten_numbers(&data, &mut values)?;
                values
            }
        };
        inputs.push(InputTensor {
            name: input.name.clone(),
            datatype: input.datatype.clone(),
            shape: input.shape.clone(),
            values,
        });
    }
    if !binary.is_empty() {
        return Err(invalid(format!(
            "{} binary bytes follow the tensors",
            binary.len()
        )));
    }
    Ok(ParsedRest { request, inputs })
}

/// The REST body parser: the completion request, and the JSON header the answer reads (id,
/// parameters, requested outputs).
pub(crate) fn parse_rest_request(
    body: &[u8],
    header_length: Option<usize>,
) -> Result<(CompletionRequest, OipInferRequest), ServeError> {
    let parsed = parse_rest(body, header_length)?;
    let params = json_params(&parsed.request.parameters);
    Ok((request_of(parsed.inputs, &params)?, parsed.request))
}

fn json_params(map: &HashMap<String, Value>) -> HashMap<String, Param> {
    map.iter()
        .filter_map(|(k, v)| Param::from_json(v).map(|p| (k.clone(), p)))
        .collect()
}

#[utoipa::path(post, path = "/v2/models/{name}/infer",
    summary = "OIP inference (JSON tensors or the binary tensor extension)",
    params(("name" = String, Path, description = "The model"),
        OipInferHeaders),
    request_body(content((OipInferRequest = "application/json"),
        (inline(Binary) = "application/octet-stream"))),
    responses(OipInferResponses))]
async fn infer(
    State(state): State<AppState>,
    Path(model): Path<String>,
    Extension(id): Extension<RequestId>,
    headers: HeaderMap,
    memory: Option<Extension<Arc<Reservation>>>,
    body: Body,
) -> Response {
    infer_rest(state, model, None, id, headers, memory, body).await
}

#[utoipa::path(post, path = "/v2/models/{name}/versions/{version}/infer",
    summary = "OIP inference (JSON tensors or the binary tensor extension)",
    params(("name" = String, Path, description = "The model"),
        ("version" = String, Path, description = "Its version"),
        OipInferHeaders),
    request_body(content((OipInferRequest = "application/json"),
        (inline(Binary) = "application/octet-stream"))),
    responses(OipInferResponses))]
async fn infer_versioned(
    State(state): State<AppState>,
    Path((model, version)): Path<(String, String)>,
    Extension(id): Extension<RequestId>,
    headers: HeaderMap,
    memory: Option<Extension<Arc<Reservation>>>,
    body: Body,
) -> Response {
    infer_rest(state, model, Some(version), id, headers, memory, body).await
}

async fn infer_rest(
    state: AppState,
    model: String,
    version: Option<String>,
    RequestId(request_id): RequestId,
    headers: HeaderMap,
    memory: Option<Extension<Arc<Reservation>>>,
    body: Body,
) -> Response {
    match infer_rest_inner(state, model, version, request_id, headers, memory, body).await {
        Ok(r) => r,
        Err(e) => oip_error(e),
    }
}

async fn infer_rest_inner(
    state: AppState,
    model: String,
    version: Option<String>,
    request_id: String,
    headers: HeaderMap,
    memory: Option<Extension<Arc<Reservation>>>,
    body: Body,
) -> Result<Response, ServeError> {
    let started = Instant::now();
    let header_length = headers
        .get(&HEADER_LENGTH)
        .map(|v| {
            v.to_str()
                .ok()
                .and_then(|s| s.trim().parse::<usize>().ok())
                .ok_or_else(|| invalid("Inference-Header-Content-Length must be an integer"))
        })
        .transpose()?;
    model_at(&state.service, &model, version.as_deref())?;
    let timeout = super::rest::header_timeout(&headers)?;
    let body = super::body::read(
        body,
        &headers,
        BodyKind::Oip { header_length },
        state.service.limits(),
        memory.as_ref().map(|Extension(r)| r),
    )
    .await?;
    let call = Call {
        model: ModelRef {
            name: Some(model),
            version,
        },
        protocol: Protocol::Rest,
        request_id,
        timeout,
        started,
    };
    // Parsing runs inside the core's preprocessing stage; what the answer needs of the request
    // (id, requested outputs, binary flags) comes back with the completion.
    let (completion, (id, params, outputs)) = state
        .service
        .complete(call, move |_| {
            let (request, header) = parse_rest_request(&body, header_length)?;
            Ok((request, (header.id, header.parameters, header.outputs)))
        })
        .await?;
    let binary_default = params
        .get("binary_data_output")
        .and_then(Value::as_bool)
        .unwrap_or(false);
    let requested: Vec<String> = outputs.iter().map(|o| o.name.clone()).collect();
    let binary_of = |name: &str| {
        outputs
            .iter()
            .find(|o| o.name == name)
            .and_then(|o| o.parameters.get("binary_data").and_then(Value::as_bool))
            .unwrap_or(binary_default)
    };
    let (model_name, model_version) = (completion.model.clone(), completion.version.clone());
    let mut blobs = Vec::new();
    let outputs: Vec<OipOutputTensor> = outputs_of(completion, &requested)?
        .into_iter()
        .map(|o| {
            if binary_of(o.name) {
                let raw = o.data.to_raw();
                let t = OipOutputTensor {
                    data: None,
                    datatype: o.data.datatype().into(),
                    name: o.name.into(),
                    parameters: Some(wire::OipOutputParameters {
                        binary_data_size: raw.len(),
                    }),
                    shape: o.shape,
                };
                blobs.push(raw);
                t
            } else {
                OipOutputTensor {
                    data: Some(o.data.to_json()),
                    datatype: o.data.datatype().into(),
                    name: o.name.into(),
                    parameters: None,
                    shape: o.shape,
                }
            }
        })
        .collect();
    let head = OipInferResponse {
        id,
        model_name,
        model_version,
        outputs,
    };
    let head = serde_json::to_vec(&head)
        .map_err(|e| ServeError::Internal(format!("cannot encode the answer: {e}")))?;
    if blobs.is_empty() {
        return Ok(([(header::CONTENT_TYPE, "application/json")], head).into_response());
    }
    let head_len = head.len();
    let mut body = head;
    for b in blobs {
        body.extend_from_slice(&b);
    }
    Ok((
        [
            (header::CONTENT_TYPE, "application/octet-stream".to_string()),
            (HEADER_LENGTH, head_len.to_string()),
        ],
        body,
    )
        .into_response())
}

#[cfg(test)]
mod tests {
    use super::*;
    use aranet_core::pipeline::Sampling;
    use serde_json::json;

    #[test]
    fn binary_body_splits_into_json_and_tensors() {
        let points: Vec<f32> = (0..192).map(|i| i as f32 * 0.01).collect();
        let raw: Vec<u8> = points.iter().flat_map(|x| x.to_le_bytes()).collect();
        let head = json!({"inputs": [{"name": "points", "shape": [1, 64, 3], "datatype": "FP32",
                                       "parameters": {"binary_data_size": raw.len()}}],
                          "parameters": {"timeout_ms": 500, "sampling": "random"}})
        .to_string();
        let mut body = head.clone().into_bytes();
        body.extend_from_slice(&raw);
        let (request, _) = parse_rest_request(&body, Some(head.len())).unwrap();
        assert_eq!(request.points.len(), 64);
        assert_eq!(request.points[1], [points[3], points[4], points[5]]);
        assert_eq!(request.options.timeout_ms, Some(500));
        assert_eq!(request.options.sampling, Some(Sampling::Random));
    }

    #[test]
    fn bad_tensors_are_invalid_arguments() {
        let cases = [
            json!({"inputs": [{"name": "points", "shape": [4, 3], "datatype": "FP32", "data": [1, 2, 3]}]}),
            json!({"inputs": [{"name": "points", "shape": [1, 3], "datatype": "INT32", "data": [1, 2, 3]}]}),
            json!({"inputs": [{"name": "points", "shape": [3], "datatype": "FP32", "data": [1, 2, 3]}]}),
            json!({"inputs": [{"name": "points", "shape": [2, 1, 3], "datatype": "FP32", "data": [1, 2, 3, 4, 5, 6]}]}),
            json!({"inputs": [{"name": "colour", "shape": [1, 3], "datatype": "FP32", "data": [1, 2, 3]}]}),
            json!({"inputs": [{"name": "points", "shape": [1, 3], "datatype": "FP32", "data": ["a", 2, 3]}]}),
            json!({"inputs": [{"name": "points", "shape": [1, 3], "datatype": "FP32",
                               "parameters": {"binary_data_size": 1000}}]}),
            json!({"inputs": []}),
        ];
        for case in cases {
            let body = case.to_string().into_bytes();
            let result = parse_rest_request(&body, None);
            assert!(
                matches!(result, Err(ServeError::InvalidArgument(_))),
                "{case}: {result:?}"
            );
        }
        assert!(parse_rest(b"{}", Some(10)).is_err());
    }

    #[test]
    fn mutated_bodies_never_panic_the_parser() {
        use rand::{Rng, SeedableRng};
        let raw: Vec<u8> = (0..192).flat_map(|i| (i as f32).to_le_bytes()).collect();
        let head = json!({"id": "x", "inputs": [{"name": "points", "shape": [64, 3],
            "datatype": "FP32", "parameters": {"binary_data_size": raw.len()}}],
            "outputs": [{"name": "completed", "parameters": {"binary_data": true}}]})
        .to_string();
        let mut body = head.clone().into_bytes();
        body.extend_from_slice(&raw);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for _ in 0..3000 {
            let mut b = body.clone();
            for _ in 0..rng.random_range(1..8) {
                let i = rng.random_range(0..b.len());
                match rng.random_range(0..3) {
                    0 => b[i] = rng.random(),
                    1 => b.truncate(i),
                    _ => b.insert(i, rng.random()),
                }
                if b.is_empty() {
                    break;
                }
            }
            let length = rng
                .random_bool(0.5)
                .then(|| rng.random_range(0..=b.len() + 4));
            // Any outcome but a panic is fine; errors must be invalid arguments.
            if let Err(e) = parse_rest_request(&b, length.or(Some(head.len()))) {
                assert!(matches!(e, ServeError::InvalidArgument(_)), "{e}");
            }
        }
    }
}
