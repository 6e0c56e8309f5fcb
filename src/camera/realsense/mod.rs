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
//! - [`modes`]: stream-mode negotiation and node roles from what V4L2 enumerates.
//! - [`usb`]: USB (libusb) enumeration joined with sysfs; the "no camera" report.
//! - Feature `realsense` (default), on Linux only: [`uvc_xu`] (`UVCIOC_CTRL_QUERY`, errno
//!   mapping), [`v4l_stream`] (mmap streaming), [`v4l_transport`] ([`V4l2Transport`], the
//!   Linux [`UvcTransport`]) and [`usb::RusbEnumerator`].

pub mod calibration;
pub mod device;
pub mod discovery;
pub mod formats;
pub mod hwm;
pub mod intrinsics;
pub mod metadata;
pub mod modes;
pub mod transport;
pub mod usb;
#[cfg(all(feature = "realsense", target_os = "linux"))]
pub mod uvc_xu;
#[cfg(all(feature = "realsense", target_os = "linux"))]
pub mod v4l_stream;
#[cfg(all(feature = "realsense", target_os = "linux"))]
pub mod v4l_transport;

pub use device::{
    CameraStats, DeviceCalibration, EmitterMode, LaserPowerRange, RealSenseCamera, RealSenseConfig,
    StreamProfile,
};
pub use transport::{
    RawFrame, StreamKind, StreamRequest, TransportError, UsbIdentity, UvcTransport, XuQuery,
};
#[cfg(all(feature = "realsense", target_os = "linux"))]
pub use v4l_transport::{V4l2Config, V4l2Transport};
