//! Triangle meshes: the in-memory type every module shares, plus its invariants (watertight,
//! oriented, signed volume). File formats live in [`super::mesh_io`].

use nalgebra::{Isometry3, Point3, Vector3};

/// Errors of mesh validation.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MeshError {
    /// A triangle refers to a vertex that does not exist.
    #[error(
        "triangle {triangle} refers to vertex {index}, but the mesh has {vertex_count} vertices"
    )]
    IndexOutOfRange {
        /// Triangle index.
        triangle: usize,
        /// Offending vertex index.
        index: u32,
        /// Vertex count.
        vertex_count: usize,
    },
    /// A vertex coordinate is NaN or infinite.
    #[error("vertex {0} has a non-finite coordinate")]
    NonFiniteVertex(usize),
    /// The mesh has no triangles.
    #[error("mesh has no triangles")]
    Empty,
    /// Per-vertex attribute arrays must match the vertex count.
    #[error("{attribute} has {len} entries for {vertex_count} vertices")]
    AttributeLength {
        /// Attribute name.
        attribute: &'static str,
        /// Its length.
        len: usize,
        /// Vertex count.
        vertex_count: usize,
    },
}

/// An indexed triangle mesh in metres (model frame). Triangles are counter-clockwise seen from
/// outside (outward normals by the right-hand rule).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TriMesh {
    /// Vertex positions, metres.
    pub vertices: Vec<Point3<f64>>,
    /// Triangles as vertex indices.
    pub triangles: Vec<[u32; 3]>,
    /// Optional per-vertex unit normals.
    pub normals: Option<Vec<Vector3<f64>>>,
    /// Optional per-vertex RGB colours.
    pub colors: Option<Vec<[u8; 3]>>,
}

/// Summary of the edge topology of a mesh, from [`TriMesh::topology`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Topology {
    /// Undirected edges used by exactly one triangle.
    pub boundary_edges: usize,
    /// Undirected edges used by more than two triangles.
    pub non_manifold_edges: usize,
    /// Directed edges that appear twice (two neighbours with inconsistent orientation).
    pub misoriented_edges: usize,
    /// Triangles with a repeated vertex or zero area.
    pub degenerate_triangles: usize,
}

impl Topology {
    /// Closed, 2-manifold and consistently oriented.
    pub fn is_watertight(&self) -> bool {
        self.boundary_edges == 0 && self.non_manifold_edges == 0 && self.misoriented_edges == 0
    }
}

impl TriMesh {
    /// Builds a mesh and validates indices and coordinates.
    ///
    /// # Errors
    /// An out-of-range index, a non-finite vertex, or no triangles.
    pub fn new(vertices: Vec<Point3<f64>>, triangles: Vec<[u32; 3]>) -> Result<Self, MeshError> {
        let mesh = Self { vertices, triangles, normals: None, colors: None };
        mesh.validate()?;
        Ok(mesh)
    }

    /// Checks indices, coordinates and attribute lengths.
    ///
    /// # Errors
    /// The first problem found.
    pub fn validate(&self) -> Result<(), MeshError> {
        if self.triangles.is_empty() {
            return Err(MeshError::Empty);
        }
        if let Some(i) = self.vertices.iter().position(|v| !v.coords.iter().all(|c| c.is_finite()))
        {
            return Err(MeshError::NonFiniteVertex(i));
        }
        let n = self.vertices.len();
        for (t, tri) in self.triangles.iter().enumerate() {
            for &index in tri {
                if index as usize >= n {
                    return Err(MeshError::IndexOutOfRange { triangle: t, index, vertex_count: n });
                }
            }
        }
        if let Some(normals) = &self.normals {
            if normals.len() != n {
                return Err(MeshError::AttributeLength {
                    attribute: "normals",
                    len: normals.len(),
                    vertex_count: n,
                });
            }
        }
        if let Some(colors) = &self.colors {
            if colors.len() != n {
                return Err(MeshError::AttributeLength {
                    attribute: "colors",
                    len: colors.len(),
                    vertex_count: n,
                });
            }
        }
        Ok(())
    }

    /// The three corners of triangle `t`.
    #[inline]
    pub fn corners(&self, t: usize) -> [Point3<f64>; 3] {
        let [a, b, c] = self.triangles[t];
        [self.vertices[a as usize], self.vertices[b as usize], self.vertices[c as usize]]
    }

    /// Area-weighted (unnormalized) face normal `(b − a) × (c − a)`; its norm is twice the area.
    #[inline]
    pub fn face_normal_scaled(&self, t: usize) -> Vector3<f64> {
        let [a, b, c] = self.corners(t);
        (b - a).cross(&(c - a))
    }

    /// Total surface area, m².
    pub fn area(&self) -> f64 {
        (0..self.triangles.len()).map(|t| 0.5 * self.face_normal_scaled(t).norm()).sum()
    }

    /// Signed volume (divergence theorem), m³; positive for outward-oriented closed meshes.
    pub fn signed_volume(&self) -> f64 {
        (0..self.triangles.len())
            .map(|t| {
                let [a, b, c] = self.corners(t);
                a.coords.dot(&b.coords.cross(&c.coords)) / 6.0
            })
            .sum()
    }

    /// Axis-aligned bounding box `(min, max)`; `None` for a mesh without vertices.
    pub fn bounding_box(&self) -> Option<(Point3<f64>, Point3<f64>)> {
        let first = *self.vertices.first()?;
        let (mut lo, mut hi) = (first, first);
        for v in &self.vertices {
            lo = lo.inf(v);
            hi = hi.sup(v);
        }
        Some((lo, hi))
    }

    /// Edge topology: boundary, non-manifold and misoriented edges, degenerate triangles.
    pub fn topology(&self) -> Topology {
        use std::collections::HashMap;
        let mut directed: HashMap<(u32, u32), u32> =
            HashMap::with_capacity(self.triangles.len() * 3);
        let mut topo = Topology::default();
        for (t, tri) in self.triangles.iter().enumerate() {
            if tri[0] == tri[1]
                || tri[1] == tri[2]
                || tri[0] == tri[2]
                || self.face_normal_scaled(t).norm() == 0.0
            {
                topo.degenerate_triangles += 1;
            }
            for k in 0..3 {
                *directed.entry((tri[k], tri[(k + 1) % 3])).or_insert(0) += 1;
            }
        }
        let mut undirected: HashMap<(u32, u32), u32> = HashMap::with_capacity(directed.len());
        for (&(a, b), &count) in &directed {
            if count > 1 {
                topo.misoriented_edges += 1;
            }
            *undirected.entry((a.min(b), a.max(b))).or_insert(0) += count;
        }
        for &count in undirected.values() {
            match count {
                1 => topo.boundary_edges += 1,
                2 => {}
                _ => topo.non_manifold_edges += 1,
            }
        }
        topo
    }

    /// Merges vertices closer than `tol_m` (grid hashing), remapping triangles and dropping
    /// triangles that collapse. Per-vertex attributes of the first vertex kept are retained.
    pub fn weld(&self, tol_m: f64) -> TriMesh {
        use std::collections::HashMap;
        let inv = 1.0 / tol_m.max(f64::MIN_POSITIVE);
        let key = |p: &Point3<f64>| {
            ((p.x * inv).round() as i64, (p.y * inv).round() as i64, (p.z * inv).round() as i64)
        };
        let mut map: HashMap<(i64, i64, i64), u32> = HashMap::with_capacity(self.vertices.len());
        let mut remap = Vec::with_capacity(self.vertices.len());
        let mut vertices = Vec::new();
        let mut keep = Vec::new();
        for (i, v) in self.vertices.iter().enumerate() {
            let id = *map.entry(key(v)).or_insert_with(|| {
                vertices.push(*v);
                keep.push(i);
                (vertices.len() - 1) as u32
            });
            remap.push(id);
        }
        let triangles = self
            .triangles
            .iter()
            .map(|t| [remap[t[0] as usize], remap[t[1] as usize], remap[t[2] as usize]])
            .filter(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2])
            .collect();
        TriMesh {
            vertices,
            triangles,
            normals: self.normals.as_ref().map(|n| keep.iter().map(|&i| n[i]).collect()),
            colors: self.colors.as_ref().map(|c| keep.iter().map(|&i| c[i]).collect()),
        }
    }

    /// Area-weighted per-vertex normals from the faces.
    pub fn compute_vertex_normals(&self) -> Vec<Vector3<f64>> {
        let mut acc = vec![Vector3::zeros(); self.vertices.len()];
        for (t, tri) in self.triangles.iter().enumerate() {
            let n = self.face_normal_scaled(t);
            for &i in tri {
                acc[i as usize] += n;
            }
        }
        acc.into_iter().map(|n| n.try_normalize(0.0).unwrap_or_else(Vector3::z)).collect()
    }

    /// The mesh with every vertex (and normal) transformed by `t`.
    pub fn transformed(&self, t: &Isometry3<f64>) -> TriMesh {
        TriMesh {
            vertices: self.vertices.iter().map(|v| t * v).collect(),
            triangles: self.triangles.clone(),
            normals: self.normals.as_ref().map(|ns| ns.iter().map(|n| t.rotation * n).collect()),
            colors: self.colors.clone(),
        }
    }

    /// The mesh uniformly scaled (e.g. millimetres → metres with `0.001`).
    pub fn scaled(&self, factor: f64) -> TriMesh {
        TriMesh {
            vertices: self.vertices.iter().map(|v| Point3::from(v.coords * factor)).collect(),
            triangles: self.triangles.clone(),
            normals: self.normals.clone(),
            colors: self.colors.clone(),
        }
    }

    /// Appends another mesh (indices shifted). Attributes are kept only if both have them.
    pub fn append(&mut self, other: &TriMesh) {
        let base = self.vertices.len() as u32;
        self.normals = match (self.normals.take(), &other.normals) {
            (Some(mut a), Some(b)) => {
                a.extend_from_slice(b);
                Some(a)
            }
            _ => None,
        };
        self.colors = match (self.colors.take(), &other.colors) {
            (Some(mut a), Some(b)) => {
                a.extend_from_slice(b);
                Some(a)
            }
            _ => None,
        };
        self.vertices.extend_from_slice(&other.vertices);
        self.triangles
            .extend(other.triangles.iter().map(|t| [t[0] + base, t[1] + base, t[2] + base]));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Unit cube [0,1]³ with outward triangles.
    pub(crate) fn cube() -> TriMesh {
        let v: Vec<Point3<f64>> = (0..8)
            .map(|i| Point3::new((i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64))
            .collect();
        let t = vec![
            [0, 2, 1],
            [1, 2, 3], // z = 0 (normal −z)
            [4, 5, 6],
            [5, 7, 6], // z = 1
            [0, 1, 4],
            [1, 5, 4], // y = 0
            [2, 6, 3],
            [3, 6, 7], // y = 1
            [0, 4, 2],
            [2, 4, 6], // x = 0
            [1, 3, 5],
            [3, 7, 5], // x = 1
        ];
        TriMesh::new(v, t).unwrap()
    }

    #[test]
    fn cube_is_watertight_with_unit_volume() {
        let c = cube();
        assert!(c.topology().is_watertight(), "{:?}", c.topology());
        assert!((c.signed_volume() - 1.0).abs() < 1e-12);
        assert!((c.area() - 6.0).abs() < 1e-12);
    }

    #[test]
    fn flipped_triangle_is_detected() {
        let mut c = cube();
        c.triangles[0] = [0, 1, 2];
        assert!(!c.topology().is_watertight());
        c.triangles.pop();
        assert!(c.topology().boundary_edges > 0);
    }

    #[test]
    fn validation_names_the_problem() {
        let v = vec![Point3::origin(), Point3::new(1.0, 0.0, 0.0), Point3::new(0.0, f64::NAN, 0.0)];
        assert_eq!(TriMesh::new(v.clone(), vec![[0, 1, 2]]), Err(MeshError::NonFiniteVertex(2)));
        let v = vec![Point3::origin(); 3];
        assert!(matches!(
            TriMesh::new(v.clone(), vec![[0, 1, 3]]),
            Err(MeshError::IndexOutOfRange { index: 3, .. })
        ));
        assert_eq!(TriMesh::new(v, vec![]), Err(MeshError::Empty));
    }

    #[test]
    fn weld_merges_duplicates() {
        let mut soup = TriMesh::default();
        let c = cube();
        for t in 0..c.triangles.len() {
            let [a, b, d] = c.corners(t);
            let base = soup.vertices.len() as u32;
            soup.vertices.extend([a, b, d]);
            soup.triangles.push([base, base + 1, base + 2]);
        }
        assert!(!soup.topology().is_watertight());
        let welded = soup.weld(1e-9);
        assert_eq!(welded.vertices.len(), 8);
        assert!(welded.topology().is_watertight());
    }
}
