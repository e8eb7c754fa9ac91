//! The OpenAPI 3.1 document of the API, served at `GET /v1/openapi.json`. A test checks
//! that its paths and methods are exactly the router's ([`super::routes::routes`]).

use axum::Json;
use rig_solve::SolverKind;
use serde_json::{Map, Value, json};

fn error_ref() -> Value {
    json!({ "application/json": { "schema": { "$ref": "#/components/schemas/Error" } } })
}

/// Error answers named by status.
fn errors(statuses: &[u16]) -> Map<String, Value> {
    let mut m = Map::new();
    for s in statuses {
        let description = match s {
            400 => {
                "Malformed request (invalid_id, invalid_json, invalid_query, invalid_path, malformed_upload)."
            }
            401 => "A token is configured and the request has none or a wrong one (unauthorized).",
            403 => {
                "Refused: a mutating request whose Origin is another site (cross_origin), or a loopback daemon asked for a non-loopback Host (bad_host)."
            }
            404 => "No such capture or file (not_found, no_such_file).",
            406 => "No acceptable answer format (not_acceptable).",
            409 => "The capture is not finished yet (not_ready).",
            413 => "The body is larger than the configured limit (too_large).",
            415 => "The body is not of the expected media type (unsupported_media_type).",
            422 => "The request or stack cannot be used (invalid_request, invalid_stack).",
            429 => {
                "The capture queue, or the uploads in flight, are full (busy); Retry-After says when to try again."
            }
            500 => "The solver or the daemon failed (reconstruction_failed, internal).",
            503 => {
                "The daemon is stopping, the rig is not ready or the data directory is below its free-space reserve (shutting_down, not_ready, no_space)."
            }
            _ => "Error.",
        };
        let mut r = json!({ "description": description, "content": error_ref() });
        if *s == 429 {
            r["headers"] = json!({ "Retry-After": {
                "description": "Seconds until the queue likely has room.",
                "schema": { "type": "integer", "minimum": 1 } } });
        }
        m.insert(s.to_string(), r);
    }
    m
}

/// A solver's name, from [`SolverKind::ALL`]; `GET /v1/rig` says which this daemon offers.
fn solver_schema() -> Value {
    json!({ "type": "string", "enum": SolverKind::ALL.map(SolverKind::as_str) })
}

fn id_param() -> Value {
    json!({ "name": "id", "in": "path", "required": true,
            "description": "Capture id: 1-64 of A-Z a-z 0-9 - _, starting with a letter or digit.",
            "schema": { "type": "string", "pattern": ID_PATTERN } })
}

/// What a file route answers: a JSON document (an object) or bytes.
fn binary(media: &str, description: &str) -> Value {
    let schema = if media == "application/json" {
        json!({ "type": "object" })
    } else {
        json!({ "type": "string", "contentEncoding": "binary" })
    };
    json!({ "200": { "description": description, "content": { media: { "schema": schema } } } })
}

/// The pattern of a capture id (`CaptureId`).
const ID_PATTERN: &str = "^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$";
/// The pattern of a tag (`validate_tag`).
const TAG_PATTERN: &str = "^[A-Za-z0-9._-]{1,64}$";
/// Three numbers, `x,y,z`.
const VECTOR_PATTERN: &str = "^-?[0-9]+(\\.[0-9]+)?,-?[0-9]+(\\.[0-9]+)?,-?[0-9]+(\\.[0-9]+)?$";

fn op(summary: &str, mut responses: Map<String, Value>, extra: &[u16]) -> Value {
    responses.extend(errors(extra));
    // Any request may meet the Origin and Host checks.
    responses.extend(errors(&[403]));
    json!({ "summary": summary, "responses": responses })
}

fn ok(description: &str, schema: Value) -> Map<String, Value> {
    let v = json!({ "200": { "description": description,
                             "content": { "application/json": { "schema": schema } } } });
    v.as_object().cloned().unwrap_or_default()
}

fn file_op(summary: &str, media: &str) -> Value {
    let mut o = op(
        summary,
        binary(media, summary)
            .as_object()
            .cloned()
            .unwrap_or_default(),
        &[400, 404, 409],
    );
    o["parameters"] = json!([id_param()]);
    o
}

fn secured(mut o: Value) -> Value {
    o["security"] = json!([{ "bearer": [] }, {}]);
    o
}

/// The document.
pub fn document() -> Value {
    let capture = json!({ "$ref": "#/components/schemas/Capture" });
    let mut paths = Map::new();

    let mut create = op(
        "Queue a capture: a dark frame, then one frame per LED, then the normal map.",
        json!({ "202": { "description": "Queued; Location names the capture.",
                         "headers": { "Location": { "schema": { "type": "string" } } },
                         "content": { "application/json": { "schema": capture } } } })
        .as_object()
        .cloned()
        .unwrap_or_default(),
        &[400, 401, 413, 415, 422, 429, 503],
    );
    create["requestBody"] = json!({ "required": false, "content": { "application/json": {
        "schema": { "$ref": "#/components/schemas/CaptureRequest" } } } });
    let mut list = op(
        "List captures, newest first, a page at a time.",
        ok(
            "A page; links.next (and a Link header) point at the next.",
            json!({ "$ref": "#/components/schemas/CapturePage" }),
        ),
        &[400],
    );
    list["parameters"] = json!([
        { "name": "tag", "in": "query", "schema": { "type": "string", "pattern": TAG_PATTERN } },
        { "name": "since", "in": "query", "description": "RFC 3339 UTC time; captures created at or after it.",
          "schema": { "type": "string", "format": "date-time" } },
        { "name": "state", "in": "query", "schema": { "$ref": "#/components/schemas/State" } },
        { "name": "limit", "in": "query", "schema": { "type": "integer", "minimum": 1, "maximum": 1000, "default": 50 } },
        { "name": "cursor", "in": "query", "description": "From the previous page's next.",
          "schema": { "type": "string", "minLength": 1 } }
    ]);
    paths.insert(
        "/v1/captures".into(),
        json!({ "post": secured(create), "get": list }),
    );

    let mut show = op(
        "A capture: state, timings, quality figures, links.",
        ok("The capture.", capture.clone()),
        &[400, 404],
    );
    show["parameters"] = json!([id_param()]);
    let mut del = op(
        "Cancel the capture if it is not finished, then delete it and its files.",
        json!({ "204": { "description": "Deleted." } })
            .as_object()
            .cloned()
            .unwrap_or_default(),
        &[400, 401, 404],
    );
    del["parameters"] = json!([id_param()]);
    paths.insert(
        "/v1/captures/{id}".into(),
        json!({ "get": show, "delete": secured(del) }),
    );

    for (path, summary, media) in [
        (
            "/v1/captures/{id}/normal.npy",
            "The normal map: float32 H x W x 3 .npy, x right, y up, z toward the camera.",
            "application/x-npy",
        ),
        (
            "/v1/captures/{id}/normal.png",
            "An 8-bit view of the normal map, RGB = (n + 1) / 2.",
            "image/png",
        ),
        (
            "/v1/captures/{id}/depth.npy",
            "Depth along the camera axis: float32 H x W .npy, millimetres (pixels without a rig model), 0 outside the mask.",
            "application/x-npy",
        ),
        (
            "/v1/captures/{id}/mesh.ply",
            "The depth as a triangle mesh: binary little-endian PLY, millimetres, vertex normals, faces inside the mask.",
            "application/x-ply",
        ),
        (
            "/v1/captures/{id}/rig_model.json",
            "The capture's rig model (rig-model/1): its lights' positions, axes, profiles and intensities, and the camera.",
            "application/json",
        ),
        (
            "/v1/captures/{id}/mask.png",
            "The object mask, 255 on the object.",
            "image/png",
        ),
        (
            "/v1/captures/{id}/meta.json",
            "The capture's meta.json as stored.",
            "application/json",
        ),
        (
            "/v1/captures/{id}/ground-truth/normal.npy",
            "The true normals of a simulated capture (never a result).",
            "application/x-npy",
        ),
        (
            "/v1/captures/{id}/ground-truth/depth.npy",
            "The true depth of a simulated capture, millimetres along the camera axis (never a result).",
            "application/x-npy",
        ),
        (
            "/v1/captures/{id}/archive.tar",
            "The capture's DiLiGenT folder as a ustar archive, streamed.",
            "application/x-tar",
        ),
    ] {
        paths.insert(path.into(), json!({ "get": file_op(summary, media) }));
    }
    // Archives streaming at once, and the files they hold open, are bounded
    // (`HttpOptions::max_archives`, `HttpOptions::max_archive_files`).
    let archive = &mut paths["/v1/captures/{id}/archive.tar"]["get"]["responses"];
    if let Some(r) = archive.as_object_mut() {
        r.extend(errors(&[429]));
    }
    for (path, name, _) in super::inspection::ROUTES {
        let what = rig_solve::inspect::files::FILES
            .iter()
            .find(|(n, _)| n == name)
            .map_or("", |(_, w)| *w);
        let summary = format!(
            "Inspection output (when the capture was inspected; units in meta.json's inspection): {what}."
        );
        paths.insert(
            (*path).into(),
            json!({ "get": file_op(&summary, super::inspection::media_type(name)) }),
        );
    }
    for view in super::exr::VIEWS {
        let summary = format!("{} Made from {} on request.", view.what, view.source);
        paths.insert(
            view.path.into(),
            json!({ "get": file_op(&summary, super::exr::EXR) }),
        );
    }
    let mut relight = file_op(
        "The part shaded from its normals and albedo (uniform grey without an inspection) for a distant light: albedo * max(n . l, 0), 8-bit sRGB on the albedo view's scale.",
        "image/png",
    );
    relight["parameters"] = json!([id_param(),
        { "name": "light", "in": "query", "schema": { "type": "string", "pattern": VECTOR_PATTERN },
          "description": "x,y,z toward the light (x right, y up, z toward the camera); default 0,0,1." },
        { "name": "azimuth_deg", "in": "query", "schema": { "type": "number" },
          "description": "Instead of light: from +x toward +y, with elevation_deg." },
        { "name": "elevation_deg", "in": "query", "schema": { "type": "number", "minimum": 0, "maximum": 90 },
          "description": "Above the image plane; 90 is along the camera axis." }]);
    paths.insert(
        "/v1/captures/{id}/relight.png".into(),
        json!({ "get": relight }),
    );
    let mut rti = file_op(
        "A relightable image (RTI) in Relight's web layout, fitted from the stored frames on request: a ustar archive of one folder {id}-rti/ with info.json, plane_{j}.jpg, lights.lp and an OpenLIME index.html.",
        "application/x-tar",
    );
    rti["parameters"] = json!([id_param(),
        { "name": "basis", "in": "query", "schema": { "type": "string", "enum": ["hsh", "hsh2", "ptm"] },
          "description": "hsh (hemispherical harmonics, order 3: 9 terms, the default), hsh2 (4 terms) or ptm (polynomial texture map, 6 terms)." },
        { "name": "quality", "in": "query", "schema": { "type": "integer", "minimum": 1, "maximum": 100 },
          "description": "The planes' JPEG quality; default 95." }]);
    if let Some(r) = rti["responses"].as_object_mut() {
        r.extend(errors(&[422, 429]));
    }
    paths.insert("/v1/captures/{id}/rti.tar".into(), json!({ "get": rti }));
    let mut frame = file_op(
        "Frame k as stored (16-bit PNG): 0.png is the dark frame, 1.png to q.png the lit frames in filenames.txt order.",
        "image/png",
    );
    frame["parameters"] = json!([id_param(), { "name": "frame", "in": "path", "required": true,
        "description": "k.png, k a number", "schema": { "type": "string", "pattern": "^[0-9]+\\.png$" } }]);
    paths.insert(
        "/v1/captures/{id}/frames/{frame}".into(),
        json!({ "get": frame }),
    );

    let mut upload = op(
        "Reconstruct an uploaded stack (multipart/form-data).",
        json!({
            "200": { "description": "The normal map (format npy or png).",
                     "content": { "application/x-npy": { "schema": { "type": "string", "contentEncoding": "binary" } },
                                  "image/png": { "schema": { "type": "string", "contentEncoding": "binary" } } } },
            "201": { "description": "format=json: the upload is kept as a capture.",
                     "headers": { "Location": { "schema": { "type": "string" } } },
                     "content": { "application/json": { "schema": capture.clone() } } }
        }).as_object().cloned().unwrap_or_default(),
        &[400, 401, 406, 413, 415, 422, 429, 500, 503],
    );
    upload["parameters"] = json!([
        { "name": "format", "in": "query", "schema": { "type": "string", "enum": ["npy", "png", "json"] },
          "description": "Else chosen by Accept; npy by default." },
        { "name": "solver", "in": "query", "schema": solver_schema() },
        { "name": "inspect", "in": "query", "schema": { "type": "boolean" },
          "description": "format=json: compute the inspection outputs (default: the daemon's [inspection] enabled)." }
    ]);
    upload["requestBody"] = json!({ "required": true, "content": { "multipart/form-data": { "schema": {
        "type": "object", "required": ["frames", "light_directions.txt", "light_intensities.txt"],
        "properties": {
            "frames": { "type": "array", "items": { "type": "string", "contentEncoding": "binary" },
                        "description": "PNG frames in order; the file names name them." },
            "light_directions.txt": { "type": "string", "contentEncoding": "binary" },
            "light_intensities.txt": { "type": "string", "contentEncoding": "binary" },
            "filenames.txt": { "type": "string", "contentEncoding": "binary" },
            "mask.png": { "type": "string", "contentEncoding": "binary" },
            "dark.png": { "type": "string", "contentEncoding": "binary" },
            "solver": solver_schema(),
            "tag": { "type": "string", "pattern": TAG_PATTERN } } } } } });
    paths.insert(
        "/v1/reconstructions".into(),
        json!({ "post": secured(upload) }),
    );

    let mut events = op(
        "Server-sent events: state changes, frames, deletions; lagged when this stream missed some.",
        json!({ "200": { "description": "An event stream; each event's name is its type.",
                         "content": { "text/event-stream": { "schema": {
                             "description": "One message: its event name and its data, an Event as JSON.",
                             "type": "object", "required": ["event", "data"], "properties": {
                                 "event": { "type": "string", "enum": ["state", "frame", "deleted", "lagged"] },
                                 "data": { "type": "string", "contentMediaType": "application/json",
                                           "contentSchema": { "$ref": "#/components/schemas/Event" } } } } } } } })
        .as_object().cloned().unwrap_or_default(),
        &[400],
    );
    events["parameters"] = json!([{ "name": "capture", "in": "query", "description": "Only this capture's events.",
                                    "schema": { "type": "string", "pattern": ID_PATTERN } }]);
    paths.insert("/v1/events".into(), json!({ "get": events }));

    paths.insert(
        "/v1/rig".into(),
        json!({ "get": op(
        "The LED controller, camera, model, solvers, versions and queue.",
        ok("The rig.", json!({ "type": "object" })), &[]) }),
    );
    paths.insert(
        "/v1/openapi.json".into(),
        json!({ "get": op(
        "This document.", ok("OpenAPI 3.1.", json!({ "type": "object" })), &[]) }),
    );
    paths.insert(
        "/healthz".into(),
        json!({ "get": op(
        "Liveness: the process serves.", ok("Up.", json!({ "type": "object" })), &[]) }),
    );
    paths.insert(
        "/readyz".into(),
        json!({ "get": op(
        "Readiness: the rig and the model are up and the daemon is not stopping.",
        ok("Ready.", json!({ "type": "object" })), &[503]) }),
    );
    paths.insert(
        "/metrics".into(),
        json!({ "get": op(
        "Prometheus metrics (text format 0.0.4).",
        binary("text/plain", "Metrics.").as_object().cloned().unwrap_or_default(), &[]) }),
    );

    json!({
        "openapi": "3.1.0",
        "info": {
            "title": "rigd",
            "version": env!("CARGO_PKG_VERSION"),
            "description": "The photometric-stereo rig: captures, normal maps, uploads, events. \
                            Every error is {\"error\":{\"code\",\"message\"}} with a stable code."
        },
        "paths": paths,
        "components": {
            "securitySchemes": { "bearer": { "type": "http", "scheme": "bearer",
                "description": "Needed by every POST and DELETE when rigd has a token configured." } },
            "schemas": {
                "Error": { "type": "object", "required": ["error"], "properties": { "error": {
                    "type": "object", "required": ["code", "message"], "properties": {
                        "code": { "type": "string" }, "message": { "type": "string" } } } } },
                "State": { "type": "string",
                           "enum": ["queued", "capturing", "captured", "reconstructing", "done", "failed"] },
                "CaptureRequest": { "type": "object", "additionalProperties": false,
                    "description": "Every field is optional; null is the same as leaving it out.",
                    "properties": {
                    "lights": { "type": ["array", "null"], "items": { "type": "integer", "minimum": 0, "maximum": 65535 },
                                "minItems": 1, "maxItems": 256, "uniqueItems": true,
                                "description": "LEDs in order (those this rig has: GET /v1/rig); all when left out." },
                    "exposure_us": { "type": ["integer", "null"], "minimum": 1, "maximum": 10000000 },
                    "pose": { "type": ["object", "null"], "required": ["position", "orientation"], "properties": {
                        "position": { "type": "array", "items": { "type": "number" }, "minItems": 3, "maxItems": 3 },
                        "orientation": { "type": "array", "items": { "type": "number" }, "minItems": 4, "maxItems": 4,
                                         "description": "qx qy qz qw, unit length" } } },
                    "tag": { "type": ["string", "null"], "pattern": TAG_PATTERN },
                    "solver": { "anyOf": [solver_schema(), { "type": "null" }] },
                    "reconstruct": { "type": "boolean", "default": true },
                    "inspect": { "type": ["boolean", "null"],
                                 "description": "Albedo, gradient, curvature, relief and defects beside the normals; default: the daemon's [inspection] enabled." } } },
                "Capture": { "type": "object", "description": "The capture's meta.json with links.",
                    "required": ["id", "state", "timings", "links"], "properties": {
                        "id": { "type": "string" },
                        "state": { "$ref": "#/components/schemas/State" },
                        "tag": { "type": "string" },
                        "request": { "$ref": "#/components/schemas/CaptureRequest" },
                        "trigger": { "type": "object" },
                        "error": { "type": "object", "properties": {
                            "kind": { "type": "string", "enum": ["cancelled", "timeout", "sequencer",
                                      "reconstruction", "storage", "interrupted"] },
                            "message": { "type": "string" } } },
                        "timings": { "type": "object" },
                        "quality": { "type": "object" },
                        "versions": { "type": "object" },
                        "files": { "type": "array", "items": { "type": "string" } },
                        "inspection": { "type": "object", "description": "Units, figures and files of the inspection, or its error.",
                            "properties": { "summary": { "type": "object" }, "error": { "type": "string" },
                                            "files": { "type": "object", "additionalProperties": { "type": "string" } } } },
                        "links": { "type": "object", "additionalProperties": { "type": "string" } } } },
                "CapturePage": { "type": "object", "required": ["items"], "properties": {
                    "items": { "type": "array", "items": { "$ref": "#/components/schemas/Capture" } },
                    "next": { "type": ["string", "null"] },
                    "links": { "type": "object" } } },
                "Event": { "type": "object", "required": ["type"], "properties": {
                    "type": { "type": "string", "enum": ["state", "frame", "deleted", "lagged"] },
                    "id": { "type": "string" }, "state": { "$ref": "#/components/schemas/State" },
                    "index": { "type": "integer" }, "total": { "type": "integer" },
                    "led": { "type": "integer" }, "missed": { "type": "integer" } } }
            }
        }
    })
}

/// `GET /v1/openapi.json`.
pub(super) async fn serve() -> Json<Value> {
    Json(document())
}
