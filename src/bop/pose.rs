//! BOP pose fields ↔ typed poses: `cam_R_m2c` (row-major 3×3) and `cam_t_m2c` (millimetres)
//! against `Isometry3` in metres. This is the one place a pose crosses the millimetre boundary
//! (DESIGN.md §3: millimetres only at BOP I/O); scene files, the dataset reader and the HTTP
//! export all convert here.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

use crate::geometry::lie::rotation_from_matrix;
use crate::geometry::models_info::MM_PER_M;

/// A rotation read from a file must be orthonormal to this tolerance (Frobenius of RᵀR − I);
/// BOP files carry about 8 digits.
pub const ROTATION_TOL: f64 = 1e-3;

/// Why BOP pose fields do not form a pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseMmError {
    /// The rotation or the translation has the wrong number of values.
    #[error("rotation needs 9 numbers and translation 3, found {rotation} and {translation}")]
    Lengths {
        /// Numbers in the rotation.
        rotation: usize,
        /// Numbers in the translation.
        translation: usize,
    },
    /// A NaN or infinite value.
    #[error("non-finite value")]
    NonFinite,
    /// The matrix is not a proper rotation within [`ROTATION_TOL`].
    #[error("not a rotation (|RᵀR − I| = {deviation:.2e}, det = {determinant:.4})")]
    NotARotation {
        /// Frobenius norm of RᵀR − I.
        deviation: f64,
        /// det R.
        determinant: f64,
    },
}

/// A pose from BOP's row-major rotation and millimetre translation.
///
/// # Errors
/// Wrong lengths, non-finite values, or a matrix that is not orthonormal with det +1.
pub fn pose_from_mm(r_rowmajor: &[f64], t_mm: &[f64]) -> Result<Isometry3<f64>, PoseMmError> {
    if r_rowmajor.len() != 9 || t_mm.len() != 3 {
        return Err(PoseMmError::Lengths { rotation: r_rowmajor.len(), translation: t_mm.len() });
    }
    if r_rowmajor.iter().chain(t_mm).any(|v| !v.is_finite()) {
        return Err(PoseMmError::NonFinite);
    }
    let m = Matrix3::from_row_slice(r_rowmajor);
    let deviation = (m.transpose() * m - Matrix3::identity()).norm();
    let determinant = m.determinant();
    if !(deviation < ROTATION_TOL && determinant > 0.0) {
        return Err(PoseMmError::NotARotation { deviation, determinant });
    }
    let r = UnitQuaternion::from_rotation_matrix(&rotation_from_matrix(&m));
    let t = Vector3::new(t_mm[0], t_mm[1], t_mm[2]) / MM_PER_M;
    Ok(Isometry3::from_parts(Translation3::from(t), r))
}

/// BOP's row-major rotation and millimetre translation of a pose.
pub fn pose_to_mm(cam_t_obj: &Isometry3<f64>) -> (Vec<f64>, Vec<f64>) {
    let m = cam_t_obj.rotation.to_rotation_matrix().into_inner();
    let r: [f64; 9] = std::array::from_fn(|k| m[(k / 3, k % 3)]);
    pose_mm_from_rowmajor_m(&r, &cam_t_obj.translation.vector.into())
}

/// BOP's row-major rotation and millimetre translation from a row-major rotation and a
/// translation in metres (the form typed pose results keep): the rotation as is, the
/// translation scaled by [`MM_PER_M`].
pub fn pose_mm_from_rowmajor_m(r_rowmajor: &[f64; 9], t_m: &[f64; 3]) -> (Vec<f64>, Vec<f64>) {
    (r_rowmajor.to_vec(), t_m.iter().map(|&x| x * MM_PER_M).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roundtrip_and_rowmajor_layout() {
        let pose = Isometry3::from_parts(
            Translation3::new(0.01, -0.02, 0.7),
            UnitQuaternion::from_euler_angles(0.4, -0.3, 2.9),
        );
        let (r, t) = pose_to_mm(&pose);
        let m = pose.rotation.to_rotation_matrix().into_inner();
        assert_eq!((r[1], r[3]), (m[(0, 1)], m[(1, 0)]), "row-major");
        assert_eq!(t, vec![0.01 * MM_PER_M, -0.02 * MM_PER_M, 0.7 * MM_PER_M]);
        let back = pose_from_mm(&r, &t).unwrap();
        assert!((back.translation.vector - pose.translation.vector).norm() < 1e-12);
        assert!(back.rotation.angle_to(&pose.rotation) < 1e-9);
        let rows: [f64; 9] = std::array::from_fn(|k| r[k]);
        assert_eq!(pose_mm_from_rowmajor_m(&rows, &[0.0, 0.1, 0.5]), (r, vec![0.0, 100.0, 500.0]));
    }

    #[test]
    fn bad_fields_are_typed_errors() {
        let eye = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        assert_eq!(
            pose_from_mm(&eye[..8], &[0.0; 3]),
            Err(PoseMmError::Lengths { rotation: 8, translation: 3 })
        );
        assert_eq!(pose_from_mm(&eye, &[0.0, f64::NAN, 0.0]), Err(PoseMmError::NonFinite));
        let mut scaled = eye;
        scaled[0] = 2.0;
        assert!(matches!(pose_from_mm(&scaled, &[0.0; 3]), Err(PoseMmError::NotARotation { .. })));
        let mut mirror = eye;
        mirror[8] = -1.0;
        let e = pose_from_mm(&mirror, &[0.0; 3]).unwrap_err();
        assert!(matches!(e, PoseMmError::NotARotation { determinant, .. } if determinant < 0.0));
        assert!(e.to_string().contains("not a rotation"), "{e}");
    }
}
