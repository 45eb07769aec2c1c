//! The `/v1` REST handlers: typed extractors and the translation of bodies to
//! [`CompletionRequest`]s and of [`Completion`]s to JSON or PLY; health, readiness, metrics and
//! the OpenAPI document.

use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::body::Body;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::{Extension, Json};

use super::body::{self, BodyKind};
use super::{AppState, RequestId, TIMEOUT_HEADER, openapi};
use crate::error::ServeError;
use crate::memory::Reservation;
use crate::protocol::Protocol;
use crate::service::{Call, ModelRef};
use crate::wire::{self, ErrorBody, ErrorDetail, ErrorResponse};
use aranet_core::{CompletionRequest, Limits, RequestOptions};
use aranet_geometry::cloud::PointCloud;
use aranet_geometry::io::{Format, Located, ReadLimits};

/// Liveness.
#[utoipa::path(get, path = "/healthz", summary = "Liveness",
    responses((status = 200, description = "alive", body = String, content_type = "text/plain")))]
pub(super) async fn healthz() -> &'static str {
    "ok"
}

/// Readiness.
#[utoipa::path(get, path = "/readyz", summary = "Readiness: models loaded, not draining",
    responses((status = 200, description = "ready", body = String, content_type = "text/plain"),
        (status = 503, response = ErrorResponse)))]
pub(super) async fn readyz(State(state): State<AppState>) -> Response {
    if state.service.ready() {
        "ready".into_response()
    } else {
        ServeError::Unavailable("not ready".into()).into_response()
    }
}

/// The Prometheus exposition.
#[utoipa::path(get, path = "/metrics", summary = "Prometheus metrics",
    responses((status = 200, description = "text exposition", body = String,
        content_type = "text/plain")))]
pub(super) async fn metrics(State(state): State<AppState>) -> Response {
    (
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        state.service.metrics().render(),
    )
        .into_response()
}

/// This document.
#[utoipa::path(get, path = "/openapi.json", summary = "This document",
    responses((status = 200, description = "OpenAPI 3", body = Object,
        content_type = "application/json")))]
pub(super) async fn openapi_json() -> Json<&'static utoipa::openapi::OpenApi> {
    Json(openapi::document())
}

/// The served models and the directories that failed to load.
#[utoipa::path(get, path = "/v1/models", summary = "List the served models",
    responses((status = 200, description = "Models and load failures", body = wire::ModelList),
        (status = 401, response = ErrorResponse)))]
pub(super) async fn list_models(State(state): State<AppState>) -> Json<wire::ModelList> {
    let repo = state.service.repository();
    Json(wire::ModelList {
        failed: repo.failures().iter().cloned().map(Into::into).collect(),
        models: repo.list().into_iter().map(Into::into).collect(),
    })
}

/// One served model.
#[utoipa::path(get, path = "/v1/models/{name}", summary = "Describe one model",
    params(("name" = String, Path, description = "The model")),
    responses((status = 200, description = "The model", body = wire::ModelInfo),
        (status = 401, response = ErrorResponse), (status = 404, response = ErrorResponse)))]
pub(super) async fn model_info(
    State(state): State<AppState>,
    Path(name): Path<String>,
) -> Result<Json<wire::ModelInfo>, ServeError> {
    let entry = state.service.repository().get(Some(&name), None)?;
    Ok(Json(entry.info.clone().into()))
}

/// A completion with the default model.
// Both completion routes' body (the scan) is set by `openapi::ScanBody`.
#[utoipa::path(
    post,
    path = "/v1/complete",
    summary = "Complete a partial scan",
    params(wire::RequestOptions, wire::CompletionHeaders),
    responses(wire::CompletionResponses)
)]
pub(super) async fn complete_default(
    State(state): State<AppState>,
    Extension(id): Extension<RequestId>,
    headers: HeaderMap,
    query: Result<Query<wire::RequestOptions>, QueryRejection>,
    memory: Option<Extension<Arc<Reservation>>>,
    body: Body,
) -> Result<Response, ServeError> {
    let model = ModelRef::default();
    complete(state, model, id, headers, query, memory, body).await
}

/// A completion with a named model.
#[utoipa::path(post, path = "/v1/models/{name}/complete", summary = "Complete a partial scan",
    params(("name" = String, Path, description = "The model"), wire::RequestOptions,
        wire::CompletionHeaders),
    responses(wire::CompletionResponses))]
pub(super) async fn complete_named(
    State(state): State<AppState>,
    Path(name): Path<String>,
    Extension(id): Extension<RequestId>,
    headers: HeaderMap,
    query: Result<Query<wire::RequestOptions>, QueryRejection>,
    memory: Option<Extension<Arc<Reservation>>>,
    body: Body,
) -> Result<Response, ServeError> {
    let model = ModelRef {
        name: Some(name),
        version: None,
    };
    complete(state, model, id, headers, query, memory, body).await
}

/// A completion with one version of a named model.
#[utoipa::path(post, path = "/v1/models/{name}/versions/{version}/complete",
    summary = "Complete a partial scan with one version of a model",
    params(("name" = String, Path, description = "The model"),
        ("version" = String, Path, description = "Its version"), wire::RequestOptions,
        wire::CompletionHeaders),
    responses(wire::CompletionResponses))]
pub(super) async fn complete_versioned(
    State(state): State<AppState>,
    Path((name, version)): Path<(String, String)>,
    Extension(id): Extension<RequestId>,
    headers: HeaderMap,
    query: Result<Query<wire::RequestOptions>, QueryRejection>,
    memory: Option<Extension<Arc<Reservation>>>,
    body: Body,
) -> Result<Response, ServeError> {
    let model = ModelRef {
        name: Some(name),
        version: Some(version),
    };
    complete(state, model, id, headers, query, memory, body).await
}

/// Shared body of the completion routes; `model` is the model asked for.
async fn complete(
    state: AppState,
    model: ModelRef,
    RequestId(request_id): RequestId,
    headers: HeaderMap,
    query: Result<Query<wire::RequestOptions>, QueryRejection>,
    memory: Option<Extension<Arc<Reservation>>>,
    body: Body,
) -> Result<Response, ServeError> {
    let started = Instant::now();
    let Query(query) = query.map_err(|e| ServeError::InvalidArgument(e.body_text()))?;
    let query = RequestOptions::try_from(query)?;
    let media = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("application/json")
        .to_string();
    let body = body::read(
        body,
        &headers,
        cloud_format(&media)?.map_or(BodyKind::CompletionJson, BodyKind::Cloud),
        state.service.limits(),
        memory.as_ref().map(|Extension(r)| r),
    )
    .await?;
    let answer = AnswerFormat::of(&headers);
    let call = Call {
        model,
        protocol: Protocol::Rest,
        request_id,
        timeout: header_timeout(&headers)?,
        started,
    };
    // A LAS/LAZ or E57 scan's frame (f64 origin, header fields) comes back with the answer.
    let (completion, frame) = state
        .service
        .complete(call, move |limits| parse_body(&body, &media, query, limits))
        .await?;
    let frame = frame.as_ref();
    let origin = frame.map(|f| f.origin).filter(|o| *o != [0.0; 3]);
    match answer {
        AnswerFormat::Ply => Ok((
            [(header::CONTENT_TYPE, "application/x-ply")],
            Body::from(completion.to_ply(origin)?),
        )
            .into_response()),
        AnswerFormat::Georeferenced(format) => {
            let located = match frame {
                Some(f) => f.with_points(completion.cloud()),
                None => Located::plain(completion.cloud()),
            };
            let mut bytes = Vec::new();
            aranet_geometry::io::write_located(&located, format, &mut bytes)
                .map_err(|e| ServeError::Internal(format!("cannot write the answer: {e}")))?;
            Ok((
                [(header::CONTENT_TYPE, format.media_type())],
                Body::from(bytes),
            )
                .into_response())
        }
        AnswerFormat::Json => {
            let mut wire = wire::Completion::from(completion);
            wire.origin = origin;
            Ok(Json(wire).into_response())
        }
    }
}

/// What a completion is answered in, by `Accept`: the answer format of highest quality value
/// (`q`, RFC 9110 §12.5.1; ties go to the earlier entry, `q=0` excludes), JSON when nothing we
/// write is asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum AnswerFormat {
    Json,
    Ply,
    /// LAS, LAZ or E57: written in the scan's frame when the scan was one of them.
    Georeferenced(Format),
}

impl AnswerFormat {
    fn of(headers: &HeaderMap) -> Self {
        let accept = headers
            .get(header::ACCEPT)
            .and_then(|v| v.to_str().ok())
            .unwrap_or("");
        let mut best: Option<(f32, Self)> = None;
        for range in accept.split(',') {
            let Some(format) = Self::of_media_type(range) else {
                continue;
            };
            let q = quality_value(range);
            if q > 0.0 && best.is_none_or(|(b, _)| q > b) {
                best = Some((q, format));
            }
        }
        best.map_or(Self::Json, |(_, format)| format)
    }

    /// The answer format a media range names (wildcards answer JSON).
    fn of_media_type(range: &str) -> Option<Self> {
        match essence(range).as_str() {
            "application/json" | "application/*" | "*/*" => return Some(Self::Json),
            _ => {}
        }
        match Format::from_media_type(range)? {
            Format::Ply(_) => Some(Self::Ply),
            f @ (Format::Las { .. } | Format::E57) => Some(Self::Georeferenced(f)),
            _ => None,
        }
    }
}

/// The `q` parameter of one `Accept` entry: 1 when absent, 0 when malformed (RFC 9110 allows
/// 0–1 with at most three decimals).
fn quality_value(range: &str) -> f32 {
    range
        .split(';')
        .skip(1)
        .find_map(|param| {
            let (name, value) = param.split_once('=')?;
            name.trim()
                .eq_ignore_ascii_case("q")
                .then(|| value.trim().parse::<f32>().ok())
        })
        .map_or(1.0, |q| {
            q.filter(|q| (0.0..=1.0).contains(q)).unwrap_or(0.0)
        })
}

/// The `X-Request-Timeout-Ms` header, if any.
pub(super) fn header_timeout(headers: &HeaderMap) -> Result<Option<Duration>, ServeError> {
    headers
        .get(&TIMEOUT_HEADER)
        .map(|v| {
            v.to_str()
                .ok()
                .and_then(|s| s.trim().parse::<u64>().ok())
                .map(Duration::from_millis)
                .ok_or_else(|| {
                    ServeError::InvalidArgument("X-Request-Timeout-Ms must be an integer".into())
                })
        })
        .transpose()
}

/// The essence of a media type, lower-cased (`text/CSV; charset=utf-8` → `text/csv`).
fn essence(media: &str) -> String {
    media
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase()
}

/// The cloud format of a completion body of `media`; `None` for JSON.
fn cloud_format(media: &str) -> Result<Option<Format>, ServeError> {
    match essence(media).as_str() {
        "application/json" => Ok(None),
        other => Format::from_media_type(other).map(Some).ok_or_else(|| {
            ServeError::InvalidArgument(format!("unsupported Content-Type `{media}`"))
        }),
    }
}

/// Parses a body by its media type: JSON, or a cloud file in any format `io` reads (a LAS/LAZ
/// or E57 scan relative to its origin, whose frame comes back beside the request to answer
/// in). Options of a JSON body override those of the query string.
pub(crate) fn parse_body(
    body: &[u8],
    media: &str,
    query: RequestOptions,
    limits: Limits,
) -> Result<(CompletionRequest, Option<Located>), ServeError> {
    let Some(format) = cloud_format(media)? else {
        let parsed: wire::CompletionRequest = serde_json::from_slice(body)
            .map_err(|e| ServeError::InvalidArgument(format!("invalid JSON body: {e}")))?;
        let request = CompletionRequest {
            points: parsed.points,
            reference: parsed.reference,
            options: match parsed.options {
                Some(options) => options.try_into()?,
                None => query,
            },
        };
        return Ok((request, None));
    };
    let read_limits = ReadLimits {
        max_points: limits.max_points,
        max_bytes: limits.max_body_bytes,
    };
    let Located {
        cloud,
        origin,
        frame: file_frame,
    } = aranet_geometry::io::read_located(body, format, &read_limits)?;
    let frame = file_frame.is_some().then(|| Located {
        cloud: PointCloud::default(),
        origin,
        frame: file_frame,
    });
    let request = CompletionRequest {
        points: cloud.points,
        reference: None,
        options: query,
    };
    Ok((request, frame))
}

/// An error as the REST answer: the class's status and JSON body, `Retry-After` when the
/// error says when, `Connection: close` after a body that did not arrive, `WWW-Authenticate`
/// for a refused key.
impl IntoResponse for ServeError {
    fn into_response(self) -> Response {
        let row = self.class().row();
        let status = StatusCode::from_u16(row.http).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
        let body = ErrorBody {
            error: ErrorDetail {
                code: row.code.into(),
                message: self.to_string(),
            },
        };
        let mut response = (status, Json(body)).into_response();
        let headers = response.headers_mut();
        if let Some(after) = self.retry_after() {
            headers.insert(
                header::RETRY_AFTER,
                HeaderValue::from(after.as_secs().max(1)),
            );
        }
        if matches!(self, ServeError::BodyTimeout(_)) {
            // The rest of the body is still on its way: this connection cannot carry another
            // request (HTTP/2 drops the header; its stream is simply reset).
            headers.insert(header::CONNECTION, HeaderValue::from_static("close"));
        }
        if matches!(self, ServeError::Unauthenticated(_)) {
            headers.insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        response
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn answer(accept: &str) -> AnswerFormat {
        let mut headers = HeaderMap::new();
        headers.insert(header::ACCEPT, accept.parse().unwrap());
        AnswerFormat::of(&headers)
    }

    #[test]
    fn accept_picks_the_highest_quality_value_then_the_earlier_entry() {
        assert_eq!(AnswerFormat::of(&HeaderMap::new()), AnswerFormat::Json);
        assert_eq!(answer("application/x-ply"), AnswerFormat::Ply);
        assert_eq!(
            answer("application/json, application/x-ply"),
            AnswerFormat::Json
        );
        assert_eq!(
            answer("application/x-ply, application/json"),
            AnswerFormat::Ply
        );
        assert_eq!(
            answer("application/json;q=0.5, application/x-ply;q=0.9"),
            AnswerFormat::Ply
        );
        assert_eq!(
            answer("application/x-ply;q=0.2, application/json"),
            AnswerFormat::Json
        );
        assert_eq!(
            answer("application/vnd.laszip; q=0.8, application/x-ply;Q=0.7"),
            AnswerFormat::Georeferenced(Format::Las { compressed: true })
        );
        assert_eq!(
            answer("*/*;q=0.1, application/vnd.e57"),
            AnswerFormat::Georeferenced(Format::E57)
        );
    }

    #[test]
    fn accept_skips_excluded_unknown_and_malformed_entries() {
        assert_eq!(answer("application/x-ply;q=0"), AnswerFormat::Json);
        assert_eq!(
            answer("application/x-ply;q=abc, text/csv"),
            AnswerFormat::Json
        );
        assert_eq!(answer("application/x-ply;q=2"), AnswerFormat::Json);
        assert_eq!(
            answer("image/png, application/vnd.las"),
            AnswerFormat::Georeferenced(Format::Las { compressed: false })
        );
        assert_eq!(
            answer(",,;q=, application/x-ply;level=1"),
            AnswerFormat::Ply
        );
    }
}
