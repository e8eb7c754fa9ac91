//! [`AppError`]: every way a request can fail, with its HTTP status and a stable code.
//!
//! # Format
//! ```text
//! HTTP/1.1 429 Too Many Requests
//! Retry-After: 3
//! Content-Type: application/json
//!
//! {"error":{"code":"busy","message":"the rig is busy: 8 captures are queued, ..."}}
//! ```
//! Codes are snake_case and stable; messages are for people and may change.

use std::time::Duration;

use axum::Json;
use axum::extract::multipart::MultipartError;
use axum::extract::rejection::{JsonRejection, PathRejection, QueryRejection};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde_json::json;

use crate::capture::{CancelError, ReconstructError, SubmitError};
use crate::store::{self, InvalidId};

/// A failed request.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AppError {
    /// No such resource (`not_found`, `no_such_file`, `no_route`).
    #[error("{message}")]
    NotFound {
        /// The stable code.
        code: &'static str,
        /// What was not found.
        message: String,
    },
    /// A capture id that cannot name a capture (`invalid_id`).
    #[error(transparent)]
    InvalidId(#[from] InvalidId),
    /// The request is malformed: bad JSON, query, upload, unknown field (`code` says which).
    #[error("{message}")]
    BadRequest {
        /// The stable code.
        code: &'static str,
        /// What is wrong.
        message: String,
    },
    /// Well-formed, but the stack or request cannot be used (`invalid_stack`, `invalid_request`).
    #[error("{message}")]
    Unprocessable {
        /// The stable code.
        code: &'static str,
        /// What is wrong.
        message: String,
    },
    /// A mutating request without the configured bearer token (`unauthorized`).
    #[error("{0}")]
    Unauthorized(&'static str),
    /// Refused whoever asks (`cross_origin`: a mutating request from another site's page;
    /// `bad_host`: a loopback daemon asked for another host name, as DNS rebinding does).
    #[error("{message}")]
    Forbidden {
        /// The stable code.
        code: &'static str,
        /// Why.
        message: String,
    },
    /// The queue is full (`busy`): 429 with `Retry-After`.
    #[error("{message}")]
    Busy {
        /// What the scheduler said.
        message: String,
        /// When to try again.
        retry_after: Duration,
    },
    /// The resource is not there yet (`not_ready`): the capture is still running.
    #[error("{0}")]
    NotReady(String),
    /// The body is larger than the configured limit (`too_large`).
    #[error("{0}")]
    TooLarge(String),
    /// The body's media type is not accepted here (`unsupported_media_type`).
    #[error("{0}")]
    UnsupportedMediaType(String),
    /// None of the `Accept`ed types can be produced (`not_acceptable`).
    #[error("{0}")]
    NotAcceptable(String),
    /// The daemon is stopping (`shutting_down`), or the rig is not ready (`not_ready`).
    #[error("{message}")]
    Unavailable {
        /// The stable code.
        code: &'static str,
        /// Why.
        message: String,
    },
    /// A solver failed on an uploaded stack (`reconstruction_failed`).
    #[error("{0}")]
    ReconstructionFailed(String),
    /// Anything else (`internal`); logged in full.
    #[error("{0}")]
    Internal(String),
}

impl AppError {
    /// A 400 with `code`.
    pub fn bad_request(code: &'static str, message: impl Into<String>) -> AppError {
        AppError::BadRequest {
            code,
            message: message.into(),
        }
    }

    /// A 404 with `code`.
    pub fn not_found(code: &'static str, message: impl Into<String>) -> AppError {
        AppError::NotFound {
            code,
            message: message.into(),
        }
    }

    /// An internal error, logged.
    pub fn internal(e: impl std::fmt::Display) -> AppError {
        AppError::Internal(e.to_string())
    }

    /// The HTTP status.
    pub fn status(&self) -> StatusCode {
        match self {
            AppError::NotFound { .. } => StatusCode::NOT_FOUND,
            AppError::InvalidId(_) | AppError::BadRequest { .. } => StatusCode::BAD_REQUEST,
            AppError::Unprocessable { .. } => StatusCode::UNPROCESSABLE_ENTITY,
            AppError::Unauthorized(_) => StatusCode::UNAUTHORIZED,
            AppError::Forbidden { .. } => StatusCode::FORBIDDEN,
            AppError::Busy { .. } => StatusCode::TOO_MANY_REQUESTS,
            AppError::NotReady(_) => StatusCode::CONFLICT,
            AppError::TooLarge(_) => StatusCode::PAYLOAD_TOO_LARGE,
            AppError::UnsupportedMediaType(_) => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            AppError::NotAcceptable(_) => StatusCode::NOT_ACCEPTABLE,
            AppError::Unavailable { .. } => StatusCode::SERVICE_UNAVAILABLE,
            AppError::ReconstructionFailed(_) | AppError::Internal(_) => {
                StatusCode::INTERNAL_SERVER_ERROR
            }
        }
    }

    /// The stable code.
    pub fn code(&self) -> &'static str {
        match self {
            AppError::NotFound { code, .. }
            | AppError::BadRequest { code, .. }
            | AppError::Unprocessable { code, .. }
            | AppError::Forbidden { code, .. }
            | AppError::Unavailable { code, .. } => code,
            AppError::InvalidId(_) => "invalid_id",
            AppError::Unauthorized(_) => "unauthorized",
            AppError::Busy { .. } => "busy",
            AppError::NotReady(_) => "not_ready",
            AppError::TooLarge(_) => "too_large",
            AppError::UnsupportedMediaType(_) => "unsupported_media_type",
            AppError::NotAcceptable(_) => "not_acceptable",
            AppError::ReconstructionFailed(_) => "reconstruction_failed",
            AppError::Internal(_) => "internal",
        }
    }
}

/// The JSON error body for `code` and `message`.
pub fn error_body(code: &str, message: &str) -> serde_json::Value {
    json!({ "error": { "code": code, "message": message } })
}

impl IntoResponse for AppError {
    fn into_response(self) -> Response {
        let status = self.status();
        let message = self.to_string();
        if status.is_server_error() {
            tracing::error!(code = self.code(), %message, "request failed");
        }
        let mut resp = (status, Json(error_body(self.code(), &message))).into_response();
        match &self {
            AppError::Busy { retry_after, .. } => {
                let secs = retry_after.as_secs().max(1);
                resp.headers_mut()
                    .insert(header::RETRY_AFTER, HeaderValue::from(secs));
            }
            AppError::Unauthorized(_) => {
                resp.headers_mut().insert(
                    header::WWW_AUTHENTICATE,
                    HeaderValue::from_static("Bearer realm=\"rigd\""),
                );
            }
            _ => {}
        }
        resp
    }
}

impl From<store::Error> for AppError {
    fn from(e: store::Error) -> AppError {
        match e {
            store::Error::InvalidId(e) => AppError::InvalidId(e),
            store::Error::NotFound(id) => {
                AppError::not_found("not_found", format!("no capture {id}"))
            }
            store::Error::NoSuchFile { .. } => AppError::not_found("no_such_file", e.to_string()),
            store::Error::InvalidCursor(_) => {
                AppError::bad_request("invalid_query", format!("cursor: {e}"))
            }
            store::Error::Active(..) => AppError::NotReady(e.to_string()),
            other => AppError::internal(other),
        }
    }
}

impl From<SubmitError> for AppError {
    fn from(e: SubmitError) -> AppError {
        match e {
            SubmitError::Busy { retry_after, .. } => AppError::Busy {
                message: e.to_string(),
                retry_after,
            },
            SubmitError::Invalid(e) => AppError::Unprocessable {
                code: "invalid_request",
                message: e.message,
            },
            SubmitError::ShuttingDown => AppError::Unavailable {
                code: "shutting_down",
                message: e.to_string(),
            },
            SubmitError::NoSpace { .. } => AppError::Unavailable {
                code: "no_space",
                message: e.to_string(),
            },
            SubmitError::Store(s) => s.into(),
        }
    }
}

impl From<CancelError> for AppError {
    fn from(e: CancelError) -> AppError {
        match e {
            CancelError::NotFound(id) => {
                AppError::not_found("not_found", format!("no capture {id}"))
            }
            CancelError::Finished(..) => AppError::NotReady(e.to_string()),
            CancelError::Store(s) => s.into(),
        }
    }
}

impl From<ReconstructError> for AppError {
    fn from(e: ReconstructError) -> AppError {
        match e {
            ReconstructError::Invalid(m) => AppError::Unprocessable {
                code: "invalid_stack",
                message: m,
            },
            ReconstructError::Failed(m) => AppError::ReconstructionFailed(m),
            ReconstructError::ShuttingDown => AppError::Unavailable {
                code: "shutting_down",
                message: e.to_string(),
            },
            ReconstructError::Busy { retry_after, .. } => AppError::Busy {
                message: e.to_string(),
                retry_after,
            },
        }
    }
}

impl From<JsonRejection> for AppError {
    fn from(e: JsonRejection) -> AppError {
        match e.status() {
            StatusCode::PAYLOAD_TOO_LARGE => AppError::TooLarge(e.body_text()),
            StatusCode::UNSUPPORTED_MEDIA_TYPE => AppError::UnsupportedMediaType(e.body_text()),
            _ => AppError::bad_request("invalid_json", e.body_text()),
        }
    }
}

impl From<QueryRejection> for AppError {
    fn from(e: QueryRejection) -> AppError {
        AppError::bad_request("invalid_query", e.body_text())
    }
}

impl From<PathRejection> for AppError {
    fn from(e: PathRejection) -> AppError {
        AppError::bad_request("invalid_path", e.body_text())
    }
}

impl From<MultipartError> for AppError {
    fn from(e: MultipartError) -> AppError {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            return AppError::TooLarge(e.body_text());
        }
        AppError::bad_request(
            "malformed_upload",
            format!(
                "the multipart body is malformed or incomplete: {}",
                e.body_text()
            ),
        )
    }
}

/// Runs blocking store work off the async threads; a panic becomes an internal error.
pub async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, AppError> + Send + 'static,
) -> Result<T, AppError> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| AppError::internal(format!("a worker failed: {e}")))?
}
