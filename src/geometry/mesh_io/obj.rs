//! Wavefront OBJ: `v` (optionally with `r g b` in [0, 1]), `vt`, `vn`, `f` with `a`, `a/b`,
//! `a//c`, `a/b/c` corners and negative (relative) indices; polygons ear-clipped
//! ([`triangulate_polygon`]); comments and `o g s usemtl mtllib l p` ignored.
//!
//! OBJ normals belong to face corners; they become per-vertex normals only when every use of
//! a vertex names the same normal, otherwise the mesh gets no normals.

use std::path::Path;

use nalgebra::{Point3, Vector3};

use super::{finish, write_file, MeshIoError, MAX_ELEMENT_COUNT};
use crate::geometry::mesh::TriMesh;
use crate::geometry::triangulate::triangulate_polygon;

/// Marker for "no normal referenced yet" in the per-vertex normal map.
const NO_NORMAL: u32 = u32::MAX;

/// Marker for "vertices reference conflicting normals".
const CONFLICTING_NORMAL: u32 = u32::MAX - 1;

/// Reads an OBJ mesh from bytes; `name` is used in errors.
///
/// # Errors
/// [`MeshIoError::Syntax`] with the line for a malformed statement, non-finite coordinates
/// ([`MeshIoError::NonFinite`]), index 0 or out-of-range indices
/// ([`MeshIoError::IndexOutOfRange`]), more than [`MAX_ELEMENT_COUNT`] vertices, or no faces.
pub fn read_obj(bytes: &[u8], name: &str) -> Result<TriMesh, MeshIoError> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let line = bytes[..e.valid_up_to()].iter().filter(|&&b| b == b'\n').count() + 1;
        MeshIoError::Syntax { name: name.to_string(), line, problem: "not UTF-8 text".into() }
    })?;
    let mut vertices: Vec<Point3<f64>> = Vec::new();
    let mut colors: Vec<[u8; 3]> = Vec::new();
    let mut all_colored = true;
    let mut normals_in: Vec<Vector3<f64>> = Vec::new();
    let mut tex_count: usize = 0;
    let mut vertex_normal: Vec<u32> = Vec::new();
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    let mut corners: Vec<u32> = Vec::new();
    for (line_idx, raw) in text.lines().enumerate() {
        let line_no = line_idx + 1;
        let syntax = |problem: String| MeshIoError::Syntax {
            name: name.to_string(),
            line: line_no,
            problem,
        };
        let line = raw.split('#').next().unwrap_or("").trim();
        let mut words = line.split_ascii_whitespace();
        let Some(keyword) = words.next() else { continue };
        let floats = |words: std::str::SplitAsciiWhitespace<'_>| -> Result<Vec<f64>, MeshIoError> {
            words
                .map(|w| w.parse::<f64>().map_err(|_| syntax(format!("`{w}` is not a number"))))
                .collect()
        };
        match keyword {
            "v" => {
                let vals = floats(words)?;
                if !matches!(vals.len(), 3 | 4 | 6) {
                    return Err(syntax(format!("`v` needs 3, 4 or 6 numbers, got {}", vals.len())));
                }
                if vals.iter().any(|v| !v.is_finite()) {
                    return Err(MeshIoError::NonFinite {
                        name: name.to_string(),
                        what: format!("line {line_no}"),
                    });
                }
                if vertices.len() >= MAX_ELEMENT_COUNT {
                    return Err(MeshIoError::AbsurdCount {
                        name: name.to_string(),
                        what: "vertices".into(),
                        count: vertices.len() as u64 + 1,
                        limit: MAX_ELEMENT_COUNT as u64,
                    });
                }
                vertices.push(Point3::new(vals[0], vals[1], vals[2]));
                vertex_normal.push(NO_NORMAL);
                if vals.len() >= 6 {
                    let c = |v: f64| (v * 255.0).round().clamp(0.0, 255.0) as u8;
                    colors.push([c(vals[3]), c(vals[4]), c(vals[5])]);
                } else {
                    all_colored = false;
                }
            }
            "vn" => {
                let vals = floats(words)?;
                if vals.len() != 3 {
                    return Err(syntax(format!("`vn` needs 3 numbers, got {}", vals.len())));
                }
                if vals.iter().any(|v| !v.is_finite()) {
                    return Err(MeshIoError::NonFinite {
                        name: name.to_string(),
                        what: format!("line {line_no}"),
                    });
                }
                normals_in.push(Vector3::new(vals[0], vals[1], vals[2]));
            }
            "vt" => {
                let vals = floats(words)?;
                if vals.is_empty() || vals.len() > 3 {
                    return Err(syntax(format!("`vt` needs 1 to 3 numbers, got {}", vals.len())));
                }
                tex_count += 1;
            }
            "f" => {
                corners.clear();
                for word in words {
                    let mut parts = word.split('/');
                    let v_str = parts.next().unwrap_or("");
                    let t_str = parts.next();
                    let n_str = parts.next();
                    if parts.next().is_some() {
                        return Err(syntax(format!("malformed face corner `{word}`")));
                    }
                    let v = resolve(v_str, vertices.len(), name, line_no, "vertex")?;
                    if let Some(t) = t_str.filter(|t| !t.is_empty()) {
                        resolve(t, tex_count, name, line_no, "texture coordinate")?;
                    }
                    if let Some(n) = n_str {
                        let n = resolve(n, normals_in.len(), name, line_no, "normal")?;
                        let slot = &mut vertex_normal[v as usize];
                        if *slot == NO_NORMAL {
                            *slot = n;
                        } else if *slot != CONFLICTING_NORMAL
                            && *slot != n
                            && normals_in.get(*slot as usize) != normals_in.get(n as usize)
                        {
                            *slot = CONFLICTING_NORMAL;
                        }
                    }
                    corners.push(v);
                }
                if corners.len() < 3 {
                    return Err(syntax(format!(
                        "face has {} corners (at least 3 needed)",
                        corners.len()
                    )));
                }
                if corners.len() == 3 {
                    triangles.push([corners[0], corners[1], corners[2]]);
                } else {
                    triangulate_polygon(&vertices, &corners, &mut triangles).map_err(|source| {
                        MeshIoError::Polygon {
                            name: name.to_string(),
                            what: format!("line {line_no}"),
                            source,
                        }
                    })?;
                }
            }
            "o" | "g" | "s" | "usemtl" | "mtllib" | "l" | "p" | "vp" | "cstype" | "deg"
            | "curv" | "parm" | "end" | "mg" | "lod" | "bevel" | "c_interp" | "d_interp"
            | "shadow_obj" | "trace_obj" => {}
            other => return Err(syntax(format!("unknown statement `{other}`"))),
        }
    }
    let normals = if !normals_in.is_empty()
        && vertex_normal.iter().all(|&n| n != NO_NORMAL && n != CONFLICTING_NORMAL)
    {
        Some(vertex_normal.iter().map(|&n| normals_in[n as usize]).collect())
    } else {
        None
    };
    let colors = (all_colored && !colors.is_empty()).then_some(colors);
    finish(TriMesh { vertices, triangles, normals, colors }, name)
}

/// Resolves a 1-based (or negative, relative) OBJ index against `count` items defined so far.
fn resolve(s: &str, count: usize, name: &str, line: usize, what: &str) -> Result<u32, MeshIoError> {
    let i: i64 = s.parse().map_err(|_| MeshIoError::Syntax {
        name: name.to_string(),
        line,
        problem: format!("{what} index `{s}` is not an integer"),
    })?;
    let resolved = if i > 0 { i - 1 } else { count as i64 + i };
    if i == 0 || resolved < 0 || resolved >= count as i64 {
        return Err(MeshIoError::IndexOutOfRange {
            name: name.to_string(),
            what: format!("line {line} ({what})"),
            index: i,
            vertex_count: count,
        });
    }
    Ok(resolved as u32)
}

/// Encodes a mesh as OBJ text: `v x y z [r g b]`, `vn` per vertex when present, and
/// `f a//a b//b c//c` (or `f a b c`).
pub fn obj_bytes(mesh: &TriMesh) -> Vec<u8> {
    use std::fmt::Write;
    let normals = mesh.normals.as_ref().filter(|n| n.len() == mesh.vertices.len());
    let colors = mesh.colors.as_ref().filter(|c| c.len() == mesh.vertices.len());
    let mut s = String::from("# written by glint\n");
    for (i, v) in mesh.vertices.iter().enumerate() {
        let _ = write!(s, "v {} {} {}", v.x, v.y, v.z);
        if let Some(c) = colors {
            let f = |b: u8| f64::from(b) / 255.0;
            let _ = write!(s, " {} {} {}", f(c[i][0]), f(c[i][1]), f(c[i][2]));
        }
        s.push('\n');
    }
    if let Some(ns) = normals {
        for n in ns {
            let _ = writeln!(s, "vn {} {} {}", n.x, n.y, n.z);
        }
    }
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| i + 1);
        if normals.is_some() {
            let _ = writeln!(s, "f {a}//{a} {b}//{b} {c}//{c}");
        } else {
            let _ = writeln!(s, "f {a} {b} {c}");
        }
    }
    s.into_bytes()
}

/// Writes a mesh as OBJ (see [`obj_bytes`]).
///
/// # Errors
/// I/O errors naming the file.
pub fn write_obj(path: &Path, mesh: &TriMesh) -> Result<(), MeshIoError> {
    write_file(path, &obj_bytes(mesh))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corner_forms_and_relative_indices() {
        let text = "# square\nmtllib a.mtl\no sq\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n\
                    vt 0 0\nvn 0 0 1\ng x\ns off\nusemtl m\nf 1/1/1 2//1 3/1/1 4/1/1\nf -4 -2 -1\n";
        let m = read_obj(text.as_bytes(), "s.obj").unwrap();
        assert_eq!(m.triangles.len(), 3);
        assert_eq!(m.triangles[2], [0, 2, 3]);
        assert_eq!(m.normals.as_ref().unwrap()[3], Vector3::z());
    }

    #[test]
    fn conflicting_corner_normals_drop_vertex_normals() {
        // Vertex 1 is used with normals 1, 2 and then 1 again (found by the fuzz test: the
        // third use once indexed the normals with the "conflicting" marker).
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nvn 0 1 0\n\
                    f 1//1 2//1 3//1\nf 1//2 3//1 2//1\nf 1//1 2//1 3//1\n";
        let m = read_obj(text.as_bytes(), "c.obj").unwrap();
        assert!(m.normals.is_none());
    }

    #[test]
    fn errors_carry_line_numbers() {
        let e = read_obj(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "e.obj").unwrap_err();
        assert!(matches!(e, MeshIoError::IndexOutOfRange { index: 4, .. }), "{e}");
        assert!(e.to_string().contains("line 4"), "{e}");
        let e = read_obj(b"v 0 0 0\nv 1 x 0\n", "e.obj").unwrap_err();
        assert!(matches!(e, MeshIoError::Syntax { line: 2, .. }), "{e}");
        let e = read_obj(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "e.obj").unwrap_err();
        assert!(matches!(e, MeshIoError::IndexOutOfRange { index: 0, .. }), "{e}");
    }
}
