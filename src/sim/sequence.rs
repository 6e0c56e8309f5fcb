//! Pick sequences (issue #14): one tote seen again after every pick. A pick removes one part
//! and lets the others re-settle in the physics engine ([`pick_and_resettle`], the same
//! machinery the simulated camera's `pick` uses); [`PickSequenceRun`] steps a tote through `N`
//! picks and renders each state, for `glint synth --pick-sequence N` and for incremental
//! MoPR's tests.
//!
//! Seeds: the tote of sequence seed `s` is `SceneGenerator::drop_tote(s)` and its camera
//! `SceneGenerator::camera(s)`; the rendering after `k` picks uses the noise seed
//! [`pick_noise_seed`]`(s, k)`, as the simulated camera does, so image 0 is exactly
//! `SceneGenerator::generate(s)` and a simulated camera that is given the same picks shows the
//! same images. Random pick choices and camera jitter draw from their own streams of `s`.

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::camera::SimCamera as PlacedCamera;
use super::drop::{settle_after_pick, DropError, DropState, SettleReport};
use super::scene::{SceneError, SceneGenerator, SceneParams, SimFrame};

/// Noise seed of a tote state: after `k` picks from the tote of seed `t` the rendering uses
/// `t ^ (k × PICK_NOISE_SEED_STRIDE)` (an odd 64-bit constant, so every state of a tote gets
/// its own sensor noise and state 0 is the plain [`SceneGenerator::generate`] of `t`).
pub const PICK_NOISE_SEED_STRIDE: u64 = 0xD1B5_4A32_D192_ED03;

/// The noise seed of the tote of seed `tote_seed` after `picks` picks.
pub fn pick_noise_seed(tote_seed: u64, picks: u64) -> u64 {
    tote_seed ^ picks.wrapping_mul(PICK_NOISE_SEED_STRIDE)
}

/// Seed offset of the random pick choices of a sequence.
const PICK_CHOICE_SEED: u64 = 0x5049_434B_4F52_4445;
/// Seed offset of the per-image camera jitter of a sequence.
const CAMERA_JITTER_SEED: u64 = 0x4A49_5454_4552_4341;

/// Errors of a pick sequence.
#[derive(Debug, thiserror::Error)]
pub enum SequenceError {
    /// Dropping or rendering the tote.
    #[error("scene")]
    Scene(#[from] SceneError),
    /// A pick's re-settle.
    #[error("re-settling after pick {pick}")]
    Resettle {
        /// The pick (1-based).
        pick: usize,
        /// The physics error.
        #[source]
        source: DropError,
    },
    /// More picks asked for than parts in the tote.
    #[error("a sequence of {picks} picks needs at least {picks} parts; the tote of seed {seed} holds {count}")]
    TooManyPicks {
        /// Picks asked for.
        picks: usize,
        /// Parts in the tote.
        count: usize,
        /// The sequence seed.
        seed: u64,
    },
}

/// Which part a pick takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PickOrder {
    /// The part whose highest mesh point is highest (what a robot picking from the top of the
    /// pile takes first); ties go to the lower index.
    #[default]
    Top,
    /// A seeded uniform choice among the parts left.
    Random,
}

impl PickOrder {
    /// The name used in `pick_sequence.json` and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Top => "top",
            Self::Random => "random",
        }
    }
}

/// Largest per-image camera offset of [`SequenceCamera::Jitter`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraJitterParams {
    /// Largest translation of the camera centre, metres (default 5 mm).
    pub translation_max_m: f64,
    /// Largest rotation about a random axis, radians (default 0.5°).
    pub rotation_max_rad: f64,
}

impl Default for CameraJitterParams {
    fn default() -> Self {
        Self { translation_max_m: 0.005, rotation_max_rad: 0.5_f64.to_radians() }
    }
}

/// The camera over a sequence.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum SequenceCamera {
    /// One pose for every image (the default: a camera mounted over the cell).
    #[default]
    Fixed,
    /// Image 0 at the tote's camera pose, every later image offset from it by a seeded jitter
    /// within these bounds (a camera on a vibrating mount, or a robot-mounted camera
    /// returning to its viewpoint).
    Jitter(CameraJitterParams),
}

impl SequenceCamera {
    /// The name used in `pick_sequence.json`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Fixed => "fixed",
            Self::Jitter(_) => "jitter",
        }
    }
}

/// What a sequence does.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SequenceParams {
    /// Picks after the first image (`picks + 1` images).
    pub picks: usize,
    /// Which part each pick takes.
    pub order: PickOrder,
    /// The camera.
    pub camera: SequenceCamera,
}

/// How far one remaining part moved in a re-settle, world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InstanceMotion {
    /// Displacement of the model origin, metres.
    pub translation_m: f64,
    /// Angle of the relative rotation, radians.
    pub rotation_rad: f64,
}

/// One pick and the re-settle after it.
#[derive(Debug, Clone, PartialEq)]
pub struct Resettle {
    /// Index (into the instances before the pick) of the removed one.
    pub removed_index: usize,
    /// The re-settle's physics report.
    pub report: SettleReport,
    /// Motion of each remaining instance, in their order after the pick.
    pub motion: Vec<InstanceMotion>,
}

impl Resettle {
    /// Largest displacement of a remaining part's origin, metres.
    pub fn max_translation_m(&self) -> f64 {
        self.motion.iter().map(|m| m.translation_m).fold(0.0, f64::max)
    }
}

/// One pick of a [`PickSequenceRun`].
#[derive(Debug, Clone, PartialEq)]
pub struct PickStep {
    /// Stable id of the removed part.
    pub removed_inst_id: u32,
    /// Its part type (index into the generator's parts).
    pub removed_part_index: usize,
    /// The re-settle (`removed_index`: its GT index before the pick).
    pub resettle: Resettle,
}

/// Removes instance `index` and lets the rest re-settle ([`settle_after_pick`]), measuring
/// how far each remaining part moved.
///
/// # Errors
/// `index` out of range.
pub fn pick_and_resettle(state: &mut DropState, index: usize) -> Result<Resettle, DropError> {
    let before: Vec<Isometry3<f64>> = state.scene().world_t_obj.clone();
    let report = settle_after_pick(state, index)?;
    let kept = before.iter().enumerate().filter(|(i, _)| *i != index).map(|(_, p)| p);
    let motion = kept
        .zip(&state.scene().world_t_obj)
        .map(|(a, b)| InstanceMotion {
            translation_m: (b.translation.vector - a.translation.vector).norm(),
            rotation_rad: a.rotation.angle_to(&b.rotation),
        })
        .collect();
    Ok(Resettle { removed_index: index, report, motion })
}

/// The instance whose highest mesh point (world z) is highest; ties → lower index.
pub fn topmost_instance(state: &DropState) -> Option<usize> {
    let scene = state.scene();
    let parts = state.parts();
    scene
        .world_t_obj
        .iter()
        .zip(&scene.part_index)
        .map(|(pose, &k)| {
            parts.get(k).map_or(f64::MIN, |part| {
                part.mesh().vertices.iter().map(|v| (pose * v).z).fold(f64::MIN, f64::max)
            })
        })
        .enumerate()
        .fold(None, |best: Option<(usize, f64)>, (i, z)| match best {
            Some((_, bz)) if bz >= z => best,
            _ => Some((i, z)),
        })
        .map(|(i, _)| i)
}

/// A small seeded offset of `cam` within `jitter`: the camera turns by up to
/// `rotation_max_rad` about a random axis through its centre and its centre moves by up to
/// `translation_max_m` in a random direction.
pub fn jitter_camera(cam: &PlacedCamera, jitter: &CameraJitterParams, seed: u64) -> PlacedCamera {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let unit = |rng: &mut ChaCha8Rng| loop {
        let v = Vector3::new(
            rng.random_range(-1.0..=1.0),
            rng.random_range(-1.0..=1.0),
            rng.random_range(-1.0..=1.0),
        );
        let n = v.norm();
        if n > 1e-3 && n <= 1.0 {
            return Unit::new_normalize(v);
        }
    };
    let axis = unit(&mut rng);
    let angle = jitter.rotation_max_rad.abs() * rng.random::<f64>();
    let dir = unit(&mut rng);
    let shift = jitter.translation_max_m.abs() * rng.random::<f64>();
    let world_t_cam = cam.cam_t_world.inverse();
    let centre = world_t_cam.translation.vector + dir.into_inner() * shift;
    let rotation = world_t_cam.rotation * UnitQuaternion::from_axis_angle(&axis, angle);
    let moved = Isometry3::from_parts(Translation3::from(centre), rotation);
    PlacedCamera { cam_t_world: moved.inverse(), intrinsics: cam.intrinsics, height_m: centre.z }
}

/// A tote stepped through a pick sequence: [`Self::frame`] renders the current state,
/// [`Self::pick`] takes the next part. Stable instance ids: the index in image 0.
pub struct PickSequenceRun {
    state: DropState,
    seed: u64,
    params: SequenceParams,
    camera: PlacedCamera,
    inst_ids: Vec<u32>,
    picks: usize,
    choice_rng: ChaCha8Rng,
}

impl std::fmt::Debug for PickSequenceRun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PickSequenceRun")
            .field("seed", &self.seed)
            .field("picks", &self.picks)
            .field("inst_ids", &self.inst_ids)
            .finish()
    }
}

impl PickSequenceRun {
    /// Drops the tote of `seed`.
    ///
    /// # Errors
    /// The drop failed, or the tote holds fewer parts than `params.picks`.
    pub fn start(
        generator: &SceneGenerator,
        scene: &SceneParams,
        params: &SequenceParams,
        seed: u64,
    ) -> Result<Self, SequenceError> {
        let state = generator.drop_tote(scene, seed)?;
        let count = state.scene().world_t_obj.len();
        if params.picks > count {
            return Err(SequenceError::TooManyPicks { picks: params.picks, count, seed });
        }
        Ok(Self {
            state,
            seed,
            params: *params,
            camera: SceneGenerator::camera(scene, seed),
            inst_ids: (0..count as u32).collect(),
            picks: 0,
            choice_rng: ChaCha8Rng::seed_from_u64(seed ^ PICK_CHOICE_SEED),
        })
    }

    /// Stable ids of the current instances, in GT order.
    pub fn inst_ids(&self) -> &[u32] {
        &self.inst_ids
    }

    /// Picks taken so far.
    pub fn picks(&self) -> usize {
        self.picks
    }

    /// The physics state (current poses, part types).
    pub fn state(&self) -> &DropState {
        &self.state
    }

    /// The camera of the current image.
    pub fn camera(&self) -> PlacedCamera {
        match self.params.camera {
            SequenceCamera::Jitter(j) if self.picks > 0 => {
                let stream = (self.seed ^ CAMERA_JITTER_SEED).wrapping_add(self.picks as u64);
                jitter_camera(&self.camera, &j, stream)
            }
            _ => self.camera.clone(),
        }
    }

    /// Renders the current state (image `picks()`).
    ///
    /// # Errors
    /// Any imaging stage's error.
    pub fn frame(
        &self,
        generator: &mut SceneGenerator,
        scene: &SceneParams,
    ) -> Result<SimFrame, SequenceError> {
        let noise = pick_noise_seed(self.seed, self.picks as u64);
        Ok(generator.render_with_camera(scene, self.state.scene(), &self.camera(), noise)?)
    }

    /// Takes the next part ([`SequenceParams::order`]) and re-settles the rest.
    ///
    /// # Errors
    /// The tote is empty, or the physics rejected the pick.
    pub fn pick(&mut self) -> Result<PickStep, SequenceError> {
        let count = self.inst_ids.len();
        let pick = self.picks + 1;
        let index = match self.params.order {
            PickOrder::Top => topmost_instance(&self.state),
            PickOrder::Random => (count > 0).then(|| self.choice_rng.random_range(0..count)),
        }
        .ok_or(SequenceError::Resettle {
            pick,
            source: DropError::PickIndex { index: 0, count },
        })?;
        let removed_part_index = self.state.scene().part_index.get(index).copied().unwrap_or(0);
        let resettle = pick_and_resettle(&mut self.state, index)
            .map_err(|source| SequenceError::Resettle { pick, source })?;
        let removed_inst_id = self.inst_ids.remove(index);
        self.picks = pick;
        Ok(PickStep { removed_inst_id, removed_part_index, resettle })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::drop::DropParams;

    fn box_generator() -> (SceneGenerator, SceneParams) {
        let mesh = crate::geometry::primitives::cuboid(0.05, 0.02, 0.012);
        let mut params = SceneParams::default();
        params.drop = DropParams { instance_count_min: 6, instance_count_max: 6, ..params.drop };
        (SceneGenerator::new(&mesh, &params).unwrap(), params)
    }

    #[test]
    fn noise_seed_of_the_first_image_is_the_tote_seed() {
        assert_eq!(pick_noise_seed(77, 0), 77);
        assert_ne!(pick_noise_seed(77, 1), pick_noise_seed(77, 2));
    }

    #[test]
    fn camera_jitter_stays_within_its_bounds() {
        let cam = place_camera_for_test();
        let j = CameraJitterParams::default();
        let mut moved_any = false;
        for seed in 0..20 {
            let c = jitter_camera(&cam, &j, seed);
            let (a, b) = (cam.cam_t_world.inverse(), c.cam_t_world.inverse());
            let shift = (a.translation.vector - b.translation.vector).norm();
            let turn = a.rotation.angle_to(&b.rotation);
            assert!(shift <= j.translation_max_m + 1e-12 && turn <= j.rotation_max_rad + 1e-12);
            moved_any |= shift > 1e-4;
            assert_eq!(c.intrinsics, cam.intrinsics);
        }
        assert!(moved_any);
        assert_eq!(jitter_camera(&cam, &j, 3), jitter_camera(&cam, &j, 3));
    }

    fn place_camera_for_test() -> PlacedCamera {
        SceneGenerator::camera(&SceneParams::default(), 5)
    }

    #[test]
    fn top_picks_take_the_highest_part_and_keep_stable_ids() {
        let (generator, params) = box_generator();
        let seq = SequenceParams { picks: 3, ..SequenceParams::default() };
        let mut run = PickSequenceRun::start(&generator, &params, &seq, 8).unwrap();
        assert_eq!(run.inst_ids(), &[0, 1, 2, 3, 4, 5]);
        let mut ids = run.inst_ids().to_vec();
        for _ in 0..3 {
            let top = topmost_instance(run.state()).unwrap();
            let tops: Vec<f64> = run
                .state()
                .scene()
                .world_t_obj
                .iter()
                .map(|p| {
                    let mesh = run.state().parts()[0].mesh();
                    mesh.vertices.iter().map(|v| (p * v).z).fold(f64::MIN, f64::max)
                })
                .collect();
            assert!(tops.iter().all(|&z| z <= tops[top]));
            let step = run.pick().unwrap();
            assert_eq!(step.removed_inst_id, ids.remove(top));
            assert_eq!(step.resettle.removed_index, top);
            assert_eq!(run.inst_ids(), ids.as_slice());
            assert_eq!(step.resettle.motion.len(), ids.len());
            assert!(step.resettle.report.at_rest);
        }
        assert_eq!(run.picks(), 3);
        let too_many = SequenceParams { picks: 7, ..seq };
        assert!(matches!(
            PickSequenceRun::start(&generator, &params, &too_many, 8),
            Err(SequenceError::TooManyPicks { picks: 7, count: 6, .. })
        ));
    }

    #[test]
    fn random_picks_are_seeded() {
        let (generator, params) = box_generator();
        let seq = SequenceParams { picks: 2, order: PickOrder::Random, ..Default::default() };
        let removed = |seed| {
            let mut run = PickSequenceRun::start(&generator, &params, &seq, seed).unwrap();
            (0..2).map(|_| run.pick().unwrap().removed_inst_id).collect::<Vec<_>>()
        };
        assert_eq!(removed(4), removed(4));
    }
}
