//! Intel RealSense D4xx without librealsense (reference/realsense.md). Pure protocol code,
//! tested on byte fixtures; the OS-facing part is the [`UvcTransport`] trait.
//!
//! - [`hwm`]: hardware-monitor command framing over the depth XU, GVD, advanced mode.
//! - [`calibration`]: GETINTCAL tables (header, CRC32, coefficients, RGB calibration).
//! - [`intrinsics`]: per-resolution intrinsics and extrinsics as librealsense computes them.
//! - [`formats`]: Z16 / YUYV / UYVY decoding with size validation.
//! - [`metadata`]: UVC + Intel metadata (timestamps, frame counter).
//! - [`discovery`]: VID/PID → `/dev/videoN` through sysfs.
//! - [`device`]: [`RealSenseCamera`], the [`crate::camera::Camera`] on top of all of it.

pub mod calibration;
pub mod device;
pub mod discovery;
pub mod formats;
pub mod hwm;
pub mod intrinsics;
pub mod metadata;
pub mod transport;

pub use device::{
    CameraStats, DeviceCalibration, EmitterMode, RealSenseCamera, RealSenseConfig, StreamProfile,
};
pub use transport::{
    RawFrame, StreamKind, StreamRequest, TransportError, UsbIdentity, UvcTransport,
};
