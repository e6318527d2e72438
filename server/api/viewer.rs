//! The Rerun 0.36.3 web viewer, served same-origin at `/viewer/` (issue "Keep, view and
//! share"): the files of `re_web_viewer_server` 0.36.3 from crates.io, embedded in the binary,
//! so a recording opens in the browser without installing anything and without network
//! access. The version is locked (`=0.36.3` in `Cargo.toml`) to the SDK that writes the
//! recordings.
//!
//! | path | file | type |
//! |---|---|---|
//! | `/viewer/` | `index.html` | `text/html` (needs a credential when a token is in force) |
//! | `/viewer/re_viewer.js` | the wasm-bindgen glue | `text/javascript` |
//! | `/viewer/re_viewer_bg.wasm` | the viewer | `application/wasm` |
//! | `/viewer/favicon.ico`, `/viewer/apple-touch-icon.png` | icons | images |
//!
//! Anything else under `/viewer/` is 404 (no file system behind it, so no traversal). The
//! script and the wasm are public like the page's own script: they are Rerun's code, not a
//! user's data. A recording is opened with `/viewer/?url=<absolute URL ending in .rrd>`
//! (the viewer accepts only absolute http(s) URLs whose path ends in `.rrd`, hence the
//! recordings' `/api/recordings/{id}.rrd` form); with a token in force, the page takes both
//! links signed from the result (`viewer_signed_url`, `recording_signed_url`).

use std::sync::OnceLock;

use axum::body::Body;
use axum::extract::Path;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Redirect, Response};
use re_web_viewer_server::WebViewerData;

use super::error::ApiError;

/// The embedded files, loaded once.
fn data() -> Result<&'static WebViewerData, ApiError> {
    static DATA: OnceLock<Result<WebViewerData, String>> = OnceLock::new();
    DATA.get_or_init(|| WebViewerData::load(None).map_err(|e| e.to_string()))
        .as_ref()
        .map_err(|e| ApiError::Internal(format!("the embedded Rerun web viewer could not be loaded: {e}")))
}

fn file(bytes: &'static [u8], content_type: &'static str, cache: &'static str) -> Response {
    let mut r = (StatusCode::OK, Body::from(bytes)).into_response();
    let h = r.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static(cache));
    r
}

/// `GET /viewer/`: the viewer's page.
pub(super) async fn index() -> Result<Response, ApiError> {
    Ok(file(data()?.index_html(), "text/html; charset=utf-8", "no-cache"))
}

/// `GET /viewer`: to `/viewer/` (the page loads its files relative to it), query kept.
pub(super) async fn bare(uri: axum::http::Uri) -> Redirect {
    match uri.query() {
        Some(q) => Redirect::permanent(&format!("/viewer/?{q}")),
        None => Redirect::permanent("/viewer/"),
    }
}

/// `GET /viewer/{file}`: one of the viewer's files, else 404 (its page only at `/viewer/`,
/// behind the credential check).
pub(super) async fn asset(Path(name): Path<String>) -> Result<Response, ApiError> {
    let d = data()?;
    // The wasm and the script change only with the crate version (locked): cache for a day.
    const LONG: &str = "public, max-age=86400";
    Ok(match name.as_str() {
        "re_viewer.js" => file(d.viewer_js(), "text/javascript; charset=utf-8", LONG),
        "re_viewer_bg.wasm" => file(d.viewer_wasm(), "application/wasm", LONG),
        "favicon.ico" => file(d.favicon(), "image/x-icon", LONG),
        "apple-touch-icon.png" => file(d.apple_touch_icon(), "image/png", LONG),
        _ => return Err(ApiError::not_found(format!("viewer file {name}"))),
    })
}
