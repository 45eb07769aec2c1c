//! The HTTP transports (axum): the router and its middleware (request ids, API and admin keys),
//! the state every handler shares, and the handlers — `/v1` ([`rest`]), OIP's REST half
//! ([`oip`]), model control ([`control`]), the OpenAPI document ([`openapi`]) and the viewer
//! ([`viewer`]); request bodies are read by [`body`]. Everything else — limits, batching,
//! errors — belongs to the core.

pub mod body;
pub mod control;
pub mod oip;
pub mod openapi;
pub mod rest;
pub mod viewer;

use std::sync::Arc;

use axum::Router;
use axum::extract::{Request, State};
use axum::http::{HeaderName, HeaderValue, Version, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};

use crate::auth::Access;
use crate::error::ServeError;
use crate::service::Service;
use rest::{
    complete_default, complete_named, complete_versioned, healthz, list_models, metrics,
    model_info, openapi_json, readyz,
};

/// Request and response header carrying the request id.
pub const REQUEST_ID: HeaderName = HeaderName::from_static("x-request-id");
/// Request header carrying a deadline in milliseconds.
pub const TIMEOUT_HEADER: HeaderName = HeaderName::from_static("x-request-timeout-ms");

/// State of every handler.
#[derive(Clone)]
pub struct AppState {
    /// The core.
    pub service: Arc<Service>,
    /// Inference and admin keys (none configured = open).
    pub access: Arc<Access>,
}

/// The request id of a request, put there by the request-id middleware.
#[derive(Debug, Clone)]
pub struct RequestId(pub String);

/// The REST router: completion and model routes behind the API key check, health, readiness,
/// metrics and the OpenAPI document open.
pub fn router(state: AppState, with_metrics: bool) -> Router {
    let api = Router::new()
        .route("/v1/complete", post(complete_default))
        .route("/v1/models/{name}/complete", post(complete_named))
        .route(
            "/v1/models/{name}/versions/{version}/complete",
            post(complete_versioned),
        )
        .route("/v1/models", get(list_models))
        .route("/v1/models/{name}", get(model_info))
        .merge(oip::routes())
        .route_layer(middleware::from_fn_with_state(state.clone(), require_key))
        .merge(control::routes(state.clone()));
    let mut open = Router::new()
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .route("/openapi.json", get(openapi_json))
        .merge(oip::health_routes())
        .merge(viewer::routes());
    if with_metrics {
        open = open.route("/metrics", get(metrics));
    }
    api.merge(open)
        .layer(middleware::from_fn(request_id))
        .layer(middleware::from_fn(crate::trace::traced))
        .with_state(state)
}

/// The router of the separate ops listener: metrics, liveness and readiness, always plain
/// HTTP so that Prometheus and probes need neither a certificate nor a key.
pub fn ops_router(state: AppState) -> Router {
    Router::new()
        .route("/metrics", get(metrics))
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .with_state(state)
}

/// Takes `x-request-id` from the request (or makes one), records it in the request span, and
/// echoes it on the response.
async fn request_id(mut req: Request, next: Next) -> Response {
    let id = req
        .headers()
        .get(&REQUEST_ID)
        .and_then(|v| v.to_str().ok())
        .filter(|v| !v.is_empty() && v.len() <= 128)
        .map_or_else(crate::new_request_id, str::to_string);
    req.extensions_mut().insert(RequestId(id.clone()));
    tracing::Span::current().record("request_id", id.as_str());
    let mut response = next.run(req).await;
    if let Ok(v) = HeaderValue::from_str(&id) {
        response.headers_mut().insert(REQUEST_ID, v);
    }
    response
}

/// Refuses the request with 401 when inference keys are configured and it carries none of them
/// (nor an admin key).
async fn require_key(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let admitted = state.access.admits_inference(authorization(&req));
    admit(admitted, crate::error::NO_API_KEY, req, next).await
}

/// Refuses a model-control call with 401 unless it carries an admin key (any key, once keys
/// are configured: see [`Access::admits_control`]).
pub async fn require_admin(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let admitted = state.access.admits_control(authorization(&req));
    admit(admitted, crate::error::NO_ADMIN_KEY, req, next).await
}

fn authorization(req: &Request) -> Option<&str> {
    req.headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
}

/// Runs an admitted request; answers another with `refusal`. The body of a refused request is
/// never read, so an HTTP/1 connection is closed after the answer (`Connection: close`) rather
/// than left with unread bytes for the client's next request.
async fn admit(admitted: bool, refusal: ServeError, req: Request, next: Next) -> Response {
    if admitted {
        return next.run(req).await;
    }
    let mut response = refusal.into_response();
    if req.version() <= Version::HTTP_11 {
        response
            .headers_mut()
            .insert(header::CONNECTION, HeaderValue::from_static("close"));
    }
    response
}
