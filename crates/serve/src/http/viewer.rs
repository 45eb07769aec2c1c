//! The web viewer at `/`: a page that sends a scan file to the REST API and draws the answer in
//! 3D (three.js), with its quality block and timings (docs/api.md, "Viewer"). Its files are
//! compiled into the binary, three.js among them (vendored from the npm registry with its
//! licence, `crates/serve/assets/three/`), so the page fetches nothing from another host. The
//! API reference at `/docs` is Swagger UI over `/openapi.json`, vendored the same way
//! (`crates/serve/assets/swagger-ui/`, swagger-ui-dist from the npm registry).

use axum::Router;
use axum::extract::Path;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;

/// One embedded file: its path under `/assets/`, media type and bytes.
struct Asset {
    path: &'static str,
    media_type: &'static str,
    bytes: &'static [u8],
}

macro_rules! asset {
    ($path:literal, $media_type:expr) => {
        Asset {
            path: $path,
            media_type: $media_type,
            bytes: include_bytes!(concat!("../../assets/", $path)),
        }
    };
}

const JS: &str = "text/javascript; charset=utf-8";

/// The files the page loads.
static ASSETS: &[Asset] = &[
    asset!("viewer/viewer.js", JS),
    asset!("viewer/viewer.css", "text/css; charset=utf-8"),
    asset!("three/three.module.js", JS),
    asset!("three/three.core.js", JS),
    asset!("three/OrbitControls.js", JS),
    asset!("three/LICENSE", "text/plain; charset=utf-8"),
    asset!("swagger-ui/swagger-ui-bundle.js", JS),
    asset!("swagger-ui/swagger-ui.css", "text/css; charset=utf-8"),
    asset!("swagger-ui/docs.js", JS),
    asset!("swagger-ui/LICENSE", "text/plain; charset=utf-8"),
    asset!("swagger-ui/NOTICE", "text/plain; charset=utf-8"),
];

/// The viewer's page.
const INDEX: &str = include_str!("../../assets/viewer/index.html");

/// The API reference's page.
const DOCS: &str = include_str!("../../assets/swagger-ui/docs.html");

/// The pages' routes: the viewer at `/`, the API reference at `/docs` and their `/assets/…`,
/// open like the health routes (the viewer asks for an API key itself when the server needs
/// one; `/openapi.json` is open too).
pub(crate) fn routes<S: Clone + Send + Sync + 'static>() -> Router<S> {
    Router::new()
        .route("/", get(|| page(INDEX)))
        .route("/docs", get(|| page(DOCS)))
        .route("/assets/{*path}", get(asset))
}

async fn page(html: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        html,
    )
        .into_response()
}

async fn asset(Path(path): Path<String>) -> Response {
    match ASSETS.iter().find(|a| a.path == path) {
        Some(a) => (
            [
                (header::CONTENT_TYPE, a.media_type),
                (header::CACHE_CONTROL, "public, max-age=3600"),
            ],
            a.bytes,
        )
            .into_response(),
        None => (StatusCode::NOT_FOUND, format!("no asset {path}\n")).into_response(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_file_the_page_and_its_modules_name_is_embedded() {
        let named = |text: &str| -> Vec<String> {
            text.split(['"', '\''])
                .filter(|s| s.starts_with("/assets/"))
                .map(|s| s.trim_start_matches("/assets/").to_string())
                .collect()
        };
        let mut wanted = named(INDEX);
        wanted.extend(named(DOCS));
        for a in ASSETS.iter().filter(|a| a.media_type == JS) {
            wanted.extend(named(std::str::from_utf8(a.bytes).unwrap()));
        }
        // three.module.js imports its core relatively.
        wanted.push("three/three.core.js".into());
        assert!(wanted.len() >= 8, "{wanted:?}");
        // Neither page names another host.
        for html in [INDEX, DOCS] {
            assert!(
                !html.contains("http://") && !html.contains("https://"),
                "{html}"
            );
        }
        for w in wanted {
            assert!(ASSETS.iter().any(|a| a.path == w), "{w} is not embedded");
        }
    }
}
