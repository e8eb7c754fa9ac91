//! `POST /v1/captures`, `GET /v1/captures`, `GET` and `DELETE /v1/captures/{id}`, and the
//! JSON view of a capture (its `meta.json` with links to its files).

use std::collections::BTreeMap;

use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::{PathRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};

use super::error::blocking;
use super::lookup::{capture_id, get_meta};
use super::{AppError, AppState};
use crate::record::{CaptureRequest, CaptureState, RequestError, Trigger, validate_tag};
use crate::store::{CaptureId, CaptureMeta, Cursor, ListQuery, MAX_LIST_LIMIT, Timestamp};

/// A capture as the API shows it: everything in its `meta.json`, and links.
#[derive(Serialize)]
pub(super) struct CaptureView<'a> {
    #[serde(flatten)]
    meta: &'a CaptureMeta,
    links: BTreeMap<&'static str, String>,
}

/// The URL of capture `id`.
pub(super) fn capture_url(id: &CaptureId) -> String {
    format!("/v1/captures/{id}")
}

impl<'a> CaptureView<'a> {
    pub(super) fn new(meta: &'a CaptureMeta) -> CaptureView<'a> {
        let base = capture_url(&meta.id);
        let mut links = BTreeMap::new();
        links.insert("self", base.clone());
        links.insert("meta", format!("{base}/meta.json"));
        let has = |f: &str| meta.files.iter().any(|x| x == f);
        if has("normal.npy") {
            links.insert("normal_npy", format!("{base}/normal.npy"));
        }
        if has("normal.png") {
            links.insert("normal_png", format!("{base}/normal.png"));
        }
        if has("mask.png") {
            links.insert("mask", format!("{base}/mask.png"));
        }
        if has(crate::store::DEPTH_NPY) {
            links.insert("depth_npy", format!("{base}/depth.npy"));
        }
        if has(crate::store::MESH_PLY) {
            links.insert("mesh_ply", format!("{base}/mesh.ply"));
        }
        if has(rig_diligent::rig_model::FILE) {
            links.insert("rig_model", format!("{base}/rig_model.json"));
        }
        for (_, name, link) in super::inspection::ROUTES {
            if has(name) {
                links.insert(link, format!("{base}/{name}"));
            }
        }
        for view in super::exr::VIEWS {
            if has(view.source) {
                links.insert(view.link, format!("{base}/{}", view.file));
            }
        }
        if has(crate::store::NORMAL_NPY) {
            links.insert("relight", format!("{base}/relight.png"));
        }
        if meta.stack.is_some() {
            links.insert("frames", format!("{base}/frames/{{k}}.png"));
            links.insert("archive", format!("{base}/archive.tar"));
            links.insert("rti", format!("{base}/rti.tar"));
        }
        if has(crate::store::GROUND_TRUTH_NPY) {
            links.insert("ground_truth", format!("{base}/ground-truth/normal.npy"));
        }
        if has(crate::store::GROUND_TRUTH_DEPTH_NPY) {
            links.insert(
                "ground_truth_depth",
                format!("{base}/ground-truth/depth.npy"),
            );
        }
        CaptureView { meta, links }
    }
}

/// `POST /v1/captures`: queues a capture; the body is a [`CaptureRequest`] (or empty).
pub(super) async fn create(
    State(st): State<AppState>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, AppError> {
    // A declared type must be JSON even for an empty body: an HTML form (which a page of
    // another site can post without asking) says urlencoded, multipart or text/plain.
    if let Some(ct) = headers.get(header::CONTENT_TYPE)
        && !ct.as_bytes().starts_with(b"application/json")
    {
        return Err(AppError::UnsupportedMediaType(format!(
            "the body must be JSON (Content-Type: application/json), not {:?}",
            String::from_utf8_lossy(ct.as_bytes())
        )));
    }
    let request: CaptureRequest = if body.iter().all(u8::is_ascii_whitespace) {
        CaptureRequest::default()
    } else {
        CaptureRequest::from_json(&body).map_err(|e| match e {
            RequestError::Invalid(e) => AppError::Unprocessable {
                code: "invalid_request",
                message: format!("the capture request: {e}"),
            },
            RequestError::Json(e) => {
                AppError::bad_request("invalid_json", format!("the capture request: {e}"))
            }
        })?
    };
    let ticket = st.scheduler().submit(request, Trigger::Http).await?;
    let meta = ticket.meta().clone();
    let url = capture_url(&meta.id);
    let mut resp = (StatusCode::ACCEPTED, Json(CaptureView::new(&meta))).into_response();
    resp.headers_mut().insert(
        header::LOCATION,
        HeaderValue::from_str(&url).map_err(AppError::internal)?,
    );
    Ok(resp)
}

/// `GET /v1/captures/{id}`.
pub(super) async fn show(
    State(st): State<AppState>,
    path: Result<Path<String>, PathRejection>,
) -> Result<Response, AppError> {
    let meta = get_meta(&st, capture_id(path)?).await?;
    Ok(Json(CaptureView::new(&meta)).into_response())
}

/// `DELETE /v1/captures/{id}`: cancels it if it is not finished, then deletes it.
pub(super) async fn remove(
    State(st): State<AppState>,
    path: Result<Path<String>, PathRejection>,
) -> Result<StatusCode, AppError> {
    let id = capture_id(path)?;
    st.scheduler().delete(&id).await?;
    Ok(StatusCode::NO_CONTENT)
}

/// The query of `GET /v1/captures`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ListParams {
    tag: Option<String>,
    since: Option<String>,
    state: Option<String>,
    limit: Option<usize>,
    cursor: Option<String>,
}

impl ListParams {
    fn query(&self) -> Result<ListQuery, AppError> {
        let bad = |m: String| AppError::bad_request("invalid_query", m);
        if let Some(t) = &self.tag {
            validate_tag(t).map_err(bad)?;
        }
        let since = match &self.since {
            Some(s) => Some(
                s.parse::<Timestamp>()
                    .map_err(|e| bad(format!("since: {e}")))?,
            ),
            None => None,
        };
        let state = match &self.state {
            Some(s) => Some(
                s.parse::<CaptureState>()
                    .map_err(|e| bad(format!("state: {e}")))?,
            ),
            None => None,
        };
        let limit = match self.limit {
            None => 50,
            Some(n) if (1..=MAX_LIST_LIMIT).contains(&n) => n,
            Some(n) => return Err(bad(format!("limit: {n} is outside 1..={MAX_LIST_LIMIT}"))),
        };
        let cursor = match &self.cursor {
            Some(c) => Some(c.parse::<Cursor>()?),
            None => None,
        };
        Ok(ListQuery {
            tag: self.tag.clone(),
            since,
            state,
            limit,
            cursor,
        })
    }

    /// The URL of the page after `cursor`, with the same filters.
    fn next_url(&self, cursor: &Cursor, limit: usize) -> String {
        let mut q = vec![format!("limit={limit}"), format!("cursor={cursor}")];
        if let Some(t) = &self.tag {
            q.push(format!("tag={t}"));
        }
        if let Some(s) = &self.since {
            q.push(format!("since={}", encode_query_value(s)));
        }
        if let Some(s) = &self.state {
            q.push(format!("state={s}"));
        }
        format!("/v1/captures?{}", q.join("&"))
    }
}

/// Percent-encodes what RFC 3339 times may hold that a query value may not.
fn encode_query_value(s: &str) -> String {
    s.replace('%', "%25")
        .replace('+', "%2B")
        .replace(' ', "%20")
}

#[derive(Serialize)]
struct PageView<'a> {
    items: Vec<CaptureView<'a>>,
    next: Option<String>,
    links: BTreeMap<&'static str, String>,
}

/// `GET /v1/captures?tag=&since=&state=&limit=&cursor=`: newest first; a `Link` header and
/// `links.next` point at the next page.
pub(super) async fn list(
    State(st): State<AppState>,
    params: Result<Query<ListParams>, QueryRejection>,
) -> Result<Response, AppError> {
    let Query(params) = params?;
    let query = params.query()?;
    let limit = query.limit;
    let store = st.scheduler().store().clone();
    let page = blocking(move || Ok(store.list(&query)?)).await?;
    let mut links = BTreeMap::new();
    let next = page.next.as_ref().map(|c| {
        let url = params.next_url(c, limit);
        links.insert("next", url);
        c.to_string()
    });
    let view = PageView {
        items: page.items.iter().map(CaptureView::new).collect(),
        next,
        links,
    };
    let link = view
        .links
        .get("next")
        .map(|u| format!("<{u}>; rel=\"next\""));
    let mut resp = Json(&view).into_response();
    if let Some(l) = link {
        resp.headers_mut().insert(
            header::LINK,
            HeaderValue::from_str(&l).map_err(AppError::internal)?,
        );
    }
    Ok(resp)
}
