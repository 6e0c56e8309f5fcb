//! The appliance's HTTP API and dashboard (DESIGN.md §7).
//!
//! [`app`] builds the whole [`axum::Router`] from one route table ([`routes::ROUTES`]),
//! which is also checked against `web/openapi.json` by the tests. The router depends only
//! on traits: [`SceneRepository`] (storage) and [`CaptureTrigger`] (the capture path),
//! plus the shared [`LiveView`] the capture loop updates. [`daemon::serve`] runs it.
//! Records are the store's ([`crate::store::Pick`], [`crate::store::NewScene`],
//! [`crate::store::SceneId`]), poses are [`crate::results::PoseResults`], and the next pick
//! comes from [`crate::picking`]; this layer only maps them to HTTP (the dashboard's pose
//! overlays are drawn by [`crate::render::overlay`], [`overlay`] serves them).
//!
//! Every mutating route needs `Authorization: Bearer <token>`; every error is
//! `{"error": {"code", "message"}}` ([`ApiError`]), also the ones about malformed HTTP, which
//! the connection guard ([`gate`]) answers before the HTTP library sees the request. The
//! daemon's accept loop ([`listen`]) bounds connections and their timeouts.

pub mod daemon;
pub mod error;
pub mod export;
pub mod feedback;
pub mod gate;
mod handlers;
pub mod idempotency;
pub mod images;
pub mod listen;
pub mod live;
pub mod metrics;
pub mod overlay;
pub mod picks;
pub mod policy_cache;
pub mod priority;
pub mod reasoner;
pub mod reasoning_metrics;
pub mod repo;
pub mod routes;
pub mod segmenting;
pub mod sled_repo;

use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use serde::Serialize;
use tokio::sync::{broadcast, watch, Semaphore};

pub use daemon::{serve, shutdown_signal, DaemonError};
pub use error::ApiError;
pub use live::{LiveStatus, LiveView};
pub use picks::{CameraControl, CameraControlError, CameraPick, PickCapture};
pub use repo::{
    captured_scene, CaptureError, CaptureRequest, CaptureTrigger, FrameCapture, MemoryRepository,
    PickPage, RepoError, ScenePage, SceneRepository, SceneSummary, CAPTURE_CAMERA_NAME,
};
pub use routes::{app, RouteSpec, ROUTES};

use crate::config::{PickConfig, ServerConfig};
use crate::store::{Pick, SceneId};

/// Picks acted out at once (one camera, one tote: a second pick waits on the first's
/// re-settle, so it is refused instead).
pub const PICKS_AT_ONCE: usize = 1;

/// The OpenAPI 3 description of every route, served at `/openapi.json`.
pub const OPENAPI_JSON: &str = include_str!("../../web/openapi.json");

/// A change in the scene store, broadcast to `GET /api/v1/events` subscribers.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SceneEvent {
    /// A scene was captured and stored.
    Created {
        /// Its summary.
        scene: SceneSummary,
    },
    /// A scene was deleted.
    Deleted {
        /// Its id.
        id: SceneId,
    },
    /// A pick was recorded (SSE event `pick`).
    Picked {
        /// The record.
        pick: Pick,
    },
    /// The reasoning worker stored a scene's pose results (SSE event `poses_ready`).
    PosesReady {
        /// The scene.
        scene_id: SceneId,
        /// Poses found.
        poses: usize,
        /// Instances without a pose.
        unposed: usize,
        /// Wall time of the reasoning, seconds.
        seconds: f64,
    },
    /// Robot feedback on a pick was stored (SSE event `pick_result`).
    PickResult {
        /// The pick's id.
        pick_id: String,
        /// The record with its feedback.
        pick: Pick,
    },
}

/// What `POST picks` and `GET next-pick` need beyond the repository: the pick settings and
/// the camera.
#[derive(Clone)]
pub struct PickWiring {
    /// Hand-eye transform, grasp offsets, next-pick rule.
    pub config: PickConfig,
    /// The camera side of a pick.
    pub camera: Arc<dyn CameraControl>,
}

/// Settings of the HTTP layer (from [`ServerConfig`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HttpSettings {
    /// Bearer token of mutating routes.
    pub auth_token: String,
    /// Largest request body, bytes.
    pub body_limit_bytes: usize,
    /// Per-request timeout.
    pub request_timeout: Duration,
    /// Scene-event broadcast capacity.
    pub event_buffer: usize,
}

impl From<&ServerConfig> for HttpSettings {
    fn from(c: &ServerConfig) -> Self {
        Self {
            auth_token: c.auth_token.clone(),
            body_limit_bytes: c.body_limit_bytes,
            request_timeout: c.request_timeout,
            event_buffer: c.event_buffer,
        }
    }
}

pub(crate) struct Shared {
    pub(crate) repo: Arc<dyn SceneRepository>,
    pub(crate) capture: Arc<dyn CaptureTrigger>,
    pub(crate) live: Arc<LiveView>,
    pub(crate) events: broadcast::Sender<SceneEvent>,
    pub(crate) metrics: Arc<metrics::HttpMetrics>,
    pub(crate) settings: HttpSettings,
    pub(crate) started: Instant,
    pub(crate) shutdown_tx: watch::Sender<bool>,
    pub(crate) pick: OnceLock<PickWiring>,
    /// One permit: the pick under way.
    pub(crate) pick_gate: Arc<Semaphore>,
    pub(crate) idempotency: idempotency::IdempotencyCache,
    /// The reasoning worker, when the daemon runs one.
    pub(crate) reasoner: OnceLock<Arc<reasoner::Reasoner>>,
    /// The pick policy's answers for the newest results read.
    pub(crate) policy_cache: policy_cache::PolicyCache,
}

/// Everything the handlers share; cheap to clone.
#[derive(Clone)]
pub struct AppState {
    pub(crate) inner: Arc<Shared>,
}

impl AppState {
    /// State over a repository, a capture path and the live view.
    pub fn new(
        settings: HttpSettings,
        repo: Arc<dyn SceneRepository>,
        capture: Arc<dyn CaptureTrigger>,
        live: Arc<LiveView>,
    ) -> Self {
        let (events, _) = broadcast::channel(settings.event_buffer.max(1));
        let (shutdown_tx, _) = watch::channel(false);
        Self {
            inner: Arc::new(Shared {
                repo,
                capture,
                live,
                events,
                metrics: Arc::new(metrics::HttpMetrics::default()),
                settings,
                started: Instant::now(),
                shutdown_tx,
                pick: OnceLock::new(),
                pick_gate: Arc::new(Semaphore::new(PICKS_AT_ONCE)),
                idempotency: idempotency::IdempotencyCache::default(),
                reasoner: OnceLock::new(),
                policy_cache: policy_cache::PolicyCache::default(),
            }),
        }
    }

    /// Wires the pick loop (once; later calls are refused and return `false`). Without it,
    /// `POST picks` answers 503 and `next-pick` uses [`PickConfig::default`] (identity
    /// hand-eye transform).
    pub fn set_picks(&self, wiring: PickWiring) -> bool {
        self.inner.pick.set(wiring).is_ok()
    }

    /// Attaches the reasoning worker (once; later calls return `false`): stored scenes go to
    /// it, `/status` and `/metrics` show it, `next-pick` uses its part library.
    pub fn set_reasoner(&self, reasoner: Arc<reasoner::Reasoner>) -> bool {
        self.inner.reasoner.set(reasoner).is_ok()
    }

    /// The reasoning worker, if attached.
    pub fn reasoner(&self) -> Option<&Arc<reasoner::Reasoner>> {
        self.inner.reasoner.get()
    }

    /// Publishes a scene event (no-op without subscribers).
    pub fn publish(&self, event: SceneEvent) {
        // `send` fails only when nobody listens, which is fine.
        let _ = self.inner.events.send(event);
    }

    /// Subscribes to scene events.
    pub fn subscribe(&self) -> broadcast::Receiver<SceneEvent> {
        self.inner.events.subscribe()
    }

    /// Ends open event streams so a graceful shutdown can finish.
    pub fn begin_shutdown(&self) {
        self.inner.shutdown_tx.send_replace(true);
    }

    /// The request counters (for tests and the daemon).
    pub fn http_metrics(&self) -> &Arc<metrics::HttpMetrics> {
        &self.inner.metrics
    }

    /// The live view.
    pub fn live(&self) -> &Arc<LiveView> {
        &self.inner.live
    }
}
