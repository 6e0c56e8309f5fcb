//! [`V4l2Transport`]: the real [`UvcTransport`] of a D4xx on Linux (feature `realsense`).
//!
//! - **Discovery**: libusb by VID/PID joined with sysfs ([`super::usb::find_cameras`]);
//!   with a serial, the USB iSerial (ASIC serial) is compared first, then the label serial
//!   from a GVD over the depth XU of each candidate.
//! - **Nodes**: the provisional roles from sysfs are confirmed with VIDIOC_ENUM_FMT (Z16 →
//!   depth, YUYV/UYVY → colour; [`super::modes::classify_node`]).
//! - **Capture**: per stream, S_FMT + S_PARM on the mode chosen by
//!   [`super::modes::choose_mode`], mmap streaming ([`MmapQueue`]); all nodes are
//!   multiplexed in one `poll`.
//! - **Timestamps**: each stream's metadata node (capture + 1) is set to `D4XX` (UVC
//!   header and Intel capture-timing block) or else `UVCH` (UVC header only: device PTS,
//!   no frame counter); its buffers are paired with video buffers by equal
//!   `v4l2_buffer.sequence` (uvcvideo copies the video sequence into the metadata buffer).
//!   Without a metadata node (kernel without `UVC_INFO_META` for the PID) frames carry only
//!   the host monotonic buffer timestamp, which [`super::RealSenseCamera`] then uses.
//! - **Controls**: extension-unit queries with `UVCIOC_CTRL_QUERY` on the depth node
//!   ([`super::uvc_xu`]): HWM, emitter, laser power. Depth units come over HWM.
//! - **Unplug**: `POLLHUP`, ENODEV/EIO from DQBUF/QBUF, ENODEV from ioctls →
//!   [`TransportError::Disconnected`]; the camera's reconnect loop calls [`UvcTransport::open`]
//!   again, which rediscovers the (possibly renumbered) nodes.

use std::collections::VecDeque;
use std::path::Path;
use std::time::{Duration, Instant};

use v4l::video::Capture;
use v4l::Device;

use super::discovery::{DiscoveredDevice, StreamNodes, INTEL_VID};
use super::formats::FourCc;
use super::hwm::{self, HwmCommand, Opcode, DEPTH_XU_UNIT, HWM_BUFFER_SIZE, XU_SELECTOR_HWMONITOR};
use super::modes::{choose_mode, classify_node, fps_from_interval, NodeMode, NodeRole, PollEvent};
use super::transport::{
    RawFrame, StreamKind, StreamRequest, TransportError, UsbIdentity, UvcTransport, XuQuery,
};
use super::usb::{find_cameras, RusbEnumerator, SearchRoots, UsbEnumerator};
use super::uvc_xu::{map_control_errno, map_io_error, map_stream_errno, xu_query};
use super::v4l_stream::{
    enum_format_codes, query_capabilities, set_meta_format, set_video_format, Dequeued, MmapQueue,
    VideoFormat, BUF_FLAG_ERROR, BUF_TYPE_META_CAPTURE, BUF_TYPE_VIDEO_CAPTURE, META_FORMAT_D4XX,
    META_FORMAT_UVCH,
};

/// Default number of mmap buffers per node (librealsense uses 4).
pub const DEFAULT_BUFFERS: u32 = 4;
/// Metadata buffers kept while waiting for their video buffer.
pub const METADATA_RING: usize = 8;

/// Configuration of a [`V4l2Transport`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct V4l2Config {
    /// Where sysfs and `/dev` are.
    pub roots: SearchRoots,
    /// Label serial (GVD) or USB serial to select; `None` takes the first camera.
    pub serial: Option<String>,
    /// mmap buffers per node.
    pub buffers: u32,
    /// Stream the metadata nodes (timestamps, frame counter).
    pub metadata: bool,
}

impl Default for V4l2Config {
    fn default() -> Self {
        Self {
            roots: SearchRoots::default(),
            serial: None,
            buffers: DEFAULT_BUFFERS,
            metadata: true,
        }
    }
}

struct ActiveStream {
    kind: StreamKind,
    format: FourCc,
    width: u32,
    height: u32,
    video: MmapQueue,
    meta: Option<MmapQueue>,
    meta_format: Option<FourCc>,
    meta_ring: VecDeque<(u32, Vec<u8>)>,
}

struct OpenCamera {
    /// Depth capture node, held open for XU queries.
    control: Device,
    depth: StreamNodes,
    color: Option<StreamNodes>,
    streams: Vec<ActiveStream>,
}

/// The Linux V4L2 + uvcvideo transport of a D4xx.
pub struct V4l2Transport<U: UsbEnumerator = RusbEnumerator> {
    config: V4l2Config,
    usb: U,
    open: Option<OpenCamera>,
    pending: VecDeque<RawFrame>,
    metadata_format: Option<FourCc>,
}

impl V4l2Transport<RusbEnumerator> {
    /// A transport over libusb enumeration.
    pub fn new(config: V4l2Config) -> Self {
        Self::with_enumerator(config, RusbEnumerator)
    }
}

/// Opens a V4L2 node (read-write, non-blocking), with errors that say what to fix.
///
/// # Errors
/// `NotFound` for a missing node; `Io` naming permissions for EACCES; `Disconnected` for
/// ENODEV/ENXIO.
pub fn open_node(path: &Path) -> Result<Device, TransportError> {
    // `v4l` unwraps the C-string conversion: refuse interior NULs here.
    if std::os::unix::ffi::OsStrExt::as_bytes(path.as_os_str()).contains(&0) {
        return Err(TransportError::NotFound(format!("{} is not a node path", path.display())));
    }
    Device::with_path(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => TransportError::NotFound(format!(
            "video node {} does not exist (camera unplugged, or nodes renumbered)",
            path.display()
        )),
        std::io::ErrorKind::PermissionDenied => TransportError::Io {
            context: format!(
                "opening {} (permission denied: add the user to group `video` or install \
                 librealsense's udev rules)",
                path.display()
            ),
            source: e,
        },
        _ => map_io_error(e, &format!("opening {}", path.display()), map_control_errno),
    })
}

/// Formats a node lists (VIDIOC_ENUM_FMT).
fn node_formats(device: &Device) -> Result<Vec<FourCc>, TransportError> {
    enum_format_codes(device, BUF_TYPE_VIDEO_CAPTURE)
}

/// Every (format, size, rates) a node offers (discrete sizes; a stepwise interval adds its
/// two end rates).
fn node_modes(device: &Device) -> Result<Vec<NodeMode>, TransportError> {
    use v4l::frameinterval::FrameIntervalEnum;
    use v4l::framesize::FrameSizeEnum;
    let map = |e| map_io_error(e, "enumerating frame sizes", map_control_errno);
    let mut out = Vec::new();
    for format in node_formats(device)? {
        let fourcc = v4l::FourCC::new(&format.0);
        for size in device.enum_framesizes(fourcc).map_err(map)? {
            let FrameSizeEnum::Discrete(d) = size.size else {
                continue;
            };
            let mut fps = Vec::new();
            for iv in device.enum_frameintervals(fourcc, d.width, d.height).map_err(map)? {
                match iv.interval {
                    FrameIntervalEnum::Discrete(f) => {
                        fps.extend(fps_from_interval(f.numerator, f.denominator));
                    }
                    FrameIntervalEnum::Stepwise(s) => {
                        fps.extend(fps_from_interval(s.min.numerator, s.min.denominator));
                        fps.extend(fps_from_interval(s.max.numerator, s.max.denominator));
                    }
                }
            }
            out.push(NodeMode { format, width: d.width, height: d.height, fps });
        }
    }
    Ok(out)
}

/// The nodes of `camera` whose formats say `role` (sysfs guess first).
fn confirm_role(
    camera: &DiscoveredDevice,
    guess: Option<&StreamNodes>,
    role: NodeRole,
) -> Result<Option<StreamNodes>, TransportError> {
    let mut candidates: Vec<&StreamNodes> = guess.into_iter().collect();
    for n in [&camera.depth, &camera.infrared, &camera.color].into_iter().flatten() {
        if !candidates.contains(&n) {
            candidates.push(n);
        }
    }
    candidates.extend(camera.other.iter());
    for nodes in candidates {
        let device = open_node(&nodes.capture)?;
        // Not a V4L2 node at all (ENOTTY) is an error.
        query_capabilities(&device, &nodes.capture.display().to_string())?;
        // No formats: not a video-capture node (e.g. a mis-paired metadata node).
        let formats = node_formats(&device)?;
        if classify_node(&formats) == role {
            return Ok(Some(nodes.clone()));
        }
    }
    Ok(None)
}

impl<U: UsbEnumerator + Send> V4l2Transport<U> {
    /// A transport over any USB enumerator (tests pass a fake).
    pub fn with_enumerator(config: V4l2Config, usb: U) -> Self {
        Self { config, usb, open: None, pending: VecDeque::new(), metadata_format: None }
    }

    /// The configuration.
    pub fn config(&self) -> &V4l2Config {
        &self.config
    }

    /// Metadata format the last `start_streams` got (`D4XX`, `UVCH`, or `None`).
    pub fn metadata_format(&self) -> Option<FourCc> {
        self.metadata_format
    }

    /// GVD serials (label, ASIC) of the camera whose depth node is `control`.
    fn gvd_serials(control: &Device) -> Result<(String, String), TransportError> {
        let cmd = HwmCommand::new(Opcode::Gvd);
        let rejected = |e: hwm::HwmError| TransportError::Rejected(format!("GVD: {e}"));
        let mut frame = cmd.encode_for_xu().map_err(rejected)?;
        let fd = control.handle().fd();
        xu_query(fd, DEPTH_XU_UNIT, XU_SELECTOR_HWMONITOR, XuQuery::SetCur, &mut frame)?;
        let mut buf = vec![0u8; HWM_BUFFER_SIZE];
        xu_query(fd, DEPTH_XU_UNIT, XU_SELECTOR_HWMONITOR, XuQuery::GetCur, &mut buf)?;
        let reply = hwm::reply_from_xu_buffer(cmd.opcode, &buf)
            .and_then(|r| hwm::parse_reply(cmd.opcode, r))
            .map_err(rejected)?;
        let gvd = hwm::parse_gvd(reply).map_err(rejected)?;
        Ok((gvd.serial, gvd.asic_serial))
    }

    fn open_camera(camera: &DiscoveredDevice) -> Result<OpenCamera, TransportError> {
        let not_found = |what: &str| {
            TransportError::NotFound(format!(
                "{} at USB {}: no {what} node among its /dev/video nodes",
                camera.product.name(),
                camera.port
            ))
        };
        let depth = confirm_role(camera, camera.depth.as_ref(), NodeRole::Depth)?
            .ok_or_else(|| not_found("depth (Z16)"))?;
        let color = confirm_role(camera, camera.color.as_ref(), NodeRole::Color)?;
        let control = open_node(&depth.capture)?;
        Ok(OpenCamera { control, depth, color, streams: Vec::new() })
    }

    fn select<'c>(
        &self,
        cameras: &'c [DiscoveredDevice],
    ) -> Result<(OpenCamera, &'c DiscoveredDevice), TransportError> {
        let Some(wanted) = self.config.serial.as_deref() else {
            let camera =
                cameras.first().ok_or_else(|| TransportError::NotFound("no camera".into()))?;
            return Ok((Self::open_camera(camera)?, camera));
        };
        let same = |s: &str| s.trim().eq_ignore_ascii_case(wanted.trim());
        let mut seen = Vec::new();
        for camera in cameras {
            if camera.usb_serial.as_deref().is_some_and(same) {
                return Ok((Self::open_camera(camera)?, camera));
            }
            let opened = match Self::open_camera(camera) {
                Ok(o) => o,
                Err(TransportError::Disconnected) => continue,
                Err(e) => {
                    seen.push(format!("{}: {e}", camera.port));
                    continue;
                }
            };
            match Self::gvd_serials(&opened.control) {
                Ok((label, asic)) if same(&label) || same(&asic) => return Ok((opened, camera)),
                Ok((label, _)) => seen.push(format!("{} has serial {label}", camera.port)),
                Err(e) => seen.push(format!("{}: GVD failed: {e}", camera.port)),
            }
        }
        Err(TransportError::NotFound(format!(
            "no D4xx with serial {wanted}; found: {}",
            if seen.is_empty() { "none".to_owned() } else { seen.join("; ") }
        )))
    }

    fn start_one(
        &self,
        nodes: &StreamNodes,
        req: &StreamRequest,
    ) -> Result<ActiveStream, TransportError> {
        let device = open_node(&nodes.capture)?;
        let modes = node_modes(&device)?;
        let mode = choose_mode(&modes, req).map_err(|e| TransportError::Rejected(e.to_string()))?;
        let ctx =
            format!("setting {:?} to {} {}x{}", req.kind, mode.format, mode.width, mode.height);
        let wanted = VideoFormat { format: mode.format, width: mode.width, height: mode.height };
        let got = set_video_format(&device, wanted).map_err(|e| match e {
            TransportError::Rejected(why) => TransportError::Rejected(format!("{ctx}: {why}")),
            other => other,
        })?;
        if got != wanted {
            return Err(TransportError::Rejected(format!(
                "{ctx}: the driver set {} {}x{}",
                got.format, got.width, got.height
            )));
        }
        device.set_params(&v4l::video::capture::Parameters::with_fps(mode.fps)).map_err(|e| {
            map_io_error(e, &format!("{ctx} @ {} fps", mode.fps), map_control_errno)
        })?;
        let video = MmapQueue::new(device, BUF_TYPE_VIDEO_CAPTURE, self.config.buffers)?;
        let (meta, meta_format) = match (&nodes.metadata, self.config.metadata) {
            (Some(path), true) => open_metadata(path, self.config.buffers)?.unzip(),
            _ => (None, None),
        };
        Ok(ActiveStream {
            kind: req.kind,
            format: mode.format,
            width: mode.width,
            height: mode.height,
            video,
            meta,
            meta_format,
            meta_ring: VecDeque::new(),
        })
    }
}

/// Opens a metadata node as `D4XX` or `UVCH`; `None` (frames keep host timestamps) when
/// the node is not a metadata node or accepts neither. A disconnect is still an error.
fn open_metadata(path: &Path, buffers: u32) -> Result<Option<(MmapQueue, FourCc)>, TransportError> {
    let device = match open_node(path) {
        Ok(d) => d,
        Err(TransportError::Disconnected) => return Err(TransportError::Disconnected),
        Err(_) => return Ok(None),
    };
    let format = match set_meta_format(&device, &[META_FORMAT_D4XX, META_FORMAT_UVCH]) {
        Ok((format, _size)) => format,
        Err(TransportError::Disconnected) => return Err(TransportError::Disconnected),
        Err(_) => return Ok(None),
    };
    match MmapQueue::new(device, BUF_TYPE_META_CAPTURE, buffers) {
        Ok(q) => Ok(Some((q, format))),
        Err(TransportError::Disconnected) => Err(TransportError::Disconnected),
        Err(_) => Ok(None),
    }
}

/// What one queue's poll event asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ready {
    /// Nothing to do.
    No,
    /// Buffers can be dequeued.
    Yes,
    /// `POLLERR`: dequeue to learn why (EIO after an unplug); if nothing dequeues, the
    /// queue errored without a buffer, which uvcvideo only does on disconnect.
    Errored,
}

fn ready(revents: i16) -> Result<Ready, TransportError> {
    match super::modes::classify_poll(revents) {
        PollEvent::Idle => Ok(Ready::No),
        PollEvent::Readable => Ok(Ready::Yes),
        PollEvent::Gone => Err(TransportError::Disconnected),
        PollEvent::Error => Ok(Ready::Errored),
    }
}

/// Fails with `Disconnected` when an errored queue gave nothing.
fn check_drained(ready: Ready, drained: usize) -> Result<(), TransportError> {
    if ready == Ready::Errored && drained == 0 {
        Err(TransportError::Disconnected)
    } else {
        Ok(())
    }
}

/// Keeps a metadata buffer until its video buffer arrives (the oldest goes when full).
fn push_metadata(ring: &mut VecDeque<(u32, Vec<u8>)>, sequence: u32, bytes: Vec<u8>) {
    if ring.len() >= METADATA_RING {
        ring.pop_front();
    }
    ring.push_back((sequence, bytes));
}

/// The metadata buffer with the video buffer's `sequence`, removed from the ring.
fn take_metadata(ring: &mut VecDeque<(u32, Vec<u8>)>, sequence: u32) -> Option<Vec<u8>> {
    let i = ring.iter().position(|(seq, _)| *seq == sequence)?;
    ring.remove(i).map(|(_, bytes)| bytes)
}

impl ActiveStream {
    /// Dequeues every ready metadata buffer into the ring; returns how many.
    fn drain_metadata(&mut self) -> Result<usize, TransportError> {
        let Some(meta) = self.meta.as_mut() else {
            return Ok(0);
        };
        let mut n = 0;
        while let Some(d) = meta.dequeue()? {
            n += 1;
            if d.flags & BUF_FLAG_ERROR == 0 {
                push_metadata(&mut self.meta_ring, d.sequence, meta.data(&d).to_vec());
            }
            meta.requeue(d.index)?;
        }
        Ok(n)
    }

    fn frame(&mut self, d: &Dequeued) -> RawFrame {
        let metadata = take_metadata(&mut self.meta_ring, d.sequence);
        RawFrame {
            kind: self.kind,
            format: self.format,
            width: self.width,
            height: self.height,
            data: self.video.data(d).to_vec(),
            metadata,
            sequence: d.sequence,
            host_timestamp_us: d.timestamp_us,
        }
    }

    /// Dequeues every ready video buffer into `out` (corrupted ones are requeued unseen);
    /// returns how many were dequeued.
    fn drain_video(&mut self, out: &mut VecDeque<RawFrame>) -> Result<usize, TransportError> {
        let mut n = 0;
        while let Some(d) = self.video.dequeue()? {
            n += 1;
            if d.flags & BUF_FLAG_ERROR == 0 {
                let frame = self.frame(&d);
                out.push_back(frame);
            }
            self.video.requeue(d.index)?;
        }
        Ok(n)
    }

    fn stop(&mut self) -> Result<(), TransportError> {
        let meta = self.meta.as_mut().map_or(Ok(()), MmapQueue::stop);
        self.video.stop().and(meta)
    }
}

impl<U: UsbEnumerator + Send> UvcTransport for V4l2Transport<U> {
    fn open(&mut self) -> Result<UsbIdentity, TransportError> {
        self.close();
        let found = find_cameras(&self.config.roots, &self.usb, self.config.serial.as_deref())
            .map_err(|e| match e {
                super::discovery::DiscoveryError::ListClass { path, source } => {
                    TransportError::Io { context: format!("listing {}", path.display()), source }
                }
            })?;
        if found.cameras.is_empty() {
            return Err(TransportError::NotFound(found.report.explain()));
        }
        let (opened, camera) = self.select(&found.cameras)?;
        let location = format!(
            "USB {} (bus {}, address {}, USB {}); depth {}, colour {}",
            camera.port,
            camera.bus.map_or("?".into(), |b| b.to_string()),
            camera.address.map_or("?".into(), |a| a.to_string()),
            camera.usb_version.as_deref().unwrap_or("?"),
            opened.depth.capture.display(),
            opened.color.as_ref().map_or("none".into(), |c| c.capture.display().to_string()),
        );
        self.open = Some(opened);
        Ok(UsbIdentity { vendor_id: INTEL_VID, product_id: camera.product.product_id(), location })
    }

    fn close(&mut self) {
        // Dropping the queues and devices stops streaming, unmaps and closes, ignoring the
        // errors an unplugged device gives.
        self.open = None;
        self.pending.clear();
    }

    fn xu_set(&mut self, unit: u8, selector: u8, data: &[u8]) -> Result<(), TransportError> {
        let mut copy = data.to_vec();
        self.xu_query(unit, selector, XuQuery::SetCur, &mut copy)
    }

    fn xu_get(&mut self, unit: u8, selector: u8, data: &mut [u8]) -> Result<(), TransportError> {
        self.xu_query(unit, selector, XuQuery::GetCur, data)
    }

    fn xu_query(
        &mut self,
        unit: u8,
        selector: u8,
        query: XuQuery,
        data: &mut [u8],
    ) -> Result<(), TransportError> {
        let open = self.open.as_ref().ok_or_else(not_open)?;
        xu_query(open.control.handle().fd(), unit, selector, query, data)
    }

    fn start_streams(&mut self, streams: &[StreamRequest]) -> Result<(), TransportError> {
        self.stop_streams()?;
        let mut active = Vec::new();
        {
            let open = self.open.as_ref().ok_or_else(not_open)?;
            for req in streams {
                let nodes = match req.kind {
                    StreamKind::Depth => &open.depth,
                    StreamKind::Color => open.color.as_ref().ok_or_else(|| {
                        TransportError::Rejected("this camera has no colour node".into())
                    })?,
                };
                active.push(self.start_one(nodes, req)?);
            }
        }
        // Metadata first, so no video buffer completes before its metadata queue runs.
        for s in &mut active {
            if let Some(meta) = s.meta.as_mut() {
                meta.start()?;
            }
            s.video.start()?;
        }
        self.metadata_format = active.iter().find_map(|s| s.meta_format);
        self.pending.clear();
        if let Some(open) = self.open.as_mut() {
            open.streams = active;
        }
        Ok(())
    }

    fn stop_streams(&mut self) -> Result<(), TransportError> {
        self.pending.clear();
        let Some(open) = self.open.as_mut() else {
            return Ok(());
        };
        let mut result = Ok(());
        for mut s in open.streams.drain(..) {
            let r = s.stop();
            if result.is_ok() {
                result = r;
            }
        }
        result
    }

    fn read_frame(&mut self, timeout: Duration) -> Result<Option<RawFrame>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(frame) = self.pending.pop_front() {
                return Ok(Some(frame));
            }
            let open = self.open.as_mut().ok_or_else(not_open)?;
            if open.streams.is_empty() {
                return Err(TransportError::Rejected("no stream is running".into()));
            }
            let mut fds = Vec::with_capacity(open.streams.len() * 2);
            for s in &open.streams {
                fds.push(pollfd(s.video.fd()));
                if let Some(m) = &s.meta {
                    fds.push(pollfd(m.fd()));
                }
            }
            let remaining = deadline.saturating_duration_since(Instant::now());
            let ms = i32::try_from(remaining.as_millis()).unwrap_or(i32::MAX);
            // SAFETY: `fds` is a valid array of `fds.len()` pollfd structs.
            let rc = unsafe { libc::poll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, ms) };
            if rc < 0 {
                let e = std::io::Error::last_os_error();
                if e.raw_os_error() == Some(libc::EINTR) {
                    continue;
                }
                return Err(map_io_error(e, "poll", map_stream_errno));
            }
            if rc == 0 {
                return Ok(None);
            }
            let mut events = fds.iter().map(|p| p.revents);
            for s in &mut open.streams {
                let video = ready(events.next().unwrap_or(0))?;
                if s.meta.is_some() {
                    let meta = ready(events.next().unwrap_or(0))?;
                    if meta != Ready::No {
                        check_drained(meta, s.drain_metadata()?)?;
                    }
                }
                if video != Ready::No {
                    // Metadata completed since the poll first, then the video buffers.
                    s.drain_metadata()?;
                    check_drained(video, s.drain_video(&mut self.pending)?)?;
                }
            }
            if self.pending.is_empty() && Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }
}

fn pollfd(fd: std::os::raw::c_int) -> libc::pollfd {
    libc::pollfd { fd, events: libc::POLLIN, revents: 0 }
}

fn not_open() -> TransportError {
    TransportError::Rejected("the camera is not open".into())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::realsense::usb::tests::{d415_at, fake_sysfs, FakeUsb};

    fn transport(roots: SearchRoots, usb: FakeUsb) -> V4l2Transport<FakeUsb> {
        V4l2Transport::with_enumerator(V4l2Config { roots, ..V4l2Config::default() }, usb)
    }

    #[test]
    fn a_path_with_a_nul_is_refused_not_a_panic() {
        let e = open_node(Path::new("/dev/video\0x")).err();
        assert!(matches!(e, Some(TransportError::NotFound(_))), "{e:?}");
    }

    #[test]
    fn opening_a_missing_node_names_it() {
        let path = Path::new("/dev/video-glint-does-not-exist");
        match open_node(path) {
            Err(TransportError::NotFound(why)) => {
                assert!(why.contains("/dev/video-glint-does-not-exist"), "{why}");
                assert!(why.contains("does not exist"), "{why}");
            }
            Err(e) => panic!("unexpected error {e}"),
            Ok(_) => panic!("opened a missing node"),
        }
    }

    #[test]
    fn no_camera_is_a_not_found_that_explains_the_search() {
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let roots = SearchRoots { sysfs: tmp.path().join("sys"), dev: tmp.path().join("dev") };
        let mut t = transport(roots, FakeUsb(Ok(Vec::new())));
        match t.open() {
            Err(TransportError::NotFound(why)) => {
                assert!(why.contains("VID 0x8086"), "{why}");
                assert!(why.contains("0x0B07 (RealSense D435)"), "{why}");
                assert!(why.contains("/dev/video*"), "{why}");
            }
            other => panic!("expected NotFound, got {other:?}"),
        }
        // Nothing is open: controls and reads are refused, not crashes.
        assert!(matches!(t.xu_get(3, 2, &mut [0u8; 1]), Err(TransportError::Rejected(_))));
        assert!(matches!(t.read_frame(Duration::ZERO), Err(TransportError::Rejected(_))));
        assert!(matches!(t.stop_streams(), Ok(())));
    }

    #[test]
    fn vanished_nodes_are_not_found_and_non_v4l2_nodes_are_io_errors() {
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let roots = fake_sysfs(tmp.path());
        // The fake /dev nodes are plain files: opening works, VIDIOC_QUERYCAP fails (ENOTTY).
        let mut t = transport(roots.clone(), FakeUsb(Ok(vec![d415_at(2, 5)])));
        match t.open() {
            Err(TransportError::Io { context, .. }) => {
                assert!(context.starts_with("VIDIOC_QUERYCAP on "), "{context}");
                assert!(context.ends_with("video2"), "{context}");
            }
            other => panic!("expected a QUERYCAP I/O error, got {other:?}"),
        }
        // Unplugged between the sysfs walk and the open: the node files are gone.
        for n in 2..=7 {
            std::fs::remove_file(roots.dev.join(format!("video{n}")))
                .unwrap_or_else(|e| panic!("{e}"));
        }
        match t.open() {
            Err(TransportError::NotFound(why)) => assert!(why.contains("video2"), "{why}"),
            other => panic!("expected NotFound, got {other:?}"),
        }
    }

    #[test]
    fn metadata_pairs_by_sequence_and_the_ring_is_bounded() {
        let mut ring = VecDeque::new();
        for seq in 0..(METADATA_RING as u32 + 3) {
            push_metadata(&mut ring, seq, vec![seq as u8]);
        }
        assert_eq!(ring.len(), METADATA_RING);
        // The three oldest were dropped; a video buffer without metadata gets none.
        assert_eq!(take_metadata(&mut ring, 1), None);
        assert_eq!(take_metadata(&mut ring, 5), Some(vec![5]));
        assert_eq!(take_metadata(&mut ring, 5), None);
        assert_eq!(ring.len(), METADATA_RING - 1);
    }

    #[test]
    fn poll_bits_match_libc() {
        use crate::camera::realsense::modes::poll_bits;
        assert_eq!(poll_bits::POLLIN, libc::POLLIN);
        assert_eq!(poll_bits::POLLPRI, libc::POLLPRI);
        assert_eq!(poll_bits::POLLERR, libc::POLLERR);
        assert_eq!(poll_bits::POLLHUP, libc::POLLHUP);
        assert_eq!(poll_bits::POLLNVAL, libc::POLLNVAL);
        assert_eq!(poll_bits::POLLRDNORM, libc::POLLRDNORM);
        assert_eq!(
            ready(libc::POLLERR | libc::POLLHUP).err().map(|e| e.to_string()),
            Some("device disconnected".into())
        );
        assert!(matches!(ready(libc::POLLERR), Ok(Ready::Errored)));
        assert!(matches!(check_drained(Ready::Errored, 0), Err(TransportError::Disconnected)));
        assert!(check_drained(Ready::Errored, 1).is_ok());
        assert!(check_drained(Ready::Yes, 0).is_ok());
    }
}
