//! The API's error type: every failure becomes `{"error": {"code", "message"}}` with a
//! fixed, client-facing message. Internal causes ([`InternalError`], with their whole
//! `source()` chain) are logged once here, at ERROR, and never sent.

use std::fmt;

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use super::export::ExportError;
use super::images::ImageError;
use super::picks::CameraControlError;
use super::repo::RepoError;
use crate::store::SceneId;

/// The cause of a 500: typed, with its sources; logged, never sent to the client.
#[derive(Debug, thiserror::Error)]
pub enum InternalError {
    /// The scene repository failed.
    #[error(transparent)]
    Repo(#[from] RepoError),
    /// A blocking task panicked or was cancelled.
    #[error("blocking task failed")]
    Task(#[from] tokio::task::JoinError),
    /// Encoding an image for a response failed.
    #[error("encoding an image")]
    Image(#[from] ImageError),
    /// Building a BOP export failed.
    #[error("building a BOP export")]
    Export(#[from] ExportError),
    /// The camera side of a pick failed.
    #[error("camera side of a pick")]
    Camera(#[from] CameraControlError),
    /// Rendering a pose overlay failed.
    #[error("drawing a pose overlay")]
    Overlay(#[from] crate::render::RenderError),
}

/// Displays an error and its `source()` chain as `outer: inner: …` (for logs). A cause whose
/// text its outer message already contains (an error that embeds its source) is not repeated.
pub struct ErrorChain<'a>(pub &'a (dyn std::error::Error + 'static));

impl fmt::Display for ErrorChain<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut last = self.0.to_string();
        f.write_str(&last)?;
        let mut next = self.0.source();
        while let Some(e) = next {
            let text = e.to_string();
            if !last.contains(&text) {
                write!(f, ": {text}")?;
            }
            last = text;
            next = e.source();
        }
        Ok(())
    }
}

/// An API failure.
#[derive(Debug)]
pub enum ApiError {
    /// Missing or wrong bearer token (401).
    Unauthorized,
    /// The path names no route (404).
    RouteNotFound,
    /// The route exists but not for this method (405).
    MethodNotAllowed,
    /// A named resource does not exist (404).
    NotFound {
        /// What was looked for, e.g. "scene 7".
        what: String,
    },
    /// The request is malformed (400); the message describes the client's input only.
    BadRequest {
        /// What is wrong with the request.
        message: String,
    },
    /// The body exceeds the configured limit (413).
    PayloadTooLarge,
    /// The scene's pose-results slot is empty (409).
    NoPoseResults {
        /// The scene.
        scene_id: SceneId,
    },
    /// The request is well-formed but refers to something that does not fit (422), e.g. an
    /// unknown scene in a pick body or no instance near the reported pick.
    Unprocessable {
        /// Stable code (`unknown_scene`, `no_instance_near`, ...).
        code: &'static str,
        /// What does not fit.
        message: String,
    },
    /// The request conflicts with the current state (409), e.g. a pick on an empty tote or a
    /// simulated pick on a camera that only observes.
    Conflict {
        /// Stable code (`tote_empty`, `pick_unsupported`, ...).
        code: &'static str,
        /// What conflicts.
        message: String,
    },
    /// The route needs a camera the server was started without (503).
    CameraUnavailable,
    /// Another pick is being acted out (429, with `Retry-After`): picks are one at a time, a
    /// second one is refused up front, before the camera does anything.
    CameraBusy {
        /// Seconds after which a retry may succeed.
        retry_after_s: u64,
    },
    /// The camera thread did not take the pick in time (reconnecting?); nothing was acted
    /// out (503, with `Retry-After`).
    CameraNotReady {
        /// Seconds after which a retry may succeed.
        retry_after_s: u64,
    },
    /// A new scene would eat into the disk-space reserve (507); deletes still work.
    InsufficientStorage,
    /// A stored scene's file is damaged (500 with its own code); the cause is logged.
    SceneDamaged {
        /// The scene.
        scene: SceneId,
        /// What the store found (logged, never sent).
        cause: InternalError,
    },
    /// An `Idempotency-Key` reused with another request body (422).
    IdempotencyKeyReused,
    /// The request target is longer than the server accepts (414).
    UriTooLong,
    /// The request head has more or larger header fields than the server accepts (431).
    HeadersTooLarge,
    /// The request head did not arrive within `server.header_read_timeout_s` (408).
    HeaderTimeout,
    /// The server holds its maximum of connections (503, with `Retry-After`).
    TooManyConnections {
        /// Seconds after which a retry may succeed.
        retry_after_s: u64,
    },
    /// No camera frame available yet (503).
    NoFrame,
    /// The request took longer than the configured timeout (408).
    Timeout,
    /// Anything else (500). The cause is logged, the client sees a generic message.
    Internal(InternalError),
}

#[derive(Serialize)]
struct Body<'a> {
    error: Inner<'a>,
}

#[derive(Serialize)]
struct Inner<'a> {
    code: &'a str,
    message: String,
}

impl ApiError {
    /// Wraps an internal error (logged when the response is built).
    pub fn internal(e: impl Into<InternalError>) -> Self {
        Self::Internal(e.into())
    }

    /// The HTTP status.
    pub fn status(&self) -> StatusCode {
        match self {
            Self::Unauthorized => StatusCode::UNAUTHORIZED,
            Self::RouteNotFound | Self::NotFound { .. } => StatusCode::NOT_FOUND,
            Self::MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
            Self::BadRequest { .. } => StatusCode::BAD_REQUEST,
            Self::PayloadTooLarge => StatusCode::PAYLOAD_TOO_LARGE,
            Self::NoPoseResults { .. } | Self::Conflict { .. } => StatusCode::CONFLICT,
            Self::Unprocessable { .. } => StatusCode::UNPROCESSABLE_ENTITY,
            Self::NoFrame
            | Self::CameraUnavailable
            | Self::CameraNotReady { .. }
            | Self::TooManyConnections { .. } => StatusCode::SERVICE_UNAVAILABLE,
            Self::CameraBusy { .. } => StatusCode::TOO_MANY_REQUESTS,
            Self::InsufficientStorage => StatusCode::INSUFFICIENT_STORAGE,
            Self::IdempotencyKeyReused => StatusCode::UNPROCESSABLE_ENTITY,
            Self::UriTooLong => StatusCode::URI_TOO_LONG,
            Self::HeadersTooLarge => StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
            Self::Timeout | Self::HeaderTimeout => StatusCode::REQUEST_TIMEOUT,
            Self::Internal(_) | Self::SceneDamaged { .. } => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    /// The stable machine-readable code.
    pub fn code(&self) -> &'static str {
        match self {
            Self::Unauthorized => "unauthorized",
            Self::RouteNotFound => "route_not_found",
            Self::MethodNotAllowed => "method_not_allowed",
            Self::NotFound { .. } => "not_found",
            Self::BadRequest { .. } => "bad_request",
            Self::PayloadTooLarge => "payload_too_large",
            Self::NoPoseResults { .. } => "no_pose_results",
            Self::Unprocessable { code, .. } | Self::Conflict { code, .. } => code,
            Self::CameraUnavailable => "camera_unavailable",
            Self::NoFrame => "no_frame",
            Self::CameraBusy { .. } => "camera_busy",
            Self::CameraNotReady { .. } => "camera_not_ready",
            Self::InsufficientStorage => "insufficient_storage",
            Self::SceneDamaged { .. } => "scene_damaged",
            Self::IdempotencyKeyReused => "idempotency_key_reused",
            Self::UriTooLong => "uri_too_long",
            Self::HeadersTooLarge => "headers_too_large",
            Self::HeaderTimeout => "header_timeout",
            Self::TooManyConnections { .. } => "too_many_connections",
            Self::Timeout => "timeout",
            Self::Internal(_) => "internal",
        }
    }

    fn message(&self) -> String {
        match self {
            Self::Unauthorized => "missing or invalid bearer token".into(),
            Self::RouteNotFound => "no such route".into(),
            Self::MethodNotAllowed => "method not allowed on this route".into(),
            Self::NotFound { what } => format!("{what} not found"),
            Self::BadRequest { message } => message.clone(),
            Self::PayloadTooLarge => "request body too large".into(),
            Self::NoPoseResults { scene_id } => {
                format!("no pose results for this scene yet (scene {scene_id})")
            }
            Self::Unprocessable { message, .. } | Self::Conflict { message, .. } => message.clone(),
            Self::CameraUnavailable => "this server runs without a controllable camera".into(),
            Self::NoFrame => "no camera frame available yet".into(),
            Self::CameraBusy { .. } => {
                "the camera is acting out another pick; picks run one at a time".into()
            }
            Self::CameraNotReady { .. } => {
                "the camera did not take the pick in time (starting or reconnecting); nothing \
                 was acted out"
                    .into()
            }
            Self::InsufficientStorage => "not enough free disk space for a new scene: delete \
                scenes (DELETE /api/v1/scenes/{id}) or lower store.max_bytes"
                .into(),
            Self::SceneDamaged { scene, .. } => format!(
                "scene {scene} is damaged in the store (run `glint store check` on the \
                 appliance)"
            ),
            Self::IdempotencyKeyReused => {
                "this Idempotency-Key was used for another request body".into()
            }
            Self::UriTooLong => "request target too long".into(),
            Self::HeadersTooLarge => "request header fields too large".into(),
            Self::HeaderTimeout => "request head not received in time".into(),
            Self::TooManyConnections { .. } => "too many open connections".into(),
            Self::Timeout => "request timed out; a capture or pick already under way still \
                completes and is announced on /api/v1/events (retry with the same \
                Idempotency-Key to get its result)"
                .into(),
            Self::Internal(_) => "internal server error".into(),
        }
    }
}

impl ApiError {
    /// The JSON body `{"error": {"code", "message"}}`.
    pub fn body_json(&self) -> Vec<u8> {
        let body = Body { error: Inner { code: self.code(), message: self.message() } };
        // A struct of two strings always serializes.
        serde_json::to_vec(&body).unwrap_or_default()
    }

    /// Seconds for `Retry-After`, for the errors that carry it.
    pub fn retry_after_s(&self) -> Option<u64> {
        match self {
            Self::CameraBusy { retry_after_s }
            | Self::CameraNotReady { retry_after_s }
            | Self::TooManyConnections { retry_after_s } => Some(*retry_after_s),
            _ => None,
        }
    }

    /// The whole HTTP/1.1 response, closing the connection: what the connection guard
    /// ([`super::gate`]) writes for a request it refuses before the HTTP library sees it.
    pub fn http1_response(&self) -> Vec<u8> {
        let status = self.status();
        let body = self.body_json();
        let mut head = format!(
            "HTTP/1.1 {} {}\r\ncontent-type: application/json\r\ncontent-length: {}\r\n\
             connection: close\r\n",
            status.as_u16(),
            status.canonical_reason().unwrap_or(""),
            body.len()
        );
        if let Some(s) = self.retry_after_s() {
            head.push_str(&format!("retry-after: {s}\r\n"));
        }
        head.push_str("\r\n");
        let mut out = head.into_bytes();
        out.extend_from_slice(&body);
        out
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        match &self {
            // Handled once: logged here, replaced by a generic message for the client.
            Self::Internal(cause) => tracing::error!("request failed: {}", ErrorChain(cause)),
            Self::SceneDamaged { cause, .. } => {
                tracing::error!("request failed: {}", ErrorChain(cause));
            }
            _ => {}
        }
        let status = self.status();
        let mut resp = (status, [(header::CONTENT_TYPE, "application/json")], self.body_json())
            .into_response();
        if status == StatusCode::UNAUTHORIZED {
            resp.headers_mut().insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        if let Some(s) = self.retry_after_s() {
            if let Ok(v) = HeaderValue::from_str(&s.to_string()) {
                resp.headers_mut().insert(header::RETRY_AFTER, v);
            }
        }
        resp
    }
}

impl From<RepoError> for ApiError {
    /// A repository failure: 507 for the disk reserve, `scene_damaged` for a damaged scene,
    /// 500 otherwise.
    fn from(e: RepoError) -> Self {
        match e.store_error() {
            Some(crate::store::StoreError::InsufficientSpace { .. }) => Self::InsufficientStorage,
            Some(crate::store::StoreError::DamagedScene { scene, .. }) => {
                Self::SceneDamaged { scene: *scene, cause: InternalError::Repo(e) }
            }
            _ => Self::Internal(InternalError::Repo(e)),
        }
    }
}
