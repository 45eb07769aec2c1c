//! The HTTP transports (axum): the router and its middleware (request ids, API and admin keys),
//! the state every handler shares, and the handlers — `/v1` ([`rest`]), OIP's REST half
//! ([`oip`]), model control ([`control`]), the OpenAPI document ([`openapi`]) and the viewer
//! ([`viewer`]); request bodies are read by [`body`]. Everything else — limits, batching,
//! errors — belongs to the core.

pub(crate) mod body;
pub(crate) mod control;
pub(crate) mod oip;
pub(crate) mod openapi;
pub(crate) mod rest;
pub(crate) mod viewer;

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
pub(crate) const REQUEST_ID: HeaderName = HeaderName::from_static("x-request-id");
/// Request header carrying a deadline in milliseconds.
pub(crate) const TIMEOUT_HEADER: HeaderName = HeaderName::from_static("x-request-timeout-ms");

/// State of every handler.
#[derive(Clone)]
pub(crate) struct AppState {
    /// The core.
    pub service: Arc<Service>,
    /// Inference and admin keys (none configured = open).
    pub access: Arc<Access>,
}

/// The request id of a request, put there by the request-id middleware.
#[derive(Debug, Clone)]
pub(crate) struct RequestId(pub String);

/// The REST router: completion and model routes behind the API key check, health, readiness,
/// metrics and the OpenAPI document open.
pub(crate) fn router(state: AppState, with_metrics: bool) -> Router {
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
pub(crate) fn ops_router(state: AppState) -> Router {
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
pub(crate) async fn require_admin(
    State(state): State<AppState>,
    req: Request,
    next: Next,
) -> Response {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ModelControl;
    use crate::testing::{keyed_access, line_scan, text_service, write_model};
    use axum::body::{Body, to_bytes};
    use axum::http::{HeaderMap, StatusCode};
    use serde_json::{Value, json};
    use std::time::Duration;
    use tower::ServiceExt;

    /// The router over an echo model `echo`, with inference key `infer` and admin key `admin`.
    fn app(root: &std::path::Path) -> Router {
        write_model(root, "echo", "echo 1");
        router_over(text_service(root, ModelControl::Explicit))
    }

    /// The router over `service`, with inference key `infer` and admin key `admin`.
    fn router_over(service: Arc<Service>) -> Router {
        router(
            AppState {
                service,
                access: Arc::new(keyed_access()),
            },
            true,
        )
    }

    /// Sends one request through the router: status, headers and the body as JSON (or text).
    async fn send(
        app: &Router,
        method: &str,
        path: &str,
        key: Option<&str>,
        body: Option<Value>,
    ) -> (StatusCode, HeaderMap, Value) {
        let mut request = Request::builder().method(method).uri(path);
        if let Some(key) = key {
            request = request.header(header::AUTHORIZATION, format!("Bearer {key}"));
        }
        let request = match body {
            Some(b) => request
                .header(header::CONTENT_TYPE, "application/json")
                .body(Body::from(b.to_string())),
            None => request.body(Body::empty()),
        }
        .unwrap();
        let response = app.clone().oneshot(request).await.unwrap();
        let (parts, body) = response.into_parts();
        let bytes = to_bytes(body, 1 << 24).await.unwrap();
        let value = serde_json::from_slice(&bytes)
            .unwrap_or_else(|_| Value::String(String::from_utf8_lossy(&bytes).into_owned()));
        (parts.status, parts.headers, value)
    }

    fn scan() -> Value {
        json!({ "points": line_scan() })
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn keys_guard_the_routes_and_answers_come_back_in_process() {
        let root = tempfile::tempdir().unwrap();
        let app = app(root.path());
        let (status, _, body) = send(&app, "GET", "/healthz", None, None).await;
        assert_eq!((status, body), (StatusCode::OK, json!("ok")));
        let (status, _, body) = send(&app, "GET", "/v1/models", None, None).await;
        assert_eq!(status, StatusCode::UNAUTHORIZED, "{body}");
        let (status, _, body) = send(&app, "GET", "/v1/models", Some("infer"), None).await;
        assert_eq!(status, StatusCode::OK);
        assert_eq!(body["models"][0]["name"], "echo", "{body}");
        // A completion: every point sent comes back as observed, the echo's one point after.
        let (status, headers, body) =
            send(&app, "POST", "/v1/complete", Some("admin"), Some(scan())).await;
        assert_eq!(status, StatusCode::OK, "{body}");
        assert_eq!(body["model"], "echo");
        assert_eq!(
            body["source"].as_array().unwrap().len(),
            body["points"].as_array().unwrap().len()
        );
        assert!(body["points"].as_array().unwrap().len() >= 100, "{body}");
        assert!(headers.contains_key(&REQUEST_ID));
        let (status, _, body) = send(
            &app,
            "POST",
            "/v1/complete",
            Some("infer"),
            Some(json!({"points": []})),
        )
        .await;
        assert_eq!(status, StatusCode::BAD_REQUEST, "{body}");
    }

    /// Triton's statistics count what the version answered and how long each phase took.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_statistics_count_answers_failures_and_inference_calls() {
        let root = tempfile::tempdir().unwrap();
        let app = app(root.path());
        let stats = |path: &'static str| {
            let app = app.clone();
            async move { send(&app, "GET", path, Some("infer"), None).await }
        };
        let (status, _, before) = stats("/v2/models/echo/stats").await;
        assert_eq!(status, StatusCode::OK, "{before}");
        assert_eq!(before["model_stats"][0]["inference_count"], 0, "{before}");
        assert_eq!(before["model_stats"][0]["last_inference"], 0);
        for _ in 0..2 {
            let (status, _, body) =
                send(&app, "POST", "/v1/complete", Some("infer"), Some(scan())).await;
            assert_eq!(status, StatusCode::OK, "{body}");
        }
        let few = json!({ "points": line_scan()[..3] });
        let (status, _, _) = send(&app, "POST", "/v1/complete", Some("infer"), Some(few)).await;
        assert_eq!(status, StatusCode::BAD_REQUEST);
        let (status, _, after) = stats("/v2/models/echo/stats").await;
        assert_eq!(status, StatusCode::OK);
        let m = &after["model_stats"][0];
        assert_eq!(
            (m["name"].as_str(), m["version"].as_str()),
            (Some("echo"), Some("1"))
        );
        assert_eq!(m["inference_count"], 2, "{m}");
        assert_eq!(m["execution_count"], 2, "batches of one: {m}");
        assert!(
            m["last_inference"].as_u64().unwrap() > 1_600_000_000_000,
            "{m}"
        );
        let s = &m["inference_stats"];
        assert_eq!(s["success"]["count"], 2, "{s}");
        assert_eq!(s["fail"]["count"], 1, "the scan of three points: {s}");
        assert!(s["success"]["ns"].as_u64().unwrap() > 0, "{s}");
        for phase in ["queue", "compute_input", "compute_infer", "compute_output"] {
            assert_eq!(s[phase]["count"], 2, "{phase}: {s}");
        }
        let (_, _, all) = stats("/v2/models/stats").await;
        assert_eq!(all["model_stats"].as_array().unwrap().len(), 1, "{all}");
        assert_eq!(all["model_stats"][0], *m);
        let (status, _, versioned) = stats("/v2/models/echo/versions/1/stats").await;
        assert_eq!((status, &versioned["model_stats"][0]), (StatusCode::OK, m));
        let (status, _, _) = stats("/v2/models/absent/stats").await;
        assert_eq!(status, StatusCode::NOT_FOUND);
    }

    /// Triton's model configuration says what the batcher does, in Triton's terms.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_model_configuration_is_tritons_form_of_the_batcher() {
        let root = tempfile::tempdir().unwrap();
        let app = app(root.path());
        let (status, _, config) =
            send(&app, "GET", "/v2/models/echo/config", Some("infer"), None).await;
        assert_eq!(status, StatusCode::OK, "{config}");
        assert_eq!(config["name"], "echo");
        assert_eq!(
            config["max_batch_size"], 0,
            "no batch dimension in the tensors"
        );
        assert_eq!(config["input"][0]["name"], "points");
        assert_eq!(config["input"][0]["data_type"], "TYPE_FP32");
        assert_eq!(config["input"][0]["dims"], json!([-1, 3]));
        assert_eq!(
            config["input"][1]["optional"], true,
            "reference is optional"
        );
        let outputs: Vec<&str> = config["output"]
            .as_array()
            .unwrap()
            .iter()
            .map(|o| o["name"].as_str().unwrap())
            .collect();
        assert_eq!(outputs, ["completed", "source", "predicted", "report"]);
        assert_eq!(config["output"][3]["data_type"], "TYPE_STRING");
        // testing::text_service: one worker, batches of one, four requests queued, no delay.
        assert_eq!(config["instance_group"][0]["count"], 1);
        assert_eq!(config["instance_group"][0]["kind"], "KIND_CPU");
        let batching = &config["dynamic_batching"];
        assert_eq!(batching["max_queue_delay_microseconds"], 0);
        assert_eq!(batching["priority_levels"], 1);
        assert_eq!(batching["default_queue_policy"]["max_queue_size"], 4);
        assert_eq!(
            config["parameters"]["aranet_max_batch"]["string_value"],
            "1"
        );
        assert_eq!(config["parameters"]["aranet_version"]["string_value"], "1");
        let (status, _, versioned) = send(
            &app,
            "GET",
            "/v2/models/echo/versions/1/config",
            Some("infer"),
            None,
        )
        .await;
        assert_eq!((status, &versioned), (StatusCode::OK, &config));
        let (status, _, body) =
            send(&app, "GET", "/v2/models/absent/config", Some("infer"), None).await;
        assert_eq!(status, StatusCode::NOT_FOUND, "{body}");
        let (status, _, _) = send(&app, "GET", "/v2/models/echo/config", None, None).await;
        assert_eq!(status, StatusCode::UNAUTHORIZED);
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn model_control_needs_the_admin_key_and_refuses_overrides() {
        let root = tempfile::tempdir().unwrap();
        let app = app(root.path());
        let index = "/v2/repository/index";
        let (status, _, _) = send(&app, "POST", index, Some("infer"), None).await;
        assert_eq!(
            status,
            StatusCode::UNAUTHORIZED,
            "an inference key controls nothing"
        );
        let (status, _, body) = send(&app, "POST", index, Some("admin"), None).await;
        assert_eq!(status, StatusCode::OK);
        assert_eq!(body[0]["name"], "echo", "{body}");
        let unload = "/v2/repository/models/echo/unload";
        let overriding = json!({"parameters": {"config": "{}"}});
        let (status, _, body) = send(&app, "POST", unload, Some("admin"), Some(overriding)).await;
        assert_eq!(status, StatusCode::BAD_REQUEST);
        assert!(
            body["error"].as_str().unwrap().contains("`config`"),
            "{body}"
        );
        let (status, _, body) = send(&app, "POST", unload, Some("admin"), None).await;
        assert_eq!(status, StatusCode::OK, "{body}");
        let (status, _, _) = send(&app, "GET", "/v1/models/echo", Some("infer"), None).await;
        assert_eq!(status, StatusCode::NOT_FOUND);
        let load = "/v2/repository/models/echo/load";
        let (status, _, body) = send(&app, "POST", load, Some("admin"), None).await;
        assert_eq!(status, StatusCode::OK, "{body}");
        let (status, _, _) = send(&app, "GET", "/v1/models/echo", Some("infer"), None).await;
        assert_eq!(status, StatusCode::OK);
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 4)]
    async fn a_higher_priority_overtakes_the_queue_and_an_unknown_level_is_refused() {
        use crate::priority::{Level, Priorities};
        let root = tempfile::tempdir().unwrap();
        // One worker, 300 ms per forward: what arrives while it runs waits in the queue.
        write_model(root.path(), "slow", "slow 1 slow");
        let level = Level {
            max_queue: 4,
            timeout: None,
        };
        let priorities = Priorities {
            levels: vec![level, level],
            default_level: 2,
            aging: None,
        };
        let app = router_over(crate::testing::text_service_with(
            root.path(),
            ModelControl::None,
            priorities,
        ));
        let order = Arc::new(std::sync::Mutex::new(Vec::new()));
        let mut tasks = Vec::new();
        // The first takes the worker; two more at the default level wait; then one at level 1.
        for (name, priority) in [
            ("busy", None),
            ("low-1", None),
            ("low-2", None),
            ("high", Some(1)),
        ] {
            let (app, order) = (app.clone(), Arc::clone(&order));
            let mut body = scan();
            if let Some(p) = priority {
                body["options"] = json!({ "priority": p });
            }
            tasks.push(tokio::spawn(async move {
                let (status, _, answer) =
                    send(&app, "POST", "/v1/complete", Some("infer"), Some(body)).await;
                assert_eq!(status, StatusCode::OK, "{name}: {answer}");
                order.lock().unwrap().push(name);
            }));
            tokio::time::sleep(Duration::from_millis(60)).await;
        }
        for t in tasks {
            t.await.unwrap();
        }
        assert_eq!(
            *order.lock().unwrap(),
            ["busy", "high", "low-1", "low-2"],
            "level 1 is taken before the older level-2 requests"
        );
        let mut body = scan();
        body["options"] = json!({ "priority": 3 });
        let (status, _, answer) =
            send(&app, "POST", "/v1/complete", Some("infer"), Some(body)).await;
        assert_eq!(status, StatusCode::BAD_REQUEST, "{answer}");
        assert_eq!(answer["error"]["code"], "invalid_argument", "{answer}");
        let message = answer["error"]["message"].as_str().unwrap();
        assert!(message.contains("levels 1 to 2"), "{answer}");
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_draining_service_refuses_new_work_with_503_and_health_says_so() {
        let root = tempfile::tempdir().unwrap();
        write_model(root.path(), "echo", "echo 1");
        let service = text_service(root.path(), ModelControl::None);
        let app = router_over(Arc::clone(&service));
        let (status, _, _) = send(&app, "POST", "/v1/complete", Some("infer"), Some(scan())).await;
        assert_eq!(status, StatusCode::OK);
        service.drain();
        let (status, headers, body) =
            send(&app, "POST", "/v1/complete", Some("infer"), Some(scan())).await;
        assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE, "{body}");
        assert_eq!(body["error"]["code"], "unavailable", "{body}");
        assert!(headers.contains_key(&REQUEST_ID));
        let (status, _, _) = send(&app, "GET", "/readyz", None, None).await;
        assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE);
    }
}
