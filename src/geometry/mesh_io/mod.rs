//! Mesh file formats: PLY (ascii, binary little/big endian), Wavefront OBJ and STL (ascii and
//! binary), read into a [`TriMesh`]; PLY, OBJ and STL writers for exports and round trips.
//!
//! Readers take bytes plus a `name` used only in error messages, so every [`MeshIoError`]
//! names the file and the problem (a line number for text formats, the element and property
//! for PLY, the triangle index for STL). Readers never panic and never allocate from a header
//! count they have not checked against the bytes that remain ([`bounded_capacity`]).
//!
//! Units are those of the file; [`load_bop_model`] converts BOP models from millimetres to
//! metres at this boundary (DESIGN.md: millimetres exist only at BOP file I/O).

mod obj;
mod ply;
mod stl;

use std::path::{Path, PathBuf};

pub use obj::{obj_bytes, read_obj, write_obj};
pub use ply::{ply_bytes, read_ply, write_ply, PlyFormat};
pub use stl::{read_stl, stl_bytes, write_stl, StlFormat, STL_WELD_REL_TOL};

use super::mesh::{MeshError, TriMesh};
use super::models_info::MM_PER_M;
use super::triangulate::TriangulateError;

/// Absolute cap on any element count read from a file (vertices, faces, list lengths,
/// triangles): 2²⁸ ≈ 268 M, far above any CAD model glint handles, so a larger count is a
/// corrupt header rather than a real mesh.
pub const MAX_ELEMENT_COUNT: usize = 1 << 28;

/// Cap on what is pre-allocated from a (checked) count: vectors start at most this large and
/// grow only as records are actually parsed.
pub const MAX_PREALLOCATED_ELEMENTS: usize = 1 << 20;

/// Minimum bytes per record of an ascii element: one digit and one separator.
pub const MIN_ASCII_RECORD_BYTES: usize = 2;

/// Errors reading or writing mesh files. Every variant names the file (`name`).
#[derive(Debug, thiserror::Error)]
pub enum MeshIoError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not in a supported format (unknown extension and magic, PLY format line).
    #[error("{name}: unsupported format: {problem}")]
    Unsupported {
        /// File name.
        name: String,
        /// What was found.
        problem: String,
    },
    /// A malformed header (PLY) at a line of the header.
    #[error("{name}: line {line}: malformed header: {problem}")]
    Header {
        /// File name.
        name: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        problem: String,
    },
    /// A malformed line of a text format (OBJ, ascii STL, ascii PLY body).
    #[error("{name}: line {line}: {problem}")]
    Syntax {
        /// File name.
        name: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        problem: String,
    },
    /// A bad value in a PLY element record.
    #[error("{name}: element `{element}` record {index}, property `{property}`: {problem}")]
    PlyData {
        /// File name.
        name: String,
        /// Element name (`vertex`, `face`, ...).
        element: String,
        /// Record index within the element.
        index: usize,
        /// Property name.
        property: String,
        /// What is wrong (truncated, non-finite, bad list length...).
        problem: String,
    },
    /// Binary data ends before the header says it should.
    #[error("{name}: truncated: {what}")]
    Truncated {
        /// File name.
        name: String,
        /// What was being read.
        what: String,
    },
    /// A count in the header is larger than the file (or [`MAX_ELEMENT_COUNT`]) allows.
    #[error("{name}: absurd count for {what}: {count} (at most {limit} possible)")]
    AbsurdCount {
        /// File name.
        name: String,
        /// Which count.
        what: String,
        /// The count found.
        count: u64,
        /// The largest count the remaining bytes (or the cap) allow.
        limit: u64,
    },
    /// A NaN or infinite coordinate.
    #[error("{name}: {what}: non-finite coordinate")]
    NonFinite {
        /// File name.
        name: String,
        /// Where (vertex index, line, triangle).
        what: String,
    },
    /// A face index outside the vertex array.
    #[error("{name}: {what}: vertex index {index} out of range ({vertex_count} vertices)")]
    IndexOutOfRange {
        /// File name.
        name: String,
        /// Where (face record, line).
        what: String,
        /// The index as written in the file.
        index: i64,
        /// Vertices available.
        vertex_count: usize,
    },
    /// A polygonal face could not be triangulated (a corner names a missing vertex).
    #[error("{name}: {what}: {source}")]
    Polygon {
        /// File name.
        name: String,
        /// Where (face record, line).
        what: String,
        /// The triangulator's error, naming the corner and index.
        #[source]
        source: TriangulateError,
    },
    /// A malformed STL triangle.
    #[error("{name}: triangle {triangle}: {problem}")]
    Stl {
        /// File name.
        name: String,
        /// 0-based triangle index.
        triangle: usize,
        /// What is wrong.
        problem: String,
    },
    /// The parsed data does not form a valid mesh (e.g. no faces).
    #[error("{name}: not a valid mesh: {source}")]
    InvalidMesh {
        /// File name.
        name: String,
        /// The validation error.
        source: MeshError,
    },
}

/// A mesh file format, from an extension or magic bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeshFormat {
    /// Stanford PLY.
    Ply,
    /// Wavefront OBJ.
    Obj,
    /// STL (ascii or binary).
    Stl,
}

impl MeshFormat {
    /// The format named by a file extension (case-insensitive).
    pub fn from_extension(path: &Path) -> Option<Self> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "ply" => Some(Self::Ply),
            "obj" => Some(Self::Obj),
            "stl" => Some(Self::Stl),
            _ => None,
        }
    }

    /// The format recognised from the first bytes (`ply` magic, `solid` or a binary STL whose
    /// size is exactly 84 + 50·n, or OBJ statements); `None` if nothing matches.
    pub fn from_magic(bytes: &[u8]) -> Option<Self> {
        if bytes.starts_with(b"ply\n") || bytes.starts_with(b"ply\r\n") {
            return Some(Self::Ply);
        }
        if stl::is_binary_stl(bytes) || trim_ascii_start(bytes).starts_with(b"solid") {
            return Some(Self::Stl);
        }
        let head = &bytes[..bytes.len().min(4096)];
        let text = std::str::from_utf8(head).ok()?;
        let looks_obj = text.lines().any(|l| {
            let l = l.trim_start();
            l.starts_with("v ") || l.starts_with("f ") || l.starts_with("vn ")
        });
        looks_obj.then_some(Self::Obj)
    }
}

/// Reads a mesh file, choosing the format by extension (PLY, OBJ, STL) or, for an unknown
/// extension, by magic bytes. Units are those of the file.
///
/// # Errors
/// I/O, an unsupported format, or any parse error of the format's reader.
pub fn read_mesh(path: &Path) -> Result<TriMesh, MeshIoError> {
    let bytes = std::fs::read(path)
        .map_err(|source| MeshIoError::Io { path: path.to_path_buf(), source })?;
    let name = path.display().to_string();
    let format = MeshFormat::from_extension(path)
        .or_else(|| MeshFormat::from_magic(&bytes))
        .ok_or_else(|| MeshIoError::Unsupported {
            name: name.clone(),
            problem: "unknown extension and no PLY/OBJ/STL signature".into(),
        })?;
    read_mesh_bytes(&bytes, &name, format)
}

/// Reads a mesh from bytes in the given format; `name` is used in errors.
///
/// # Errors
/// Any parse error of the format's reader.
pub fn read_mesh_bytes(
    bytes: &[u8],
    name: &str,
    format: MeshFormat,
) -> Result<TriMesh, MeshIoError> {
    match format {
        MeshFormat::Ply => read_ply(bytes, name),
        MeshFormat::Obj => read_obj(bytes, name),
        MeshFormat::Stl => read_stl(bytes, name),
    }
}

/// Reads a BOP model (`obj_XXXXXX.ply`, millimetres) and returns it in metres: vertices
/// divided by [`MM_PER_M`], normals and colours kept.
///
/// # Errors
/// As [`read_mesh`].
pub fn load_bop_model(path: &Path) -> Result<TriMesh, MeshIoError> {
    Ok(read_mesh(path)?.scaled(1.0 / MM_PER_M))
}

/// Checks a header `count` of records, each at least `min_record_bytes` long, against the
/// `remaining` bytes and [`MAX_ELEMENT_COUNT`], and returns the capacity to pre-allocate
/// (at most [`MAX_PREALLOCATED_ELEMENTS`]).
///
/// # Errors
/// [`MeshIoError::AbsurdCount`] when the count cannot fit.
pub fn bounded_capacity(
    count: u64,
    min_record_bytes: usize,
    remaining: usize,
    name: &str,
    what: &str,
) -> Result<usize, MeshIoError> {
    let by_bytes = (remaining / min_record_bytes.max(1)) as u64;
    let limit = by_bytes.min(MAX_ELEMENT_COUNT as u64);
    if count > limit {
        return Err(MeshIoError::AbsurdCount {
            name: name.to_string(),
            what: what.to_string(),
            count,
            limit,
        });
    }
    Ok((count as usize).min(MAX_PREALLOCATED_ELEMENTS))
}

/// Writes bytes to `path`, naming it in the error.
fn write_file(path: &Path, bytes: &[u8]) -> Result<(), MeshIoError> {
    std::fs::write(path, bytes)
        .map_err(|source| MeshIoError::Io { path: path.to_path_buf(), source })
}

/// `bytes` without leading ASCII whitespace.
fn trim_ascii_start(bytes: &[u8]) -> &[u8] {
    let n = bytes.iter().take_while(|b| b.is_ascii_whitespace()).count();
    &bytes[n..]
}

/// Validates a parsed mesh, wrapping the error with the file name.
fn finish(mesh: TriMesh, name: &str) -> Result<TriMesh, MeshIoError> {
    mesh.validate()
        .map_err(|source| MeshIoError::InvalidMesh { name: name.to_string(), source })?;
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounded_capacity_rejects_counts_beyond_the_bytes() {
        assert_eq!(bounded_capacity(10, 12, 120, "f", "vertex").unwrap(), 10);
        let e = bounded_capacity(11, 12, 120, "f", "vertex").unwrap_err();
        assert!(matches!(e, MeshIoError::AbsurdCount { count: 11, limit: 10, .. }), "{e}");
        let e = bounded_capacity(u64::MAX, 1, usize::MAX, "f", "face").unwrap_err();
        assert!(e.to_string().contains("face"), "{e}");
        assert_eq!(
            bounded_capacity(1 << 27, 1, 1 << 28, "f", "x").unwrap(),
            MAX_PREALLOCATED_ELEMENTS
        );
    }

    #[test]
    fn formats_from_extension_and_magic() {
        assert_eq!(MeshFormat::from_extension(Path::new("a/B.PLY")), Some(MeshFormat::Ply));
        assert_eq!(MeshFormat::from_extension(Path::new("a.stl")), Some(MeshFormat::Stl));
        assert_eq!(MeshFormat::from_extension(Path::new("a.off")), None);
        assert_eq!(MeshFormat::from_magic(b"ply\nformat ascii 1.0\n"), Some(MeshFormat::Ply));
        assert_eq!(MeshFormat::from_magic(b"  solid x\n"), Some(MeshFormat::Stl));
        assert_eq!(MeshFormat::from_magic(b"# c\nv 0 0 0\n"), Some(MeshFormat::Obj));
        assert_eq!(MeshFormat::from_magic(b"\x00\x01garbage"), None);
    }
}
