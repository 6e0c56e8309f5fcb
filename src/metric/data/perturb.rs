//! The perturbations Tⁱ of T⁰ (paper §III-C: "a random perturbation applied to T⁰ within the
//! crop range", range set by ẽ = 2.5).
//!
//! # Our reading of ẽ
//! The paper gives ẽ = 2.5 without its unit. We read it as the perturbation range in units of
//! the BOP correctness threshold 0.1·d (d = model diameter): a translation of up to
//! ẽ·0.1·d (13 mm for the 52 mm zigzag bracket) and a rotation of up to the angle that moves
//! a point at radius d/2 by the same distance, ẽ·0.1·d / (d/2) = ẽ·0.2 rad (28.6°). So the
//! samples reach 2.5× the error at which a pose stops counting as correct, and both the
//! "correct" side (ADD-S < 0.1·d, the triplet baseline's positives) and the clearly wrong side
//! are populated; with a perturbation of at most 0.25·d a perturbed object stays inside a
//! window of S ≈ 800·d + 50 px. Magnitudes are uniform in [0, max) and independent for the
//! rotation and the translation; axis and direction are uniform on the sphere. The rotation is
//! about the model's bounding-sphere centre (so it does not also translate the part).

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::Rng;
use rand_distr::{Distribution, UnitSphere};

use crate::eval::pose_error::DEFAULT_CORRECT_FRACTION_OF_DIAMETER;

/// The paper's ẽ.
pub const DEFAULT_E_TILDE: f64 = 2.5;

/// Largest translation and rotation of a perturbation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerturbationRange {
    /// Largest translation, metres.
    pub translation_max_m: f64,
    /// Largest rotation angle, radians.
    pub rotation_max_rad: f64,
}

impl PerturbationRange {
    /// The range of ẽ for a part of diameter `diameter_m` (see the module docs):
    /// translation ẽ·0.1·d, rotation ẽ·0.1·d / (d/2).
    pub fn from_e_tilde(e_tilde: f64, diameter_m: f64) -> Self {
        let translation_max_m = e_tilde * DEFAULT_CORRECT_FRACTION_OF_DIAMETER * diameter_m;
        Self { translation_max_m, rotation_max_rad: translation_max_m / (0.5 * diameter_m) }
    }
}

/// One rigid perturbation: a rotation about the object's centre, then a translation, both in
/// the camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Perturbation {
    /// Rotation axis (camera frame).
    pub axis: Unit<Vector3<f64>>,
    /// Rotation angle, radians.
    pub angle_rad: f64,
    /// Translation, metres (camera frame).
    pub translation_m: Vector3<f64>,
}

impl Perturbation {
    /// No motion.
    pub fn identity() -> Self {
        Self { axis: Vector3::z_axis(), angle_rad: 0.0, translation_m: Vector3::zeros() }
    }

    /// A random perturbation inside `range` (see the module docs).
    pub fn sample<R: Rng + ?Sized>(range: &PerturbationRange, rng: &mut R) -> Self {
        let axis: [f64; 3] = UnitSphere.sample(rng);
        let direction: [f64; 3] = UnitSphere.sample(rng);
        let angle_rad = range.rotation_max_rad * rng.random::<f64>();
        let distance_m = range.translation_max_m * rng.random::<f64>();
        Self {
            axis: Unit::new_normalize(Vector3::from(axis)),
            angle_rad,
            translation_m: Vector3::from(direction) * distance_m,
        }
    }

    /// `cam_t_obj` moved by this perturbation: camera-frame points `x` of the object go to
    /// `R (x − c) + c + t` with `c` the camera-frame image of `centre_model`.
    pub fn apply(&self, cam_t_obj: &Isometry3<f64>, centre_model: &Point3<f64>) -> Isometry3<f64> {
        let r = UnitQuaternion::from_axis_angle(&self.axis, self.angle_rad);
        let c = (cam_t_obj * centre_model).coords;
        let t = r * (cam_t_obj.translation.vector - c) + c + self.translation_m;
        Isometry3::from_parts(Translation3::from(t), r * cam_t_obj.rotation)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn range_follows_e_tilde_in_units_of_the_correctness_threshold() {
        let r = PerturbationRange::from_e_tilde(2.5, 0.05);
        assert!((r.translation_max_m - 0.0125).abs() < 1e-15);
        assert!((r.rotation_max_rad - 0.5).abs() < 1e-12);
    }

    #[test]
    fn samples_stay_in_range_and_are_seeded() {
        let range = PerturbationRange::from_e_tilde(2.5, 0.05);
        let mut a = ChaCha8Rng::seed_from_u64(7);
        let mut b = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..200 {
            let p = Perturbation::sample(&range, &mut a);
            assert_eq!(p, Perturbation::sample(&range, &mut b));
            assert!(p.angle_rad >= 0.0 && p.angle_rad < range.rotation_max_rad);
            assert!(p.translation_m.norm() < range.translation_max_m);
        }
    }

    #[test]
    fn rotation_is_about_the_object_centre() {
        let pose = Isometry3::translation(0.1, 0.0, 0.5);
        let centre = Point3::new(0.01, 0.0, 0.0);
        let p = Perturbation {
            axis: Vector3::y_axis(),
            angle_rad: 1.0,
            translation_m: Vector3::new(0.0, 0.002, 0.0),
        };
        let moved = p.apply(&pose, &centre);
        // The centre only translates.
        let shift = moved * centre - pose * centre;
        assert!((shift - Vector3::new(0.0, 0.002, 0.0)).norm() < 1e-12);
        let same = Perturbation::identity().apply(&pose, &centre);
        assert!((same.translation.vector - pose.translation.vector).norm() < 1e-15);
        assert_eq!(same.rotation, pose.rotation);
    }
}
