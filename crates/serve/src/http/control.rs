//! Model control on REST: Triton's repository extension — `POST /v2/repository/index`,
//! `…/models/{name}/load` and `…/unload` — behind the admin key (D-serve-15); gRPC's calls are
//! [`crate::grpc::control`]'s. The work itself is the repository's
//! ([`crate::repository::ModelRepository`]).

use axum::body::Bytes;
use axum::extract::{Path, State};
use axum::middleware;
use axum::response::{IntoResponse, Response};
use axum::routing::post;
use axum::{Json, Router};
use serde::de::DeserializeOwned;

use super::oip::oip_error;
use super::{AppState, require_admin};
use crate::error::ServeError;
use crate::wire::{self, ErrorResponse, OipErrorResponse};

/// The repository routes, behind the admin key check.
pub(crate) fn routes(state: AppState) -> Router<AppState> {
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
        (state.service)
            .change_model(name, request.parameters.keys(), load)
            .await
    };
    match outcome.await {
        Ok(()) => ().into_response(),
        Err(e) => oip_error(e),
    }
}
