//! Writing a BOP `models/` folder: `obj_XXXXXX.ply` in millimetres and `models_info.json`.

use std::path::{Path, PathBuf};

use crate::geometry::mesh::TriMesh;
use crate::geometry::mesh_io::{write_ply, MeshIoError, PlyFormat};
use crate::geometry::models_info::{
    write_models_info, ModelInfoMm, ModelsInfoError, ModelsInfoMm, MM_PER_M,
};

/// Errors writing a models folder.
#[derive(Debug, thiserror::Error)]
pub enum ModelsWriteError {
    /// The folder could not be created.
    #[error("{path}: {source}")]
    Io {
        /// The folder.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A mesh could not be written.
    #[error(transparent)]
    Mesh(#[from] MeshIoError),
    /// `models_info.json` could not be written.
    #[error(transparent)]
    Info(#[from] ModelsInfoError),
    /// Two models share an id.
    #[error("obj_id {0} appears twice")]
    DuplicateId(u32),
}

/// One model to write: id, mesh in metres, and its BOP info (mm).
#[derive(Debug, Clone)]
pub struct ModelToWrite<'a> {
    /// BOP object id.
    pub obj_id: u32,
    /// Mesh, metres.
    pub mesh_m: &'a TriMesh,
    /// Info entry, mm.
    pub info: ModelInfoMm,
}

/// Writes `dir/obj_XXXXXX.ply` (binary PLY, mm, with vertex normals) for each model and
/// `dir/models_info.json`. Returns the written PLY paths.
///
/// # Errors
/// I/O, a duplicate id, or a mesh write failure.
pub fn write_bop_models(
    dir: &Path,
    models: &[ModelToWrite<'_>],
) -> Result<Vec<PathBuf>, ModelsWriteError> {
    std::fs::create_dir_all(dir)
        .map_err(|source| ModelsWriteError::Io { path: dir.to_path_buf(), source })?;
    let mut infos = ModelsInfoMm::new();
    let mut paths = Vec::with_capacity(models.len());
    for m in models {
        if infos.insert(m.obj_id, m.info.clone()).is_some() {
            return Err(ModelsWriteError::DuplicateId(m.obj_id));
        }
        let mut mesh_mm = m.mesh_m.scaled(MM_PER_M);
        if mesh_mm.normals.is_none() {
            mesh_mm.normals = Some(m.mesh_m.compute_vertex_normals());
        }
        let path = dir.join(format!("obj_{:06}.ply", m.obj_id));
        write_ply(&path, &mesh_mm, PlyFormat::BinaryLittleEndian)?;
        paths.push(path);
    }
    write_models_info(&dir.join("models_info.json"), &infos)?;
    Ok(paths)
}
