//! UVC metadata buffers of D4xx streams (reference/realsense.md §5; kernel
//! `Documentation/userspace-api/media/v4l/pixfmt-meta-d4xx.rst`, librealsense
//! `src/metadata.h`, `src/ds/ds-timestamp.cpp`).
//!
//! Layout (`V4L2_META_FMT_D4XX`, all little-endian):
//! `u64 ns` (host clock), `u16 sof`, then the UVC payload header
//! `{u8 len, u8 info, [u32 pts], [u8 scr[6]]}` (`len` counts itself), then Intel blocks
//! `{u32 id, u32 size, ...}` where `size` is the whole block. The first block is
//! `md_capture_timing` (id 0x80000001, 40 bytes). The `UVCH` fallback format carries the
//! UVC header only.

use super::hwm::le_u32;

/// Offset of the UVC payload header (after `u64 ns, u16 sof`).
pub const UVC_HEADER_OFFSET: usize = 10;
/// UVC `bmHeaderInfo` bit: presentation timestamp present.
pub const UVC_INFO_PTS: u8 = 0x04;
/// UVC `bmHeaderInfo` bit: source clock reference present.
pub const UVC_INFO_SCR: u8 = 0x08;
/// Size of the SCR field.
pub const UVC_SCR_SIZE: usize = 6;
/// Id of the capture-timing block.
pub const MD_CAPTURE_TIMING_ID: u32 = 0x8000_0001;
/// Id of the depth-control block.
pub const MD_DEPTH_CONTROL_ID: u32 = 0x8000_0000;
/// Size of the capture-timing block.
pub const MD_CAPTURE_TIMING_SIZE: usize = 40;
/// Size of an Intel block header `{u32 id, u32 size}`.
pub const MD_BLOCK_HEADER_SIZE: usize = 8;
/// Most Intel blocks walked in one buffer (a bound against looping on garbage).
pub const MAX_METADATA_BLOCKS: usize = 64;

/// Errors parsing a metadata buffer.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum MetadataError {
    /// The buffer ends before a field.
    #[error("metadata buffer of {len} bytes ends inside {field} (needs {needed})")]
    Truncated {
        /// Field being read.
        field: &'static str,
        /// Buffer length.
        len: usize,
        /// Bytes needed.
        needed: usize,
    },
    /// The UVC header length byte is impossible.
    #[error("UVC header length {len} is invalid (flags 0x{info:02X})")]
    BadUvcHeader {
        /// Length byte.
        len: u8,
        /// Info byte.
        info: u8,
    },
    /// An Intel block's size is smaller than its header or runs past the buffer.
    #[error("metadata block 0x{id:08X} at offset {offset} has invalid size {size}")]
    BadBlock {
        /// Block id.
        id: u32,
        /// Offset in the buffer.
        offset: usize,
        /// Declared size.
        size: u32,
    },
}

/// The UVC payload header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UvcHeader {
    /// `bLength`.
    pub length: u8,
    /// `bmHeaderInfo`.
    pub info: u8,
    /// Presentation timestamp: the D4xx frame timestamp in µs.
    pub pts: Option<u32>,
    /// Source clock reference.
    pub scr: Option<[u8; UVC_SCR_SIZE]>,
}

/// `md_capture_timing`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CaptureTiming {
    /// Block version.
    pub version: u32,
    /// Which fields are valid.
    pub flags: u32,
    /// Hardware frame counter.
    pub frame_counter: u32,
    /// Sensor timestamp, µs.
    pub sensor_timestamp: u32,
    /// Readout time, µs.
    pub readout_time: u32,
    /// Exposure time, µs.
    pub exposure_time: u32,
    /// Frame interval, µs.
    pub frame_interval: u32,
    /// Pipe latency, µs.
    pub pipe_latency: u32,
}

/// A parsed metadata buffer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameMetadata {
    /// Host clock at capture, ns.
    pub host_ns: u64,
    /// USB start-of-frame counter.
    pub sof: u16,
    /// UVC payload header.
    pub uvc: UvcHeader,
    /// Capture-timing block, if present.
    pub capture_timing: Option<CaptureTiming>,
    /// Ids of all Intel blocks found, in order.
    pub block_ids: Vec<u32>,
}

impl FrameMetadata {
    /// Device timestamp in µs (UVC PTS; librealsense: ms = pts × 0.001).
    pub fn device_timestamp_us(&self) -> Option<u32> {
        self.uvc.pts
    }

    /// Hardware frame counter.
    pub fn frame_counter(&self) -> Option<u32> {
        self.capture_timing.map(|t| t.frame_counter)
    }
}

fn need(field: &'static str, buf: &[u8], needed: usize) -> Result<(), MetadataError> {
    if buf.len() < needed {
        return Err(MetadataError::Truncated { field, len: buf.len(), needed });
    }
    Ok(())
}

/// Parses a D4XX (or UVCH) metadata buffer.
///
/// # Errors
/// Truncation, impossible header length, or a malformed block.
pub fn parse_metadata(buf: &[u8]) -> Result<FrameMetadata, MetadataError> {
    need("uvc header", buf, UVC_HEADER_OFFSET + 2)?;
    let host_ns = u64::from_le_bytes(std::array::from_fn(|i| buf[i]));
    let sof = u16::from_le_bytes([buf[8], buf[9]]);
    let (length, info) = (buf[UVC_HEADER_OFFSET], buf[UVC_HEADER_OFFSET + 1]);
    let mut needed_len = 2;
    if info & UVC_INFO_PTS != 0 {
        needed_len += 4;
    }
    if info & UVC_INFO_SCR != 0 {
        needed_len += UVC_SCR_SIZE;
    }
    if usize::from(length) < needed_len {
        return Err(MetadataError::BadUvcHeader { len: length, info });
    }
    let header_end = UVC_HEADER_OFFSET + usize::from(length);
    need("uvc header", buf, header_end)?;
    let mut off = UVC_HEADER_OFFSET + 2;
    let pts = if info & UVC_INFO_PTS != 0 {
        let v = le_u32(buf, off);
        off += 4;
        Some(v)
    } else {
        None
    };
    let scr =
        if info & UVC_INFO_SCR != 0 { Some(std::array::from_fn(|i| buf[off + i])) } else { None };
    let uvc = UvcHeader { length, info, pts, scr };

    let mut capture_timing = None;
    let mut block_ids = Vec::new();
    let mut off = header_end;
    while off + MD_BLOCK_HEADER_SIZE <= buf.len() && block_ids.len() < MAX_METADATA_BLOCKS {
        let id = le_u32(buf, off);
        let size = le_u32(buf, off + 4);
        let end = off.checked_add(size as usize).filter(|&e| e <= buf.len());
        let end = match end {
            Some(e) if size as usize >= MD_BLOCK_HEADER_SIZE => e,
            _ => return Err(MetadataError::BadBlock { id, offset: off, size }),
        };
        if id == MD_CAPTURE_TIMING_ID {
            if (size as usize) < MD_CAPTURE_TIMING_SIZE {
                return Err(MetadataError::BadBlock { id, offset: off, size });
            }
            let f = |i: usize| le_u32(buf, off + 8 + 4 * i);
            capture_timing = Some(CaptureTiming {
                version: f(0),
                flags: f(1),
                frame_counter: f(2),
                sensor_timestamp: f(3),
                readout_time: f(4),
                exposure_time: f(5),
                frame_interval: f(6),
                pipe_latency: f(7),
            });
        }
        block_ids.push(id);
        off = end;
    }
    Ok(FrameMetadata { host_ns, sof, uvc, capture_timing, block_ids })
}

/// Builds a D4XX metadata buffer (the device side; fakes and tests): standard 12-byte UVC
/// header with PTS and SCR, then a capture-timing block.
pub fn encode_d4xx_metadata(host_ns: u64, pts_us: u32, timing: &CaptureTiming) -> Vec<u8> {
    let mut b = Vec::with_capacity(UVC_HEADER_OFFSET + 12 + MD_CAPTURE_TIMING_SIZE);
    b.extend_from_slice(&host_ns.to_le_bytes());
    b.extend_from_slice(&0u16.to_le_bytes());
    b.push((2 + 4 + UVC_SCR_SIZE) as u8);
    b.push(UVC_INFO_PTS | UVC_INFO_SCR);
    b.extend_from_slice(&pts_us.to_le_bytes());
    b.extend_from_slice(&[0u8; UVC_SCR_SIZE]);
    for v in [
        MD_CAPTURE_TIMING_ID,
        MD_CAPTURE_TIMING_SIZE as u32,
        timing.version,
        timing.flags,
        timing.frame_counter,
        timing.sensor_timestamp,
        timing.readout_time,
        timing.exposure_time,
        timing.frame_interval,
        timing.pipe_latency,
    ] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    b
}

/// Unwraps the 32-bit µs device clock (wraps every ~71.6 min) into a monotonic u64.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TimestampUnwrapper {
    last: Option<u32>,
    high: u64,
}

impl TimestampUnwrapper {
    /// Feeds the next raw timestamp; returns the unwrapped value. A backwards step of more
    /// than half the range counts as a wrap.
    pub fn unwrap(&mut self, raw: u32) -> u64 {
        if let Some(last) = self.last {
            if raw < last && last - raw > u32::MAX / 2 {
                self.high += 1 << 32;
            }
        }
        self.last = Some(raw);
        self.high + u64::from(raw)
    }

    /// Forgets history (after a reconnect the device clock restarts).
    pub fn reset(&mut self) {
        *self = Self::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn timing(counter: u32) -> CaptureTiming {
        CaptureTiming {
            version: 1,
            flags: 0x3F,
            frame_counter: counter,
            sensor_timestamp: 1234,
            readout_time: 5,
            exposure_time: 8000,
            frame_interval: 33333,
            pipe_latency: 7,
        }
    }

    #[test]
    fn hand_built_d4xx_buffer() {
        // Byte by byte: ns, sof, header {12, 0x0C, pts=0x01020304, scr}, capture timing.
        let mut b = vec![0x88, 0x77, 0x66, 0x55, 0x44, 0x33, 0x22, 0x11, 0x34, 0x12];
        b.extend_from_slice(&[12, 0x0C, 0x04, 0x03, 0x02, 0x01, 1, 2, 3, 4, 5, 6]);
        b.extend_from_slice(&[0x01, 0x00, 0x00, 0x80, 40, 0, 0, 0]);
        for v in [1u32, 0x3F, 42, 1234, 5, 8000, 33333, 7] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        let md = parse_metadata(&b).unwrap();
        assert_eq!(md.host_ns, 0x1122_3344_5566_7788);
        assert_eq!(md.sof, 0x1234);
        assert_eq!(md.device_timestamp_us(), Some(0x0102_0304));
        assert_eq!(md.uvc.scr, Some([1, 2, 3, 4, 5, 6]));
        assert_eq!(md.frame_counter(), Some(42));
        assert_eq!(md.capture_timing, Some(timing(42)));
        let enc = parse_metadata(&encode_d4xx_metadata(7, 0x0102_0304, &timing(42))).unwrap();
        assert_eq!((enc.uvc.pts, enc.capture_timing), (md.uvc.pts, md.capture_timing));
        assert_eq!(enc.block_ids, vec![MD_CAPTURE_TIMING_ID]);
    }

    #[test]
    fn unknown_blocks_are_skipped() {
        let mut b = encode_d4xx_metadata(1, 2, &timing(5));
        // Insert a 12-byte depth-control block before the capture timing.
        let header_end = UVC_HEADER_OFFSET + 12;
        let mut block = MD_DEPTH_CONTROL_ID.to_le_bytes().to_vec();
        block.extend_from_slice(&12u32.to_le_bytes());
        block.extend_from_slice(&[0xAA; 4]);
        b.splice(header_end..header_end, block);
        let md = parse_metadata(&b).unwrap();
        assert_eq!(md.block_ids, vec![MD_DEPTH_CONTROL_ID, MD_CAPTURE_TIMING_ID]);
        assert_eq!(md.frame_counter(), Some(5));
    }

    #[test]
    fn uvch_only_and_malformed() {
        let mut b = vec![0u8; 10];
        b.extend_from_slice(&[6, 0x04, 10, 0, 0, 0]);
        let md = parse_metadata(&b).unwrap();
        assert_eq!((md.device_timestamp_us(), md.capture_timing), (Some(10), None));
        // Header claims PTS + SCR but is only 6 long.
        let mut bad = b.clone();
        bad[11] = 0x0C;
        assert!(matches!(parse_metadata(&bad), Err(MetadataError::BadUvcHeader { .. })));
        assert!(matches!(parse_metadata(&b[..11]), Err(MetadataError::Truncated { .. })));
        // A zero-sized block must not loop forever.
        let mut z = b.clone();
        z.extend_from_slice(&[1, 0, 0, 0x80, 0, 0, 0, 0]);
        assert!(matches!(parse_metadata(&z), Err(MetadataError::BadBlock { size: 0, .. })));
        // A capture-timing block that is too short.
        let mut s = b.clone();
        s.extend_from_slice(&[1, 0, 0, 0x80, 12, 0, 0, 0, 0, 0, 0, 0]);
        assert!(matches!(parse_metadata(&s), Err(MetadataError::BadBlock { .. })));
    }

    #[test]
    fn timestamps_unwrap() {
        let mut u = TimestampUnwrapper::default();
        assert_eq!(u.unwrap(u32::MAX - 10), u64::from(u32::MAX - 10));
        assert_eq!(u.unwrap(5), (1u64 << 32) + 5);
        assert_eq!(u.unwrap(3), (1u64 << 32) + 3);
        u.reset();
        assert_eq!(u.unwrap(7), 7);
    }
}
