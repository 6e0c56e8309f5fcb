//! The live view shared by the capture loop and the API: camera state, the latest frame,
//! frame rate and drop counters.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::camera::{CameraState, Frame};

/// Frames older than this do not count towards the reported frame rate.
pub const FPS_WINDOW: Duration = Duration::from_secs(2);
/// Most frame arrival times kept for the frame-rate estimate.
pub const FPS_MAX_SAMPLES: usize = 256;

#[derive(Debug)]
struct LiveInner {
    state: CameraState,
    latest: Option<Arc<Frame>>,
    arrivals: VecDeque<Instant>,
    frames_total: u64,
    dropped_total: u64,
    errors_total: u64,
    device: Option<String>,
}

/// Live camera status (`GET /api/v1/status`'s `camera`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LiveStatus {
    /// Lifecycle state.
    pub state: CameraState,
    /// Device description, once opened.
    pub device: Option<String>,
    /// Frames per second over the last [`FPS_WINDOW`].
    pub fps: f64,
    /// Frames published since start.
    pub frames_total: u64,
    /// Frames dropped by the bounded queue since start.
    pub dropped_frames_total: u64,
    /// Camera errors since start.
    pub errors_total: u64,
    /// Whether a latest frame is available.
    pub has_frame: bool,
}

/// Shared live state; cheap to clone behind an `Arc`.
#[derive(Debug)]
pub struct LiveView {
    inner: Mutex<LiveInner>,
}

impl Default for LiveView {
    fn default() -> Self {
        Self::new()
    }
}

impl LiveView {
    /// Idle camera, no frame.
    pub fn new() -> Self {
        Self {
            inner: Mutex::new(LiveInner {
                state: CameraState::Idle,
                latest: None,
                arrivals: VecDeque::with_capacity(FPS_MAX_SAMPLES),
                frames_total: 0,
                dropped_total: 0,
                errors_total: 0,
                device: None,
            }),
        }
    }

    fn lock(&self) -> MutexGuard<'_, LiveInner> {
        // Poisoning only means a panic elsewhere; the fields stay consistent.
        self.inner.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Makes `frame` the latest frame and counts it at `now`.
    pub fn publish(&self, frame: Frame, now: Instant) {
        let mut g = self.lock();
        g.latest = Some(Arc::new(frame));
        g.frames_total += 1;
        if g.arrivals.len() == FPS_MAX_SAMPLES {
            g.arrivals.pop_front();
        }
        g.arrivals.push_back(now);
    }

    /// Records the camera's state.
    pub fn set_state(&self, state: CameraState) {
        self.lock().state = state;
    }

    /// Records the device description.
    pub fn set_device(&self, device: String) {
        self.lock().device = Some(device);
    }

    /// Adds `n` dropped frames.
    pub fn add_dropped(&self, n: u64) {
        self.lock().dropped_total += n;
    }

    /// Counts one camera error.
    pub fn add_error(&self) {
        self.lock().errors_total += 1;
    }

    /// The latest frame.
    pub fn latest(&self) -> Option<Arc<Frame>> {
        self.lock().latest.clone()
    }

    /// Status at `now`.
    pub fn status(&self, now: Instant) -> LiveStatus {
        let g = self.lock();
        let recent: Vec<&Instant> = g
            .arrivals
            .iter()
            .filter(|t| now.saturating_duration_since(**t) <= FPS_WINDOW)
            .collect();
        let fps = match (recent.first(), recent.last()) {
            (Some(a), Some(b)) if recent.len() >= 2 => {
                let span = b.saturating_duration_since(**a).as_secs_f64();
                if span > 0.0 {
                    (recent.len() - 1) as f64 / span
                } else {
                    0.0
                }
            }
            _ => 0.0,
        };
        LiveStatus {
            state: g.state,
            device: g.device.clone(),
            fps,
            frames_total: g.frames_total,
            dropped_frames_total: g.dropped_total,
            errors_total: g.errors_total,
            has_frame: g.latest.is_some(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fps_from_recent_arrivals_only() {
        let live = LiveView::new();
        let t0 = Instant::now();
        let frame = crate::server::images::tests::frame(4, 3);
        for i in 0..11 {
            live.publish(frame.clone(), t0 + Duration::from_millis(100 * i));
        }
        let s = live.status(t0 + Duration::from_millis(1000));
        assert!((s.fps - 10.0).abs() < 1e-9, "{}", s.fps);
        assert_eq!(s.frames_total, 11);
        // Long after the last frame the rate is zero, not the stale 10 fps.
        assert_eq!(live.status(t0 + Duration::from_secs(10)).fps, 0.0);
    }
}
