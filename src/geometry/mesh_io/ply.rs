//! Stanford PLY: ascii, binary_little_endian and binary_big_endian; any property order and
//! scalar type (`char`…`double` and `int8`…`float64`), list properties with any count type,
//! unknown elements and properties skipped, faces with more than three corners triangulated
//! ([`triangulate_polygon`]), optional normals (`nx ny nz`) and colours
//! (`red green blue [alpha]`), face lists named `vertex_indices` or `vertex_index`.

use std::path::Path;

use nalgebra::{Point3, Vector3};

use super::{bounded_capacity, finish, write_file, MeshIoError};
use super::{MAX_ELEMENT_COUNT, MIN_ASCII_RECORD_BYTES};
use crate::geometry::mesh::TriMesh;
use crate::geometry::triangulate::triangulate_polygon;

/// PLY storage format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PlyFormat {
    /// Text.
    Ascii,
    /// Binary, little endian (the default: compact and native on x86/ARM).
    #[default]
    BinaryLittleEndian,
    /// Binary, big endian.
    BinaryBigEndian,
}

impl PlyFormat {
    fn keyword(self) -> &'static str {
        match self {
            Self::Ascii => "ascii",
            Self::BinaryLittleEndian => "binary_little_endian",
            Self::BinaryBigEndian => "binary_big_endian",
        }
    }
}

/// A PLY scalar type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    fn is_integer(self) -> bool {
        !matches!(self, Self::F32 | Self::F64)
    }

    /// Inclusive integer range of the type.
    fn int_range(self) -> (i64, i64) {
        match self {
            Self::I8 => (i8::MIN.into(), i8::MAX.into()),
            Self::U8 => (0, u8::MAX.into()),
            Self::I16 => (i16::MIN.into(), i16::MAX.into()),
            Self::U16 => (0, u16::MAX.into()),
            Self::I32 => (i32::MIN.into(), i32::MAX.into()),
            Self::U32 => (0, u32::MAX.into()),
            Self::F32 | Self::F64 => (i64::MIN, i64::MAX),
        }
    }
}

#[derive(Debug, Clone, Copy)]
enum Kind {
    Scalar(Scalar),
    List { count: Scalar, item: Scalar },
}

#[derive(Debug)]
struct Property {
    name: String,
    kind: Kind,
}

#[derive(Debug)]
struct Element {
    name: String,
    count: u64,
    props: Vec<Property>,
}

struct Header {
    format: PlyFormat,
    elements: Vec<Element>,
    body_offset: usize,
}

fn parse_header(bytes: &[u8], name: &str) -> Result<Header, MeshIoError> {
    let err = |line: usize, problem: String| MeshIoError::Header {
        name: name.to_string(),
        line,
        problem,
    };
    let mut pos = 0;
    let mut line_no = 0;
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        line_no += 1;
        let Some(len) = bytes[pos..].iter().position(|&b| b == b'\n') else {
            return Err(err(line_no, "no `end_header` line".into()));
        };
        let raw = &bytes[pos..pos + len];
        pos += len + 1;
        let line = std::str::from_utf8(raw)
            .map_err(|_| err(line_no, "header line is not text".into()))?
            .trim();
        let mut words = line.split_ascii_whitespace();
        let keyword = words.next().unwrap_or("");
        if line_no == 1 {
            if line != "ply" {
                return Err(err(1, "missing `ply` magic".into()));
            }
            continue;
        }
        match keyword {
            "" | "comment" | "obj_info" => {}
            "format" => {
                let f = match words.next() {
                    Some("ascii") => PlyFormat::Ascii,
                    Some("binary_little_endian") => PlyFormat::BinaryLittleEndian,
                    Some("binary_big_endian") => PlyFormat::BinaryBigEndian,
                    other => {
                        return Err(MeshIoError::Unsupported {
                            name: name.to_string(),
                            problem: format!("PLY format `{}`", other.unwrap_or("")),
                        })
                    }
                };
                if words.next() != Some("1.0") {
                    return Err(err(line_no, "format version must be 1.0".into()));
                }
                format = Some(f);
            }
            "element" => {
                let (Some(ename), Some(count), None) = (words.next(), words.next(), words.next())
                else {
                    return Err(err(line_no, "expected `element <name> <count>`".into()));
                };
                let count: u64 = count.parse().map_err(|_| {
                    err(line_no, format!("element count `{count}` is not a number"))
                })?;
                elements.push(Element { name: ename.to_string(), count, props: Vec::new() });
            }
            "property" => {
                let Some(element) = elements.last_mut() else {
                    return Err(err(line_no, "property before any element".into()));
                };
                let parts: Vec<&str> = words.collect();
                let bad_type = |t: &str| err(line_no, format!("unknown property type `{t}`"));
                let prop = match parts.as_slice() {
                    ["list", count, item, pname] => {
                        let count = Scalar::parse(count).ok_or_else(|| bad_type(count))?;
                        let item = Scalar::parse(item).ok_or_else(|| bad_type(item))?;
                        if !count.is_integer() {
                            return Err(err(line_no, "list count type must be an integer".into()));
                        }
                        Property { name: pname.to_string(), kind: Kind::List { count, item } }
                    }
                    [ty, pname] => Property {
                        name: pname.to_string(),
                        kind: Kind::Scalar(Scalar::parse(ty).ok_or_else(|| bad_type(ty))?),
                    },
                    _ => return Err(err(line_no, format!("malformed property line `{line}`"))),
                };
                element.props.push(prop);
            }
            "end_header" => break,
            other => return Err(err(line_no, format!("unknown header keyword `{other}`"))),
        }
    }
    let format = format.ok_or_else(|| err(line_no, "no `format` line".into()))?;
    Ok(Header { format, elements, body_offset: pos })
}

/// Sequential reader of an element body, ascii or binary.
struct Body<'a> {
    data: &'a [u8],
    pos: usize,
    format: PlyFormat,
    /// 1-based line of the next token (ascii only).
    line: usize,
}

impl<'a> Body<'a> {
    fn remaining(&self) -> usize {
        self.data.len().saturating_sub(self.pos)
    }

    /// Reads one value of type `ty` as f64 (integers are exact up to 2⁵³, beyond any u32).
    fn read(&mut self, ty: Scalar) -> Result<f64, String> {
        match self.format {
            PlyFormat::Ascii => self.read_ascii(ty),
            PlyFormat::BinaryLittleEndian | PlyFormat::BinaryBigEndian => self.read_binary(ty),
        }
    }

    fn read_binary(&mut self, ty: Scalar) -> Result<f64, String> {
        let n = ty.size();
        let Some(b) = self.data.get(self.pos..self.pos + n) else {
            return Err("truncated: the data ends here".into());
        };
        self.pos += n;
        let big = self.format == PlyFormat::BinaryBigEndian;
        let mut a = [0u8; 8];
        a[..n].copy_from_slice(b);
        if big {
            a[..n].reverse();
        }
        Ok(match ty {
            Scalar::I8 => f64::from(a[0] as i8),
            Scalar::U8 => f64::from(a[0]),
            Scalar::I16 => f64::from(i16::from_le_bytes([a[0], a[1]])),
            Scalar::U16 => f64::from(u16::from_le_bytes([a[0], a[1]])),
            Scalar::I32 => f64::from(i32::from_le_bytes([a[0], a[1], a[2], a[3]])),
            Scalar::U32 => f64::from(u32::from_le_bytes([a[0], a[1], a[2], a[3]])),
            Scalar::F32 => f64::from(f32::from_le_bytes([a[0], a[1], a[2], a[3]])),
            Scalar::F64 => f64::from_le_bytes(a),
        })
    }

    fn read_ascii(&mut self, ty: Scalar) -> Result<f64, String> {
        while let Some(&b) = self.data.get(self.pos) {
            if !b.is_ascii_whitespace() {
                break;
            }
            if b == b'\n' {
                self.line += 1;
            }
            self.pos += 1;
        }
        let start = self.pos;
        while self.data.get(self.pos).is_some_and(|b| !b.is_ascii_whitespace()) {
            self.pos += 1;
        }
        if start == self.pos {
            return Err(format!("line {}: truncated: the data ends here", self.line));
        }
        let token = std::str::from_utf8(&self.data[start..self.pos]).unwrap_or("\u{fffd}");
        let bad = || format!("line {}: `{token}` is not a valid {ty:?}", self.line);
        if ty.is_integer() {
            let v: i64 = match token.parse() {
                Ok(v) => v,
                Err(_) => {
                    let f: f64 = token.parse().map_err(|_| bad())?;
                    if f.fract() != 0.0 || !f.is_finite() {
                        return Err(bad());
                    }
                    f as i64
                }
            };
            let (lo, hi) = ty.int_range();
            if v < lo || v > hi {
                return Err(format!("line {}: {v} out of range for {ty:?}", self.line));
            }
            Ok(v as f64)
        } else {
            // Text keeps its full precision even for `float` properties.
            token.parse().map_err(|_| bad())
        }
    }

    /// Skips one property value (a scalar, or a list with its length): ascii tokens are still
    /// parsed (malformed text stays an error), binary bytes are jumped over.
    fn skip(&mut self, kind: Kind) -> Result<(), String> {
        match kind {
            Kind::Scalar(ty) => self.read(ty).map(drop),
            Kind::List { count, item } => {
                let n = self.read_list_len(count, item)?;
                if self.format == PlyFormat::Ascii {
                    for _ in 0..n {
                        self.read(item)?;
                    }
                } else {
                    // Bounded by read_list_len: n·size ≤ remaining.
                    self.pos += n * item.size();
                }
                Ok(())
            }
        }
    }

    /// Smallest possible size of one record of `props`.
    fn min_record_bytes(&self, props: &[Property]) -> usize {
        match self.format {
            PlyFormat::Ascii => MIN_ASCII_RECORD_BYTES * props.len(),
            _ => props
                .iter()
                .map(|p| match p.kind {
                    Kind::Scalar(s) => s.size(),
                    Kind::List { count, .. } => count.size(),
                })
                .sum(),
        }
    }

    /// Reads a list length and checks it against the remaining bytes and the cap.
    fn read_list_len(&mut self, count: Scalar, item: Scalar) -> Result<usize, String> {
        let n = self.read(count)?;
        if n < 0.0 {
            return Err(format!("negative list length {n}"));
        }
        let n = n as u64;
        let per_item = match self.format {
            PlyFormat::Ascii => MIN_ASCII_RECORD_BYTES,
            _ => item.size(),
        };
        let limit = ((self.remaining() / per_item) as u64).min(MAX_ELEMENT_COUNT as u64);
        if n > limit {
            return Err(format!("absurd list length {n} (at most {limit} possible)"));
        }
        Ok(n as usize)
    }
}

/// Role of a vertex property.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Role {
    Coord(usize),
    Normal(usize),
    Color(usize),
    Skip,
}

fn vertex_role(name: &str) -> Role {
    match name {
        "x" => Role::Coord(0),
        "y" => Role::Coord(1),
        "z" => Role::Coord(2),
        "nx" => Role::Normal(0),
        "ny" => Role::Normal(1),
        "nz" => Role::Normal(2),
        "red" | "diffuse_red" => Role::Color(0),
        "green" | "diffuse_green" => Role::Color(1),
        "blue" | "diffuse_blue" => Role::Color(2),
        _ => Role::Skip,
    }
}

/// Reads a PLY mesh from bytes; `name` (usually the path) is used in errors.
///
/// # Errors
/// A malformed header, an unsupported format, truncated data, non-finite coordinates,
/// out-of-range or non-integer face indices, absurd counts, or no faces; each names the
/// element, record and property.
pub fn read_ply(bytes: &[u8], name: &str) -> Result<TriMesh, MeshIoError> {
    let header = parse_header(bytes, name)?;
    let mut body = Body {
        data: bytes,
        pos: header.body_offset,
        format: header.format,
        line: bytes[..header.body_offset].iter().filter(|&&b| b == b'\n').count() + 1,
    };
    let mut vertices: Option<Vec<Point3<f64>>> = None;
    let mut normals: Vec<Vector3<f64>> = Vec::new();
    let mut colors: Vec<[u8; 3]> = Vec::new();
    let (mut has_normals, mut has_colors) = (false, false);
    let mut poly_indices: Vec<u32> = Vec::new();
    let mut poly_starts: Vec<usize> = Vec::new();
    let mut faces_seen = false;
    for element in &header.elements {
        let ename = element.name.as_str();
        let data_err = |index: usize, property: &str, problem: String| MeshIoError::PlyData {
            name: name.to_string(),
            element: ename.to_string(),
            index,
            property: property.to_string(),
            problem,
        };
        let min_record = body.min_record_bytes(&element.props);
        if min_record == 0 {
            continue; // no properties: nothing stored per record
        }
        let capacity = bounded_capacity(
            element.count,
            min_record,
            body.remaining(),
            name,
            &format!("element `{ename}`"),
        )?;
        let count = element.count as usize;
        let is_vertex = ename == "vertex" && vertices.is_none();
        let is_face = ename == "face" && !faces_seen;
        if is_vertex {
            let roles: Vec<Role> = element.props.iter().map(|p| vertex_role(&p.name)).collect();
            for axis in 0..3 {
                if !roles.contains(&Role::Coord(axis)) {
                    return Err(data_err(0, ["x", "y", "z"][axis], "missing property".into()));
                }
            }
            has_normals = (0..3).all(|a| roles.contains(&Role::Normal(a)));
            has_colors = (0..3).all(|a| roles.contains(&Role::Color(a)));
            let mut verts = Vec::with_capacity(capacity);
            if has_normals {
                normals.reserve(capacity);
            }
            if has_colors {
                colors.reserve(capacity);
            }
            for index in 0..count {
                let (mut p, mut n, mut c) = ([0.0; 3], [0.0; 3], [0u8; 3]);
                for (prop, &role) in element.props.iter().zip(&roles) {
                    match prop.kind {
                        Kind::Scalar(ty) => {
                            let v = body.read(ty).map_err(|e| data_err(index, &prop.name, e))?;
                            match role {
                                Role::Coord(a) => p[a] = v,
                                Role::Normal(a) => n[a] = v,
                                Role::Color(a) => {
                                    c[a] = if ty.is_integer() {
                                        v.clamp(0.0, 255.0) as u8
                                    } else {
                                        (v * 255.0).round().clamp(0.0, 255.0) as u8
                                    }
                                }
                                Role::Skip => {}
                            }
                            if matches!(role, Role::Coord(_) | Role::Normal(_)) && !v.is_finite() {
                                return Err(data_err(index, &prop.name, "non-finite value".into()));
                            }
                        }
                        Kind::List { .. } => {
                            body.skip(prop.kind).map_err(|e| data_err(index, &prop.name, e))?;
                        }
                    }
                }
                verts.push(Point3::new(p[0], p[1], p[2]));
                if has_normals {
                    normals.push(Vector3::new(n[0], n[1], n[2]));
                }
                if has_colors {
                    colors.push(c);
                }
            }
            vertices = Some(verts);
        } else if is_face {
            faces_seen = true;
            let list_prop = element
                .props
                .iter()
                .position(|p| p.name == "vertex_indices" || p.name == "vertex_index")
                .ok_or_else(|| {
                    data_err(0, "vertex_indices", "face element has no index list".into())
                })?;
            let Kind::List { count: len_ty, item: index_ty } = element.props[list_prop].kind else {
                return Err(data_err(0, &element.props[list_prop].name, "not a list".into()));
            };
            poly_starts.reserve(capacity);
            poly_indices.reserve(capacity.saturating_mul(3));
            for index in 0..count {
                for (k, prop) in element.props.iter().enumerate() {
                    let err = |e: String| data_err(index, &prop.name, e);
                    if k != list_prop {
                        body.skip(prop.kind).map_err(err)?;
                        continue;
                    }
                    let n = body.read_list_len(len_ty, index_ty).map_err(err)?;
                    if n < 3 {
                        return Err(err(format!("face has {n} vertices (at least 3 needed)")));
                    }
                    poly_starts.push(poly_indices.len());
                    for _ in 0..n {
                        let v = body.read(index_ty).map_err(err)?;
                        if !(v >= 0.0 && v <= f64::from(u32::MAX) && v.fract() == 0.0) {
                            return Err(MeshIoError::IndexOutOfRange {
                                name: name.to_string(),
                                what: format!("face {index}"),
                                index: v as i64,
                                vertex_count: vertices.as_ref().map_or(0, Vec::len),
                            });
                        }
                        poly_indices.push(v as u32);
                    }
                }
            }
        } else {
            // Unknown element (edges, materials, a second vertex set): skip its records.
            for index in 0..count {
                for prop in &element.props {
                    body.skip(prop.kind).map_err(|e| data_err(index, &prop.name, e))?;
                }
            }
        }
    }
    let vertices = vertices.unwrap_or_default();
    let vertex_count = vertices.len();
    poly_starts.push(poly_indices.len());
    let mut triangles =
        Vec::with_capacity(poly_indices.len().min(super::MAX_PREALLOCATED_ELEMENTS));
    for (face, w) in poly_starts.windows(2).enumerate() {
        let poly = &poly_indices[w[0]..w[1]];
        if let Some(&bad) = poly.iter().find(|&&i| i as usize >= vertex_count) {
            return Err(MeshIoError::IndexOutOfRange {
                name: name.to_string(),
                what: format!("face {face}"),
                index: i64::from(bad),
                vertex_count,
            });
        }
        if let [a, b, c] = *poly {
            triangles.push([a, b, c]);
        } else {
            triangulate_polygon(&vertices, poly, &mut triangles).map_err(|source| {
                MeshIoError::Polygon {
                    name: name.to_string(),
                    what: format!("face {face}"),
                    source,
                }
            })?;
        }
    }
    let mesh = TriMesh {
        vertices,
        triangles,
        normals: has_normals.then_some(normals),
        colors: has_colors.then_some(colors),
    };
    finish(mesh, name)
}

/// Encodes a mesh as PLY: `double` x y z, then `double` nx ny nz and `uchar` red green blue
/// when the mesh has them, and faces as `list uchar uint vertex_indices`.
pub fn ply_bytes(mesh: &TriMesh, format: PlyFormat) -> Vec<u8> {
    let normals = mesh.normals.as_ref().filter(|n| n.len() == mesh.vertices.len());
    let colors = mesh.colors.as_ref().filter(|c| c.len() == mesh.vertices.len());
    let mut header = format!(
        "ply\nformat {} 1.0\ncomment written by glint\nelement vertex {}\n\
         property double x\nproperty double y\nproperty double z\n",
        format.keyword(),
        mesh.vertices.len()
    );
    if normals.is_some() {
        header.push_str("property double nx\nproperty double ny\nproperty double nz\n");
    }
    if colors.is_some() {
        header.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    header.push_str(&format!(
        "element face {}\nproperty list uchar uint vertex_indices\nend_header\n",
        mesh.triangles.len()
    ));
    let mut out = header.into_bytes();
    match format {
        PlyFormat::Ascii => {
            use std::fmt::Write;
            let mut s = String::new();
            for (i, v) in mesh.vertices.iter().enumerate() {
                let _ = write!(s, "{} {} {}", v.x, v.y, v.z);
                if let Some(n) = normals {
                    let _ = write!(s, " {} {} {}", n[i].x, n[i].y, n[i].z);
                }
                if let Some(c) = colors {
                    let _ = write!(s, " {} {} {}", c[i][0], c[i][1], c[i][2]);
                }
                s.push('\n');
            }
            for t in &mesh.triangles {
                let _ = writeln!(s, "3 {} {} {}", t[0], t[1], t[2]);
            }
            out.extend_from_slice(s.as_bytes());
        }
        PlyFormat::BinaryLittleEndian | PlyFormat::BinaryBigEndian => {
            let big = format == PlyFormat::BinaryBigEndian;
            let f64b = |v: f64| if big { v.to_be_bytes() } else { v.to_le_bytes() };
            for (i, v) in mesh.vertices.iter().enumerate() {
                for c in v.coords.iter() {
                    out.extend_from_slice(&f64b(*c));
                }
                if let Some(n) = normals {
                    for c in n[i].iter() {
                        out.extend_from_slice(&f64b(*c));
                    }
                }
                if let Some(c) = colors {
                    out.extend_from_slice(&c[i]);
                }
            }
            for t in &mesh.triangles {
                out.push(3);
                for &i in t {
                    out.extend_from_slice(&if big { i.to_be_bytes() } else { i.to_le_bytes() });
                }
            }
        }
    }
    out
}

/// Writes a mesh as PLY (see [`ply_bytes`]).
///
/// # Errors
/// I/O errors naming the file.
pub fn write_ply(path: &Path, mesh: &TriMesh, format: PlyFormat) -> Result<(), MeshIoError> {
    write_file(path, &ply_bytes(mesh, format))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mixed_types_extra_props_and_quads() {
        let text = "ply\r\nformat ascii 1.0\r\ncomment x\r\nelement vertex 4\r\n\
            property uchar red\r\nproperty float32 z\r\nproperty double x\r\nproperty int16 y\r\n\
            property uchar green\r\nproperty list uint8 int tags\r\nproperty uchar blue\r\n\
            element edge 1\r\nproperty int a\r\nproperty int b\r\n\
            element face 1\r\nproperty ushort stl\r\nproperty list int uint vertex_index\r\n\
            end_header\r\n\
            1 0 0 0 2 0 3\r\n4 0 1 0 5 2 7 7 6\r\n7 0 1 1 8 1 9 9\r\n10 0 0 1 11 0 12\r\n\
            0 1\r\n5 4 0 1 2 3\r\n";
        let m = read_ply(text.as_bytes(), "t.ply").unwrap();
        assert_eq!(m.vertices.len(), 4);
        assert_eq!(m.vertices[2], Point3::new(1.0, 1.0, 0.0));
        assert_eq!(m.triangles.len(), 2);
        assert_eq!(m.colors.as_ref().unwrap()[1], [4, 5, 6]);
        assert!(m.normals.is_none());
        assert!((m.area() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn header_errors_name_the_line() {
        let e = read_ply(b"ply\nformat ascii 1.0\nelement vertex x\nend_header\n", "h.ply")
            .unwrap_err();
        assert!(matches!(e, MeshIoError::Header { line: 3, .. }), "{e}");
        let e =
            read_ply(b"ply\nformat binary_middle_endian 1.0\nend_header\n", "h.ply").unwrap_err();
        assert!(matches!(e, MeshIoError::Unsupported { .. }), "{e}");
        let e = read_ply(b"plx\n", "h.ply").unwrap_err();
        assert!(e.to_string().contains("h.ply") && e.to_string().contains("magic"), "{e}");
    }
}
