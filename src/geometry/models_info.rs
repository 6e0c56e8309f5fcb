//! BOP `models_info.json` (reference/algorithms.md §7): per object the diameter and bounding
//! box in millimetres and the optional discrete / continuous symmetries. Millimetres exist only
//! here, at the file boundary; [`crate::geometry::symmetry::SymmetrySet::from_bop`] converts to metres.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// Millimetres per metre, for BOP I/O.
pub const MM_PER_M: f64 = 1000.0;

/// Errors reading or writing `models_info.json`.
#[derive(Debug, thiserror::Error)]
pub enum ModelsInfoError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The JSON does not have the BOP layout.
    #[error("{path}: not a BOP models_info.json: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// What serde saw.
        source: serde_json::Error,
    },
    /// A value is out of range (named field of object `obj_id`).
    #[error("{path}: object {obj_id}: field `{field}`: {problem}")]
    Field {
        /// The file.
        path: PathBuf,
        /// The object id key.
        obj_id: String,
        /// The field name.
        field: &'static str,
        /// What is wrong.
        problem: String,
    },
}

/// A continuous symmetry: rotation about `axis` through the point `offset` (mm in the file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContinuousSymmetryMm {
    /// Rotation axis in the model frame (need not be unit length in the file).
    pub axis: [f64; 3],
    /// A point on the axis, mm.
    #[serde(default)]
    pub offset: [f64; 3],
}

/// One entry of `models_info.json`, exactly as BOP writes it (millimetres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelInfoMm {
    /// Diameter, mm: the largest distance between two model vertices.
    pub diameter: f64,
    /// Bounding box minimum x, mm.
    pub min_x: f64,
    /// Bounding box minimum y, mm.
    pub min_y: f64,
    /// Bounding box minimum z, mm.
    pub min_z: f64,
    /// Bounding box size x, mm.
    pub size_x: f64,
    /// Bounding box size y, mm.
    pub size_y: f64,
    /// Bounding box size z, mm.
    pub size_z: f64,
    /// Discrete symmetries: row-major 4×4 transforms, translation in mm (identity implied).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub symmetries_discrete: Vec<Vec<f64>>,
    /// Continuous symmetries.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub symmetries_continuous: Vec<ContinuousSymmetryMm>,
}

/// A parsed `models_info.json`: object id → info, in id order.
pub type ModelsInfoMm = BTreeMap<u32, ModelInfoMm>;

/// Reads and validates a BOP `models_info.json`.
///
/// # Errors
/// I/O, JSON layout, a non-numeric key, or an invalid field (non-finite or non-positive
/// diameter, a discrete symmetry that is not 16 numbers, a zero continuous axis), each naming
/// the file, object and field.
pub fn read_models_info(path: &Path) -> Result<ModelsInfoMm, ModelsInfoError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| ModelsInfoError::Io { path: path.to_path_buf(), source })?;
    let raw: BTreeMap<String, ModelInfoMm> = serde_json::from_str(&text)
        .map_err(|source| ModelsInfoError::Json { path: path.to_path_buf(), source })?;
    let field = |obj_id: &str, field: &'static str, problem: String| ModelsInfoError::Field {
        path: path.to_path_buf(),
        obj_id: obj_id.to_string(),
        field,
        problem,
    };
    let mut out = ModelsInfoMm::new();
    for (key, info) in raw {
        let id: u32 = key
            .parse()
            .map_err(|_| field(&key, "obj_id", format!("key `{key}` is not an integer")))?;
        if !(info.diameter.is_finite() && info.diameter > 0.0) {
            return Err(field(
                &key,
                "diameter",
                format!("{} is not a positive number", info.diameter),
            ));
        }
        let bbox = [info.min_x, info.min_y, info.min_z, info.size_x, info.size_y, info.size_z];
        if bbox.iter().any(|v| !v.is_finite()) {
            return Err(field(&key, "min_*/size_*", "non-finite bounding box".into()));
        }
        for (i, m) in info.symmetries_discrete.iter().enumerate() {
            if m.len() != 16 || m.iter().any(|v| !v.is_finite()) {
                return Err(field(
                    &key,
                    "symmetries_discrete",
                    format!("entry {i} must be 16 finite numbers (row-major 4x4), has {}", m.len()),
                ));
            }
        }
        for (i, c) in info.symmetries_continuous.iter().enumerate() {
            let n = (c.axis[0].powi(2) + c.axis[1].powi(2) + c.axis[2].powi(2)).sqrt();
            if !(n.is_finite() && n > 0.0) || c.offset.iter().any(|v| !v.is_finite()) {
                return Err(field(
                    &key,
                    "symmetries_continuous",
                    format!("entry {i}: zero or non-finite axis/offset"),
                ));
            }
        }
        out.insert(id, info);
    }
    Ok(out)
}

/// Writes a BOP `models_info.json` (pretty-printed, ids as string keys).
///
/// # Errors
/// I/O errors naming the file.
pub fn write_models_info(path: &Path, infos: &ModelsInfoMm) -> Result<(), ModelsInfoError> {
    let as_strings: BTreeMap<String, &ModelInfoMm> =
        infos.iter().map(|(k, v)| (k.to_string(), v)).collect();
    let text = serde_json::to_string_pretty(&as_strings)
        .map_err(|source| ModelsInfoError::Json { path: path.to_path_buf(), source })?;
    std::fs::write(path, text)
        .map_err(|source| ModelsInfoError::Io { path: path.to_path_buf(), source })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shared_models() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/models/public")
    }

    #[test]
    fn reads_the_shared_models_info() {
        let infos = read_models_info(&shared_models().join("models_info.json")).unwrap();
        assert_eq!(infos.len(), 5);
        assert!((infos[&1].diameter - 51.3400473315502).abs() < 1e-9);
        assert_eq!(infos[&3].symmetries_discrete.len(), 1);
        assert_eq!(infos[&4].symmetries_continuous[0].axis, [0.0, 1.0, 0.0]);
    }

    #[test]
    fn rejects_bad_fields_naming_them() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("models_info.json");
        let bad = r#"{"1": {"diameter": -3, "min_x":0,"min_y":0,"min_z":0,"size_x":1,"size_y":1,"size_z":1}}"#;
        std::fs::write(&p, bad).unwrap();
        let e = read_models_info(&p).unwrap_err().to_string();
        assert!(e.contains("diameter") && e.contains("object 1"), "{e}");
        let bad = r#"{"2": {"diameter": 3, "min_x":0,"min_y":0,"min_z":0,"size_x":1,"size_y":1,"size_z":1,
            "symmetries_discrete": [[1,0,0]]}}"#;
        std::fs::write(&p, bad).unwrap();
        let e = read_models_info(&p).unwrap_err().to_string();
        assert!(e.contains("symmetries_discrete"), "{e}");
        std::fs::write(&p, "{\"x\": 1").unwrap();
        assert!(matches!(read_models_info(&p), Err(ModelsInfoError::Json { .. })));
    }

    #[test]
    fn write_read_roundtrip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("models_info.json");
        let infos = read_models_info(&shared_models().join("models_info.json")).unwrap();
        write_models_info(&p, &infos).unwrap();
        assert_eq!(read_models_info(&p).unwrap(), infos);
    }
}
