//! V4L2 memory-mapped streaming on one node (video or metadata capture), on the `v4l`
//! crate's device handle, ioctl wrapper and bindgen'd `videodev2.h` structs.
//!
//! `v4l`'s own `io::mmap::Stream` is not used: it polls one node at a time (a D4xx needs
//! depth, colour and their metadata nodes multiplexed in one `poll`), starts lazily on the
//! first `next()` (so an external `poll` before it sees `POLLERR`), and panics in `Drop`
//! when `STREAMOFF` fails with anything but ENODEV — an unplug must never crash glint.
//! [`MmapQueue`] does REQBUFS → QUERYBUF + mmap → QBUF all → STREAMON, then non-blocking
//! DQBUF/QBUF, and tears down (STREAMOFF, munmap, REQBUFS 0) in `Drop` ignoring errors.
//!
//! What still comes from `v4l`: the device handle (its `Drop` unwraps `close(2)`, which
//! cannot fail for a V4L2 fd it owns: V4L2 files have no `flush`, and the VFS ignores the
//! driver's `release` result), the ioctl wrapper and request numbers, the bindgen'd structs,
//! frame-size/interval enumeration and S_PARM.

use std::os::raw::{c_int, c_void};

use v4l::v4l2;
use v4l::v4l_sys::{v4l2_buffer, v4l2_capability, v4l2_fmtdesc, v4l2_format, v4l2_requestbuffers};
use v4l::Device;

use super::formats::FourCc;
use super::transport::TransportError;
use super::uvc_xu::{map_control_errno, map_io_error, map_stream_errno};

/// `V4L2_BUF_TYPE_VIDEO_CAPTURE`.
pub const BUF_TYPE_VIDEO_CAPTURE: u32 = v4l::buffer::Type::VideoCapture as u32;
/// `V4L2_BUF_TYPE_META_CAPTURE`.
pub const BUF_TYPE_META_CAPTURE: u32 = v4l::buffer::Type::MetaCapture as u32;
/// `V4L2_MEMORY_MMAP`.
const MEMORY_MMAP: u32 = v4l::memory::Memory::Mmap as u32;
/// Upper bound on buffers a queue asks for (the driver may grant fewer).
pub const MAX_BUFFERS: u32 = 32;
/// Microseconds per second, for `struct timeval` → µs.
const US_PER_S: u64 = 1_000_000;

/// D4xx metadata format `'D4XX'` (UVC header + Intel blocks), preferred.
pub const META_FORMAT_D4XX: FourCc = FourCc(*b"D4XX");
/// Standard UVC metadata format `'UVCH'` (12-byte UVC header only), the fallback.
pub const META_FORMAT_UVCH: FourCc = FourCc(*b"UVCH");

/// One dequeued buffer's bookkeeping.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dequeued {
    /// Buffer index, to requeue.
    pub index: u32,
    /// Bytes of payload.
    pub bytesused: u32,
    /// `v4l2_buffer.sequence`.
    pub sequence: u32,
    /// `v4l2_buffer.timestamp` (CLOCK_MONOTONIC) in µs.
    pub timestamp_us: u64,
    /// `V4L2_BUF_FLAG_*`.
    pub flags: u32,
}

/// `V4L2_BUF_FLAG_ERROR`: the buffer holds a corrupted frame (still to be requeued).
pub const BUF_FLAG_ERROR: u32 = 0x0000_0040;

struct Mapping {
    ptr: *mut c_void,
    len: usize,
}

/// Memory-mapped buffers of one node, streaming or not.
pub struct MmapQueue {
    device: Device,
    buf_type: u32,
    buffers: Vec<Mapping>,
    streaming: bool,
}

// SAFETY: the mappings are private to this queue (no aliasing handles are given out beyond
// borrows of `&self`), and the fd may be used from any thread.
unsafe impl Send for MmapQueue {}

fn ioctl<T>(device: &Device, request: v4l2::vidioc::_IOC_TYPE, arg: &mut T) -> std::io::Result<()> {
    // SAFETY: every call site passes the videodev2 struct its request number encodes.
    unsafe { v4l2::ioctl(device.handle().fd(), request, arg as *mut T as *mut c_void) }
}

/// Most formats one node is asked to list (a bound against a looping driver).
pub const MAX_FORMATS: u32 = 64;

// The three helpers below issue QUERYCAP / ENUM_FMT / S_FMT directly instead of through
// `v4l`'s wrappers, which panic on some driver replies (`from_utf8(..).unwrap()` on the
// description strings, `expect` on unknown colorspace / transfer-function values) and
// hide ENUM_FMT errors behind an empty list.

/// VIDIOC_QUERYCAP: fails unless `device` is a V4L2 node.
///
/// # Errors
/// Mapped errno (ENOTTY for a non-V4L2 file → `Io`, ENODEV → `Disconnected`).
pub fn query_capabilities(device: &Device, what: &str) -> Result<(), TransportError> {
    // SAFETY: all-zero is a valid v4l2_capability.
    let mut caps: v4l2_capability = unsafe { std::mem::zeroed() };
    ioctl(device, v4l2::vidioc::VIDIOC_QUERYCAP, &mut caps)
        .map_err(|e| map_io_error(e, &format!("VIDIOC_QUERYCAP on {what}"), map_control_errno))
}

/// VIDIOC_ENUM_FMT over `buf_type`: the fourccs a node lists (EINVAL ends the list).
///
/// # Errors
/// Any other errno, mapped.
pub fn enum_format_codes(device: &Device, buf_type: u32) -> Result<Vec<FourCc>, TransportError> {
    let mut out = Vec::new();
    for index in 0..MAX_FORMATS {
        // SAFETY: all-zero is a valid v4l2_fmtdesc.
        let mut desc: v4l2_fmtdesc = unsafe { std::mem::zeroed() };
        desc.index = index;
        desc.type_ = buf_type;
        match ioctl(device, v4l2::vidioc::VIDIOC_ENUM_FMT, &mut desc) {
            Ok(()) => out.push(FourCc(desc.pixelformat.to_le_bytes())),
            Err(e) if e.raw_os_error() == Some(libc::EINVAL) => break,
            Err(e) => return Err(map_io_error(e, "VIDIOC_ENUM_FMT", map_control_errno)),
        }
    }
    Ok(out)
}

/// The format a video node took.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VideoFormat {
    /// Pixel format.
    pub format: FourCc,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
}

/// VIDIOC_S_FMT on a video-capture node (progressive); returns what the driver set.
///
/// # Errors
/// Mapped errno.
pub fn set_video_format(
    device: &Device,
    wanted: VideoFormat,
) -> Result<VideoFormat, TransportError> {
    // SAFETY: all-zero is a valid v4l2_format.
    let mut f: v4l2_format = unsafe { std::mem::zeroed() };
    f.type_ = BUF_TYPE_VIDEO_CAPTURE;
    f.fmt.pix.width = wanted.width;
    f.fmt.pix.height = wanted.height;
    f.fmt.pix.pixelformat = wanted.format.to_u32();
    f.fmt.pix.field = FIELD_NONE;
    ioctl(device, v4l2::vidioc::VIDIOC_S_FMT, &mut f)
        .map_err(|e| map_io_error(e, "VIDIOC_S_FMT", map_control_errno))?;
    // SAFETY: the driver filled `pix` for a VIDEO_CAPTURE format.
    let pix = unsafe { f.fmt.pix };
    Ok(VideoFormat {
        format: FourCc(pix.pixelformat.to_le_bytes()),
        width: pix.width,
        height: pix.height,
    })
}

/// `V4L2_FIELD_NONE` (progressive frames).
const FIELD_NONE: u32 = 1;

/// Sets the format of a metadata node, trying `formats` in order; returns the one the
/// driver accepted and its buffer size.
///
/// # Errors
/// `Rejected` when none is accepted; disconnect / I/O.
pub fn set_meta_format(
    device: &Device,
    formats: &[FourCc],
) -> Result<(FourCc, u32), TransportError> {
    for &format in formats {
        // SAFETY: all-zero is a valid v4l2_format (plain integers and unions of them).
        let mut f: v4l2_format = unsafe { std::mem::zeroed() };
        f.type_ = BUF_TYPE_META_CAPTURE;
        // Writing a union field is safe; it selects `meta` for S_FMT.
        f.fmt.meta.dataformat = format.to_u32();
        match ioctl(device, v4l2::vidioc::VIDIOC_S_FMT, &mut f) {
            Ok(()) => {
                // SAFETY: the driver filled `meta` for a META_CAPTURE format.
                let (got, size) = unsafe { (f.fmt.meta.dataformat, f.fmt.meta.buffersize) };
                if got == format.to_u32() {
                    return Ok((format, size));
                }
            }
            Err(e) => match map_io_error(e, "setting the metadata format", map_control_errno) {
                TransportError::Rejected(_) | TransportError::Busy => {}
                other => return Err(other),
            },
        }
    }
    Err(TransportError::Rejected(format!(
        "metadata node accepts none of {}",
        formats.iter().map(|f| f.to_string()).collect::<Vec<_>>().join(", ")
    )))
}

impl MmapQueue {
    /// Requests up to `count` mmap buffers of `buf_type` on `device` and maps them.
    ///
    /// # Errors
    /// REQBUFS/QUERYBUF/mmap failures, mapped; zero buffers granted is `Rejected`.
    pub fn new(device: Device, buf_type: u32, count: u32) -> Result<Self, TransportError> {
        // SAFETY: all-zero is a valid v4l2_requestbuffers.
        let mut req: v4l2_requestbuffers = unsafe { std::mem::zeroed() };
        req.count = count.clamp(1, MAX_BUFFERS);
        req.type_ = buf_type;
        req.memory = MEMORY_MMAP;
        ioctl(&device, v4l2::vidioc::VIDIOC_REQBUFS, &mut req)
            .map_err(|e| map_io_error(e, "VIDIOC_REQBUFS", map_stream_errno))?;
        if req.count == 0 {
            return Err(TransportError::Rejected("the driver granted no mmap buffers".into()));
        }
        let mut queue = Self { device, buf_type, buffers: Vec::new(), streaming: false };
        for index in 0..req.count.min(MAX_BUFFERS) {
            let mut buf = queue.descriptor(index);
            ioctl(&queue.device, v4l2::vidioc::VIDIOC_QUERYBUF, &mut buf)
                .map_err(|e| map_io_error(e, "VIDIOC_QUERYBUF", map_stream_errno))?;
            let len = buf.length as usize;
            // SAFETY: `offset` is the member QUERYBUF fills for MMAP buffers.
            let offset = unsafe { buf.m.offset };
            // SAFETY: maps `len` bytes of the driver's buffer at the cookie it returned;
            // the mapping is unmapped exactly once in Drop.
            let ptr = unsafe {
                libc::mmap(
                    std::ptr::null_mut(),
                    len,
                    libc::PROT_READ | libc::PROT_WRITE,
                    libc::MAP_SHARED,
                    queue.fd(),
                    offset as libc::off_t,
                )
            };
            if ptr == libc::MAP_FAILED {
                let e = std::io::Error::last_os_error();
                return Err(map_io_error(e, "mmap of a V4L2 buffer", map_stream_errno));
            }
            queue.buffers.push(Mapping { ptr, len });
        }
        Ok(queue)
    }

    fn descriptor(&self, index: u32) -> v4l2_buffer {
        // SAFETY: all-zero is a valid v4l2_buffer.
        let mut buf: v4l2_buffer = unsafe { std::mem::zeroed() };
        buf.index = index;
        buf.type_ = self.buf_type;
        buf.memory = MEMORY_MMAP;
        buf
    }

    /// The node's file descriptor (for `poll`).
    pub fn fd(&self) -> c_int {
        self.device.handle().fd()
    }

    /// Number of mapped buffers.
    pub fn len(&self) -> usize {
        self.buffers.len()
    }

    /// Whether no buffer is mapped (never after a successful [`MmapQueue::new`]).
    pub fn is_empty(&self) -> bool {
        self.buffers.is_empty()
    }

    /// Queues every buffer and starts streaming.
    ///
    /// # Errors
    /// QBUF/STREAMON failures, mapped.
    pub fn start(&mut self) -> Result<(), TransportError> {
        for index in 0..self.buffers.len() as u32 {
            self.requeue(index)?;
        }
        let mut ty = self.buf_type as c_int;
        ioctl(&self.device, v4l2::vidioc::VIDIOC_STREAMON, &mut ty)
            .map_err(|e| map_io_error(e, "VIDIOC_STREAMON", map_stream_errno))?;
        self.streaming = true;
        Ok(())
    }

    /// Stops streaming (all buffers return to the application).
    ///
    /// # Errors
    /// STREAMOFF failure, mapped.
    pub fn stop(&mut self) -> Result<(), TransportError> {
        if !self.streaming {
            return Ok(());
        }
        self.streaming = false;
        let mut ty = self.buf_type as c_int;
        ioctl(&self.device, v4l2::vidioc::VIDIOC_STREAMOFF, &mut ty)
            .map_err(|e| map_io_error(e, "VIDIOC_STREAMOFF", map_stream_errno))
    }

    /// Dequeues one filled buffer without blocking; `Ok(None)` when none is ready.
    ///
    /// # Errors
    /// DQBUF failures, mapped (ENODEV / EIO → `Disconnected`).
    pub fn dequeue(&mut self) -> Result<Option<Dequeued>, TransportError> {
        let mut buf = self.descriptor(0);
        match ioctl(&self.device, v4l2::vidioc::VIDIOC_DQBUF, &mut buf) {
            Ok(()) => {}
            Err(e) if e.raw_os_error() == Some(libc::EAGAIN) => return Ok(None),
            Err(e) => return Err(map_io_error(e, "VIDIOC_DQBUF", map_stream_errno)),
        }
        if buf.index as usize >= self.buffers.len() {
            return Err(TransportError::Rejected(format!(
                "driver returned buffer {} of {}",
                buf.index,
                self.buffers.len()
            )));
        }
        let secs = u64::try_from(buf.timestamp.tv_sec).unwrap_or(0);
        let usecs = u64::try_from(buf.timestamp.tv_usec).unwrap_or(0);
        Ok(Some(Dequeued {
            index: buf.index,
            bytesused: buf.bytesused,
            sequence: buf.sequence,
            timestamp_us: secs.saturating_mul(US_PER_S).saturating_add(usecs),
            flags: buf.flags,
        }))
    }

    /// The payload of a dequeued buffer (`bytesused`, bounded by the mapping).
    pub fn data(&self, d: &Dequeued) -> &[u8] {
        match self.buffers.get(d.index as usize) {
            Some(m) => {
                let len = (d.bytesused as usize).min(m.len);
                // SAFETY: `ptr` maps `m.len ≥ len` bytes for the queue's lifetime, and the
                // driver does not write a buffer between DQBUF and the next QBUF.
                unsafe { std::slice::from_raw_parts(m.ptr as *const u8, len) }
            }
            None => &[],
        }
    }

    /// Gives buffer `index` back to the driver.
    ///
    /// # Errors
    /// QBUF failure, mapped.
    pub fn requeue(&mut self, index: u32) -> Result<(), TransportError> {
        let mut buf = self.descriptor(index);
        ioctl(&self.device, v4l2::vidioc::VIDIOC_QBUF, &mut buf)
            .map_err(|e| map_io_error(e, "VIDIOC_QBUF", map_stream_errno))
    }
}

impl Drop for MmapQueue {
    fn drop(&mut self) {
        // Errors are ignored on purpose: after an unplug every call fails with ENODEV.
        let _ = self.stop();
        for m in self.buffers.drain(..) {
            // SAFETY: each mapping was created by mmap with this length and is unmapped once.
            unsafe {
                libc::munmap(m.ptr, m.len);
            }
        }
        // SAFETY: all-zero is a valid v4l2_requestbuffers; count 0 frees the buffers.
        let mut req: v4l2_requestbuffers = unsafe { std::mem::zeroed() };
        req.type_ = self.buf_type;
        req.memory = MEMORY_MMAP;
        let _ = ioctl(&self.device, v4l2::vidioc::VIDIOC_REQBUFS, &mut req);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bindgen_structs_have_the_kernel_sizes() {
        // Sizes from linux/videodev2.h on 64-bit targets; the request numbers encode them.
        #[cfg(target_pointer_width = "64")]
        {
            assert_eq!(std::mem::size_of::<v4l2_buffer>(), 88);
            assert_eq!(std::mem::size_of::<v4l2_format>(), 208);
        }
        assert_eq!(std::mem::size_of::<v4l2_requestbuffers>(), 20);
        assert_eq!(std::mem::size_of::<v4l2_fmtdesc>(), 64);
        assert_eq!(std::mem::size_of::<v4l2_capability>(), 104);
        assert_eq!(FIELD_NONE, v4l::v4l_sys::v4l2_field_V4L2_FIELD_NONE);
        let reqbufs = super::super::uvc_xu::ioc_iowr(b'V', 8, 20);
        assert_eq!(reqbufs as v4l2::vidioc::_IOC_TYPE, v4l2::vidioc::VIDIOC_REQBUFS);
        assert_eq!(BUF_TYPE_META_CAPTURE, 13);
        assert_eq!(META_FORMAT_D4XX.to_u32(), u32::from_le_bytes(*b"D4XX"));
    }

    #[test]
    fn format_ioctls_on_a_non_v4l2_file_are_errors() {
        let device =
            Device::with_path("/dev/null").unwrap_or_else(|e| panic!("opening /dev/null: {e}"));
        let e = query_capabilities(&device, "/dev/null").err();
        assert!(
            matches!(&e, Some(TransportError::Io { context, .. }) if context.ends_with("/dev/null")),
            "{e:?}"
        );
        let e = enum_format_codes(&device, BUF_TYPE_VIDEO_CAPTURE).err();
        assert!(matches!(e, Some(TransportError::Io { .. })), "{e:?}");
        let wanted = VideoFormat { format: FourCc::Z16, width: 1280, height: 720 };
        assert!(matches!(set_video_format(&device, wanted), Err(TransportError::Io { .. })));
        let e = set_meta_format(&device, &[META_FORMAT_D4XX, META_FORMAT_UVCH]).err();
        assert!(matches!(e, Some(TransportError::Io { .. })), "{e:?}");
    }

    #[test]
    fn streaming_on_a_file_that_is_not_a_video_node_is_an_error() {
        let device =
            Device::with_path("/dev/null").unwrap_or_else(|e| panic!("opening /dev/null: {e}"));
        match MmapQueue::new(device, BUF_TYPE_VIDEO_CAPTURE, 4) {
            Err(TransportError::Io { context, .. }) => assert_eq!(context, "VIDIOC_REQBUFS"),
            Err(e) => panic!("unexpected error {e}"),
            Ok(_) => panic!("/dev/null granted V4L2 buffers"),
        }
    }
}
