//! [`RenderMesh`]: a [`TriMesh`] prepared once for rendering (f32 vertex arrays, unit face
//! normals, bounding sphere, watertightness), so that rendering thousands of candidate poses
//! repeats none of this work.

use nalgebra::Point3;

use super::RenderError;
use crate::geometry::TriMesh;

/// A sphere enclosing every vertex of a mesh, model frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoundingSphere {
    /// Centre, model frame, metres.
    pub centre: Point3<f64>,
    /// Radius, metres.
    pub radius_m: f64,
}

/// Mesh data prepared for the rasterizer. Build it once per model with [`RenderMesh::new`].
#[derive(Debug, Clone, PartialEq)]
pub struct RenderMesh {
    pub(crate) positions: Vec<[f32; 3]>,
    pub(crate) triangles: Vec<[u32; 3]>,
    /// Unit face normals (model frame); zero for a degenerate triangle.
    pub(crate) face_normals: Vec<[f32; 3]>,
    /// Unit per-vertex normals (model frame), when the source mesh has them.
    pub(crate) vertex_normals: Option<Vec<[f32; 3]>>,
    pub(crate) sphere: BoundingSphere,
    pub(crate) watertight: bool,
}

fn to_f32(p: &[f64; 3]) -> [f32; 3] {
    [p[0] as f32, p[1] as f32, p[2] as f32]
}

impl RenderMesh {
    /// Prepares `mesh` (metres, model frame). Vertex normals of the mesh, if present, are used
    /// for interpolated shading normals; otherwise the renderer reports face normals.
    ///
    /// # Errors
    /// [`RenderError::Mesh`] when the mesh fails [`TriMesh::validate`] (no triangles,
    /// out-of-range index, non-finite vertex, attribute length mismatch).
    pub fn new(mesh: &TriMesh) -> Result<Self, RenderError> {
        mesh.validate()?;
        let positions: Vec<[f32; 3]> =
            mesh.vertices.iter().map(|v| to_f32(&[v.x, v.y, v.z])).collect();
        let face_normals = (0..mesh.triangles.len())
            .map(|t| {
                let n = mesh.face_normal_scaled(t).try_normalize(0.0).unwrap_or_default();
                to_f32(&[n.x, n.y, n.z])
            })
            .collect();
        let vertex_normals = mesh.normals.as_ref().map(|ns| {
            ns.iter()
                .map(|n| {
                    let n = n.try_normalize(0.0).unwrap_or_default();
                    to_f32(&[n.x, n.y, n.z])
                })
                .collect()
        });
        // The bounding box centre is a good enough sphere centre (conservative: the radius is
        // the largest distance to any vertex).
        let (lo, hi) =
            mesh.bounding_box().ok_or(RenderError::Mesh(crate::geometry::MeshError::Empty))?;
        let centre = nalgebra::center(&lo, &hi);
        let radius_m = mesh.vertices.iter().map(|v| (v - centre).norm()).fold(0.0, f64::max);
        Ok(Self {
            positions,
            triangles: mesh.triangles.clone(),
            face_normals,
            vertex_normals,
            sphere: BoundingSphere { centre, radius_m },
            watertight: mesh.topology().is_watertight(),
        })
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// The bounding sphere used for quick rejection of instances outside the window.
    pub fn bounding_sphere(&self) -> BoundingSphere {
        self.sphere
    }

    /// Closed, manifold and consistently oriented: back faces can be culled safely
    /// ([`super::BackFaces::Auto`]).
    pub fn is_watertight(&self) -> bool {
        self.watertight
    }

    /// Whether shading normals are interpolated from per-vertex normals.
    pub fn has_vertex_normals(&self) -> bool {
        self.vertex_normals.is_some()
    }
}
