//! What MoPR prepares once per part type: the object model (diameter, symmetries, surface
//! samples, solid voxels), its render mesh, its LINE-2D template set, the collision grid
//! eroded by the tolerance ([`super::collision`]) and the model samples local ICP moves.

use nalgebra::{Isometry3, Point3, Vector3};

use super::collision::CollisionModel;
use super::MoprError;
use crate::geometry::model::ObjectModel;
use crate::linemod::templates::TemplateSet;
use crate::render::RenderMesh;

/// Default number of model samples local ICP may use (about half face the camera): about
/// the density of the observation subsample (≤ 400 points of the visible side), enough for a
/// 6-DoF point-to-plane solve of a part seen at 0.5–0.9 m.
pub const DEFAULT_ICP_SOURCE_SAMPLES: usize = 400;

/// Parameters of [`PartModel::new`].
#[derive(Debug, Clone, PartialEq)]
pub struct PartParams {
    /// Model samples kept for ICP (a regular subsample of the model's surface samples).
    pub icp_source_samples: usize,
    /// Collision tolerance, m ([`super::collision::DEFAULT_COLLISION_TOLERANCE_M`]).
    pub collision_tolerance_m: f64,
}

impl Default for PartParams {
    fn default() -> Self {
        Self {
            icp_source_samples: DEFAULT_ICP_SOURCE_SAMPLES,
            collision_tolerance_m: super::collision::DEFAULT_COLLISION_TOLERANCE_M,
        }
    }
}

/// One part type, ready for MoPR.
#[derive(Debug, Clone)]
pub struct PartModel {
    /// The object model (mesh in metres, diameter, symmetries, samples, voxels).
    pub model: ObjectModel,
    /// The render mesh.
    pub mesh: RenderMesh,
    /// LINE-2D templates of the part (rendered with the camera of the frames).
    pub templates: TemplateSet,
    /// Solid occupancy for L_C.
    pub collision: CollisionModel,
    icp_points: Vec<Point3<f64>>,
    icp_normals: Vec<Vector3<f64>>,
}

impl PartModel {
    /// Prepares a part.
    ///
    /// # Errors
    /// An invalid mesh for rendering, or a model without surface samples.
    pub fn new(
        model: ObjectModel,
        templates: TemplateSet,
        params: &PartParams,
    ) -> Result<Self, MoprError> {
        let mesh = RenderMesh::new(&model.mesh)?;
        let n = model.samples.points.len();
        if n == 0 {
            return Err(MoprError::InvalidParams {
                field: "model.samples",
                value: "0".into(),
                reason: "the model has no surface samples",
            });
        }
        let stride = n.div_ceil(params.icp_source_samples.max(1)).max(1);
        let icp_points = model.samples.points.iter().step_by(stride).copied().collect();
        let icp_normals = model.samples.normals.iter().step_by(stride).copied().collect();
        let collision = CollisionModel::new(&model.voxels, params.collision_tolerance_m);
        Ok(Self { model, mesh, templates, collision, icp_points, icp_normals })
    }

    /// BOP object id.
    pub fn obj_id(&self) -> u32 {
        self.model.obj_id
    }

    /// Diameter, m.
    pub fn diameter_m(&self) -> f64 {
        self.model.diameter_m
    }

    /// The ICP source for a candidate: the model samples (model frame) whose normal faces
    /// the camera at `cam_t_obj` (the samples the renderer would mostly draw; the hidden back
    /// side has no counterpart in the observation, `registration::icp` docs), into `out`.
    pub fn front_samples(&self, cam_t_obj: &Isometry3<f64>, out: &mut Vec<Point3<f64>>) {
        out.clear();
        for (p, n) in self.icp_points.iter().zip(&self.icp_normals) {
            let pc = cam_t_obj * p;
            let nc = cam_t_obj.rotation * n;
            if nc.dot(&pc.coords) < 0.0 {
                out.push(*p);
            }
        }
    }
}
