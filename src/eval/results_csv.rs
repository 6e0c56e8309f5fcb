//! BOP results CSV (`scene_id,im_id,obj_id,score,R,t,time`; reference/algorithms.md §7):
//! `R` is 9 space-separated numbers (row-major `cam_R_m2c`), `t` 3 numbers in millimetres,
//! `time` in seconds (−1 when unknown). Millimetres exist only here.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

use crate::geometry::lie::rotation_from_matrix;
use crate::geometry::models_info::MM_PER_M;

/// The header line BOP writes and expects.
pub const BOP_RESULTS_HEADER: &str = "scene_id,im_id,obj_id,score,R,t,time";
/// A rotation read from a file must be orthonormal to this tolerance (Frobenius of RᵀR − I).
const ROTATION_TOL: f64 = 1e-3;

/// Errors reading or writing results CSVs.
#[derive(Debug, thiserror::Error)]
pub enum ResultsCsvError {
    /// I/O on the file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A line is malformed.
    #[error("{path}:{line}: {problem}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong, naming the column.
        problem: String,
    },
}

/// One pose estimate (a row of a BOP results CSV), in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// Confidence; higher is better.
    pub score: f64,
    /// Estimated pose of the object in the camera, metres.
    pub cam_t_obj: Isometry3<f64>,
    /// Run time for the image in seconds, −1 if unknown.
    pub time_s: f64,
}

fn fmt_row(e: &Estimate) -> String {
    let r = e.cam_t_obj.rotation.to_rotation_matrix();
    let m = r.matrix();
    let t = e.cam_t_obj.translation.vector * MM_PER_M;
    let rs: Vec<String> = (0..3)
        .flat_map(|i| (0..3).map(move |j| (i, j)))
        .map(|(i, j)| format!("{:.9}", m[(i, j)]))
        .collect();
    format!(
        "{},{},{},{},{},{:.6} {:.6} {:.6},{}",
        e.scene_id,
        e.im_id,
        e.obj_id,
        e.score,
        rs.join(" "),
        t.x,
        t.y,
        t.z,
        e.time_s
    )
}

/// Writes estimates as a BOP results CSV with header.
///
/// # Errors
/// I/O errors naming the file.
pub fn write_results_csv(path: &Path, estimates: &[Estimate]) -> Result<(), ResultsCsvError> {
    let mut text = String::with_capacity(64 + estimates.len() * 160);
    text.push_str(BOP_RESULTS_HEADER);
    text.push('\n');
    for e in estimates {
        text.push_str(&fmt_row(e));
        text.push('\n');
    }
    std::fs::write(path, text)
        .map_err(|source| ResultsCsvError::Io { path: path.to_path_buf(), source })
}

/// Reads a BOP results CSV (header optional; blank lines skipped).
///
/// # Errors
/// I/O, a wrong column count, a non-numeric field, a non-rotation `R` — each naming the line
/// and column.
pub fn read_results_csv(path: &Path) -> Result<Vec<Estimate>, ResultsCsvError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| ResultsCsvError::Io { path: path.to_path_buf(), source })?;
    parse_results_csv(&text, path)
}

/// Parses the text of a BOP results CSV; `path` is used in error messages only.
///
/// # Errors
/// As [`read_results_csv`].
pub fn parse_results_csv(text: &str, path: &Path) -> Result<Vec<Estimate>, ResultsCsvError> {
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let row = raw.trim();
        if row.is_empty() || (line == 1 && row.starts_with("scene_id")) {
            continue;
        }
        let err =
            |problem: String| ResultsCsvError::Parse { path: path.to_path_buf(), line, problem };
        let cols: Vec<&str> = row.split(',').collect();
        if cols.len() != 7 {
            return Err(err(format!(
                "expected 7 columns ({BOP_RESULTS_HEADER}), found {}",
                cols.len()
            )));
        }
        let int = |k: usize, name: &str| -> Result<u32, ResultsCsvError> {
            cols[k].trim().parse().map_err(|_| {
                err(format!("column `{name}`: `{}` is not a non-negative integer", cols[k]))
            })
        };
        let float = |s: &str, name: &str| -> Result<f64, ResultsCsvError> {
            let v: f64 = s
                .trim()
                .parse()
                .map_err(|_| err(format!("column `{name}`: `{s}` is not a number")))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(err(format!("column `{name}`: `{s}` is not finite")))
            }
        };
        let floats = |k: usize, name: &str, n: usize| -> Result<Vec<f64>, ResultsCsvError> {
            let v: Vec<f64> =
                cols[k].split_whitespace().map(|s| float(s, name)).collect::<Result<_, _>>()?;
            if v.len() != n {
                return Err(err(format!(
                    "column `{name}`: expected {n} numbers, found {}",
                    v.len()
                )));
            }
            Ok(v)
        };
        let r = floats(4, "R", 9)?;
        let t = floats(5, "t", 3)?;
        let m = Matrix3::from_row_slice(&r);
        let dev = (m.transpose() * m - Matrix3::identity()).norm();
        if !(dev < ROTATION_TOL && m.determinant() > 0.0) {
            return Err(err(format!("column `R` is not a rotation (|RᵀR − I| = {dev:.2e})")));
        }
        let rot = UnitQuaternion::from_rotation_matrix(&rotation_from_matrix(&m));
        out.push(Estimate {
            scene_id: int(0, "scene_id")?,
            im_id: int(1, "im_id")?,
            obj_id: int(2, "obj_id")?,
            score: float(cols[3], "score")?,
            cam_t_obj: Isometry3::from_parts(
                Translation3::from(Vector3::new(t[0], t[1], t[2]) / MM_PER_M),
                rot,
            ),
            time_s: float(cols[6], "time")?,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roundtrip_keeps_poses() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.csv");
        let est = vec![
            Estimate {
                scene_id: 1,
                im_id: 3,
                obj_id: 2,
                score: 0.75,
                cam_t_obj: Isometry3::from_parts(
                    Translation3::new(0.01, -0.02, 0.65),
                    UnitQuaternion::from_euler_angles(0.3, -1.0, 2.0),
                ),
                time_s: 1.5,
            },
            Estimate {
                scene_id: 1,
                im_id: 4,
                obj_id: 2,
                score: 0.1,
                cam_t_obj: Isometry3::identity(),
                time_s: -1.0,
            },
        ];
        write_results_csv(&p, &est).unwrap();
        let back = read_results_csv(&p).unwrap();
        assert_eq!(back.len(), 2);
        for (a, b) in est.iter().zip(&back) {
            assert_eq!((a.scene_id, a.im_id, a.obj_id), (b.scene_id, b.im_id, b.obj_id));
            assert!(
                (a.cam_t_obj.translation.vector - b.cam_t_obj.translation.vector).norm() < 1e-8
            );
            assert!(a.cam_t_obj.rotation.angle_to(&b.cam_t_obj.rotation) < 1e-8);
        }
    }

    #[test]
    fn malformed_rows_name_line_and_column() {
        let p = Path::new("x.csv");
        let bad = format!("{BOP_RESULTS_HEADER}\n1,2,3,0.5,1 0 0 0 1 0 0 0 1,0 0 1,-1\n1,2,x,0.5,1 0 0 0 1 0 0 0 1,0 0 1,-1\n");
        let e = parse_results_csv(&bad, p).unwrap_err().to_string();
        assert!(e.contains(":3:") && e.contains("obj_id"), "{e}");
        let e =
            parse_results_csv("1,2,3,0.5,2 0 0 0 1 0 0 0 1,0 0 1,-1\n", p).unwrap_err().to_string();
        assert!(e.contains("not a rotation"), "{e}");
        let e =
            parse_results_csv("1,2,3,0.5,1 0 0 0 1 0 0 0 1,0 0,-1\n", p).unwrap_err().to_string();
        assert!(e.contains("column `t`"), "{e}");
        let e = parse_results_csv("1,2,3\n", p).unwrap_err().to_string();
        assert!(e.contains("7 columns"), "{e}");
    }
}
