//! The seam between the pure RealSense protocol and the operating system: a small
//! [`UvcTransport`] trait. The V4L2 backend (capture nodes, mmap streaming, metadata node,
//! `UVCIOC_CTRL_QUERY` for the extension unit) implements it behind the `realsense`
//! feature; tests implement it with a fake device.

use std::time::Duration;

use super::formats::FourCc;

/// Which stream a frame belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StreamKind {
    /// Depth (Z16).
    Depth,
    /// Colour (YUYV / UYVY).
    Color,
}

/// A stream to start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StreamRequest {
    /// Stream.
    pub kind: StreamKind,
    /// Pixel format.
    pub format: FourCc,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Frames per second.
    pub fps: u32,
}

/// One dequeued video buffer with its paired metadata buffer (same `v4l2_buffer.sequence`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawFrame {
    /// Stream.
    pub kind: StreamKind,
    /// Pixel format.
    pub format: FourCc,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Pixel bytes (`bytesused` of the buffer).
    pub data: Vec<u8>,
    /// Metadata buffer (D4XX or UVCH format), if a metadata node is streaming.
    pub metadata: Option<Vec<u8>>,
    /// `v4l2_buffer.sequence`.
    pub sequence: u32,
    /// `v4l2_buffer.timestamp` in µs (host monotonic clock).
    pub host_timestamp_us: u64,
}

/// UVC request codes of an extension-unit query (UVC 1.5 §A.8; reference/realsense.md §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum XuQuery {
    /// Write the current value.
    SetCur = 0x01,
    /// Read the current value.
    GetCur = 0x81,
    /// Read the minimum.
    GetMin = 0x82,
    /// Read the maximum.
    GetMax = 0x83,
    /// Read the resolution (step).
    GetRes = 0x84,
    /// Read the control size (u16).
    GetLen = 0x85,
    /// Read the capabilities byte.
    GetInfo = 0x86,
    /// Read the default value.
    GetDef = 0x87,
}

/// What the transport found when opening.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UsbIdentity {
    /// USB vendor id.
    pub vendor_id: u16,
    /// USB product id.
    pub product_id: u16,
    /// Where the device is (USB port, node paths), for logs.
    pub location: String,
}

/// Errors of a transport.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The device is gone (ENODEV, ENXIO, node vanished).
    #[error("device disconnected")]
    Disconnected,
    /// The device is busy; retry (EIO / EAGAIN / EBUSY on XU queries).
    #[error("device busy")]
    Busy,
    /// No device to open.
    #[error("no device: {0}")]
    NotFound(String),
    /// The driver refused a request (format, control).
    #[error("request refused: {0}")]
    Rejected(String),
    /// Another OS error.
    #[error("I/O error while {context}")]
    Io {
        /// What was being done.
        context: String,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
}

/// UVC access to one D4xx camera.
pub trait UvcTransport: Send {
    /// (Re)discovers and opens the device; called again on every reconnect attempt.
    ///
    /// # Errors
    /// [`TransportError::NotFound`] while the device is absent.
    fn open(&mut self) -> Result<UsbIdentity, TransportError>;

    /// Releases the device (idempotent, infallible: used after an unplug).
    fn close(&mut self);

    /// Extension-unit SET_CUR of `data` on `unit`/`selector`.
    ///
    /// # Errors
    /// Disconnect, busy, I/O.
    fn xu_set(&mut self, unit: u8, selector: u8, data: &[u8]) -> Result<(), TransportError>;

    /// Extension-unit GET_CUR into `data` (its length is the control size).
    ///
    /// # Errors
    /// Disconnect, busy, I/O.
    fn xu_get(&mut self, unit: u8, selector: u8, data: &mut [u8]) -> Result<(), TransportError>;

    /// Any extension-unit query; `data` is read for `SetCur`, written otherwise. The
    /// default serves `SetCur`/`GetCur` through [`UvcTransport::xu_set`] /
    /// [`UvcTransport::xu_get`] and refuses the rest.
    ///
    /// # Errors
    /// Disconnect, busy, I/O; `Rejected` for queries the transport cannot make.
    fn xu_query(
        &mut self,
        unit: u8,
        selector: u8,
        query: XuQuery,
        data: &mut [u8],
    ) -> Result<(), TransportError> {
        match query {
            XuQuery::SetCur => self.xu_set(unit, selector, data),
            XuQuery::GetCur => self.xu_get(unit, selector, data),
            other => Err(TransportError::Rejected(format!(
                "XU query {other:?} (unit {unit}, selector {selector}) is not supported"
            ))),
        }
    }

    /// Configures and starts the streams (and their metadata nodes).
    ///
    /// # Errors
    /// Refused format, disconnect, I/O.
    fn start_streams(&mut self, streams: &[StreamRequest]) -> Result<(), TransportError>;

    /// Stops all streams.
    ///
    /// # Errors
    /// Disconnect, I/O.
    fn stop_streams(&mut self) -> Result<(), TransportError>;

    /// Waits up to `timeout` for the next buffer of any stream; `Ok(None)` on timeout.
    ///
    /// # Errors
    /// Disconnect, I/O.
    fn read_frame(&mut self, timeout: Duration) -> Result<Option<RawFrame>, TransportError>;
}
