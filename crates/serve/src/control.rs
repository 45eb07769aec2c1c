//! Model control over the wire: Triton's repository extension — `POST /v2/repository/index`,
//! `…/models/{name}/load` and `…/unload` on REST, `RepositoryIndex`, `RepositoryModelLoad` and
//! `RepositoryModelUnload` of `inference.GRPCInferenceService` on gRPC — behind the admin key
//! (D-serve-15). The work itself is the repository's ([`crate::repository::ModelRepository`]).

use std::sync::Arc;

use axum::body::Bytes;
use axum::extract::{Path, State};
use axum::middleware;
use axum::response::{IntoResponse, Response};
use axum::routing::post;
use axum::{Json, Router};
use serde::de::DeserializeOwned;
use tonic::Status;
use tonic::metadata::MetadataMap;

use super::auth::Access;
use super::error::{NO_ADMIN_KEY, ServeError};
use super::oip::{oip_error, pb};
use super::rest::{AppState, require_admin};
use super::service::Service;
use super::wire::{self, ErrorResponse, OipErrorResponse};

/// The repository routes, behind the admin key check.
pub fn routes(state: AppState) -> Router<AppState> {
    Router::new()
        .route("/v2/repository/index", post(index))
        .route("/v2/repository/models/{name}/load", post(load))
        .route("/v2/repository/models/{name}/unload", post(unload))
        .route_layer(middleware::from_fn_with_state(state, require_admin))
}

/// A JSON body that may be empty (an empty body is the type's default).
fn json_or_default<T: DeserializeOwned + Default>(body: &[u8]) -> Result<T, ServeError> {
    if body.iter().all(u8::is_ascii_whitespace) {
        return Ok(T::default());
    }
    serde_json::from_slice(body)
        .map_err(|e| ServeError::InvalidArgument(format!("invalid repository request: {e}")))
}

/// Refuses load and unload parameters we cannot honour: overriding a model's configuration or
/// files (Triton's `config` and `file:…`). `unload_dependents` is accepted: no model has
/// dependents.
fn check_parameters<'a>(keys: impl IntoIterator<Item = &'a String>) -> Result<(), ServeError> {
    match keys.into_iter().find(|k| k.as_str() != "unload_dependents") {
        Some(key) => Err(ServeError::InvalidArgument(format!(
            "the parameter `{key}` is not supported: a model is loaded from its directory as it \
             is (overriding its configuration or files is not offered)"
        ))),
        None => Ok(()),
    }
}

#[utoipa::path(post, path = "/v2/repository/index",
    summary = "Repository index: every model directory and served model with its state",
    request_body(content = wire::RepositoryIndexRequest, description = "An empty body is `{}`"),
    responses((status = 200, description = "The index", body = Vec<wire::RepositoryIndexEntry>),
        (status = 400, response = OipErrorResponse), (status = 401, response = ErrorResponse)))]
async fn index(State(state): State<AppState>, body: Bytes) -> Response {
    let request: wire::RepositoryIndexRequest = match json_or_default(&body) {
        Ok(r) => r,
        Err(e) => return oip_error(e),
    };
    match state.service.index(request.ready).await {
        Ok(rows) => Json(
            rows.into_iter()
                .map(wire::RepositoryIndexEntry::from)
                .collect::<Vec<_>>(),
        )
        .into_response(),
        Err(e) => oip_error(e),
    }
}

#[utoipa::path(post, path = "/v2/repository/models/{name}/load",
    summary = "Load or reload a model from its directory (explicit model control); the old version serves until the new one is warm",
    params(("name" = String, Path, description = "The model (its directory's name)")),
    request_body(content = wire::RepositoryModelRequest, description = "An empty body is `{}`"),
    responses((status = 200, description = "Loaded and serving"),
        (status = 400, response = OipErrorResponse), (status = 401, response = ErrorResponse),
        (status = 404, response = OipErrorResponse), (status = 503, response = OipErrorResponse)))]
async fn load(State(state): State<AppState>, Path(name): Path<String>, body: Bytes) -> Response {
    change(&state, name, &body, true).await
}

#[utoipa::path(post, path = "/v2/repository/models/{name}/unload",
    summary = "Unload a model (explicit model control); requests that hold it finish on it",
    params(("name" = String, Path, description = "The model (its directory's name)")),
    request_body(content = wire::RepositoryModelRequest, description = "An empty body is `{}`"),
    responses((status = 200, description = "No longer served"),
        (status = 400, response = OipErrorResponse), (status = 401, response = ErrorResponse),
        (status = 404, response = OipErrorResponse), (status = 503, response = OipErrorResponse)))]
async fn unload(State(state): State<AppState>, Path(name): Path<String>, body: Bytes) -> Response {
    change(&state, name, &body, false).await
}

/// A load (`load`) or unload with its body checked; 200 with no body once done.
async fn change(state: &AppState, name: String, body: &[u8], load: bool) -> Response {
    let outcome = async {
        let request: wire::RepositoryModelRequest = json_or_default(body)?;
        check_parameters(request.parameters.keys())?;
        if load {
            state.service.load_model(name).await
        } else {
            state.service.unload_model(name).await
        }
    };
    match outcome.await {
        Ok(()) => ().into_response(),
        Err(e) => oip_error(e),
    }
}

/// The admin key check of the gRPC repository calls (the service's interceptor admits any
/// inference key).
fn authorize_grpc(access: &Access, metadata: &MetadataMap) -> Result<(), Status> {
    let presented = metadata.get("authorization").and_then(|v| v.to_str().ok());
    if access.admits_control(presented) {
        Ok(())
    } else {
        Err(NO_ADMIN_KEY.into())
    }
}

/// `RepositoryIndex`.
pub async fn grpc_index(
    service: &Arc<Service>,
    access: &Access,
    metadata: &MetadataMap,
    request: pb::RepositoryIndexRequest,
) -> Result<pb::RepositoryIndexResponse, Status> {
    authorize_grpc(access, metadata)?;
    let rows = service.index(request.ready).await?;
    Ok(pb::RepositoryIndexResponse {
        models: rows
            .into_iter()
            .map(|r| pb::repository_index_response::ModelIndex {
                name: r.name,
                version: r.version.unwrap_or_default(),
                state: r.state.as_str().into(),
                reason: r.reason.unwrap_or_default(),
            })
            .collect(),
    })
}

/// A load or unload request of gRPC: the model and the names of its parameters.
pub trait RepositoryChange {
    /// The model's name and the parameters' names.
    fn into_parts(self) -> (String, Vec<String>);
}

impl RepositoryChange for pb::RepositoryModelLoadRequest {
    fn into_parts(self) -> (String, Vec<String>) {
        (self.model_name, self.parameters.into_keys().collect())
    }
}

impl RepositoryChange for pb::RepositoryModelUnloadRequest {
    fn into_parts(self) -> (String, Vec<String>) {
        (self.model_name, self.parameters.into_keys().collect())
    }
}

/// `RepositoryModelLoad` (`load`) and `RepositoryModelUnload`.
pub async fn grpc_change(
    service: &Arc<Service>,
    access: &Access,
    request: tonic::Request<impl RepositoryChange>,
    load: bool,
) -> Result<(), Status> {
    authorize_grpc(access, request.metadata())?;
    let (name, parameters) = request.into_inner().into_parts();
    check_parameters(&parameters)?;
    if load {
        service.load_model(name).await?;
    } else {
        service.unload_model(name).await?;
    }
    Ok(())
}
