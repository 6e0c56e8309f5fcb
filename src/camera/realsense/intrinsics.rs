//! Per-resolution intrinsics and depth↔colour extrinsics computed from the calibration
//! tables exactly as librealsense does (reference/realsense.md §3 "Depth intrinsics",
//! "Color intrinsics", "Extrinsics"; `d400-private.cpp`, `d400-color.cpp`).

use nalgebra::Vector3;

use super::calibration::{CoefficientsTable, RgbCalibrationTable};
use super::hwm::RecParam;
use crate::camera::intrinsics::{DistortionModel, Extrinsics, StreamIntrinsics};
use crate::geometry::pinhole::{Intrinsics, PinholeError};

/// `rect_params` index of each resolution (librealsense `d400_calibration_table_resolutions`).
pub const RECT_RESOLUTIONS: [(usize, u32, u32); 11] = [
    (0, 1920, 1080),
    (1, 1280, 720),
    (2, 640, 480),
    (3, 848, 480),
    (4, 640, 360),
    (5, 424, 240),
    (6, 320, 240),
    (7, 480, 270),
    (8, 1280, 800),
    (9, 960, 540),
    (12, 640, 400),
];
/// Index of the 1920×1080 entry, the base of unlisted sizes.
const RECT_1080P: usize = 0;
/// Index of the 848×480 entry, the base of 848×100.
const RECT_848X480: usize = 3;
/// Full-HD width and height the unlisted sizes are scaled from.
const FULL_HD: (f64, f64) = (1920.0, 1080.0);
/// 848×100 uses the 848×480 entry shifted by this ppy.
const PPY_SHIFT_848X100: f32 = -190.0;
/// 256×144 uses the 1080p entry unscaled, shifted by these.
const PP_SHIFT_256X144: (f32, f32) = (-832.0, -468.0);
/// Calibration aspect ratio (h/w) when the table gives no calibration size.
const DEFAULT_COLOR_CAL_AR: f64 = 9.0 / 16.0;
/// Millimetres per metre (table translations are mm).
const MM_PER_M: f64 = 1000.0;

/// Errors computing intrinsics.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum IntrinsicsError {
    /// Zero width or height requested.
    #[error("resolution {width}x{height} is empty")]
    EmptyResolution {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// The resulting intrinsics are invalid (zero focal length in the table, ...).
    #[error("intrinsics at {width}x{height}")]
    Invalid {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// Cause.
        #[source]
        source: PinholeError,
    },
}

/// The `rect_params` index of a listed resolution.
pub fn rect_index(width: u32, height: u32) -> Option<usize> {
    RECT_RESOLUTIONS.iter().find(|&&(_, w, h)| w == width && h == height).map(|&(i, _, _)| i)
}

/// Builds validated intrinsics from `[fx, fy, ppx, ppy]`.
fn stream(
    width: u32,
    height: u32,
    [fx, fy, ppx, ppy]: [f64; 4],
    model: DistortionModel,
    coeffs: [f64; 5],
) -> Result<StreamIntrinsics, IntrinsicsError> {
    let pinhole = Intrinsics::new(fx, fy, ppx, ppy, width, height)
        .map_err(|source| IntrinsicsError::Invalid { width, height, source })?;
    Ok(StreamIntrinsics { pinhole, model, coeffs })
}

/// Depth-stream intrinsics at `width × height`: a matching RECPARAMSGET item first (when
/// the firmware gave any), else the coefficients table's `rect_params` with librealsense's
/// special cases (848×100, 256×144, unlisted sizes scaled from 1080p). Model
/// Brown-Conrady with zero coefficients.
///
/// # Errors
/// Empty resolution or invalid table values.
pub fn depth_intrinsics(
    table: &CoefficientsTable,
    rec_params: &[RecParam],
    width: u32,
    height: u32,
) -> Result<StreamIntrinsics, IntrinsicsError> {
    if width == 0 || height == 0 {
        return Err(IntrinsicsError::EmptyResolution { width, height });
    }
    let (fx, fy, ppx, ppy) = if let Some(r) =
        rec_params.iter().find(|r| u32::from(r.width) == width && u32::from(r.height) == height)
    {
        (r.fx, r.fy, r.ppx, r.ppy)
    } else if (width, height) == (848, 100) {
        let r = table.rect_params[RECT_848X480];
        (r.fx, r.fy, r.ppx, r.ppy + PPY_SHIFT_848X100)
    } else if (width, height) == (256, 144) {
        let r = table.rect_params[RECT_1080P];
        (r.fx, r.fy, r.ppx + PP_SHIFT_256X144.0, r.ppy + PP_SHIFT_256X144.1)
    } else if let Some(i) = rect_index(width, height) {
        let r = table.rect_params[i];
        (r.fx, r.fy, r.ppx, r.ppy)
    } else {
        let r = table.rect_params[RECT_1080P];
        let (sx, sy) = (f64::from(width) / FULL_HD.0, f64::from(height) / FULL_HD.1);
        return stream(
            width,
            height,
            [
                f64::from(r.fx) * sx,
                f64::from(r.fy) * sy,
                f64::from(r.ppx) * sx,
                f64::from(r.ppy) * sy,
            ],
            DistortionModel::BrownConrady,
            [0.0; 5],
        );
    };
    stream(
        width,
        height,
        [fx, fy, ppx, ppy].map(f64::from),
        DistortionModel::BrownConrady,
        [0.0; 5],
    )
}

/// Colour-stream intrinsics at `width × height` from the normalised RGB intrinsics with
/// librealsense's aspect-ratio rule: with `cal_ar = calib_h / calib_w` (default 9/16) and
/// `ar = h / w`, a narrower target (`ar < cal_ar`) scales `fyn, pyn` by `cal_ar / ar`,
/// otherwise `fxn, pxn` by `ar / cal_ar`; then `fx = fxn·w/2`, `ppx = (1 + pxn)·w/2`, and
/// likewise for y. Model inverse Brown-Conrady with the table's distortion.
///
/// # Errors
/// Empty resolution or invalid table values.
pub fn color_intrinsics(
    table: &RgbCalibrationTable,
    width: u32,
    height: u32,
) -> Result<StreamIntrinsics, IntrinsicsError> {
    if width == 0 || height == 0 {
        return Err(IntrinsicsError::EmptyResolution { width, height });
    }
    let f = &table.intrinsic.0;
    let (mut fxn, mut fyn, mut pxn, mut pyn) =
        (f64::from(f[0]), f64::from(f[4]), f64::from(f[2]), f64::from(f[5]));
    let cal_ar = if table.calib_width > 0 && table.calib_height > 0 {
        f64::from(table.calib_height) / f64::from(table.calib_width)
    } else {
        DEFAULT_COLOR_CAL_AR
    };
    let (w, h) = (f64::from(width), f64::from(height));
    let ar = h / w;
    if ar < cal_ar {
        fyn *= cal_ar / ar;
        pyn *= cal_ar / ar;
    } else {
        fxn *= ar / cal_ar;
        pxn *= ar / cal_ar;
    }
    let coeffs = table.distortion.map(f64::from);
    stream(
        width,
        height,
        [fxn * w / 2.0, fyn * h / 2.0, (1.0 + pxn) * w / 2.0, (1.0 + pyn) * h / 2.0],
        DistortionModel::InverseBrownConrady,
        coeffs,
    )
}

/// Colour → depth extrinsics: `R = rotation_matrix_rect` as stored, `t = −0.001 ·
/// translation_rect` (metres).
pub fn depth_t_color(table: &RgbCalibrationTable) -> Extrinsics {
    Extrinsics {
        rotation: table.rotation_matrix_rect.to_matrix(),
        translation_m: -table.translation_rect_mm_vec() / MM_PER_M,
    }
}

/// Depth → colour extrinsics: the inverse `(Rᵀ, −Rᵀt)` of [`depth_t_color`].
pub fn color_t_depth(table: &RgbCalibrationTable) -> Extrinsics {
    depth_t_color(table).inverse()
}

/// Left → right imager extrinsics: identity rotation, `t.x = 0.001 · baseline` metres.
pub fn right_t_left(table: &CoefficientsTable) -> Extrinsics {
    Extrinsics {
        rotation: nalgebra::Matrix3::identity(),
        translation_m: Vector3::new(f64::from(table.baseline_mm) / MM_PER_M, 0.0, 0.0),
    }
}
