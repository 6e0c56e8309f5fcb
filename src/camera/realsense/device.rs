//! [`RealSenseCamera`]: a D4xx camera implemented entirely on the protocol modules, over
//! any [`UvcTransport`]: open → GVD → depth units → calibration → intrinsics → start
//! streams → frames (Z16 + YUYV/UYVY decode, metadata timestamps) → on unplug a
//! `Disconnected` error and state, then reconnect with backoff.

use std::time::{Duration, Instant};

mod controls;
pub use controls::LaserPowerRange;

use super::calibration::{
    CoefficientsTable, RgbCalibrationTable, COEFFICIENTS_TABLE_ID, RGB_CALIBRATION_TABLE_ID,
};
use super::discovery::{D4xxProduct, INTEL_VID};
use super::formats::{depth_m_from_z16, rgb_from_color, FourCc};
use super::hwm::{
    self, parse_reply, reply_from_xu_buffer, GvdInfo, HwmCommand, HwmError, Opcode, RecParam,
    ADV_DEPTH_TABLE_P1, DEPTH_XU_UNIT, HWM_BUFFER_SIZE, REC_PARAMS_MIN_FIRMWARE,
    XU_SELECTOR_EMITTER, XU_SELECTOR_HWMONITOR,
};
use super::intrinsics::{color_intrinsics, color_t_depth, depth_intrinsics};
use super::metadata::{parse_metadata, TimestampUnwrapper};
use super::transport::{RawFrame, StreamKind, StreamRequest, TransportError, UvcTransport};
use crate::camera::align::align_depth_to_color;
use crate::camera::{
    CameraError, CameraIntrinsics, CameraState, DeviceInfo, Frame, ReconnectPolicy,
};

/// How often a busy (EIO/EAGAIN/EBUSY) XU query is retried.
pub const XU_BUSY_RETRIES: u32 = 5;
/// Pause between busy retries.
pub const XU_BUSY_RETRY_DELAY: Duration = Duration::from_millis(10);
/// Default stream size (D415 USB3 default profile, `rs415_device::get_profiles_tags`).
pub const DEFAULT_WIDTH: u32 = 1280;
/// Default stream height.
pub const DEFAULT_HEIGHT: u32 = 720;
/// Default frame rate.
pub const DEFAULT_FPS: u32 = 30;

/// Projector mode (depth XU selector 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum EmitterMode {
    /// Projector off.
    Off = 0,
    /// Laser on.
    Laser = 1,
    /// Automatic.
    Auto = 2,
}

/// Size and rate of one stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StreamProfile {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Frames per second.
    pub fps: u32,
}

impl Default for StreamProfile {
    fn default() -> Self {
        Self { width: DEFAULT_WIDTH, height: DEFAULT_HEIGHT, fps: DEFAULT_FPS }
    }
}

/// Configuration of a [`RealSenseCamera`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RealSenseConfig {
    /// Depth stream (Z16).
    pub depth: StreamProfile,
    /// Colour stream.
    pub color: StreamProfile,
    /// Colour pixel format (YUYV by default; UYVY also decodes).
    pub color_format: FourCc,
    /// Fill [`Frame::depth_aligned_to_color`].
    pub align_depth_to_color: bool,
    /// Projector mode set on every start; `None` leaves the device's setting.
    pub emitter: Option<EmitterMode>,
    /// Laser power (mW) set on every start, checked against the device's range; `None`
    /// leaves the device's setting.
    pub laser_power_mw: Option<u16>,
    /// Reconnect backoff after an unplug.
    pub reconnect: ReconnectPolicy,
}

impl Default for RealSenseConfig {
    fn default() -> Self {
        Self {
            depth: StreamProfile::default(),
            color: StreamProfile::default(),
            color_format: FourCc::YUYV,
            align_depth_to_color: true,
            emitter: None,
            laser_power_mw: None,
            reconnect: ReconnectPolicy::default(),
        }
    }
}

/// Everything read from the device's calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct DeviceCalibration {
    /// Depth coefficients table (id 25).
    pub coefficients: CoefficientsTable,
    /// RGB calibration table (id 32).
    pub rgb: RgbCalibrationTable,
    /// RECPARAMSGET items (empty when the firmware is older or refused).
    pub rec_params: Vec<RecParam>,
}

/// Counters a daemon can export.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CameraStats {
    /// Frames delivered.
    pub frames: u64,
    /// Single-stream buffers replaced before a partner arrived.
    pub unpaired_dropped: u64,
    /// Buffers rejected as malformed.
    pub malformed: u64,
    /// Disconnects seen.
    pub disconnects: u64,
    /// Successful reconnects.
    pub reconnects: u64,
}

struct PendingDepth {
    depth_m: Vec<f32>,
    device_timestamp_us: u64,
    frame_counter: u64,
}

/// What one open yields.
struct Opened {
    info: DeviceInfo,
    gvd: GvdInfo,
    calibration: DeviceCalibration,
    intrinsics: CameraIntrinsics,
    depth_scale_m: f32,
}

/// A RealSense D4xx camera over a [`UvcTransport`].
pub struct RealSenseCamera<T: UvcTransport> {
    transport: T,
    config: RealSenseConfig,
    state: CameraState,
    opened: Option<Opened>,
    pending_depth: Option<PendingDepth>,
    pending_color: Option<Vec<u8>>,
    timestamps: TimestampUnwrapper,
    attempt: u32,
    next_attempt_at: Option<Instant>,
    last_reconnect_error: Option<String>,
    stats: CameraStats,
}

fn device_label(opened: &Option<Opened>) -> String {
    match opened {
        Some(o) => format!("{} {}", o.info.name, o.info.serial),
        None => "RealSense".to_owned(),
    }
}

impl<T: UvcTransport> RealSenseCamera<T> {
    /// A camera that will use `transport`; nothing is opened yet.
    pub fn new(transport: T, config: RealSenseConfig) -> Self {
        Self {
            transport,
            config,
            state: CameraState::Idle,
            opened: None,
            pending_depth: None,
            pending_color: None,
            timestamps: TimestampUnwrapper::default(),
            attempt: 0,
            next_attempt_at: None,
            last_reconnect_error: None,
            stats: CameraStats::default(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &RealSenseConfig {
        &self.config
    }

    /// Counters.
    pub fn stats(&self) -> CameraStats {
        self.stats
    }

    /// The calibration read at open.
    pub fn calibration(&self) -> Option<&DeviceCalibration> {
        self.opened.as_ref().map(|o| &o.calibration)
    }

    /// GVD of the opened device (firmware, label and ASIC serials).
    pub fn gvd(&self) -> Option<&GvdInfo> {
        self.opened.as_ref().map(|o| &o.gvd)
    }

    /// Why the last reconnect attempt failed, if it did.
    pub fn last_reconnect_error(&self) -> Option<&str> {
        self.last_reconnect_error.as_deref()
    }

    /// The transport (tests and diagnostics).
    pub fn transport(&self) -> &T {
        &self.transport
    }

    fn map_transport(&mut self, context: &str, e: TransportError) -> CameraError {
        match e {
            TransportError::Disconnected => {
                CameraError::Disconnected { device: device_label(&self.opened) }
            }
            TransportError::Io { source, .. } => {
                CameraError::Io { context: context.to_owned(), source }
            }
            TransportError::NotFound(what) => CameraError::NotFound(what),
            other => CameraError::protocol(context.to_owned(), other),
        }
    }

    /// Sends one HWM command over the depth XU and returns the reply payload.
    ///
    /// # Errors
    /// Transport failures, device error codes, malformed replies.
    pub fn hwm(&mut self, cmd: &HwmCommand) -> Result<Vec<u8>, CameraError> {
        let context = format!("HWM command 0x{:02X}", cmd.opcode);
        let frame = cmd.encode_for_xu().map_err(|e| CameraError::protocol(context.clone(), e))?;
        let mut buf = vec![0u8; HWM_BUFFER_SIZE];
        let mut tries = 0;
        loop {
            let result =
                self.transport.xu_set(DEPTH_XU_UNIT, XU_SELECTOR_HWMONITOR, &frame).and_then(
                    |()| self.transport.xu_get(DEPTH_XU_UNIT, XU_SELECTOR_HWMONITOR, &mut buf),
                );
            match result {
                Ok(()) => break,
                Err(TransportError::Busy) if tries < XU_BUSY_RETRIES => {
                    tries += 1;
                    std::thread::sleep(XU_BUSY_RETRY_DELAY);
                }
                Err(e) => return Err(self.map_transport(&context, e)),
            }
        }
        let reply = reply_from_xu_buffer(cmd.opcode, &buf)
            .and_then(|r| parse_reply(cmd.opcode, r))
            .map_err(|e| CameraError::protocol(context, e))?;
        Ok(reply.to_vec())
    }

    /// Sets the projector mode.
    ///
    /// # Errors
    /// Transport failures.
    pub fn set_emitter(&mut self, mode: EmitterMode) -> Result<(), CameraError> {
        self.transport
            .xu_set(DEPTH_XU_UNIT, XU_SELECTOR_EMITTER, &[mode as u8])
            .map_err(|e| self.map_transport("setting the emitter", e))
    }

    fn read_table<R>(
        &mut self,
        id: u32,
        parse: impl Fn(&[u8]) -> Result<R, super::calibration::CalibrationError>,
    ) -> Result<R, CameraError> {
        let payload = self.hwm(&HwmCommand::new(Opcode::GetIntCal).with_p1(id))?;
        parse(&payload).map_err(|e| CameraError::protocol(format!("reading table {id}"), e))
    }

    /// The whole open sequence; no state changes.
    fn open_device(&mut self) -> Result<Opened, CameraError> {
        let identity = self.transport.open().map_err(|e| self.map_transport("opening", e))?;
        let product = D4xxProduct::from_product_id(identity.product_id)
            .filter(|_| identity.vendor_id == INTEL_VID)
            .ok_or_else(|| {
                CameraError::Unsupported(format!(
                    "USB device {:04x}:{:04x} is not a supported RealSense D4xx",
                    identity.vendor_id, identity.product_id
                ))
            })?;
        let gvd_payload = self.hwm(&HwmCommand::new(Opcode::Gvd))?;
        let gvd =
            hwm::parse_gvd(&gvd_payload).map_err(|e| CameraError::protocol("parsing GVD", e))?;

        let advanced = self.hwm(&HwmCommand::new(Opcode::AdvancedModeQuery))?;
        let advanced = hwm::parse_advanced_mode(&advanced)
            .map_err(|e| CameraError::protocol("querying advanced mode", e))?;
        let depth_scale_m = if advanced {
            let t = self.hwm(&HwmCommand::new(Opcode::GetAdvanced).with_p1(ADV_DEPTH_TABLE_P1))?;
            let t = hwm::parse_depth_table(&t)
                .map_err(|e| CameraError::protocol("reading the depth table", e))?;
            if t.depth_units_um == 0 {
                return Err(CameraError::protocol(
                    "reading the depth table",
                    HwmError::ReplyTooShort {
                        opcode: Opcode::GetAdvanced as u32,
                        len: 0,
                        needed: 4,
                    },
                ));
            }
            t.depth_scale_m() as f32
        } else {
            product.default_depth_scale_m()
        };

        let coefficients = self.read_table(COEFFICIENTS_TABLE_ID, CoefficientsTable::parse)?;
        let rgb = self.read_table(RGB_CALIBRATION_TABLE_ID, RgbCalibrationTable::parse)?;
        let rec_params = if gvd.firmware >= REC_PARAMS_MIN_FIRMWARE {
            match self.hwm(&HwmCommand::new(Opcode::RecParamsGet)) {
                Ok(p) => hwm::parse_rec_params(&p)
                    .map_err(|e| CameraError::protocol("parsing RECPARAMSGET", e))?,
                // librealsense falls back to the coefficients table when refused.
                Err(CameraError::Protocol { .. }) => Vec::new(),
                Err(e) => return Err(e),
            }
        } else {
            Vec::new()
        };
        let (d, c) = (self.config.depth, self.config.color);
        let intr = |e| CameraError::protocol("computing intrinsics", e);
        let intrinsics = CameraIntrinsics {
            depth: depth_intrinsics(&coefficients, &rec_params, d.width, d.height).map_err(intr)?,
            color: color_intrinsics(&rgb, c.width, c.height).map_err(intr)?,
            color_t_depth: color_t_depth(&rgb),
        };
        let info = DeviceInfo {
            name: product.name().to_owned(),
            product_id: identity.product_id,
            serial: gvd.serial.clone(),
            firmware: gvd.firmware.to_string(),
            location: identity.location,
        };
        Ok(Opened {
            info,
            gvd,
            calibration: DeviceCalibration { coefficients, rgb, rec_params },
            intrinsics,
            depth_scale_m,
        })
    }

    fn start_device(&mut self) -> Result<(), CameraError> {
        if let Some(mode) = self.config.emitter {
            self.set_emitter(mode)?;
        }
        if let Some(mw) = self.config.laser_power_mw {
            self.set_laser_power_mw(mw)?;
        }
        let (d, c) = (self.config.depth, self.config.color);
        let streams = [
            StreamRequest {
                kind: StreamKind::Depth,
                format: FourCc::Z16,
                width: d.width,
                height: d.height,
                fps: d.fps,
            },
            StreamRequest {
                kind: StreamKind::Color,
                format: self.config.color_format,
                width: c.width,
                height: c.height,
                fps: c.fps,
            },
        ];
        self.transport
            .start_streams(&streams)
            .map_err(|e| self.map_transport("starting streams", e))?;
        self.pending_depth = None;
        self.pending_color = None;
        self.timestamps.reset();
        Ok(())
    }

    fn enter_disconnected(&mut self) {
        self.transport.close();
        self.state = CameraState::Disconnected;
        self.stats.disconnects += 1;
        self.attempt = 1;
        self.next_attempt_at = Some(Instant::now() + self.config.reconnect.delay_for_attempt(1));
        self.pending_depth = None;
        self.pending_color = None;
    }

    /// One reconnect attempt if due (waiting for it within `deadline`). `true` once
    /// streaming again.
    fn try_reconnect(&mut self, deadline: Instant) -> bool {
        let now = Instant::now();
        let due = self.next_attempt_at.unwrap_or(now);
        if due > now {
            let wake = due.min(deadline);
            std::thread::sleep(wake.saturating_duration_since(now));
            if Instant::now() < due {
                return false;
            }
        }
        self.state = CameraState::Reconnecting { attempt: self.attempt };
        let result = self.open_device().and_then(|opened| {
            self.opened = Some(opened);
            self.start_device()
        });
        match result {
            Ok(()) => {
                self.state = CameraState::Streaming;
                self.stats.reconnects += 1;
                self.attempt = 0;
                self.next_attempt_at = None;
                self.last_reconnect_error = None;
                true
            }
            Err(e) => {
                self.transport.close();
                self.last_reconnect_error = Some(error_chain(&e));
                self.attempt = self.attempt.saturating_add(1);
                self.state = CameraState::Reconnecting { attempt: self.attempt };
                self.next_attempt_at =
                    Some(Instant::now() + self.config.reconnect.delay_for_attempt(self.attempt));
                false
            }
        }
    }

    /// Decodes one buffer; returns a frame when it completes a depth + colour pair.
    fn accept(&mut self, raw: RawFrame) -> Result<Option<Frame>, CameraError> {
        let Some(opened) = &self.opened else {
            return Err(CameraError::InvalidState { operation: "decode", state: self.state });
        };
        let (depth_k, color_k) = (opened.intrinsics.depth, opened.intrinsics.color);
        let scale = opened.depth_scale_m;
        let expect = match raw.kind {
            StreamKind::Depth => depth_k.pinhole,
            StreamKind::Color => color_k.pinhole,
        };
        if (raw.width, raw.height) != (expect.width, expect.height) {
            self.stats.malformed += 1;
            return Err(CameraError::Unsupported(format!(
                "{:?} frame is {}x{}, configured {}x{}",
                raw.kind, raw.width, raw.height, expect.width, expect.height
            )));
        }
        match raw.kind {
            StreamKind::Depth => {
                if raw.format != FourCc::Z16 {
                    self.stats.malformed += 1;
                    return Err(CameraError::Unsupported(format!("depth format {}", raw.format)));
                }
                let mut depth_m = Vec::new();
                if let Err(e) =
                    depth_m_from_z16(&raw.data, raw.width, raw.height, scale, &mut depth_m)
                {
                    self.stats.malformed += 1;
                    return Err(CameraError::protocol("decoding a depth frame", e));
                }
                let md = match raw.metadata.as_deref().map(parse_metadata).transpose() {
                    Ok(md) => md,
                    Err(e) => {
                        self.stats.malformed += 1;
                        return Err(CameraError::protocol("parsing depth metadata", e));
                    }
                };
                let device_timestamp_us = match md.as_ref().and_then(|m| m.device_timestamp_us()) {
                    Some(pts) => self.timestamps.unwrap(pts),
                    None => raw.host_timestamp_us,
                };
                let frame_counter = md
                    .as_ref()
                    .and_then(|m| m.frame_counter())
                    .map_or(u64::from(raw.sequence), u64::from);
                if self.pending_depth.is_some() {
                    self.stats.unpaired_dropped += 1;
                }
                self.pending_depth =
                    Some(PendingDepth { depth_m, device_timestamp_us, frame_counter });
            }
            StreamKind::Color => {
                let mut rgb = Vec::new();
                if let Err(e) =
                    rgb_from_color(raw.format, &raw.data, raw.width, raw.height, &mut rgb)
                {
                    self.stats.malformed += 1;
                    return Err(CameraError::protocol("decoding a colour frame", e));
                }
                if self.pending_color.is_some() {
                    self.stats.unpaired_dropped += 1;
                }
                self.pending_color = Some(rgb);
            }
        }
        if self.pending_depth.is_none() || self.pending_color.is_none() {
            return Ok(None);
        }
        let (Some(depth), Some(rgb)) = (self.pending_depth.take(), self.pending_color.take())
        else {
            return Ok(None);
        };
        let aligned = if self.config.align_depth_to_color {
            let mut out = Vec::new();
            align_depth_to_color(
                &depth.depth_m,
                &depth_k,
                &color_k,
                &opened.intrinsics.color_t_depth,
                &mut out,
            )
            .map_err(|e| CameraError::protocol("aligning depth to colour", e))?;
            Some(out)
        } else {
            None
        };
        self.stats.frames += 1;
        Ok(Some(Frame {
            rgb,
            depth_m: depth.depth_m,
            depth_aligned_to_color: aligned,
            color_intrinsics: color_k,
            depth_intrinsics: depth_k,
            device_timestamp_us: depth.device_timestamp_us,
            frame_counter: depth.frame_counter,
            instance_masks: None,
        }))
    }
}

/// An error and its sources on one line.
fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cur = c.source();
    }
    s
}

impl<T: UvcTransport> crate::camera::Camera for RealSenseCamera<T> {
    fn open(&mut self) -> Result<(), CameraError> {
        if self.state != CameraState::Idle {
            return Err(CameraError::InvalidState { operation: "open", state: self.state });
        }
        match self.open_device() {
            Ok(opened) => {
                self.opened = Some(opened);
                self.state = CameraState::Opened;
                Ok(())
            }
            Err(e) => {
                self.transport.close();
                Err(e)
            }
        }
    }

    fn start(&mut self) -> Result<(), CameraError> {
        if self.state != CameraState::Opened {
            return Err(CameraError::InvalidState { operation: "start", state: self.state });
        }
        match self.start_device() {
            Ok(()) => {
                self.state = CameraState::Streaming;
                Ok(())
            }
            Err(e @ CameraError::Disconnected { .. }) => {
                self.enter_disconnected();
                Err(e)
            }
            Err(e) => Err(e),
        }
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Option<Frame>, CameraError> {
        let deadline = Instant::now() + timeout;
        match self.state {
            CameraState::Idle | CameraState::Opened => {
                return Err(CameraError::InvalidState {
                    operation: "read frames",
                    state: self.state,
                });
            }
            CameraState::Disconnected | CameraState::Reconnecting { .. } => {
                if !self.try_reconnect(deadline) {
                    return Ok(None);
                }
            }
            CameraState::Streaming => {}
        }
        loop {
            let remaining = deadline.saturating_duration_since(Instant::now());
            match self.transport.read_frame(remaining) {
                Ok(None) => return Ok(None),
                Ok(Some(raw)) => {
                    if let Some(frame) = self.accept(raw)? {
                        return Ok(Some(frame));
                    }
                    if remaining.is_zero() {
                        return Ok(None);
                    }
                }
                Err(TransportError::Disconnected) => {
                    let device = device_label(&self.opened);
                    self.enter_disconnected();
                    return Err(CameraError::Disconnected { device });
                }
                Err(TransportError::Busy) if !remaining.is_zero() => {}
                Err(e) => return Err(self.map_transport("reading a frame", e)),
            }
        }
    }

    fn stop(&mut self) -> Result<(), CameraError> {
        match self.state {
            CameraState::Streaming => {
                self.state = CameraState::Opened;
                self.pending_depth = None;
                self.pending_color = None;
                match self.transport.stop_streams() {
                    Ok(()) => Ok(()),
                    Err(TransportError::Disconnected) => {
                        self.transport.close();
                        self.state = CameraState::Idle;
                        Ok(())
                    }
                    Err(e) => Err(self.map_transport("stopping streams", e)),
                }
            }
            CameraState::Disconnected | CameraState::Reconnecting { .. } => {
                self.transport.close();
                self.state = CameraState::Idle;
                self.next_attempt_at = None;
                Ok(())
            }
            CameraState::Idle | CameraState::Opened => Ok(()),
        }
    }

    fn state(&self) -> CameraState {
        self.state
    }

    fn device_info(&self) -> Result<&DeviceInfo, CameraError> {
        self.opened
            .as_ref()
            .map(|o| &o.info)
            .ok_or(CameraError::InvalidState { operation: "read device info", state: self.state })
    }

    fn intrinsics(&self) -> Result<&CameraIntrinsics, CameraError> {
        self.opened
            .as_ref()
            .map(|o| &o.intrinsics)
            .ok_or(CameraError::InvalidState { operation: "read intrinsics", state: self.state })
    }

    fn depth_scale(&self) -> Result<f32, CameraError> {
        self.opened.as_ref().map(|o| o.depth_scale_m).ok_or(CameraError::InvalidState {
            operation: "read the depth scale",
            state: self.state,
        })
    }
}
