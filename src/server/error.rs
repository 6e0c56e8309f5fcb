//! The API's error type: every failure becomes `{"error": {"code", "message"}}` with a
//! fixed, client-facing message. Internal causes ([`InternalError`], with their whole
//! `source()` chain) are logged once here, at ERROR, and never sent.

use std::fmt;

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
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
}

/// Displays an error and its `source()` chain as `outer: inner: …` (for logs).
pub struct ErrorChain<'a>(pub &'a (dyn std::error::Error + 'static));

impl fmt::Display for ErrorChain<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)?;
        let mut next = self.0.source();
        while let Some(e) = next {
            write!(f, ": {e}")?;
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
            Self::NoFrame | Self::CameraUnavailable => StatusCode::SERVICE_UNAVAILABLE,
            Self::Timeout => StatusCode::REQUEST_TIMEOUT,
            Self::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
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
            Self::Timeout => "request timed out".into(),
            Self::Internal(_) => "internal server error".into(),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        if let Self::Internal(cause) = &self {
            // Handled once: logged here, replaced by a generic message for the client.
            tracing::error!("request failed: {}", ErrorChain(cause));
        }
        let status = self.status();
        let body = Body { error: Inner { code: self.code(), message: self.message() } };
        let mut resp = (status, Json(body)).into_response();
        if status == StatusCode::UNAUTHORIZED {
            resp.headers_mut().insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        resp
    }
}
