//! The rapier world of a drop, in *physics units* of [`PHYSICS_UNITS_PER_M`] per metre.
//!
//! Why not metres: parry's GJK/EPA (the contact queries between convex hulls) run in f32 with
//! absolute tolerances, and at metre units the hulls of centimetre parts sit where those
//! tolerances bite. Measured on two hex-bolt heads lodged 3.9 mm into each other (issue #14):
//! `parry::query::contact` reported a penetration of 0.1 mm one way round and a *separation* of
//! 0.5 mm the other; scaled ×10 or ×100 it reported 3.89 mm both ways. So the solver never
//! pushed such parts apart and they came to rest interpenetrating. Rigid-body dynamics is
//! invariant under a change of length unit when gravity, speeds, skins, tolerances and density
//! are converted with it, which [`build_world`] does; poses and depths are converted back to
//! metres at this module's boundary.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rapier3d::dynamics::{IntegrationParameters, RigidBodyBuilder, RigidBodyHandle};
use rapier3d::geometry::ColliderBuilder;
use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::pipeline::PhysicsWorld;

use super::{DropParams, PartModel, Tote};

/// Physics length units per metre: centimetres, so parts measure 1–10 units and the tote 40.
pub(crate) const PHYSICS_UNITS_PER_M: f64 = 100.0;

/// Standard gravity, m/s².
const GRAVITY_M_S2: f64 = 9.81;

/// Metres → physics units, as f32.
pub(crate) fn units(m: f64) -> f32 {
    (m * PHYSICS_UNITS_PER_M) as f32
}

/// A world point (metres) as a physics vector.
pub(crate) fn to_units(v: &Vector3<f64>) -> Vector {
    Vector::new(units(v.x), units(v.y), units(v.z))
}

/// Physics units → metres.
pub(crate) fn metres(u: f32) -> f64 {
    f64::from(u) / PHYSICS_UNITS_PER_M
}

/// A pose in metres as a physics pose.
pub(crate) fn to_pose(iso: &Isometry3<f64>) -> Pose {
    let q = iso.rotation.quaternion();
    Pose::from_parts(
        to_units(&iso.translation.vector),
        Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
    )
}

/// A physics pose in metres.
pub(crate) fn from_pose(pose: &Pose) -> Isometry3<f64> {
    let t = pose.translation;
    let q = pose.rotation;
    Isometry3::from_parts(
        Translation3::new(metres(t.x), metres(t.y), metres(t.z)),
        UnitQuaternion::new_normalize(Quaternion::new(
            f64::from(q.w),
            f64::from(q.x),
            f64::from(q.y),
            f64::from(q.z),
        )),
    )
}

/// One body to insert: its part, pose and initial velocity (metres, m/s).
pub(crate) struct Body<'a> {
    pub part: &'a PartModel,
    pub world_t_obj: Isometry3<f64>,
    pub linvel_m_s: Vector3<f64>,
}

/// The tote's boxes as fixed colliders and one dynamic body per entry of `bodies`.
pub(crate) fn build_world(
    params: &DropParams,
    tote: &Tote,
    bodies: &[Body<'_>],
) -> (PhysicsWorld, Vec<RigidBodyHandle>) {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::new(0.0, 0.0, -units(GRAVITY_M_S2));
    world.integration_parameters = IntegrationParameters {
        dt: params.timestep_s as f32,
        length_unit: units(params.length_unit_m),
        num_solver_iterations: params.solver_iterations,
        ..IntegrationParameters::default()
    };
    for b in &tote.boxes {
        let h = to_units(&b.half_extents_m);
        let collider = ColliderBuilder::cuboid(h.x, h.y, h.z)
            .position(to_pose(&b.world_t_box))
            .friction(params.friction as f32)
            .restitution(params.restitution as f32);
        world.insert_collider(collider, None);
    }
    // kg per unit³, so masses stay in kg.
    let density = params.density_kg_m3 / PHYSICS_UNITS_PER_M.powi(3);
    let mut handles = Vec::with_capacity(bodies.len());
    for s in bodies {
        let body = RigidBodyBuilder::dynamic()
            .pose(to_pose(&s.world_t_obj))
            .linvel(to_units(&s.linvel_m_s))
            .linear_damping(params.linear_damping as f32)
            .angular_damping(params.angular_damping as f32)
            .ccd_enabled(true);
        let handle = world.insert_body(body);
        let collider = ColliderBuilder::new(s.part.shape.clone())
            .contact_skin(units(params.contact_skin_m.max(0.0)))
            .density(density as f32)
            .friction(params.friction as f32)
            .restitution(params.restitution as f32);
        world.insert_collider(collider, Some(handle));
        handles.push(handle);
    }
    (world, handles)
}

/// Steps until every body is asleep or quiet for `rest_consecutive_steps` steps, or no body
/// moved more than `rest_window_motion_m` over the last `rest_window_steps` steps (a body's
/// motion: the largest displacement of a corner of its part's bounding box, `parts[i]` being
/// body `i`'s); the step count on success, `None` at the cap.
pub(crate) fn run_until_rest(
    world: &mut PhysicsWorld,
    handles: &[RigidBodyHandle],
    params: &DropParams,
    parts: &[&PartModel],
) -> Option<usize> {
    let mut window_start = read_poses(world, handles);
    let lin = units(params.rest_linear_velocity_m_s);
    let ang = params.rest_angular_velocity_rad_s as f32;
    let mut quiet = 0usize;
    set_damping(world, handles, params.linear_damping, params.angular_damping);
    for step in 1..=params.max_steps {
        if step == params.rest_damping_after_steps {
            set_damping(world, handles, params.rest_linear_damping, params.rest_angular_damping);
        }
        world.step();
        let all_quiet = handles.iter().all(|&h| {
            world.bodies.get(h).is_none_or(|b| {
                b.is_sleeping() || (b.linvel().length() < lin && b.angvel().length() < ang)
            })
        });
        quiet = if all_quiet { quiet + 1 } else { 0 };
        if quiet >= params.rest_consecutive_steps {
            return Some(step);
        }
        if step % params.rest_window_steps == 0 {
            let now = read_poses(world, handles);
            let motion = window_start
                .iter()
                .zip(&now)
                .zip(parts)
                .flat_map(|((a, b), part)| {
                    part.box_corners.iter().map(move |c| (a * c - b * c).norm())
                })
                .fold(0.0_f64, f64::max);
            if motion < params.rest_window_motion_m {
                return Some(step);
            }
            window_start = now;
        }
    }
    None
}

/// Sets the damping of every listed body.
fn set_damping(world: &mut PhysicsWorld, handles: &[RigidBodyHandle], linear: f64, angular: f64) {
    for &h in handles {
        if let Some(b) = world.bodies.get_mut(h) {
            b.set_linear_damping(linear as f32);
            b.set_angular_damping(angular as f32);
        }
    }
}

/// Poses of the listed bodies, metres.
pub(crate) fn read_poses(world: &PhysicsWorld, handles: &[RigidBodyHandle]) -> Vec<Isometry3<f64>> {
    handles.iter().filter_map(|&h| world.bodies.get(h).map(|b| from_pose(b.position()))).collect()
}

/// Deepest contact reported by rapier's narrow phase (hull compounds), metres (≥ 0).
pub(crate) fn max_contact_depth_m(world: &PhysicsWorld) -> f64 {
    world
        .contact_pairs()
        .flat_map(|pair| pair.manifolds().iter())
        .flat_map(|m| m.points.iter())
        .map(|c| metres(-c.dist))
        .fold(0.0_f64, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn pose_conversion_round_trips() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let iso = Isometry3::from_parts(
            Translation3::new(0.1, -0.2, 0.3),
            super::super::random_rotation(&mut rng),
        );
        let back = from_pose(&to_pose(&iso));
        assert!((back.translation.vector - iso.translation.vector).norm() < 1e-6);
        assert!(back.rotation.angle_to(&iso.rotation) < 1e-5);
        assert!((f64::from(to_pose(&iso).translation.x) - 10.0).abs() < 1e-5, "centimetres");
    }
}
