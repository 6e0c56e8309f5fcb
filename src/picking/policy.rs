//! The next-pick policy (issue 15 item 3), in this order for every posed instance:
//!
//! 1. **score** finite and at least [`PickPolicy::min_score`], else `low_score`;
//! 2. **uncertainty** (the SaL-BGMM spread, paper Eq. 6–11): rotation σ at most
//!    [`PickPolicy::max_rotation_sigma_rad`] and translation σ at most
//!    [`PickPolicy::max_translation_sigma_m`], else `uncertain`;
//! 3. **visible fraction** at least [`PickPolicy::min_visible_fraction`] (when given), else
//!    `occluded`;
//! 4. not **doubtful** (a grasp failed on it last time: [`PoseResults::doubtful`]), else
//!    `doubtful`;
//! 5. origin **inside the bin box** ([`PickPolicy::bin_box`], base frame), else `outside_bin`
//!    (such poses are never offered);
//! 6. a **grasp** of the part ([`PartGeometry::obj_t_grasps`], or the configured override)
//!    whose approach axis is within [`PickPolicy::max_approach_tilt_rad`] of straight down,
//!    else `approach_tilted`, and whose gripper cylinder ([`super::Gripper`]) clears the tote walls
//!    (`approach_hits_wall`) and the other instances' voxels (`approach_hits_neighbour`).
//!    Of the grasps that pass, the least tilted is used.
//!
//! Survivors are ranked by score; scores within [`PickPolicy::score_tie`] go to the topmost
//! part (largest base-frame z of its origin: nothing lies on it); the others count as
//! `outranked`. Every rejection is counted per reason and returned with the pick or with [`PickingError::NothingPickable`].

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Point3, Vector3};
use serde::Serialize;

use super::approach::{BinBox, Blocked};
use super::{PickPolicy, PickingError};
use crate::results::{ObjectPose, PoseResults};

/// Why an instance was not chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RejectReason {
    /// Score below the minimum, or not finite.
    LowScore,
    /// Pose spread above a limit.
    Uncertain,
    /// Visible fraction below the minimum.
    Occluded,
    /// A grasp failed on this instance in the previous run.
    Doubtful,
    /// Origin outside the bin box.
    OutsideBin,
    /// No grasp's approach axis is close enough to vertical.
    ApproachTilted,
    /// The gripper would hit a tote wall.
    ApproachHitsWall,
    /// The gripper would hit another posed instance.
    ApproachHitsNeighbour,
    /// Pickable, but another instance ranked higher.
    Outranked,
}

/// Counts of rejected instances per reason.
pub type Rejections = BTreeMap<RejectReason, usize>;

/// What the policy knows of a part: its grasps and its voxels (model frame).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PartGeometry {
    /// Grasp poses `obj_t_grasp` (the gripper approaches along each grasp's +z).
    pub obj_t_grasps: Vec<Isometry3<f64>>,
    /// Occupied voxel centres of the model, metres.
    pub voxels_obj_m: Vec<Point3<f64>>,
}

/// Part geometry by BOP object id.
pub type PartLibrary = BTreeMap<u32, PartGeometry>;

/// The instance chosen and the grasp used.
#[derive(Debug, Clone, PartialEq)]
pub struct Chosen {
    /// Index into the results.
    pub instance: u32,
    /// `obj_t_grasp` used.
    pub obj_t_grasp: Isometry3<f64>,
    /// Counts of the others' rejections.
    pub rejected: Rejections,
}

/// Base-frame "down": the direction the gripper moves in to reach a part below it.
fn down() -> Vector3<f64> {
    -Vector3::z()
}

impl PickPolicy {
    /// The grasps to try for part `obj_id`: a configured override wins, else the library's,
    /// else [`PickPolicy::default_obj_t_grasp`].
    fn grasps_of(&self, obj_id: u32, library: &PartLibrary) -> Vec<Isometry3<f64>> {
        if let Some((_, t)) = self.obj_t_grasp_by_obj.iter().find(|(id, _)| *id == obj_id) {
            return vec![*t];
        }
        match library.get(&obj_id) {
            Some(g) if !g.obj_t_grasps.is_empty() => g.obj_t_grasps.clone(),
            _ => vec![self.default_obj_t_grasp],
        }
    }

    fn filter(&self, i: usize, o: &ObjectPose, results: &PoseResults) -> Option<RejectReason> {
        if !(o.score.is_finite() && o.score >= self.min_score) {
            return Some(RejectReason::LowScore);
        }
        if o.uncertainty.is_some_and(|u| {
            !(u.rotation_sigma_rad <= self.max_rotation_sigma_rad
                && u.translation_sigma_m <= self.max_translation_sigma_m)
        }) {
            return Some(RejectReason::Uncertain);
        }
        if o.visib_fract.is_some_and(|v| v < self.min_visible_fraction) {
            return Some(RejectReason::Occluded);
        }
        if results.doubtful.iter().any(|&d| d as usize == i) {
            return Some(RejectReason::Doubtful);
        }
        let origin = self.base_t_obj(o) * Point3::origin();
        if self.bin_box.as_ref().is_some_and(|b| !b.contains(&origin)) {
            return Some(RejectReason::OutsideBin);
        }
        None
    }

    /// The least tilted grasp of `o` that the gripper can reach, or why none.
    fn reachable_grasp(
        &self,
        o: &ObjectPose,
        library: &PartLibrary,
        obstacles: &[Point3<f64>],
    ) -> Result<Isometry3<f64>, RejectReason> {
        let base_t_obj = self.base_t_obj(o);
        let mut grasps: Vec<(f64, Isometry3<f64>)> = self
            .grasps_of(o.obj_id, library)
            .into_iter()
            .map(|g| {
                let approach = (base_t_obj * g).rotation * Vector3::z();
                (approach.angle(&down()), g)
            })
            .collect();
        grasps.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut worst = RejectReason::ApproachTilted;
        for (tilt, g) in grasps {
            if tilt > self.max_approach_tilt_rad {
                continue;
            }
            let base_t_grasp = base_t_obj * g;
            let approach = base_t_grasp.rotation * Vector3::z();
            let at = base_t_grasp * Point3::origin();
            match self.gripper.check(&at, &approach, self.bin_box.as_ref(), obstacles) {
                Ok(()) => return Ok(g),
                Err(Blocked::Wall) => worst = worst.max(RejectReason::ApproachHitsWall),
                Err(Blocked::Neighbour) => worst = RejectReason::ApproachHitsNeighbour,
            }
        }
        Err(worst)
    }

    /// Base-frame voxels of every posed instance but `skip`.
    fn obstacles(
        &self,
        results: &PoseResults,
        library: &PartLibrary,
        skip: usize,
    ) -> Vec<Point3<f64>> {
        let mut out = Vec::new();
        for (_, o) in results.objects.iter().enumerate().filter(|(j, _)| *j != skip) {
            if let Some(g) = library.get(&o.obj_id) {
                let t = self.base_t_obj(o);
                out.extend(g.voxels_obj_m.iter().map(|p| t * p));
            }
        }
        out
    }

    /// Every instance's verdict before ranking: the grasp it would be picked with, or why it
    /// cannot be picked (module docs: rules 1–6, in order).
    fn assess(
        &self,
        results: &PoseResults,
        library: &PartLibrary,
    ) -> Vec<Result<Isometry3<f64>, RejectReason>> {
        results
            .objects
            .iter()
            .enumerate()
            .map(|(i, o)| match self.filter(i, o, results) {
                Some(r) => Err(r),
                None => self.reachable_grasp(o, library, &self.obstacles(results, library, i)),
            })
            .collect()
    }

    /// The best of the pickable instances (module docs: score, then topmost).
    fn rank(&self, results: &PoseResults, admitted: &[(usize, Isometry3<f64>)]) -> Option<usize> {
        let height = |i: usize| (self.base_t_obj(&results.objects[i]) * Point3::origin()).z;
        let score = |i: usize| results.objects[i].score;
        admitted
            .iter()
            .max_by(|(a, _), (b, _)| {
                if (score(*a) - score(*b)).abs() <= self.score_tie {
                    height(*a).total_cmp(&height(*b))
                } else {
                    score(*a).total_cmp(&score(*b))
                }
            })
            .map(|(i, _)| *i)
    }

    /// Why each instance of `results` is not the next pick (`None` for the next pick itself;
    /// [`RejectReason::Outranked`] for pickable instances ranked below it), in instance order.
    pub fn verdicts(
        &self,
        results: &PoseResults,
        library: &PartLibrary,
    ) -> Vec<Option<RejectReason>> {
        let assessed = self.assess(results, library);
        let admitted: Vec<(usize, Isometry3<f64>)> =
            assessed.iter().enumerate().filter_map(|(i, v)| v.ok().map(|g| (i, g))).collect();
        let best = self.rank(results, &admitted);
        assessed
            .iter()
            .enumerate()
            .map(|(i, v)| match v {
                Err(r) => Some(*r),
                Ok(_) if Some(i) == best => None,
                Ok(_) => Some(RejectReason::Outranked),
            })
            .collect()
    }

    /// Chooses the next pick among `results` (module docs: the rule and its order).
    ///
    /// # Errors
    /// [`PickingError::NothingPickable`] with the counts per reason.
    pub fn choose(
        &self,
        results: &PoseResults,
        library: &PartLibrary,
    ) -> Result<Chosen, PickingError> {
        let mut rejected = Rejections::new();
        let mut admitted: Vec<(usize, Isometry3<f64>)> = Vec::new();
        for (i, verdict) in self.assess(results, library).into_iter().enumerate() {
            match verdict {
                Ok(g) => admitted.push((i, g)),
                Err(r) => *rejected.entry(r).or_default() += 1,
            }
        }
        let poses = results.objects.len();
        let best = self.rank(results, &admitted);
        let Some(&(instance, obj_t_grasp)) = admitted.iter().find(|(i, _)| Some(*i) == best) else {
            return Err(PickingError::NothingPickable { poses, rejected });
        };
        if admitted.len() > 1 {
            rejected.insert(RejectReason::Outranked, admitted.len() - 1);
        }
        let instance = u32::try_from(instance)
            .map_err(|_| PickingError::NothingPickable { poses, rejected: rejected.clone() })?;
        Ok(Chosen { instance, obj_t_grasp, rejected })
    }
}

/// A bin box a given margin around `points` (tests and tools), metres.
pub fn bin_around(points: &[Point3<f64>], margin_m: f64) -> Option<BinBox> {
    let first = points.first()?;
    let (mut lo, mut hi) = (*first, *first);
    for p in points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    Some(BinBox {
        min_m: [lo.x - margin_m, lo.y - margin_m, lo.z - margin_m],
        max_m: [hi.x + margin_m, hi.y + margin_m, hi.z + margin_m],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::{PoseSource, PoseUncertainty};
    use nalgebra::{Translation3, UnitQuaternion};

    /// Base frame = camera frame flipped: the camera 1 m up, looking down.
    fn policy() -> PickPolicy {
        let flip = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        PickPolicy {
            base_t_cam: Isometry3::from_parts(Translation3::new(0.0, 0.0, 1.0), flip),
            bin_box: Some(BinBox { min_m: [-0.2, -0.2, 0.0], max_m: [0.2, 0.2, 0.2] }),
            ..PickPolicy::default()
        }
    }

    fn at(x: f64, y: f64, base_z: f64, score: f64) -> ObjectPose {
        let cam = Isometry3::translation(x, -y, 1.0 - base_z);
        let mut o = ObjectPose::new(1, &cam, score, PoseSource::Mopr);
        o.uncertainty =
            Some(PoseUncertainty { rotation_sigma_rad: 0.01, translation_sigma_m: 0.001 });
        o
    }

    fn library() -> PartLibrary {
        // A 2 cm cube of voxels around the origin; grasps straight along ±z.
        let mut voxels = Vec::new();
        for i in -2..=2 {
            for j in -2..=2 {
                for k in -2..=2 {
                    voxels.push(Point3::new(f64::from(i), f64::from(j), f64::from(k)) * 0.004);
                }
            }
        }
        let flip = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let grasps =
            vec![Isometry3::identity(), Isometry3::from_parts(Translation3::identity(), flip)];
        [(1, PartGeometry { obj_t_grasps: grasps, voxels_obj_m: voxels })].into_iter().collect()
    }

    #[test]
    fn each_filter_rejects_with_its_reason_and_the_best_is_offered() {
        let p = policy();
        let mut uncertain = at(0.0, 0.1, 0.05, 0.99);
        uncertain.uncertainty =
            Some(PoseUncertainty { rotation_sigma_rad: 1.0, translation_sigma_m: 0.001 });
        let mut results = PoseResults::new(vec![
            at(0.0, 0.0, 0.05, 0.9),    // 0: the pick
            at(0.5, 0.0, 0.05, 0.95),   // 1: outside the bin box
            at(0.195, 0.0, 0.05, 0.95), // 2: the gripper hits the wall
            at(0.1, 0.1, 0.05, 0.95),   // 3: doubtful
            uncertain,                  // 4: uncertain
            at(-0.1, 0.0, 0.02, 0.95),  // 5: under 6: the gripper hits it
            at(-0.1, 0.0, 0.06, 0.5),   // 6: pickable, outranked
        ]);
        results.doubtful.push(3);
        let c = p.choose(&results, &library()).unwrap();
        assert_eq!(c.instance, 0);
        // Per instance, the same verdicts: the pick has none, the others their reason.
        use RejectReason as R;
        let want_each = [
            None,
            Some(R::OutsideBin),
            Some(R::ApproachHitsWall),
            Some(R::Doubtful),
            Some(R::Uncertain),
            Some(R::ApproachHitsNeighbour),
            Some(R::Outranked),
        ];
        assert_eq!(p.verdicts(&results, &library()), want_each);
        let want: Rejections = [
            (RejectReason::OutsideBin, 1),
            (RejectReason::ApproachHitsWall, 1),
            (RejectReason::Doubtful, 1),
            (RejectReason::Uncertain, 1),
            (RejectReason::ApproachHitsNeighbour, 1),
            (RejectReason::Outranked, 1),
        ]
        .into_iter()
        .collect();
        assert_eq!(c.rejected, want);
        // The grasp used approaches downwards.
        let approach = (p.base_t_obj(&results.objects[0]) * c.obj_t_grasp).rotation * Vector3::z();
        assert!(approach.angle(&down()) < 1e-9, "{approach:?}");
        // Without the winner and the one on top, the one below becomes pickable; doubting it
        // too leaves nothing, and the answer says why for each.
        results.objects.remove(6);
        results.objects.remove(0);
        results.doubtful = vec![2];
        assert_eq!(p.choose(&results, &library()).unwrap().instance, 4);
        results.doubtful = vec![2, 4];
        let verdicts = p.verdicts(&results, &library());
        assert_eq!(verdicts.len(), 5);
        assert!(verdicts.iter().all(Option::is_some), "{verdicts:?}");
        assert_eq!(verdicts[2], Some(RejectReason::Doubtful));
        match p.choose(&results, &library()) {
            Err(PickingError::NothingPickable { poses: 5, rejected }) => {
                assert_eq!(rejected.values().sum::<usize>(), 5, "{rejected:?}");
                assert_eq!(rejected.get(&RejectReason::Doubtful), Some(&2));
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn bin_around_encloses_the_points_with_the_margin() {
        let b =
            bin_around(&[Point3::new(0.0, 0.0, 0.0), Point3::new(0.1, 0.2, 0.3)], 0.01).unwrap();
        assert_eq!(b.min_m, [-0.01, -0.01, -0.01]);
        assert!((b.max_m[2] - 0.31).abs() < 1e-12);
        assert!(bin_around(&[], 0.01).is_none());
    }
}
