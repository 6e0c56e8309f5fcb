//! STL, ascii and binary. Binary is recognised by its size (exactly 84 + 50·n bytes for the
//! n triangles its header announces), even when its 80-byte header starts with `solid`, as
//! many exporters write; otherwise a file starting with `solid` is ascii. STL stores a
//! triangle soup, so the reader welds duplicated corners with [`TriMesh::weld`] at
//! [`STL_WELD_REL_TOL`] of the bounding-box diagonal (bit-identical corners always merge).

use std::path::Path;

use nalgebra::Point3;

use super::{finish, trim_ascii_start, write_file, MeshIoError, MAX_ELEMENT_COUNT};
use crate::geometry::mesh::TriMesh;

/// Weld tolerance for STL corners, relative to the bounding-box diagonal. Float32 corners of
/// a model are ≥ 6·10⁻⁸ of its size apart unless identical, so 10⁻⁸ merges exactly the
/// duplicated corners and never two distinct ones.
pub const STL_WELD_REL_TOL: f64 = 1e-8;

/// Binary STL: 80-byte header plus the u32 triangle count.
const BINARY_HEADER_BYTES: usize = 84;

/// Binary STL: normal, three corners (12 f32) and a u16 attribute count.
const BINARY_TRIANGLE_BYTES: usize = 50;

/// STL storage format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StlFormat {
    /// Text (`solid … facet normal … endsolid`).
    Ascii,
    /// Binary (80-byte header, u32 count, 50 bytes per triangle).
    #[default]
    Binary,
}

/// The triangle count announced by a binary header, if the file is long enough for one.
fn binary_count(bytes: &[u8]) -> Option<u64> {
    let c = bytes.get(80..84)?;
    Some(u64::from(u32::from_le_bytes([c[0], c[1], c[2], c[3]])))
}

/// True when `bytes` has exactly the size a binary STL with its announced count has.
pub(super) fn is_binary_stl(bytes: &[u8]) -> bool {
    binary_count(bytes).is_some_and(|n| {
        BINARY_HEADER_BYTES as u64 + BINARY_TRIANGLE_BYTES as u64 * n == bytes.len() as u64
    })
}

/// Reads an STL mesh (ascii or binary) from bytes; `name` is used in errors.
///
/// # Errors
/// Truncated binary data, a malformed ascii line (with its number), a non-finite corner
/// (with its triangle index), or no triangles.
pub fn read_stl(bytes: &[u8], name: &str) -> Result<TriMesh, MeshIoError> {
    let soup = if is_binary_stl(bytes) {
        read_binary(bytes, name)?
    } else if trim_ascii_start(bytes).starts_with(b"solid") {
        read_ascii(bytes, name)?
    } else {
        read_binary(bytes, name)?
    };
    let diag = soup.bounding_box().map_or(0.0, |(lo, hi)| (hi - lo).norm());
    let welded = soup.weld(diag * STL_WELD_REL_TOL);
    finish(welded, name)
}

fn read_binary(bytes: &[u8], name: &str) -> Result<TriMesh, MeshIoError> {
    let count = binary_count(bytes).ok_or_else(|| MeshIoError::Truncated {
        name: name.to_string(),
        what: format!(
            "binary STL header needs {BINARY_HEADER_BYTES} bytes, file has {}",
            bytes.len()
        ),
    })?;
    let available = (bytes.len() - BINARY_HEADER_BYTES) / BINARY_TRIANGLE_BYTES;
    if count > MAX_ELEMENT_COUNT as u64 {
        return Err(MeshIoError::AbsurdCount {
            name: name.to_string(),
            what: "STL triangles".into(),
            count,
            limit: MAX_ELEMENT_COUNT as u64,
        });
    }
    if count > available as u64 {
        return Err(MeshIoError::Truncated {
            name: name.to_string(),
            what: format!("header announces {count} triangles, data holds {available} (triangle {available} is cut)"),
        });
    }
    let n = count as usize; // ≤ available, so the allocation is backed by the file size
    let mut soup = TriMesh {
        vertices: Vec::with_capacity(3 * n),
        triangles: Vec::with_capacity(n),
        normals: None,
        colors: None,
    };
    for (t, rec) in
        bytes[BINARY_HEADER_BYTES..].chunks_exact(BINARY_TRIANGLE_BYTES).take(n).enumerate()
    {
        let f = |k: usize| {
            let o = 12 + 4 * k;
            f64::from(f32::from_le_bytes([rec[o], rec[o + 1], rec[o + 2], rec[o + 3]]))
        };
        for c in 0..3 {
            let p = Point3::new(f(3 * c), f(3 * c + 1), f(3 * c + 2));
            if !p.coords.iter().all(|v| v.is_finite()) {
                return Err(MeshIoError::Stl {
                    name: name.to_string(),
                    triangle: t,
                    problem: format!("corner {c} has a non-finite coordinate"),
                });
            }
            soup.vertices.push(p);
        }
        let b = 3 * t as u32;
        soup.triangles.push([b, b + 1, b + 2]);
    }
    Ok(soup)
}

fn read_ascii(bytes: &[u8], name: &str) -> Result<TriMesh, MeshIoError> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let line = bytes[..e.valid_up_to()].iter().filter(|&&b| b == b'\n').count() + 1;
        MeshIoError::Syntax { name: name.to_string(), line, problem: "not UTF-8 text".into() }
    })?;
    let mut soup = TriMesh::default();
    let mut corners: Vec<Point3<f64>> = Vec::with_capacity(3);
    let mut in_facet = false;
    let mut ended = false;
    for (idx, raw) in text.lines().enumerate() {
        let line = idx + 1;
        let triangle = soup.triangles.len();
        let syntax = |problem: String| MeshIoError::Syntax {
            name: name.to_string(),
            line,
            problem: format!("triangle {triangle}: {problem}"),
        };
        let mut words = raw.split_ascii_whitespace();
        let Some(keyword) = words.next() else { continue };
        if ended {
            if keyword == "solid" {
                ended = false; // multi-solid file
                continue;
            }
            return Err(syntax(format!("`{keyword}` after `endsolid`")));
        }
        match keyword {
            "solid" if line == 1 || !in_facet => {}
            "facet" => {
                if in_facet {
                    return Err(syntax("`facet` inside a facet".into()));
                }
                in_facet = true;
                corners.clear();
            }
            "outer" | "endloop" => {}
            "vertex" => {
                if !in_facet {
                    return Err(syntax("`vertex` outside a facet".into()));
                }
                let vals: Vec<f64> = words
                    .map(|w| w.parse::<f64>().map_err(|_| syntax(format!("`{w}` is not a number"))))
                    .collect::<Result<_, _>>()?;
                if vals.len() != 3 {
                    return Err(syntax(format!("`vertex` needs 3 numbers, got {}", vals.len())));
                }
                if vals.iter().any(|v| !v.is_finite()) {
                    return Err(MeshIoError::Stl {
                        name: name.to_string(),
                        triangle,
                        problem: format!("line {line}: non-finite coordinate"),
                    });
                }
                corners.push(Point3::new(vals[0], vals[1], vals[2]));
            }
            "endfacet" => {
                if !in_facet || corners.len() != 3 {
                    return Err(MeshIoError::Stl {
                        name: name.to_string(),
                        triangle,
                        problem: format!("line {line}: facet has {} corners, not 3", corners.len()),
                    });
                }
                if soup.triangles.len() >= MAX_ELEMENT_COUNT {
                    return Err(MeshIoError::AbsurdCount {
                        name: name.to_string(),
                        what: "STL triangles".into(),
                        count: soup.triangles.len() as u64 + 1,
                        limit: MAX_ELEMENT_COUNT as u64,
                    });
                }
                let b = soup.vertices.len() as u32;
                soup.vertices.extend_from_slice(&corners);
                soup.triangles.push([b, b + 1, b + 2]);
                in_facet = false;
            }
            "endsolid" => {
                if in_facet {
                    return Err(syntax("`endsolid` inside a facet".into()));
                }
                ended = true;
            }
            other => return Err(syntax(format!("unknown keyword `{other}`"))),
        }
    }
    if in_facet {
        return Err(MeshIoError::Stl {
            name: name.to_string(),
            triangle: soup.triangles.len(),
            problem: "file ends inside a facet".into(),
        });
    }
    Ok(soup)
}

/// Encodes a mesh as STL (face normals from the corners; vertex attributes are not stored).
pub fn stl_bytes(mesh: &TriMesh, format: StlFormat) -> Vec<u8> {
    let normal = |t: usize| mesh.face_normal_scaled(t).try_normalize(0.0).unwrap_or_default();
    match format {
        StlFormat::Ascii => {
            use std::fmt::Write;
            let mut s = String::from("solid glint\n");
            for t in 0..mesh.triangles.len() {
                let n = normal(t);
                let _ = writeln!(s, "  facet normal {} {} {}\n    outer loop", n.x, n.y, n.z);
                for p in mesh.corners(t) {
                    let _ = writeln!(s, "      vertex {} {} {}", p.x, p.y, p.z);
                }
                s.push_str("    endloop\n  endfacet\n");
            }
            s.push_str("endsolid glint\n");
            s.into_bytes()
        }
        StlFormat::Binary => {
            let mut out = Vec::with_capacity(
                BINARY_HEADER_BYTES + BINARY_TRIANGLE_BYTES * mesh.triangles.len(),
            );
            let mut header = [b' '; 80];
            header[..17].copy_from_slice(b"solid glint (bin)");
            out.extend_from_slice(&header);
            out.extend_from_slice(&(mesh.triangles.len() as u32).to_le_bytes());
            for t in 0..mesh.triangles.len() {
                let n = normal(t);
                for c in n.iter() {
                    out.extend_from_slice(&(*c as f32).to_le_bytes());
                }
                for p in mesh.corners(t) {
                    for c in p.coords.iter() {
                        out.extend_from_slice(&(*c as f32).to_le_bytes());
                    }
                }
                out.extend_from_slice(&0u16.to_le_bytes());
            }
            out
        }
    }
}

/// Writes a mesh as STL (see [`stl_bytes`]).
///
/// # Errors
/// I/O errors naming the file.
pub fn write_stl(path: &Path, mesh: &TriMesh, format: StlFormat) -> Result<(), MeshIoError> {
    write_file(path, &stl_bytes(mesh, format))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetra() -> TriMesh {
        let v = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(0.0, 0.0, 1.0),
        ];
        TriMesh::new(v, vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]).unwrap()
    }

    #[test]
    fn binary_with_solid_header_is_binary_and_welds() {
        let bytes = stl_bytes(&tetra(), StlFormat::Binary);
        assert!(bytes.starts_with(b"solid"));
        let m = read_stl(&bytes, "t.stl").unwrap();
        assert_eq!(m.vertices.len(), 4);
        assert!(m.topology().is_watertight());
        assert!((m.signed_volume() - 1.0 / 6.0).abs() < 1e-7);
    }

    #[test]
    fn truncated_binary_names_the_cut() {
        let mut bytes = stl_bytes(&tetra(), StlFormat::Binary);
        bytes[..5].copy_from_slice(b"xxxxx");
        bytes.truncate(bytes.len() - 10);
        let e = read_stl(&bytes, "cut.stl").unwrap_err();
        assert!(matches!(e, MeshIoError::Truncated { .. }), "{e}");
        assert!(e.to_string().contains("triangle 3"), "{e}");
    }
}
