//! The OpenAPI 3 document of the REST API, served at `/openapi.json`. The integration tests
//! call every path it lists, so a route and its description cannot drift apart silently.

use serde_json::{Value, json};

/// Content types a completion accepts.
const CLOUD_TYPES: [&str; 6] = [
    "application/x-ply",
    "application/x-pcd",
    "text/plain",
    "text/csv",
    "application/octet-stream",
    "application/json",
];

/// The document.
pub fn document() -> Value {
    let error = json!({"$ref": "#/components/responses/Error"});
    let mut body = serde_json::Map::new();
    for t in CLOUD_TYPES {
        let schema = if t == "application/json" {
            json!({"$ref": "#/components/schemas/CompletionRequest"})
        } else {
            json!({"type": "string", "format": "binary"})
        };
        body.insert(t.to_string(), json!({ "schema": schema }));
    }
    let complete = json!({
        "summary": "Complete a partial scan",
        "parameters": [
            {"name": "timeout_ms", "in": "query", "schema": {"type": "integer", "minimum": 0}},
            {"name": "sampling", "in": "query", "schema": {"type": "string", "enum": ["fps", "random"]}},
            {"name": "seed", "in": "query", "schema": {"type": "integer", "minimum": 0}},
            {"name": "X-Request-Timeout-Ms", "in": "header", "schema": {"type": "integer"}},
            {"name": "x-request-id", "in": "header", "schema": {"type": "string"}}
        ],
        "requestBody": {"required": true, "content": body},
        "responses": {
            "200": {"description": "The completion",
                    "content": {
                        "application/json": {"schema": {"$ref": "#/components/schemas/Completion"}},
                        "application/x-ply": {"schema": {"type": "string", "format": "binary"}}}},
            "400": error, "401": error, "404": error, "413": error, "429": error,
            "503": error, "504": error
        }
    });
    let mut named = complete.clone();
    let name =
        json!({"name": "name", "in": "path", "required": true, "schema": {"type": "string"}});
    if let Some(p) = named["parameters"].as_array_mut() {
        p.insert(0, name.clone());
    }
    let name_param = json!([name]);
    let oip = oip_paths(&error);
    let text = |d: &str| json!({"200": {"description": d, "content": {"text/plain": {"schema": {"type": "string"}}}}});
    let mut doc = json!({
        "openapi": "3.0.3",
        "info": {"title": "aranet", "version": env!("CARGO_PKG_VERSION"),
                 "description": "Completion of partial 3D scans of rail-vehicle parts (ARaNet)."},
        "paths": {
            "/v1/complete": {"post": complete},
            "/v1/models/{name}/complete": {"post": named},
            "/v1/models": {"get": {"summary": "List the served models",
                "responses": {"200": {"description": "Models and load failures",
                    "content": {"application/json": {"schema": {"type": "object", "properties": {
                        "models": {"type": "array", "items": {"$ref": "#/components/schemas/Model"}},
                        "failed": {"type": "array", "items": {"type": "object"}}}}}}}, "401": error}}},
            "/v1/models/{name}": {"get": {"summary": "Describe one model", "parameters": name_param,
                "responses": {"200": {"description": "The model",
                    "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Model"}}}},
                    "401": error, "404": error}}},
            "/healthz": {"get": {"summary": "Liveness", "responses": text("alive")}},
            "/readyz": {"get": {"summary": "Readiness: models loaded, not draining",
                "responses": {"200": text("ready")["200"], "503": error}}},
            "/metrics": {"get": {"summary": "Prometheus metrics", "responses": text("text exposition")}},
            "/openapi.json": {"get": {"summary": "This document",
                "responses": {"200": {"description": "OpenAPI 3", "content": {"application/json": {}}}}}}
        },
        "components": {
            "securitySchemes": {"bearer": {"type": "http", "scheme": "bearer"}},
            "responses": {"Error": {"description": "An error",
                "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}}},
            "schemas": {
                "Point": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3},
                "Error": {"type": "object", "required": ["error"], "properties": {"error": {
                    "type": "object", "required": ["code", "message"], "properties": {
                        "code": {"type": "string", "enum": ["invalid_argument", "too_large", "not_found",
                            "overloaded", "deadline_exceeded", "unavailable", "unauthenticated", "internal"]},
                        "message": {"type": "string"}}}}},
                "CompletionRequest": {"type": "object", "required": ["points"], "properties": {
                    "points": {"type": "array", "items": {"$ref": "#/components/schemas/Point"}, "minItems": 64},
                    "reference": {"type": "array", "items": {"$ref": "#/components/schemas/Point"}},
                    "options": {"type": "object", "properties": {
                        "timeout_ms": {"type": "integer"},
                        "sampling": {"type": "string", "enum": ["fps", "random"]},
                        "seed": {"type": "integer"}}}}},
                "Model": {"type": "object", "properties": {
                    "name": {"type": "string"}, "arch": {"type": "string"}, "version": {"type": "string"},
                    "input_mode": {"type": "string", "enum": ["resample", "zero_fill"]},
                    "output_mode": {"type": "string", "enum": ["missing_region", "complete"]},
                    "input_points": {"type": "array", "items": {"type": "integer"}},
                    "output_points": {"type": "integer"}, "calibrated": {"type": "boolean"},
                    "discriminator": {"type": "boolean"}, "default": {"type": "boolean"},
                    "training_data_hash": {"type": "string", "nullable": true}}},
                "Completion": {"type": "object", "required": ["model", "version", "request_id", "points",
                        "source", "predicted", "sampling", "timing_ms", "batch_size", "quality"],
                    "properties": {
                    "model": {"type": "string"}, "version": {"type": "string"}, "request_id": {"type": "string"},
                    "points": {"type": "array", "items": {"$ref": "#/components/schemas/Point"}},
                    "source": {"type": "array", "items": {"type": "integer", "enum": [0, 1]}},
                    "predicted": {"type": "array", "items": {"$ref": "#/components/schemas/Point"}},
                    "sampling": {"type": "object", "properties": {"input_points": {"type": "integer"},
                        "model_points": {"type": "integer"}, "method": {"type": "string"}}},
                    "timing_ms": {"type": "object", "properties": {"queue": {"type": "number"},
                        "preprocess": {"type": "number"}, "inference": {"type": "number"},
                        "postprocess": {"type": "number"}, "total": {"type": "number"}}},
                    "batch_size": {"type": "integer"},
                    "quality": {"type": "object", "properties": {
                        "basis": {"type": "string", "enum": ["reference", "reference_free"]},
                        "reference": {"type": "object", "nullable": true},
                        "seam_gap": {"type": "number"}, "density_cv": {"type": "number"},
                        "missing_ratio_estimate": {"type": "number"},
                        "coarse_fine_consistency": {"type": "number"},
                        "plausibility": {"type": "number", "nullable": true},
                        "expected_gt_to_pre": {"type": "object", "nullable": true}}}}}
            }
        },
        "security": [{"bearer": []}, {}]
    });
    if let (Some(paths), Value::Object(extra)) = (doc["paths"].as_object_mut(), oip) {
        paths.extend(extra);
    }
    doc
}

/// The Open Inference Protocol v2 REST paths (`/v2/…`, see `serve::oip`).
fn oip_paths(error: &Value) -> Value {
    let name =
        json!({"name": "name", "in": "path", "required": true, "schema": {"type": "string"}});
    let version =
        json!({"name": "version", "in": "path", "required": true, "schema": {"type": "string"}});
    let ok = |d: &str| json!({"200": {"description": d, "content": {"application/json": {}}}});
    let metadata = json!({"summary": "OIP model metadata: tensors `points`, `reference` in; \
        `completed`, `source`, `predicted`, `report` out", "parameters": [name.clone()],
        "responses": {"200": ok("Model metadata")["200"], "404": error}});
    let ready = json!({"summary": "OIP model readiness", "parameters": [name.clone()],
        "responses": {"200": ok("Ready")["200"], "404": error, "503": error}});
    let infer = json!({"summary": "OIP inference (JSON tensors or the binary tensor extension)",
        "parameters": [name.clone(),
            {"name": "Inference-Header-Content-Length", "in": "header", "schema": {"type": "integer"}}],
        "requestBody": {"required": true, "content": {
            "application/json": {"schema": {"type": "object"}},
            "application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}},
        "responses": {"200": {"description": "Output tensors", "content": {
            "application/json": {"schema": {"type": "object"}},
            "application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}},
            "400": error, "401": error, "404": error, "413": error, "429": error, "503": error,
            "504": error}});
    let versioned = |op: &Value| {
        let mut op = op.clone();
        if let Some(p) = op["parameters"].as_array_mut() {
            p.insert(1, version.clone());
        }
        op
    };
    json!({
        "/v2/health/live": {"get": {"summary": "OIP liveness", "responses": ok("Live")}},
        "/v2/health/ready": {"get": {"summary": "OIP readiness",
            "responses": {"200": ok("Ready")["200"], "503": {"description": "Not ready"}}}},
        "/v2": {"get": {"summary": "OIP server metadata", "responses": ok("Server metadata")}},
        "/v2/models/{name}": {"get": metadata.clone()},
        "/v2/models/{name}/versions/{version}": {"get": versioned(&metadata)},
        "/v2/models/{name}/ready": {"get": ready.clone()},
        "/v2/models/{name}/versions/{version}/ready": {"get": versioned(&ready)},
        "/v2/models/{name}/infer": {"post": infer.clone()},
        "/v2/models/{name}/versions/{version}/infer": {"post": versioned(&infer)},
    })
}
