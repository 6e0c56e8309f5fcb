//! The camera layer (DESIGN.md §7): a device-independent [`Camera`] trait, the [`Frame`] it
//! delivers, lifecycle state a daemon can report, and a reconnect policy.
//!
//! Implementations:
//! - [`realsense::RealSenseCamera`]: an Intel RealSense D4xx driven directly over UVC
//!   (no librealsense). The protocol (HWM commands over the depth extension unit,
//!   calibration tables, intrinsics, stream formats, metadata, sysfs discovery) is pure
//!   code tested on byte fixtures; the V4L2 I/O plugs in behind
//!   [`realsense::UvcTransport`].
//! - [`replay::ReplayCamera`]: serves a BOP folder's images in order.
//! - [`sim::SimCamera`]: renders simulated totes and acts out picks ([`pick`]): the only
//!   [`PickableCamera`], reached through [`Camera::as_pickable`].
//!
//! A frame timeout is `Ok(None)`, never an error: the design has no timeout variant.

pub mod align;
pub mod frame;
pub mod intrinsics;
pub mod pick;
pub mod realsense;
pub mod reconnect;
pub mod replay;
pub mod sim;

use std::time::Duration;

use serde::{Deserialize, Serialize};

pub use frame::Frame;
pub use intrinsics::{CameraIntrinsics, DistortionModel, Extrinsics, StreamIntrinsics};
pub use pick::{
    act_out_pick, PickOutcome, PickRefusal, PickRequest, PickSettle, PickTarget, PickableCamera,
};
pub use reconnect::ReconnectPolicy;

/// Lifecycle state of a camera, as a daemon reports it (`/api/v1/status`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum CameraState {
    /// Constructed or stopped; not streaming.
    Idle,
    /// Opened (identity and calibration read), streams not started.
    Opened,
    /// Delivering frames.
    Streaming,
    /// The device vanished (unplug, USB reset); no reconnect attempted yet.
    Disconnected,
    /// Waiting for / performing reconnect attempt number `attempt` (1-based).
    Reconnecting {
        /// Number of the next (or current) attempt, 1-based.
        attempt: u32,
    },
}

/// Identity of an opened camera.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct DeviceInfo {
    /// Product name, e.g. "Intel RealSense D415".
    pub name: String,
    /// USB product id (0 for non-USB cameras).
    pub product_id: u16,
    /// Serial number as printed on the label (RealSense: GVD bytes 48..53 as hex).
    pub serial: String,
    /// Firmware version string, e.g. "5.16.0.1" (empty when not applicable).
    pub firmware: String,
    /// Where the device is attached (USB port path, folder, ...), for logs.
    pub location: String,
}

/// Errors of any camera. Device-specific errors (HWM, calibration, formats) arrive as
/// [`CameraError::Protocol`] with their typed source attached.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    /// The device was unplugged or reset. The camera's state becomes
    /// [`CameraState::Disconnected`]; later `next_frame` calls try to reconnect.
    #[error("camera {device} disconnected")]
    Disconnected {
        /// Device description (serial or path).
        device: String,
    },
    /// The device answered something the protocol does not allow (bad reply, CRC
    /// mismatch, truncated frame, ...).
    #[error("camera protocol error while {context}")]
    Protocol {
        /// What was being done.
        context: String,
        /// The typed cause.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// An operating-system I/O error.
    #[error("camera I/O error while {context}")]
    Io {
        /// What was being done.
        context: String,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// No supported device was found.
    #[error("no camera found: {0}")]
    NotFound(String),
    /// The call is not valid in the current state (e.g. `start` before `open`).
    #[error("cannot {operation} while the camera is {state:?}")]
    InvalidState {
        /// The refused operation.
        operation: &'static str,
        /// The state at the time.
        state: CameraState,
    },
    /// A requested configuration or operation the device cannot deliver (e.g. a pick on a
    /// camera that only observes).
    #[error("unsupported by this camera: {0}")]
    Unsupported(String),
    /// A camera that simulates picks refused this one.
    #[error("pick refused: {0}")]
    PickRefused(#[from] PickRefusal),
}

/// The `stop` and `state` methods of a [`Camera`] whose lifecycle is a `state:
/// CameraState` field and that has nothing to release on stop (`Streaming` → `Opened`).
/// Use inside `impl Camera for …` (crate-internal).
macro_rules! camera_state_methods {
    () => {
        fn stop(&mut self) -> Result<(), $crate::camera::CameraError> {
            self.state = $crate::camera::stopped_state(self.state);
            Ok(())
        }

        fn state(&self) -> $crate::camera::CameraState {
            self.state
        }
    };
}
pub(crate) use camera_state_methods;

/// The state after `stop` for a camera with nothing to release: `Streaming` becomes
/// `Opened`, any other state stays.
pub fn stopped_state(state: CameraState) -> CameraState {
    match state {
        CameraState::Streaming => CameraState::Opened,
        other => other,
    }
}

impl CameraError {
    /// Wraps a typed protocol error with context.
    pub fn protocol(
        context: impl Into<String>,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        Self::Protocol { context: context.into(), source: Box::new(source) }
    }
}

/// An RGB-D camera. Object-safe and `Send`, so a daemon holds a `Box<dyn Camera>` on its
/// capture thread.
///
/// Lifecycle: `open` (identity, calibration) → `start` → `next_frame`… → `stop`. After a
/// [`CameraError::Disconnected`], the camera reconnects by itself inside later
/// `next_frame` calls following its [`ReconnectPolicy`], reporting
/// [`CameraState::Reconnecting`] meanwhile.
pub trait Camera: Send {
    /// Connects to the device and reads its identity and calibration.
    ///
    /// # Errors
    /// Device missing, I/O or protocol failure.
    fn open(&mut self) -> Result<(), CameraError>;

    /// Starts streaming.
    ///
    /// # Errors
    /// Not opened, or the device refused the stream configuration.
    fn start(&mut self) -> Result<(), CameraError>;

    /// Waits up to `timeout` for the next frame. `Ok(None)` on timeout (also while a
    /// reconnect is pending).
    ///
    /// # Errors
    /// [`CameraError::Disconnected`] once when the device vanishes; protocol errors for
    /// malformed frames (the stream goes on).
    fn next_frame(&mut self, timeout: Duration) -> Result<Option<Frame>, CameraError>;

    /// Stops streaming (state becomes `Opened`, or `Idle` if the device is gone).
    ///
    /// # Errors
    /// I/O failure while stopping.
    fn stop(&mut self) -> Result<(), CameraError>;

    /// The current lifecycle state.
    fn state(&self) -> CameraState;

    /// Identity of the opened device.
    ///
    /// # Errors
    /// [`CameraError::InvalidState`] before `open`.
    fn device_info(&self) -> Result<&DeviceInfo, CameraError>;

    /// Intrinsics of the configured streams and the depth→colour extrinsics.
    ///
    /// # Errors
    /// [`CameraError::InvalidState`] before `open`.
    fn intrinsics(&self) -> Result<&CameraIntrinsics, CameraError>;

    /// Metres per raw depth unit (D415: 0.001 unless advanced mode changed it).
    ///
    /// # Errors
    /// [`CameraError::InvalidState`] before `open`.
    fn depth_scale(&self) -> Result<f32, CameraError>;

    /// The pick capability ([`PickableCamera`]) of a camera that acts picks out (only
    /// simulators: a real camera observes, the robot acts); `None` by default. See
    /// [`act_out_pick`].
    fn as_pickable(&mut self) -> Option<&mut dyn PickableCamera> {
        None
    }
}
