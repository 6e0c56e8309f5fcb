//! The D4xx hardware-monitor (HWM) command channel (reference/realsense.md §3; librealsense
//! `src/hw-monitor.cpp` `fill_usb_buffer`, `src/platform/uvc-option.cpp`).
//!
//! A command frame (little-endian):
//!
//! | off | field |
//! |---|---|
//! | 0 | u16 len = 20 + data_len |
//! | 2 | u16 magic 0xCDAB (bytes AB CD) |
//! | 4 | u32 opcode |
//! | 8–23 | u32 p1..p4 |
//! | 24 | data |
//!
//! Over the depth extension unit the frame is padded to [`HWM_BUFFER_SIZE`], written with
//! SET_CUR on selector [`XU_SELECTOR_HWMONITOR`], and the reply read back with GET_CUR of
//! the same size; the reply length is `u32 @ 1020 + 4`. The reply's first four bytes echo
//! the opcode (anything else is a negative `i32` error code); the payload follows.

/// Extension-unit id of the depth XU (GUID C9606CCB-594C-4D25-AF47-CCC496435995).
pub const DEPTH_XU_UNIT: u8 = 3;
/// XU selector of the HWM channel.
pub const XU_SELECTOR_HWMONITOR: u8 = 1;
/// XU selector of the emitter control (u8: 0 off, 1 laser, 2 auto).
pub const XU_SELECTOR_EMITTER: u8 = 2;
/// XU selector of the depth exposure (u32 µs).
pub const XU_SELECTOR_EXPOSURE: u8 = 3;
/// XU selector of the laser power (u16 mW).
pub const XU_SELECTOR_LASER_POWER: u8 = 4;
/// Size of an HWM buffer over the XU, both directions.
pub const HWM_BUFFER_SIZE: usize = 1024;
/// Command magic, stored little-endian as bytes `AB CD`.
pub const HWM_MAGIC: u16 = 0xCDAB;
/// Bytes before the data: len, magic, opcode, four parameters.
pub const HWM_HEADER_SIZE: usize = 24;
/// The `len` field counts everything after itself and the magic: `20 + data_len`.
pub const HWM_LEN_BASE: usize = 20;
/// Largest command data that fits one buffer.
pub const HWM_MAX_DATA: usize = HWM_BUFFER_SIZE - HWM_HEADER_SIZE;
/// Offset of the u32 reply-length field in an XU reply buffer.
pub const HWM_REPLY_SIZE_OFFSET: usize = 1020;
/// Size of the opcode echo that precedes the payload of a reply.
pub const HWM_OPCODE_ECHO_SIZE: usize = 4;
/// GVD payload offset of the firmware version (printed b15.b14.b13.b12).
pub const GVD_FIRMWARE_OFFSET: usize = 12;
/// GVD payload offset of the label serial (6 bytes, printed as hex).
pub const GVD_SERIAL_OFFSET: usize = 48;
/// GVD payload offset of the ASIC serial (6 bytes).
pub const GVD_ASIC_SERIAL_OFFSET: usize = 64;
/// Length of both serial fields.
pub const GVD_SERIAL_LEN: usize = 6;
/// `p1` of GET_ADV selecting the depth table (depth units, clamps, disparity).
pub const ADV_DEPTH_TABLE_P1: u32 = 9;
/// Size of one RECPARAMSGET item `{u16 w, h; f32 fx, fy, ppx, ppy}`.
pub const REC_PARAM_ITEM_SIZE: usize = 20;
/// Micrometres per metre (advanced-mode depth units are µm).
const UM_PER_M: f64 = 1e6;

/// HWM opcodes used by glint (librealsense `ds-private.h`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Opcode {
    /// Get version data: firmware, serials.
    Gvd = 0x10,
    /// Read a calibration table; `p1` = table id.
    GetIntCal = 0x15,
    /// Hardware reset.
    HwReset = 0x20,
    /// Read an advanced-mode table; `p1` = table ([`ADV_DEPTH_TABLE_P1`]).
    GetAdvanced = 0x2C,
    /// Is advanced mode on (reply byte 0 ≠ 0)?
    AdvancedModeQuery = 0x30,
    /// Rectified depth parameters per resolution (firmware ≥ 5.11.9.5).
    RecParamsGet = 0x7E,
}

/// Errors of the HWM channel.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum HwmError {
    /// Command data too large for one buffer.
    #[error("HWM command 0x{opcode:02X}: {len} data bytes exceed the maximum {max}")]
    CommandTooLarge {
        /// Opcode.
        opcode: u32,
        /// Data length given.
        len: usize,
        /// [`HWM_MAX_DATA`].
        max: usize,
    },
    /// A reply (or a reply buffer) shorter than its fixed part.
    #[error("HWM reply to 0x{opcode:02X} has {len} bytes, needs at least {needed}")]
    ReplyTooShort {
        /// Opcode.
        opcode: u32,
        /// Bytes received.
        len: usize,
        /// Bytes needed.
        needed: usize,
    },
    /// The reply-length field of an XU buffer points past the size field itself.
    #[error("HWM reply length {declared} exceeds the {max}-byte XU buffer")]
    ReplyLengthInvalid {
        /// `u32 @ 1020 + 4`.
        declared: usize,
        /// Largest valid value.
        max: usize,
    },
    /// The device answered with an error code instead of the opcode echo.
    #[error("HWM command 0x{opcode:02X} failed with device error code {code}")]
    DeviceError {
        /// Opcode.
        opcode: u32,
        /// The negative code returned.
        code: i32,
    },
    /// The reply echoes a different, non-error opcode.
    #[error("HWM reply echoes opcode 0x{got:08X}, sent 0x{sent:02X}")]
    OpcodeMismatch {
        /// Opcode sent.
        sent: u32,
        /// First four reply bytes.
        got: u32,
    },
    /// A payload whose length is not a whole number of items.
    #[error("HWM reply to 0x{opcode:02X}: {len} bytes is not a multiple of {item}")]
    RaggedPayload {
        /// Opcode.
        opcode: u32,
        /// Payload length.
        len: usize,
        /// Item size.
        item: usize,
    },
}

/// One HWM command.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HwmCommand {
    /// Opcode (see [`Opcode`]; raw to allow others).
    pub opcode: u32,
    /// Parameters p1..p4.
    pub params: [u32; 4],
    /// Data after the header.
    pub data: Vec<u8>,
}

impl HwmCommand {
    /// A command with zero parameters and no data.
    pub fn new(opcode: Opcode) -> Self {
        Self { opcode: opcode as u32, params: [0; 4], data: Vec::new() }
    }

    /// Sets `p1`.
    pub fn with_p1(mut self, p1: u32) -> Self {
        self.params[0] = p1;
        self
    }

    /// The frame without padding: header plus data.
    ///
    /// # Errors
    /// [`HwmError::CommandTooLarge`] when the data does not fit one buffer.
    pub fn encode(&self) -> Result<Vec<u8>, HwmError> {
        if self.data.len() > HWM_MAX_DATA {
            return Err(HwmError::CommandTooLarge {
                opcode: self.opcode,
                len: self.data.len(),
                max: HWM_MAX_DATA,
            });
        }
        let mut out = Vec::with_capacity(HWM_HEADER_SIZE + self.data.len());
        // Fits u16: data ≤ 1000 bytes.
        out.extend_from_slice(&((HWM_LEN_BASE + self.data.len()) as u16).to_le_bytes());
        out.extend_from_slice(&HWM_MAGIC.to_le_bytes());
        out.extend_from_slice(&self.opcode.to_le_bytes());
        for p in self.params {
            out.extend_from_slice(&p.to_le_bytes());
        }
        out.extend_from_slice(&self.data);
        Ok(out)
    }

    /// The frame zero-padded to [`HWM_BUFFER_SIZE`], as written to the XU.
    ///
    /// # Errors
    /// As [`HwmCommand::encode`].
    pub fn encode_for_xu(&self) -> Result<Vec<u8>, HwmError> {
        let mut out = self.encode()?;
        out.resize(HWM_BUFFER_SIZE, 0);
        Ok(out)
    }

    /// Parses a command frame (the device side; used by fakes and tests).
    ///
    /// # Errors
    /// [`HwmError::ReplyTooShort`] for fewer than 24 bytes or a `len` past the buffer.
    pub fn decode(frame: &[u8]) -> Result<Self, HwmError> {
        if frame.len() < HWM_HEADER_SIZE {
            return Err(HwmError::ReplyTooShort {
                opcode: 0,
                len: frame.len(),
                needed: HWM_HEADER_SIZE,
            });
        }
        let len = usize::from(u16::from_le_bytes([frame[0], frame[1]]));
        let opcode = le_u32(frame, 4);
        let data_len = len.saturating_sub(HWM_LEN_BASE);
        let end = HWM_HEADER_SIZE + data_len;
        if end > frame.len() {
            return Err(HwmError::ReplyTooShort { opcode, len: frame.len(), needed: end });
        }
        let params = [le_u32(frame, 8), le_u32(frame, 12), le_u32(frame, 16), le_u32(frame, 20)];
        Ok(Self { opcode, params, data: frame[HWM_HEADER_SIZE..end].to_vec() })
    }
}

/// Reads a little-endian u32 at `off`; callers check bounds first.
pub(crate) fn le_u32(b: &[u8], off: usize) -> u32 {
    u32::from_le_bytes([b[off], b[off + 1], b[off + 2], b[off + 3]])
}

/// Trims an XU GET_CUR buffer to the reply: `u32 @ 1020 + 4` bytes.
///
/// # Errors
/// Buffer shorter than [`HWM_BUFFER_SIZE`] or a length field pointing into itself.
pub fn reply_from_xu_buffer(opcode: u32, buf: &[u8]) -> Result<&[u8], HwmError> {
    if buf.len() < HWM_BUFFER_SIZE {
        return Err(HwmError::ReplyTooShort { opcode, len: buf.len(), needed: HWM_BUFFER_SIZE });
    }
    let declared = le_u32(buf, HWM_REPLY_SIZE_OFFSET) as usize + HWM_OPCODE_ECHO_SIZE;
    if declared > HWM_REPLY_SIZE_OFFSET {
        return Err(HwmError::ReplyLengthInvalid { declared, max: HWM_REPLY_SIZE_OFFSET });
    }
    Ok(&buf[..declared])
}

/// Checks the opcode echo of a reply and returns its payload.
///
/// # Errors
/// [`HwmError::DeviceError`] for a negative code, [`HwmError::OpcodeMismatch`] for another
/// opcode, [`HwmError::ReplyTooShort`] for under four bytes.
pub fn parse_reply(opcode: u32, reply: &[u8]) -> Result<&[u8], HwmError> {
    if reply.len() < HWM_OPCODE_ECHO_SIZE {
        return Err(HwmError::ReplyTooShort {
            opcode,
            len: reply.len(),
            needed: HWM_OPCODE_ECHO_SIZE,
        });
    }
    let echo = le_u32(reply, 0);
    if echo == opcode {
        return Ok(&reply[HWM_OPCODE_ECHO_SIZE..]);
    }
    let code = echo as i32;
    if code < 0 {
        Err(HwmError::DeviceError { opcode, code })
    } else {
        Err(HwmError::OpcodeMismatch { sent: opcode, got: echo })
    }
}

/// Builds an XU reply buffer for `payload` (the device side; used by fakes and tests).
///
/// # Errors
/// [`HwmError::CommandTooLarge`] when the payload does not fit before the length field.
pub fn encode_xu_reply(echo: u32, payload: &[u8]) -> Result<Vec<u8>, HwmError> {
    let max = HWM_REPLY_SIZE_OFFSET - HWM_OPCODE_ECHO_SIZE;
    if payload.len() > max {
        return Err(HwmError::CommandTooLarge { opcode: echo, len: payload.len(), max });
    }
    let mut buf = vec![0u8; HWM_BUFFER_SIZE];
    buf[..4].copy_from_slice(&echo.to_le_bytes());
    buf[4..4 + payload.len()].copy_from_slice(payload);
    buf[HWM_REPLY_SIZE_OFFSET..].copy_from_slice(&(payload.len() as u32).to_le_bytes());
    Ok(buf)
}

/// A firmware version `major.minor.patch.build`, ordered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct FirmwareVersion {
    /// Major.
    pub major: u8,
    /// Minor.
    pub minor: u8,
    /// Patch.
    pub patch: u8,
    /// Build.
    pub build: u8,
}

/// First firmware that answers RECPARAMSGET (librealsense `d400-device.cpp`).
pub const REC_PARAMS_MIN_FIRMWARE: FirmwareVersion =
    FirmwareVersion { major: 5, minor: 11, patch: 9, build: 5 };

impl std::fmt::Display for FirmwareVersion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}.{}.{}.{}", self.major, self.minor, self.patch, self.build)
    }
}

/// What GVD tells about a device.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GvdInfo {
    /// Firmware version.
    pub firmware: FirmwareVersion,
    /// Label serial: GVD bytes 48..53 as upper-case hex.
    pub serial: String,
    /// ASIC serial: GVD bytes 64..69 as upper-case hex.
    pub asic_serial: String,
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02X}")).collect()
}

/// Parses a GVD payload (after the opcode echo).
///
/// # Errors
/// [`HwmError::ReplyTooShort`] when the payload ends before the ASIC serial.
pub fn parse_gvd(payload: &[u8]) -> Result<GvdInfo, HwmError> {
    let needed = GVD_ASIC_SERIAL_OFFSET + GVD_SERIAL_LEN;
    if payload.len() < needed {
        return Err(HwmError::ReplyTooShort {
            opcode: Opcode::Gvd as u32,
            len: payload.len(),
            needed,
        });
    }
    let f = &payload[GVD_FIRMWARE_OFFSET..GVD_FIRMWARE_OFFSET + 4];
    Ok(GvdInfo {
        firmware: FirmwareVersion { major: f[3], minor: f[2], patch: f[1], build: f[0] },
        serial: hex(&payload[GVD_SERIAL_OFFSET..GVD_SERIAL_OFFSET + GVD_SERIAL_LEN]),
        asic_serial: hex(&payload[GVD_ASIC_SERIAL_OFFSET..GVD_ASIC_SERIAL_OFFSET + GVD_SERIAL_LEN]),
    })
}

/// Parses the advanced-mode query reply: on when byte 0 ≠ 0.
///
/// # Errors
/// [`HwmError::ReplyTooShort`] for an empty payload.
pub fn parse_advanced_mode(payload: &[u8]) -> Result<bool, HwmError> {
    match payload.first() {
        Some(&b) => Ok(b != 0),
        None => Err(HwmError::ReplyTooShort {
            opcode: Opcode::AdvancedModeQuery as u32,
            len: 0,
            needed: 1,
        }),
    }
}

/// The advanced-mode depth table `{u32 depth_units µm; i32 clamp_min, clamp_max,
/// disp_mult, disp_shift}` (librealsense `STDepthTableControl`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DepthTableControl {
    /// Depth unit in micrometres.
    pub depth_units_um: u32,
    /// Depth clamp minimum (raw units).
    pub depth_clamp_min: i32,
    /// Depth clamp maximum (raw units).
    pub depth_clamp_max: i32,
    /// Disparity multiplier.
    pub disparity_multiplier: i32,
    /// Disparity shift.
    pub disparity_shift: i32,
}

impl DepthTableControl {
    /// Metres per raw depth unit (`units × 1e-6`).
    pub fn depth_scale_m(&self) -> f64 {
        f64::from(self.depth_units_um) / UM_PER_M
    }
}

/// Parses the GET_ADV depth-table reply.
///
/// # Errors
/// [`HwmError::ReplyTooShort`] below 20 bytes.
pub fn parse_depth_table(payload: &[u8]) -> Result<DepthTableControl, HwmError> {
    const SIZE: usize = 20;
    if payload.len() < SIZE {
        return Err(HwmError::ReplyTooShort {
            opcode: Opcode::GetAdvanced as u32,
            len: payload.len(),
            needed: SIZE,
        });
    }
    Ok(DepthTableControl {
        depth_units_um: le_u32(payload, 0),
        depth_clamp_min: le_u32(payload, 4) as i32,
        depth_clamp_max: le_u32(payload, 8) as i32,
        disparity_multiplier: le_u32(payload, 12) as i32,
        disparity_shift: le_u32(payload, 16) as i32,
    })
}

/// One RECPARAMSGET item: rectified depth intrinsics for one resolution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecParam {
    /// Width, px.
    pub width: u16,
    /// Height, px.
    pub height: u16,
    /// Focal length x, px.
    pub fx: f32,
    /// Focal length y, px.
    pub fy: f32,
    /// Principal point x, px.
    pub ppx: f32,
    /// Principal point y, px.
    pub ppy: f32,
}

fn le_f32(b: &[u8], off: usize) -> f32 {
    f32::from_bits(le_u32(b, off))
}

/// Parses a RECPARAMSGET payload: consecutive 20-byte items.
///
/// # Errors
/// [`HwmError::RaggedPayload`] when the length is not a multiple of 20.
pub fn parse_rec_params(payload: &[u8]) -> Result<Vec<RecParam>, HwmError> {
    if !payload.len().is_multiple_of(REC_PARAM_ITEM_SIZE) {
        return Err(HwmError::RaggedPayload {
            opcode: Opcode::RecParamsGet as u32,
            len: payload.len(),
            item: REC_PARAM_ITEM_SIZE,
        });
    }
    Ok(payload
        .chunks_exact(REC_PARAM_ITEM_SIZE)
        .map(|c| RecParam {
            width: u16::from_le_bytes([c[0], c[1]]),
            height: u16::from_le_bytes([c[2], c[3]]),
            fx: le_f32(c, 4),
            fy: le_f32(c, 8),
            ppx: le_f32(c, 12),
            ppy: le_f32(c, 16),
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gvd_command_bytes_match_reference() {
        let frame = HwmCommand::new(Opcode::Gvd).encode().unwrap();
        let mut expected = vec![0x14, 0x00, 0xAB, 0xCD, 0x10, 0x00, 0x00, 0x00];
        expected.extend_from_slice(&[0; 16]);
        assert_eq!(frame, expected);
        let xu = HwmCommand::new(Opcode::Gvd).encode_for_xu().unwrap();
        assert_eq!(xu.len(), HWM_BUFFER_SIZE);
        assert_eq!(&xu[..24], &expected[..]);
    }

    #[test]
    fn command_with_params_and_data_roundtrips() {
        let cmd = HwmCommand {
            opcode: Opcode::GetIntCal as u32,
            params: [25, 2, 3, 0xDEADBEEF],
            data: vec![1, 2, 3],
        };
        let frame = cmd.encode().unwrap();
        assert_eq!(&frame[..2], &[23, 0]);
        assert_eq!(&frame[8..12], &[25, 0, 0, 0]);
        assert_eq!(&frame[20..24], &[0xEF, 0xBE, 0xAD, 0xDE]);
        assert_eq!(HwmCommand::decode(&frame).unwrap(), cmd);
        let big = HwmCommand { data: vec![0; HWM_MAX_DATA + 1], ..cmd };
        assert!(matches!(big.encode(), Err(HwmError::CommandTooLarge { .. })));
    }

    #[test]
    fn reply_echo_error_and_mismatch() {
        let buf = encode_xu_reply(0x15, &[9, 8, 7]).unwrap();
        let reply = reply_from_xu_buffer(0x15, &buf).unwrap();
        assert_eq!(parse_reply(0x15, reply).unwrap(), &[9, 8, 7]);
        let err = encode_xu_reply((-7i32) as u32, &[]).unwrap();
        let reply = reply_from_xu_buffer(0x15, &err).unwrap();
        assert_eq!(parse_reply(0x15, reply), Err(HwmError::DeviceError { opcode: 0x15, code: -7 }));
        assert!(matches!(
            parse_reply(0x15, &[0x10, 0, 0, 0]),
            Err(HwmError::OpcodeMismatch { .. })
        ));
        assert!(matches!(parse_reply(0x15, &[0x15]), Err(HwmError::ReplyTooShort { .. })));
        let mut bogus = buf.clone();
        bogus[HWM_REPLY_SIZE_OFFSET..].copy_from_slice(&5000u32.to_le_bytes());
        assert!(matches!(
            reply_from_xu_buffer(0x15, &bogus),
            Err(HwmError::ReplyLengthInvalid { .. })
        ));
        assert!(reply_from_xu_buffer(0x15, &buf[..100]).is_err());
    }

    #[test]
    fn gvd_serial_and_firmware() {
        let mut p = vec![0u8; 80];
        p[12..16].copy_from_slice(&[100, 7, 12, 5]);
        p[48..54].copy_from_slice(&[0x81, 0x91, 0x12, 0x07, 0x07, 0x01]);
        p[64..70].copy_from_slice(&[0xAB, 0xCD, 0xEF, 0x01, 0x23, 0x45]);
        let g = parse_gvd(&p).unwrap();
        assert_eq!(g.serial, "819112070701");
        assert_eq!(g.asic_serial, "ABCDEF012345");
        assert_eq!(g.firmware.to_string(), "5.12.7.100");
        assert!(g.firmware >= REC_PARAMS_MIN_FIRMWARE);
        assert!(
            FirmwareVersion { major: 5, minor: 11, patch: 9, build: 4 } < REC_PARAMS_MIN_FIRMWARE
        );
        assert!(parse_gvd(&p[..69]).is_err());
    }

    #[test]
    fn advanced_mode_depth_table() {
        let mut p = vec![0u8; 20];
        p[..4].copy_from_slice(&100u32.to_le_bytes());
        p[8..12].copy_from_slice(&65535i32.to_le_bytes());
        let t = parse_depth_table(&p).unwrap();
        assert!((t.depth_scale_m() - 1e-4).abs() < 1e-15);
        assert_eq!(t.depth_clamp_max, 65535);
        assert!(parse_depth_table(&p[..19]).is_err());
        assert_eq!(parse_advanced_mode(&[1]), Ok(true));
        assert_eq!(parse_advanced_mode(&[0, 5]), Ok(false));
        assert!(parse_advanced_mode(&[]).is_err());
    }

    #[test]
    fn rec_params_items() {
        let mut p = Vec::new();
        p.extend_from_slice(&848u16.to_le_bytes());
        p.extend_from_slice(&480u16.to_le_bytes());
        for v in [421.0f32, 421.5, 424.0, 238.2398] {
            p.extend_from_slice(&v.to_le_bytes());
        }
        let items = parse_rec_params(&p).unwrap();
        assert_eq!(items.len(), 1);
        assert_eq!((items[0].width, items[0].height, items[0].ppy), (848, 480, 238.2398));
        assert!(parse_rec_params(&p[..19]).is_err());
    }
}
