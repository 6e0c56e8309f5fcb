//! Physics drop of one part type — or several, [`drop_mixed`] — into a tote (DESIGN.md §4
//! "Tote and drop").
//!
//! Engine: rapier3d 0.36 (f32, single-threaded, hence deterministic for a seed). Its math types
//! are glam's; they are converted to nalgebra `f64` metres at the boundary of `physics` only (the
//! world runs in centimetres: parry's contact queries misreport millimetre penetrations at
//! metre units).
//!
//! World frame: z up, origin at the centre of the tote's inner floor (floor top at z = 0),
//! tote inner size along x × y. The part's collision shape is a compound of convex hulls from
//! VHACD, merged where VHACD sliced a convex region and grown until they enclose the mesh
//! (module `part`), computed once per part by [`PartModel::new`] and shared (`Arc`) by every
//! instance. VHACD at the default resolution 96 costs up to a few tenths of a second for the
//! library parts (it grows with the cube of the resolution).
//!
//! After the bodies come to rest the scene is verified against the *actual* meshes
//! ([`check`]): every vertex inside the tote, and no surface sample of one instance
//! deeper than [`DropParams::max_penetration_m`] inside another (oriented parry trimesh inside
//! test). A failed check (or no rest within [`DropParams::max_steps`]) re-drops with the next
//! poses of the same seeded stream, up to [`DropParams::max_attempts`].

pub mod check;
mod part;
mod physics;
mod tote;

pub use part::{CompoundReport, DecompositionParams, PartModel};
pub use tote::{Tote, ToteBox, ToteParams};

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::dynamics::RigidBodyHandle;
use rapier3d::pipeline::PhysicsWorld;

use physics::{build_world, read_poses, run_until_rest, Body};

use crate::geometry::mesh::MeshError;

/// Errors of the physics drop.
#[derive(Debug, thiserror::Error)]
pub enum DropError {
    /// The part mesh is invalid.
    #[error("part mesh is invalid")]
    Mesh(#[from] MeshError),
    /// The part mesh is not closed and consistently oriented (needed for inside tests).
    #[error("part mesh is not watertight ({boundary_edges} boundary, {non_manifold_edges} non-manifold, {misoriented_edges} misoriented edges)")]
    NotWatertight {
        /// Boundary edges.
        boundary_edges: usize,
        /// Non-manifold edges.
        non_manifold_edges: usize,
        /// Misoriented edges.
        misoriented_edges: usize,
    },
    /// parry rejected the mesh.
    #[error("collision mesh construction failed: {0}")]
    CollisionMesh(String),
    /// VHACD produced no convex part.
    #[error("convex decomposition of the part produced no hull")]
    EmptyDecomposition,
    /// A parameter is out of its valid range.
    #[error("drop parameter `{field}` = {value} is invalid: {reason}")]
    Param {
        /// Field name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is expected.
        reason: &'static str,
    },
    /// No attempt produced a valid resting scene.
    #[error("no valid resting scene after {attempts} drops (last: {last_failure})")]
    NoValidScene {
        /// Attempts made.
        attempts: usize,
        /// Why the last attempt was rejected.
        last_failure: String,
    },
    /// `settle_after_pick` was given an index past the instance list.
    #[error("cannot pick instance {index}: only {count} instances remain")]
    PickIndex {
        /// Requested index.
        index: usize,
        /// Remaining instances.
        count: usize,
    },
}

/// Parameters of a drop. Defaults: a 0.40 × 0.30 m tote, 8–12 instances, 240 Hz steps, rest
/// after 30 consecutive quiet steps.
#[derive(Debug, Clone, PartialEq)]
pub struct DropParams {
    /// Tote geometry.
    pub tote: ToteParams,
    /// Fewest instances (inclusive).
    pub instance_count_min: usize,
    /// Most instances (inclusive).
    pub instance_count_max: usize,
    /// Gap above the wall top where the lowest instance's bounding sphere starts, metres.
    pub drop_clearance_m: f64,
    /// Spacing added between bounding spheres of the initial poses, metres.
    pub spawn_gap_m: f64,
    /// Fraction of the tote's free inner half-size over which instances are spawned: below 1
    /// they are poured over the middle and pile up (occlusions, touching instances, as in real
    /// bins) instead of spreading as a single layer.
    pub spawn_region_fraction: f64,
    /// Largest initial speed (random direction), m/s: breaks symmetric stacks.
    pub initial_speed_max_m_s: f64,
    /// Physics time step, seconds.
    pub timestep_s: f64,
    /// Step cap per settling run.
    pub max_steps: usize,
    /// Rest: every linear speed below this, m/s.
    pub rest_linear_velocity_m_s: f64,
    /// Rest: every angular speed below this, rad/s.
    pub rest_angular_velocity_rad_s: f64,
    /// Rest: that many consecutive quiet steps.
    pub rest_consecutive_steps: usize,
    /// Largest accepted interpenetration between actual meshes (and with the tote), metres.
    pub max_penetration_m: f64,
    /// Drops tried before giving up.
    pub max_attempts: usize,
    /// Coulomb friction coefficient (metal on plastic ≈ 0.3–0.5).
    pub friction: f64,
    /// Restitution (metal parts on a plastic tote bounce little).
    pub restitution: f64,
    /// Part density, kg/m³ (steel 7850; only ratios matter for a single part type).
    pub density_kg_m3: f64,
    /// Linear damping, 1/s (air drag and rolling resistance; speeds up settling).
    pub linear_damping: f64,
    /// Angular damping, 1/s.
    pub angular_damping: f64,
    /// Contact skin of the part colliders, metres: rapier keeps contacts at this distance, so
    /// the solver's residual resting penetration (≈ 1–2 mm between piled parts without it) is
    /// absorbed by the skin; parts then rest up to this much above the floor.
    pub contact_skin_m: f64,
    /// rapier's length unit, metres: its tolerances (allowed penetration 0.5 % of this) scale
    /// with it, so it is set to the part scale rather than the 1 m default.
    pub length_unit_m: f64,
    /// Steps after which the damping of every body switches to [`Self::rest_linear_damping`]
    /// and [`Self::rest_angular_damping`]: round parts (screws, gears, cylindrical
    /// connectors) otherwise keep rolling on the floor or rocking on hull edges for longer
    /// than `max_steps`. The pile has formed by then, so the stronger damping only stands in
    /// for rolling resistance (which rapier lacks) while the last bodies come to rest.
    pub rest_damping_after_steps: usize,
    /// Linear damping after [`Self::rest_damping_after_steps`], 1/s.
    pub rest_linear_damping: f64,
    /// Angular damping after [`Self::rest_damping_after_steps`], 1/s.
    pub rest_angular_damping: f64,
    /// Rest, alternatively: over a window of this many steps no point of any body moved more
    /// than [`Self::rest_window_motion_m`]. Resting hull contacts jitter (velocities of a
    /// few mm/s and tenths of rad/s that flip sign every step) without the pose drifting, so
    /// the instantaneous speed test alone can fail on a settled pile.
    pub rest_window_steps: usize,
    /// Largest motion of a body over [`Self::rest_window_steps`] for rest, metres: the largest
    /// displacement of a corner of the part's bounding box. (Not rotation angle × bounding
    /// radius: a Ø3 × 40 mm pin lying on the floor rocks about its own axis by a few hundredths
    /// of a radian, which moves its surface by 0.05 mm but its bounding sphere by 0.6 mm.)
    pub rest_window_motion_m: f64,
    /// Velocity-solver iterations per step (rapier default 4): more iterations lower the
    /// residual penetration of stacked thin parts (washers, nuts).
    pub solver_iterations: usize,
}

impl Default for DropParams {
    fn default() -> Self {
        Self {
            tote: ToteParams::default(),
            instance_count_min: 8,
            instance_count_max: 12,
            drop_clearance_m: 0.01,
            spawn_gap_m: 0.005,
            spawn_region_fraction: 0.4,
            initial_speed_max_m_s: 0.2,
            timestep_s: 1.0 / 240.0,
            max_steps: 4800,
            rest_linear_velocity_m_s: 0.005,
            rest_angular_velocity_rad_s: 0.05,
            rest_consecutive_steps: 30,
            max_penetration_m: 0.001,
            max_attempts: 4,
            friction: 0.4,
            restitution: 0.1,
            density_kg_m3: 7850.0,
            linear_damping: 0.5,
            angular_damping: 2.0,
            contact_skin_m: 0.001,
            length_unit_m: 0.05,
            rest_damping_after_steps: 960,
            rest_linear_damping: 5.0,
            rest_angular_damping: 20.0,
            solver_iterations: 8,
            rest_window_steps: 120,
            rest_window_motion_m: 0.0005,
        }
    }
}

impl DropParams {
    fn validate(&self) -> Result<(), DropError> {
        let positive = [
            ("timestep_s", self.timestep_s),
            ("max_penetration_m", self.max_penetration_m),
            ("density_kg_m3", self.density_kg_m3),
            ("length_unit_m", self.length_unit_m),
            ("rest_linear_velocity_m_s", self.rest_linear_velocity_m_s),
            ("rest_angular_velocity_rad_s", self.rest_angular_velocity_rad_s),
            ("rest_window_motion_m", self.rest_window_motion_m),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(DropError::Param { field, value, reason: "expected a positive value" });
            }
        }
        if self.instance_count_min == 0 || self.instance_count_min > self.instance_count_max {
            return Err(DropError::Param {
                field: "instance_count_min",
                value: self.instance_count_min as f64,
                reason: "expected 1 <= min <= max",
            });
        }
        if self.instance_count_max > MAX_INSTANCES {
            return Err(DropError::Param {
                field: "instance_count_max",
                value: self.instance_count_max as f64,
                reason: "expected at most MAX_INSTANCES (64)",
            });
        }
        if self.rest_window_steps == 0 {
            return Err(DropError::Param {
                field: "rest_window_steps",
                value: 0.0,
                reason: "expected at least 1",
            });
        }
        if self.solver_iterations == 0 {
            return Err(DropError::Param {
                field: "solver_iterations",
                value: 0.0,
                reason: "expected at least 1",
            });
        }
        if self.max_attempts == 0 {
            return Err(DropError::Param {
                field: "max_attempts",
                value: 0.0,
                reason: "expected at least 1",
            });
        }
        self.tote.validate()
    }
}

/// Most instances one drop accepts.
pub const MAX_INSTANCES: usize = 64;

/// Diagnostics of one settling run.
#[derive(Debug, Clone, PartialEq)]
pub struct SettleReport {
    /// Physics steps of the accepted run.
    pub steps: usize,
    /// Whether the rest criterion was met (always true for a returned drop).
    pub at_rest: bool,
    /// Drops tried (1 = first was accepted; 0 for a re-settle after a pick).
    pub attempts: usize,
    /// Deepest sampled surface point of one actual mesh inside another, metres.
    pub max_mesh_penetration_m: f64,
    /// Deepest mesh vertex outside the tote's inner box (below the floor or through a wall),
    /// metres; 0 if none.
    pub max_tote_violation_m: f64,
    /// Deepest rapier contact between hull compounds (≥ 0), metres. Diagnostic only: VHACD
    /// hulls can exceed the mesh by up to a voxel, so this overstates the mesh overlap that
    /// acceptance uses.
    pub max_contact_penetration_m: f64,
}

/// A settled scene: poses of the instances and the tote they lie in.
#[derive(Debug, Clone, PartialEq)]
pub struct DropScene {
    /// Pose of each instance, world frame (z up, tote inner floor at z = 0).
    pub world_t_obj: Vec<Isometry3<f64>>,
    /// Part type of each instance: an index into the parts the drop was given (all 0 for
    /// [`drop_instances`]).
    pub part_index: Vec<usize>,
    /// The tote.
    pub tote: Tote,
    /// Diagnostics of the last settling run.
    pub report: SettleReport,
}

/// A live simulation: the settled scene plus the physics world, for [`settle_after_pick`].
pub struct DropState {
    scene: DropScene,
    world: PhysicsWorld,
    handles: Vec<RigidBodyHandle>,
    parts: Vec<PartModel>,
    params: DropParams,
}

impl std::fmt::Debug for DropState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DropState").field("scene", &self.scene).finish()
    }
}

impl DropState {
    /// The current settled scene.
    pub fn scene(&self) -> &DropScene {
        &self.scene
    }

    /// Consumes the state, keeping the scene.
    pub fn into_scene(self) -> DropScene {
        self.scene
    }

    /// The part types of the drop ([`DropScene::part_index`] indexes them).
    pub fn parts(&self) -> &[PartModel] {
        &self.parts
    }
}

/// `parts[part_index[i]]` for every instance (`part_index` entries are in range by
/// construction).
fn instance_parts<'a>(parts: &'a [PartModel], part_index: &[usize]) -> Vec<&'a PartModel> {
    part_index.iter().filter_map(|&k| parts.get(k)).collect()
}

/// Largest bounding radius of the given parts, metres.
fn max_radius_m(parts: &[&PartModel]) -> f64 {
    parts.iter().map(|p| p.bounding_radius_m).fold(0.0_f64, f64::max)
}

/// Seed offset of the part-type assignment of a mixed drop (its own stream, so a one-part
/// drop draws nothing from it and keeps the poses of [`drop_instances`]).
const MIX_SEED: u64 = 0x4D49_5845_4450_4152;

/// The part type of each of `count` instances of a drop over `types` part types: as even a
/// split as possible (counts differ by at most one), in a seeded random order. All zeros for
/// one type.
pub fn assign_part_types(count: usize, types: usize, seed: u64) -> Vec<usize> {
    let mut out: Vec<usize> = (0..count).map(|i| i % types.max(1)).collect();
    if types > 1 {
        out.shuffle(&mut ChaCha8Rng::seed_from_u64(seed ^ MIX_SEED));
    }
    out
}

/// Drops a seeded number of instances of `part` into the tote from seeded random poses and
/// simulates until at rest; verifies containment and interpenetration on the actual meshes and
/// re-drops on failure. Same seed and inputs → bitwise identical poses.
///
/// # Errors
/// Invalid parameters, or no valid scene after `max_attempts` drops.
pub fn drop_instances(
    part: &PartModel,
    params: &DropParams,
    seed: u64,
) -> Result<DropState, DropError> {
    drop_mixed(std::slice::from_ref(part), params, seed)
}

/// [`drop_instances`] over several part types in one tote (issue #14, mixed totes): the
/// seeded instance count is split between `parts` by [`assign_part_types`]; spawn spacing
/// uses the largest part. With one part this is exactly [`drop_instances`].
///
/// # Errors
/// No part, invalid parameters, or no valid scene after `max_attempts` drops.
pub fn drop_mixed(
    parts: &[PartModel],
    params: &DropParams,
    seed: u64,
) -> Result<DropState, DropError> {
    params.validate()?;
    if parts.is_empty() {
        return Err(DropError::Param { field: "parts", value: 0.0, reason: "expected a part" });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let count = rng.random_range(params.instance_count_min..=params.instance_count_max);
    let part_index = assign_part_types(count, parts.len(), seed);
    let instance = instance_parts(parts, &part_index);
    let reach_m = max_radius_m(&instance);
    let tote = Tote::new(&params.tote);
    let mut last_failure = String::new();
    for attempt in 1..=params.max_attempts {
        let spawn = spawn_poses(reach_m, params, count, &mut rng);
        let bodies: Vec<Body<'_>> = spawn
            .iter()
            .zip(&instance)
            .map(|(s, part)| Body { part, world_t_obj: s.world_t_obj, linvel_m_s: s.linvel_m_s })
            .collect();
        let (mut world, handles) = build_world(params, &tote, &bodies);
        let steps = run_until_rest(&mut world, &handles, params, &instance);
        let poses = read_poses(&world, &handles);
        let mut report = check::verify(&instance, &tote, &poses);
        report.max_contact_penetration_m = physics::max_contact_depth_m(&world);
        report.steps = steps.unwrap_or(params.max_steps);
        report.at_rest = steps.is_some();
        report.attempts = attempt;
        match failure(&report, params) {
            None => {
                let scene = DropScene { world_t_obj: poses, part_index, tote, report };
                return Ok(DropState {
                    scene,
                    world,
                    handles,
                    parts: parts.to_vec(),
                    params: params.clone(),
                });
            }
            Some(why) => last_failure = why,
        }
    }
    Err(DropError::NoValidScene { attempts: params.max_attempts, last_failure })
}

/// Removes instance `removed_index` (an index into the current `world_t_obj`; later instances
/// shift down by one) and lets the others re-settle. The returned report tells whether they
/// came to rest and how deep the meshes interpenetrate; the state's scene is updated.
///
/// # Errors
/// `removed_index` out of range.
pub fn settle_after_pick(
    state: &mut DropState,
    removed_index: usize,
) -> Result<SettleReport, DropError> {
    let count = state.handles.len();
    if removed_index >= count {
        return Err(DropError::PickIndex { index: removed_index, count });
    }
    let handle = state.handles.remove(removed_index);
    state.scene.part_index.remove(removed_index);
    state.world.remove_body(handle);
    state.world.wake_up_all(true);
    let parts = instance_parts(&state.parts, &state.scene.part_index);
    let steps = run_until_rest(&mut state.world, &state.handles, &state.params, &parts);
    let poses = read_poses(&state.world, &state.handles);
    let mut report = check::verify(&parts, &state.scene.tote, &poses);
    report.max_contact_penetration_m = physics::max_contact_depth_m(&state.world);
    report.steps = steps.unwrap_or(state.params.max_steps);
    report.at_rest = steps.is_some();
    report.attempts = 0;
    state.scene.world_t_obj = poses;
    state.scene.report = report.clone();
    Ok(report)
}

/// Why a settled run is rejected, if it is.
fn failure(report: &SettleReport, params: &DropParams) -> Option<String> {
    if !report.at_rest {
        return Some(format!("not at rest after {} steps", params.max_steps));
    }
    if report.max_tote_violation_m > params.max_penetration_m {
        return Some(format!(
            "an instance is {:.4} m outside the tote",
            report.max_tote_violation_m
        ));
    }
    if report.max_mesh_penetration_m > params.max_penetration_m {
        return Some(format!("meshes interpenetrate by {:.4} m", report.max_mesh_penetration_m));
    }
    None
}

/// Uniformly random rotation (Shoemake's method).
pub(crate) fn random_rotation(rng: &mut ChaCha8Rng) -> UnitQuaternion<f64> {
    let (u1, u2, u3): (f64, f64, f64) = (rng.random(), rng.random(), rng.random());
    let tau = std::f64::consts::TAU;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    UnitQuaternion::new_normalize(Quaternion::new(
        b * (tau * u3).cos(),
        a * (tau * u2).sin(),
        a * (tau * u2).cos(),
        b * (tau * u3).sin(),
    ))
}

/// Largest number of random xy positions tried per height level.
const SPAWN_TRIES_PER_LEVEL: usize = 40;

/// Spawn poses and initial velocities: random orientations, bounding spheres that do not
/// overlap, stacked upwards above the tote in layers.
struct Spawn {
    world_t_obj: Isometry3<f64>,
    linvel_m_s: Vector3<f64>,
}

/// `r`: the (largest) bounding radius of the instances, metres.
fn spawn_poses(r: f64, params: &DropParams, count: usize, rng: &mut ChaCha8Rng) -> Vec<Spawn> {
    let f = params.spawn_region_fraction.clamp(0.0, 1.0);
    let hx = f * (0.5 * params.tote.inner_size_x_m - r).max(0.0);
    let hy = f * (0.5 * params.tote.inner_size_y_m - r).max(0.0);
    let mut z = params.tote.wall_height_m + params.drop_clearance_m + r;
    let min_dist = 2.0 * r + params.spawn_gap_m;
    let mut centres: Vec<Vector3<f64>> = Vec::with_capacity(count);
    let mut out = Vec::with_capacity(count);
    while out.len() < count {
        let mut placed = false;
        for _ in 0..SPAWN_TRIES_PER_LEVEL {
            let c = Vector3::new(rng.random_range(-hx..=hx), rng.random_range(-hy..=hy), z);
            if centres.iter().all(|o| (o - c).norm() >= min_dist) {
                centres.push(c);
                let rotation = random_rotation(rng);
                let dir = Vector3::new(
                    rng.random_range(-1.0..=1.0),
                    rng.random_range(-1.0..=1.0),
                    rng.random_range(-1.0..=1.0),
                );
                let speed = params.initial_speed_max_m_s * rng.random::<f64>();
                let linvel_m_s = dir.try_normalize(1e-9).unwrap_or_else(Vector3::z) * speed;
                out.push(Spawn {
                    world_t_obj: Isometry3::from_parts(Translation3::from(c), rotation),
                    linvel_m_s,
                });
                placed = true;
                break;
            }
        }
        if !placed {
            z += min_dist;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh::TriMesh;

    /// A closed box mesh, half extents (a, b, c).
    pub(crate) fn box_mesh(a: f64, b: f64, c: f64) -> TriMesh {
        crate::geometry::primitives::cuboid(2.0 * a, 2.0 * b, 2.0 * c)
    }

    /// A concave L-bracket: the L polygon (legs 60 mm, 12 mm thick) extruded 20 mm, centred.
    fn l_bracket() -> TriMesh {
        let (a, t, hz) = (0.06, 0.012, 0.01);
        let c = 0.5 * a;
        let poly =
            [(0.0, 0.0), (a, 0.0), (a, t), (t, t), (t, a), (0.0, a)].map(|(x, y)| (x - c, y - c));
        // Both caps are fans from corner 0, which sees the whole L.
        let m = crate::geometry::primitives::fan_prism(&poly, hz);
        TriMesh::new(m.vertices, m.triangles).unwrap()
    }

    #[test]
    fn concave_brackets_drop_without_interpenetration() {
        let mesh = l_bracket();
        assert!(mesh.topology().is_watertight() && mesh.signed_volume() > 0.0);
        let t0 = std::time::Instant::now();
        let part = PartModel::new(&mesh, &DecompositionParams::default()).unwrap();
        let t1 = std::time::Instant::now();
        assert!(part.hull_count() >= 2, "a concave part needs several hulls");
        let params =
            DropParams { instance_count_min: 12, instance_count_max: 12, ..Default::default() };
        let scene = drop_instances(&part, &params, 5).unwrap().into_scene();
        eprintln!(
            "L-bracket: {} hulls in {:.3} s; drop of 12 in {:.2} s, {} steps, {} attempt(s), \
             mesh penetration {:.5} m",
            part.hull_count(),
            (t1 - t0).as_secs_f64(),
            t1.elapsed().as_secs_f64(),
            scene.report.steps,
            scene.report.attempts,
            scene.report.max_mesh_penetration_m
        );
        assert_eq!(scene.world_t_obj.len(), 12);
        assert!(scene.report.at_rest);
        assert!(scene.report.max_mesh_penetration_m <= 1e-3);
        assert!(scene.report.max_tote_violation_m <= 1e-3);
    }

    #[test]
    fn box_mesh_is_closed_and_outward() {
        let m = box_mesh(0.02, 0.01, 0.005);
        assert!(m.topology().is_watertight());
        assert!(m.signed_volume() > 0.0);
    }

    #[test]
    fn part_model_rejects_open_mesh() {
        let mut m = box_mesh(0.02, 0.01, 0.005);
        m.triangles.pop();
        assert!(matches!(
            PartModel::new(&m, &DecompositionParams::default()),
            Err(DropError::NotWatertight { .. })
        ));
    }

    #[test]
    fn drop_boxes_settles_and_picks() {
        let part =
            PartModel::new(&box_mesh(0.03, 0.015, 0.01), &DecompositionParams::default()).unwrap();
        assert!(part.hull_count() >= 1);
        let params =
            DropParams { instance_count_min: 6, instance_count_max: 6, ..Default::default() };
        let mut state = drop_instances(&part, &params, 11).unwrap();
        let scene = state.scene().clone();
        assert_eq!(scene.world_t_obj.len(), 6);
        assert!(scene.report.at_rest);
        assert!(scene.report.max_mesh_penetration_m <= 1e-3);
        // Resting on the floor or on another box: the centre is low.
        assert!(scene.world_t_obj.iter().all(|p| p.translation.z < 0.1));
        let report = settle_after_pick(&mut state, 2).unwrap();
        assert_eq!(state.scene().world_t_obj.len(), 5);
        assert!(report.at_rest);
        assert!(report.max_mesh_penetration_m <= 1e-3);
        assert!(matches!(settle_after_pick(&mut state, 9), Err(DropError::PickIndex { .. })));
        let bad = DropParams { instance_count_min: 3, instance_count_max: 2, ..Default::default() };
        assert!(matches!(drop_instances(&part, &bad, 0), Err(DropError::Param { .. })));
    }
}

#[cfg(test)]
mod mixed_tests {
    use super::tests::box_mesh;
    use super::*;

    #[test]
    fn part_types_are_split_evenly_and_seeded() {
        assert_eq!(assign_part_types(5, 1, 9), vec![0; 5]);
        let a = assign_part_types(11, 3, 4);
        for k in 0..3 {
            let n = a.iter().filter(|&&t| t == k).count();
            assert!((3..=4).contains(&n), "type {k}: {n} of 11");
        }
        assert_eq!(a, assign_part_types(11, 3, 4));
        assert_ne!(a, assign_part_types(11, 3, 5), "another seed, another order");
    }

    #[test]
    fn mixed_drop_keeps_part_types_through_picks() {
        let d = DecompositionParams::default();
        let long = PartModel::new(&box_mesh(0.03, 0.008, 0.006), &d).unwrap();
        let cube = PartModel::new(&box_mesh(0.012, 0.012, 0.012), &d).unwrap();
        let params =
            DropParams { instance_count_min: 6, instance_count_max: 6, ..Default::default() };
        let mut state = drop_mixed(&[long.clone(), cube], &params, 3).unwrap();
        let scene = state.scene().clone();
        assert_eq!(scene.part_index.iter().filter(|&&k| k == 1).count(), 3);
        assert!(scene.report.at_rest && scene.report.max_mesh_penetration_m <= 1e-3);
        let removed = scene.part_index[0];
        settle_after_pick(&mut state, 0).unwrap();
        assert_eq!(state.scene().part_index, scene.part_index[1..].to_vec(), "{removed}");
        // One part type: exactly the single-part drop.
        let one = drop_mixed(std::slice::from_ref(&long), &params, 3).unwrap().into_scene();
        let single = drop_instances(&long, &params, 3).unwrap().into_scene();
        assert_eq!(one, single);
        assert!(drop_mixed(&[], &params, 3).is_err());
    }
}
