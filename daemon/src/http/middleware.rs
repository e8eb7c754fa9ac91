//! The layers every request passes: bearer-token check for mutating requests (and, with
//! `protect_reads`, for reads), body size limits, a JSON body for errors that layers answer
//! bare, request counting.

use axum::body::Body;
use axum::extract::{MatchedPath, Request, State};
use axum::http::{HeaderMap, HeaderValue, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use subtle::ConstantTimeEq;

use super::AppState;
use super::error::{AppError, error_body};

/// Whether `method` changes something (and so needs the token).
fn mutating(method: &Method) -> bool {
    !matches!(*method, Method::GET | Method::HEAD | Method::OPTIONS)
}

/// The cookie the viewer keeps the token in, for what a page cannot give a header: images
/// and the event stream.
pub(super) const TOKEN_COOKIE: &str = "rigd_token";

/// What anyone may read even with `protect_reads`: the probes (an orchestrator has no
/// token) and the viewer's own files, which hold no data and ask for the token.
fn open_to_read(path: &str) -> bool {
    matches!(path, "/" | "/healthz" | "/readyz") || path.starts_with("/ui/")
}

/// The bearer token of `Authorization`.
fn bearer(headers: &HeaderMap) -> Option<&str> {
    let v = headers.get(header::AUTHORIZATION)?.to_str().ok()?;
    let (scheme, rest) = v.split_once(' ')?;
    scheme.eq_ignore_ascii_case("bearer").then(|| rest.trim())
}

/// The token of the [`TOKEN_COOKIE`] cookie, percent-decoded (the page writes it with
/// `encodeURIComponent`).
fn cookie_token(headers: &HeaderMap) -> Option<Vec<u8>> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .find_map(|c| c.trim().strip_prefix(TOKEN_COOKIE)?.strip_prefix('='))
        .and_then(percent_decode)
}

fn percent_decode(s: &str) -> Option<Vec<u8>> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = std::str::from_utf8(b.get(i + 1..i + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    Some(out)
}

/// With a token configured, every mutating request needs `Authorization: Bearer <token>`;
/// with `protect_reads`, so does every read but [`open_to_read`]'s, which may instead carry
/// the token in the [`TOKEN_COOKIE`] cookie. A cookie never authorises a change: a browser
/// attaches cookies to requests that other pages forge. The comparison takes the same time
/// wherever the tokens differ.
pub(super) async fn auth(State(st): State<AppState>, req: Request, next: Next) -> Response {
    let Some(token) = st.options().token.as_deref() else {
        return next.run(req).await;
    };
    let changes = mutating(req.method());
    let guarded = changes || (st.options().protect_reads && !open_to_read(req.uri().path()));
    if !guarded {
        return next.run(req).await;
    }
    let given = match bearer(req.headers()) {
        Some(b) => Some(b.as_bytes().to_vec()),
        None if !changes => cookie_token(req.headers()),
        None => None,
    };
    match given {
        None if changes => AppError::Unauthorized(
            "this request changes the rig's state: send Authorization: Bearer <token>",
        )
        .into_response(),
        None => AppError::Unauthorized(
            "this rig protects its reads: send Authorization: Bearer <token>",
        )
        .into_response(),
        Some(g) if bool::from(g.ct_eq(token.as_bytes())) => next.run(req).await,
        Some(_) => AppError::Unauthorized("the bearer token is wrong").into_response(),
    }
}

/// Host and port of an `Origin` (`scheme://host[:port]`), lower-cased; none for `null` or a
/// malformed value.
fn origin_authority(origin: &str) -> Option<String> {
    let (scheme, rest) = origin.split_once("://")?;
    let authority = rest.split('/').next()?;
    if authority.is_empty() || !(scheme == "http" || scheme == "https") {
        return None;
    }
    Some(authority.to_ascii_lowercase())
}

/// Whether `host` (a `Host` header: name or address, optional port) is a loopback name.
fn loopback_host(host: &str) -> bool {
    let name = if let Some(rest) = host.strip_prefix('[') {
        rest.split(']').next().unwrap_or("")
    } else {
        host.rsplit_once(':').map_or(host, |(n, _)| n)
    };
    name.eq_ignore_ascii_case("localhost")
        || name
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

/// Browsers' cross-site requests and DNS rebinding: a mutating request whose `Origin` is
/// not this server (`Host`) is refused, as is, on a loopback daemon, any request for a host
/// name that is not a loopback one. Clients that send no `Origin` (curl, robots, scripts)
/// are not affected.
pub(super) async fn same_origin(State(st): State<AppState>, req: Request, next: Next) -> Response {
    // HTTP/2 carries the host in the URI's authority instead of a Host header.
    let host = req
        .headers()
        .get(header::HOST)
        .and_then(|v| v.to_str().ok())
        .or_else(|| req.uri().authority().map(|a| a.as_str()))
        .map(str::to_ascii_lowercase);
    if st.options().loopback_hosts_only
        && let Some(h) = &host
        && !loopback_host(h)
    {
        return AppError::Forbidden {
            code: "bad_host",
            message: format!(
                "this daemon listens on loopback and answers only localhost, 127.0.0.1 or \
                 [::1], not Host {h:?}"
            ),
        }
        .into_response();
    }
    if mutating(req.method())
        && let Some(origin) = req.headers().get(header::ORIGIN)
    {
        let origin = origin.to_str().unwrap_or("");
        let same = match (origin_authority(origin), &host) {
            (Some(a), Some(h)) => a == *h,
            _ => false,
        };
        if !same {
            return AppError::Forbidden {
                code: "cross_origin",
                message: format!(
                    "a request from the page at {origin:?} may not change this rig (Host {})",
                    host.as_deref().unwrap_or("none")
                ),
            }
            .into_response();
        }
    }
    next.run(req).await
}

/// Refuses a body whose declared length passes the route's limit before reading it; bodies
/// without a length are cut by axum's `DefaultBodyLimit` as they are read.
pub(super) async fn length_limit(State(limit): State<u64>, req: Request, next: Next) -> Response {
    let declared = req
        .headers()
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok());
    if let Some(n) = declared
        && n > limit
    {
        return AppError::TooLarge(format!(
            "the request body is {n} bytes, more than the limit of {limit} bytes"
        ))
        .into_response();
    }
    next.run(req).await
}

/// Gives a JSON error body to error responses that have none (answered by a layer or by
/// axum itself: timeouts, unknown methods, body limits).
pub(super) async fn json_errors(req: Request, next: Next) -> Response {
    let resp = next.run(req).await;
    let status = resp.status();
    if !(status.is_client_error() || status.is_server_error()) {
        return resp;
    }
    let is_json = resp
        .headers()
        .get(header::CONTENT_TYPE)
        .is_some_and(|v| v.as_bytes().starts_with(b"application/json"));
    if is_json {
        return resp;
    }
    let (code, message) = match status {
        StatusCode::REQUEST_TIMEOUT => ("timeout", "the request took too long to answer"),
        StatusCode::METHOD_NOT_ALLOWED => ("method_not_allowed", "this route has no such method"),
        StatusCode::PAYLOAD_TOO_LARGE => ("too_large", "the request body is too large"),
        StatusCode::NOT_FOUND => ("no_route", "no such route"),
        s if s.is_server_error() => ("internal", "internal error"),
        _ => ("bad_request", "bad request"),
    };
    let (mut parts, _) = resp.into_parts();
    let body = serde_json::to_vec(&error_body(code, message)).expect("json");
    parts.headers.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/json"),
    );
    parts.headers.remove(header::CONTENT_LENGTH);
    Response::from_parts(parts, Body::from(body))
}

/// Counts answered requests by matched route, method and status.
pub(super) async fn count(State(st): State<AppState>, req: Request, next: Next) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map(|m| m.as_str().to_owned())
        .unwrap_or_else(|| "unmatched".to_owned());
    let method = method_label(req.method());
    let resp = next.run(req).await;
    st.metrics()
        .http_request(&route, method, resp.status().as_u16());
    resp
}

/// The metrics label of a method: the standard ones by name, any other as `other`, so that
/// clients inventing methods cannot grow the counters without bound.
fn method_label(m: &axum::http::Method) -> &'static str {
    match m.as_str() {
        "GET" => "GET",
        "HEAD" => "HEAD",
        "POST" => "POST",
        "PUT" => "PUT",
        "DELETE" => "DELETE",
        "PATCH" => "PATCH",
        "OPTIONS" => "OPTIONS",
        _ => "other",
    }
}

/// The fallback: no route has this path.
pub(super) async fn no_route(req: Request) -> AppError {
    AppError::not_found(
        "no_route",
        format!(
            "no route {} {} (see /v1/openapi.json)",
            req.method(),
            req.uri().path()
        ),
    )
}

/// The method fallback: the path exists, the method does not.
pub(super) async fn no_method(req: Request) -> Response {
    let message = format!(
        "{} is not allowed on {} (see /v1/openapi.json)",
        req.method(),
        req.uri().path()
    );
    (
        StatusCode::METHOD_NOT_ALLOWED,
        axum::Json(error_body("method_not_allowed", &message)),
    )
        .into_response()
}
