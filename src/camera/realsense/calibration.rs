//! D4xx calibration tables read with GETINTCAL (reference/realsense.md §3–4; librealsense
//! `src/ds/ds-private.h`, `d400-private.h`, `check_calib`). All fields little-endian except
//! the header's version (big-endian). `float3x3` is column-major: `M(i, j) = f[3j + i]`.

use nalgebra::{Matrix3, Vector3};

use super::hwm::le_u32;

/// GETINTCAL table id of the depth coefficients table.
pub const COEFFICIENTS_TABLE_ID: u32 = 25;
/// GETINTCAL table id of the RGB calibration table.
pub const RGB_CALIBRATION_TABLE_ID: u32 = 32;
/// Size of `table_header`.
pub const TABLE_HEADER_SIZE: usize = 16;
/// Size of `d400_coefficients_table`.
pub const COEFFICIENTS_TABLE_SIZE: usize = 576;
/// Size of `d400_rgb_calibration_table`.
pub const RGB_CALIBRATION_TABLE_SIZE: usize = 256;
/// Number of `rect_params` entries in the coefficients table.
pub const RECT_PARAMS_COUNT: usize = 16;
/// Reflected CRC-32 (IEEE 802.3) polynomial, `rsutils/src/crc32.cpp`.
const CRC32_POLY: u32 = 0xEDB8_8320;

const fn crc32_table() -> [u32; 256] {
    let mut table = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 { CRC32_POLY ^ (c >> 1) } else { c >> 1 };
            k += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
}

static CRC32_TABLE: [u32; 256] = crc32_table();

/// Standard CRC-32 (init and final xor 0xFFFFFFFF, reflected, poly 0xEDB88320).
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut c = u32::MAX;
    for &b in bytes {
        c = CRC32_TABLE[((c ^ u32::from(b)) & 0xFF) as usize] ^ (c >> 8);
    }
    !c
}

/// Errors parsing calibration tables.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CalibrationError {
    /// Fewer bytes than the table layout needs.
    #[error("calibration table {table}: {len} bytes, needs {needed}")]
    TooShort {
        /// Table name.
        table: &'static str,
        /// Bytes received.
        len: usize,
        /// Bytes needed.
        needed: usize,
    },
    /// `table_size + 16` exceeds the bytes received.
    #[error("calibration table {table}: header says {table_size} bytes + header, got {len}")]
    SizeMismatch {
        /// Table name.
        table: &'static str,
        /// Header `table_size`.
        table_size: u32,
        /// Bytes received.
        len: usize,
    },
    /// The CRC over the bytes after the header does not match.
    #[error("calibration table {table}: CRC32 0x{computed:08X} != header 0x{stored:08X}")]
    CrcMismatch {
        /// Table name.
        table: &'static str,
        /// Header value.
        stored: u32,
        /// Computed value.
        computed: u32,
    },
    /// A field that must be finite is not.
    #[error("calibration table {table}: field {field} is not finite")]
    NonFinite {
        /// Table name.
        table: &'static str,
        /// Field name.
        field: &'static str,
    },
}

/// `table_header` (16 bytes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TableHeader {
    /// Table version (stored big-endian).
    pub version: u16,
    /// Table type.
    pub table_type: u16,
    /// Size of the table after the header.
    pub table_size: u32,
    /// Table parameter.
    pub param: u32,
    /// CRC32 of the bytes after the header.
    pub crc32: u32,
}

impl TableHeader {
    /// Parses a header.
    ///
    /// # Errors
    /// [`CalibrationError::TooShort`] below 16 bytes.
    pub fn parse(bytes: &[u8]) -> Result<Self, CalibrationError> {
        need("table_header", bytes, TABLE_HEADER_SIZE)?;
        Ok(Self {
            version: u16::from_be_bytes([bytes[0], bytes[1]]),
            table_type: u16::from_le_bytes([bytes[2], bytes[3]]),
            table_size: le_u32(bytes, 4),
            param: le_u32(bytes, 8),
            crc32: le_u32(bytes, 12),
        })
    }

    fn encode(&self) -> [u8; TABLE_HEADER_SIZE] {
        let mut h = [0u8; TABLE_HEADER_SIZE];
        h[0..2].copy_from_slice(&self.version.to_be_bytes());
        h[2..4].copy_from_slice(&self.table_type.to_le_bytes());
        h[4..8].copy_from_slice(&self.table_size.to_le_bytes());
        h[8..12].copy_from_slice(&self.param.to_le_bytes());
        h[12..16].copy_from_slice(&self.crc32.to_le_bytes());
        h
    }
}

fn need(table: &'static str, bytes: &[u8], needed: usize) -> Result<(), CalibrationError> {
    if bytes.len() < needed {
        return Err(CalibrationError::TooShort { table, len: bytes.len(), needed });
    }
    Ok(())
}

/// Validates a table as librealsense `check_calib` does: layout size, `table_size + 16 ≤
/// len`, CRC32 over all bytes after the header.
///
/// # Errors
/// See [`CalibrationError`].
pub fn check_table(
    table: &'static str,
    bytes: &[u8],
    layout_size: usize,
) -> Result<TableHeader, CalibrationError> {
    need(table, bytes, layout_size)?;
    let header = TableHeader::parse(bytes)?;
    if header.table_size as usize + TABLE_HEADER_SIZE > bytes.len() {
        return Err(CalibrationError::SizeMismatch {
            table,
            table_size: header.table_size,
            len: bytes.len(),
        });
    }
    let computed = crc32(&bytes[TABLE_HEADER_SIZE..]);
    if computed != header.crc32 {
        return Err(CalibrationError::CrcMismatch { table, stored: header.crc32, computed });
    }
    Ok(header)
}

/// Seals a table body: writes the header (size, CRC over `bytes[16..]`) in place.
fn seal(bytes: &mut [u8], version: u16, table_type: u16) {
    let header = TableHeader {
        version,
        table_type,
        table_size: (bytes.len() - TABLE_HEADER_SIZE) as u32,
        param: 0,
        crc32: crc32(&bytes[TABLE_HEADER_SIZE..]),
    };
    bytes[..TABLE_HEADER_SIZE].copy_from_slice(&header.encode());
}

/// A `float3x3`, column-major as stored: `M(i, j) = f[3j + i]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Float3x3(pub [f32; 9]);

impl Float3x3 {
    /// Element `(row, col)`.
    pub fn at(&self, row: usize, col: usize) -> f32 {
        self.0[3 * col + row]
    }

    /// As an `f64` matrix.
    pub fn to_matrix(&self) -> Matrix3<f64> {
        Matrix3::from_fn(|i, j| f64::from(self.at(i, j)))
    }

    /// From a matrix (column-major storage).
    pub fn from_matrix(m: &Matrix3<f64>) -> Self {
        let mut f = [0f32; 9];
        for j in 0..3 {
            for i in 0..3 {
                f[3 * j + i] = m[(i, j)] as f32;
            }
        }
        Self(f)
    }
}

fn f32_at(b: &[u8], off: usize) -> f32 {
    f32::from_bits(le_u32(b, off))
}

fn f32s<const N: usize>(b: &[u8], off: usize) -> [f32; N] {
    std::array::from_fn(|i| f32_at(b, off + 4 * i))
}

fn put_f32s(b: &mut [u8], off: usize, v: &[f32]) {
    for (i, x) in v.iter().enumerate() {
        b[off + 4 * i..off + 4 * i + 4].copy_from_slice(&x.to_le_bytes());
    }
}

fn finite(table: &'static str, field: &'static str, v: &[f32]) -> Result<(), CalibrationError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(CalibrationError::NonFinite { table, field })
    }
}

/// One `rect_params` entry: rectified depth intrinsics at one resolution.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RectParams {
    /// Focal length x, px.
    pub fx: f32,
    /// Focal length y, px.
    pub fy: f32,
    /// Principal point x, px.
    pub ppx: f32,
    /// Principal point y, px.
    pub ppy: f32,
}

/// `d400_coefficients_table` (table id 25, 576 bytes).
#[derive(Debug, Clone, PartialEq)]
pub struct CoefficientsTable {
    /// Header.
    pub header: TableHeader,
    /// Left imager intrinsics (offset 16).
    pub intrinsic_left: Float3x3,
    /// Right imager intrinsics (offset 52).
    pub intrinsic_right: Float3x3,
    /// World → left rotation (offset 88).
    pub world2left_rot: Float3x3,
    /// World → right rotation (offset 124).
    pub world2right_rot: Float3x3,
    /// Stereo baseline in millimetres (offset 160).
    pub baseline_mm: f32,
    /// Brown model flag (offset 164).
    pub brown_model: u32,
    /// Rectified intrinsics per resolution (offset 256); index by [`super::intrinsics::rect_index`].
    pub rect_params: [RectParams; RECT_PARAMS_COUNT],
}

const COEF: &str = "d400_coefficients_table";
const RGB: &str = "d400_rgb_calibration_table";

impl CoefficientsTable {
    /// Parses and validates (size, CRC) a GETINTCAL reply payload.
    ///
    /// # Errors
    /// See [`CalibrationError`].
    pub fn parse(bytes: &[u8]) -> Result<Self, CalibrationError> {
        let header = check_table(COEF, bytes, COEFFICIENTS_TABLE_SIZE)?;
        let rect_params = std::array::from_fn(|i| {
            let [fx, fy, ppx, ppy] = f32s::<4>(bytes, 256 + 16 * i);
            RectParams { fx, fy, ppx, ppy }
        });
        let t = Self {
            header,
            intrinsic_left: Float3x3(f32s(bytes, 16)),
            intrinsic_right: Float3x3(f32s(bytes, 52)),
            world2left_rot: Float3x3(f32s(bytes, 88)),
            world2right_rot: Float3x3(f32s(bytes, 124)),
            baseline_mm: f32_at(bytes, 160),
            brown_model: le_u32(bytes, 164),
            rect_params,
        };
        finite(COEF, "baseline", &[t.baseline_mm])?;
        for r in &t.rect_params {
            finite(COEF, "rect_params", &[r.fx, r.fy, r.ppx, r.ppy])?;
        }
        Ok(t)
    }

    /// Serialises to the 576-byte layout with a fresh header (size, CRC). The header's
    /// version and type are kept.
    pub fn encode(&self) -> Vec<u8> {
        let mut b = vec![0u8; COEFFICIENTS_TABLE_SIZE];
        put_f32s(&mut b, 16, &self.intrinsic_left.0);
        put_f32s(&mut b, 52, &self.intrinsic_right.0);
        put_f32s(&mut b, 88, &self.world2left_rot.0);
        put_f32s(&mut b, 124, &self.world2right_rot.0);
        put_f32s(&mut b, 160, &[self.baseline_mm]);
        b[164..168].copy_from_slice(&self.brown_model.to_le_bytes());
        for (i, r) in self.rect_params.iter().enumerate() {
            put_f32s(&mut b, 256 + 16 * i, &[r.fx, r.fy, r.ppx, r.ppy]);
        }
        seal(&mut b, self.header.version, self.header.table_type);
        b
    }
}

/// `d400_rgb_calibration_table` (table id 32, 256 bytes).
#[derive(Debug, Clone, PartialEq)]
pub struct RgbCalibrationTable {
    /// Header.
    pub header: TableHeader,
    /// Normalised intrinsics in [−1, 1] (offset 16): `fxn = f[0]`, `fyn = f[4]`,
    /// `pxn = f[2]`, `pyn = f[5]`.
    pub intrinsic: Float3x3,
    /// Distortion `[k1, k2, p1, p2, k3]` (offset 52).
    pub distortion: [f32; 5],
    /// Rodrigues rotation (offset 72).
    pub rotation: [f32; 3],
    /// Translation in mm (offset 84).
    pub translation_mm: [f32; 3],
    /// Projection matrix (offset 96).
    pub projection: [f32; 12],
    /// Calibration width, px (offset 144).
    pub calib_width: u16,
    /// Calibration height, px (offset 146).
    pub calib_height: u16,
    /// Rectified intrinsic matrix (offset 148).
    pub intrinsic_matrix_rect: Float3x3,
    /// Rectified rotation, colour → depth as stored (offset 184).
    pub rotation_matrix_rect: Float3x3,
    /// Rectified translation in mm (offset 220).
    pub translation_rect_mm: [f32; 3],
}

impl RgbCalibrationTable {
    /// Parses and validates (size, CRC) a GETINTCAL reply payload.
    ///
    /// # Errors
    /// See [`CalibrationError`].
    pub fn parse(bytes: &[u8]) -> Result<Self, CalibrationError> {
        let header = check_table(RGB, bytes, RGB_CALIBRATION_TABLE_SIZE)?;
        let t = Self {
            header,
            intrinsic: Float3x3(f32s(bytes, 16)),
            distortion: f32s(bytes, 52),
            rotation: f32s(bytes, 72),
            translation_mm: f32s(bytes, 84),
            projection: f32s(bytes, 96),
            calib_width: u16::from_le_bytes([bytes[144], bytes[145]]),
            calib_height: u16::from_le_bytes([bytes[146], bytes[147]]),
            intrinsic_matrix_rect: Float3x3(f32s(bytes, 148)),
            rotation_matrix_rect: Float3x3(f32s(bytes, 184)),
            translation_rect_mm: f32s(bytes, 220),
        };
        finite(RGB, "intrinsic", &t.intrinsic.0)?;
        finite(RGB, "distortion", &t.distortion)?;
        finite(RGB, "rotation_matrix_rect", &t.rotation_matrix_rect.0)?;
        finite(RGB, "translation_rect", &t.translation_rect_mm)?;
        Ok(t)
    }

    /// Serialises to the 256-byte layout with a fresh header (size, CRC).
    pub fn encode(&self) -> Vec<u8> {
        let mut b = vec![0u8; RGB_CALIBRATION_TABLE_SIZE];
        put_f32s(&mut b, 16, &self.intrinsic.0);
        put_f32s(&mut b, 52, &self.distortion);
        put_f32s(&mut b, 72, &self.rotation);
        put_f32s(&mut b, 84, &self.translation_mm);
        put_f32s(&mut b, 96, &self.projection);
        b[144..146].copy_from_slice(&self.calib_width.to_le_bytes());
        b[146..148].copy_from_slice(&self.calib_height.to_le_bytes());
        put_f32s(&mut b, 148, &self.intrinsic_matrix_rect.0);
        put_f32s(&mut b, 184, &self.rotation_matrix_rect.0);
        put_f32s(&mut b, 220, &self.translation_rect_mm);
        seal(&mut b, self.header.version, self.header.table_type);
        b
    }

    /// Rectified translation as a vector, mm.
    pub fn translation_rect_mm_vec(&self) -> Vector3<f64> {
        Vector3::from_fn(|i, _| f64::from(self.translation_rect_mm[i]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
    }

    #[test]
    fn header_version_is_big_endian() {
        let mut b = [0u8; 16];
        b[0] = 0x02;
        b[1] = 0x01;
        b[4] = 0x30;
        let h = TableHeader::parse(&b).unwrap();
        assert_eq!(h.version, 0x0201);
        assert_eq!(h.table_size, 0x30);
        assert!(TableHeader::parse(&b[..15]).is_err());
    }

    #[test]
    fn float3x3_is_column_major() {
        let m = Float3x3([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
        assert_eq!(m.at(0, 1), 4.0);
        assert_eq!(m.at(2, 0), 3.0);
        assert_eq!(m.to_matrix()[(1, 2)], 8.0);
        assert_eq!(Float3x3::from_matrix(&m.to_matrix()), m);
    }
}
