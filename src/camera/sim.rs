//! The simulated camera, glint's embedded default: streams simulated totes of one part
//! (physics drop, metal shading, D415-like LC depth; [`crate::sim::scene`]) at a set interval,
//! so the appliance runs end to end on any machine.
//!
//! With [`SimToteMode::Persistent`] (the default) the camera watches one tote: every frame
//! shows it, and [`PickableCamera::pick`] removes the picked instance and lets the rest re-settle
//! ([`settle_after_pick`]), so the next frames show the tote after the pick — the incremental
//! loop of the paper (re-estimate after every pick) without a robot. One rendering is made per
//! tote state (seeded by the tote seed and the number of picks), so the stream is
//! deterministic for a seed. [`SimToteMode::FreshEachFrame`] drops a new tote for every frame
//! (frame `n` uses seed `seed + n`) and cannot pick.

use std::time::{Duration, Instant};

use nalgebra::Isometry3;

use super::pick::{PickOutcome, PickRefusal, PickRequest, PickSettle, PickTarget, PickableCamera};
use super::{
    Camera, CameraError, CameraIntrinsics, CameraState, DeviceInfo, Extrinsics, Frame,
    StreamIntrinsics,
};
use crate::geometry::mesh::TriMesh;
use crate::sim::cell::{cell_scene_params, working_distances_m, CellLayout};
use crate::sim::drop::DropState;
use crate::sim::scene::{SceneGenerator, SceneParams, SimFrame};
use crate::sim::sequence::{pick_and_resettle, pick_noise_seed};

/// Default interval between simulated frames.
pub const DEFAULT_SIM_FRAME_INTERVAL: Duration = Duration::from_millis(1000);
/// Depth scale reported by the simulated camera, metres per unit (D4xx default, 1 mm).
const SIM_DEPTH_SCALE_M: f32 = 0.001;
// Noise seed of a tote state: `crate::sim::sequence::pick_noise_seed` (shared with the
// pick-sequence datasets, so both show the same images for the same picks). Consecutive totes
// (refills) use seeds `seed`, `seed + 1`, ….

/// What a frame of the simulated camera shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SimToteMode {
    /// One tote that changes only through picks (and a refill once empty, if enabled).
    #[default]
    Persistent,
    /// A freshly dropped tote every frame (no picks).
    FreshEachFrame,
}

/// Parameters of the simulated camera.
#[derive(Debug, Clone)]
pub struct SimCameraParams {
    /// Scene generation.
    pub scene: SceneParams,
    /// Interval between frames.
    pub frame_interval: Duration,
    /// Seed of the first tote (persistent) or frame (fresh each frame).
    pub seed: u64,
    /// What the frames show.
    pub tote_mode: SimToteMode,
    /// Persistent mode: drop a fresh tote (next seed) when a pick empties it; otherwise the
    /// empty tote stays and later picks are refused with [`PickRefusal::EmptyTote`].
    pub refill_when_empty: bool,
}

impl Default for SimCameraParams {
    fn default() -> Self {
        Self {
            scene: SceneParams::default(),
            frame_interval: DEFAULT_SIM_FRAME_INTERVAL,
            seed: 0,
            tote_mode: SimToteMode::Persistent,
            refill_when_empty: true,
        }
    }
}

impl SimCameraParams {
    /// The defaults with the scene of a bin cell of `layout` for a part of diameter
    /// `part_diameter_m` ([`crate::sim::cell`]; `glint serve --camera sim` uses the pile).
    pub fn cell(layout: CellLayout, part_diameter_m: f64) -> Self {
        Self { scene: cell_scene_params(layout, part_diameter_m), ..Self::default() }
    }

    /// Nearest and farthest camera-to-part distance of these totes, metres (what LINE-2D
    /// templates must cover), for a cell of `layout` and a part of `part_diameter_m`.
    pub fn working_distances_m(&self, layout: CellLayout, part_diameter_m: f64) -> (f64, f64) {
        working_distances_m(&self.scene, part_diameter_m, layout)
    }
}

/// The tote a persistent camera watches.
struct LiveTote {
    /// The physics state.
    drop: DropState,
    /// Its drop seed (also the camera placement seed).
    seed: u64,
    /// Picks taken from it.
    picks: u64,
    /// The rendering of the current state (dropped after each pick).
    frame: Option<SimFrame>,
}

/// A [`Camera`] that renders simulated totes.
pub struct SimCamera {
    mesh: TriMesh,
    name: String,
    params: SimCameraParams,
    generator: Option<SceneGenerator>,
    state: CameraState,
    info: DeviceInfo,
    intrinsics: Option<CameraIntrinsics>,
    counter: u64,
    last: Option<Instant>,
    tote: Option<LiveTote>,
    totes_dropped: u64,
}

impl std::fmt::Debug for SimCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimCamera").field("part", &self.name).field("state", &self.state).finish()
    }
}

fn to_frame(frame: &SimFrame, counter: u64, interval: Duration) -> Frame {
    let s = StreamIntrinsics::undistorted(frame.intrinsics);
    Frame {
        rgb: frame.rgb.clone(),
        depth_m: frame.depth_lc_m.clone(),
        depth_aligned_to_color: None,
        color_intrinsics: s,
        depth_intrinsics: s,
        device_timestamp_us: counter.saturating_mul(interval.as_micros() as u64),
        frame_counter: counter,
        instance_masks: Some(std::sync::Arc::new(frame.pred_ids.clone())),
    }
}

fn translation(p: &Isometry3<f64>) -> [f64; 3] {
    let t = p.translation.vector;
    [t.x, t.y, t.z]
}

impl SimCamera {
    /// A simulated camera over totes of `mesh` (metres), named `part_name` in its device info.
    pub fn new(mesh: TriMesh, part_name: &str, params: SimCameraParams) -> Self {
        let info = DeviceInfo {
            name: format!("glint simulated tote ({part_name})"),
            product_id: 0,
            serial: format!("sim-{}", params.seed),
            firmware: env!("CARGO_PKG_VERSION").to_string(),
            location: "sim".to_string(),
        };
        Self {
            mesh,
            name: part_name.to_string(),
            params,
            generator: None,
            state: CameraState::Idle,
            info,
            intrinsics: None,
            counter: 0,
            last: None,
            tote: None,
            totes_dropped: 0,
        }
    }

    fn refuse(&self, operation: &'static str) -> CameraError {
        CameraError::InvalidState { operation, state: self.state }
    }

    /// The persistent tote, dropped on first use.
    fn live_tote(&mut self) -> Result<&mut LiveTote, CameraError> {
        if self.tote.is_none() {
            let generator = self.generator.as_ref().ok_or_else(|| self.refuse("drop a tote"))?;
            let seed = self.params.seed.wrapping_add(self.totes_dropped);
            let drop = generator
                .drop_tote(&self.params.scene, seed)
                .map_err(|e| CameraError::protocol(format!("dropping simulated tote {seed}"), e))?;
            self.totes_dropped += 1;
            self.tote = Some(LiveTote { drop, seed, picks: 0, frame: None });
        }
        self.tote
            .as_mut()
            .ok_or(CameraError::InvalidState { operation: "drop a tote", state: CameraState::Idle })
    }

    /// Ground-truth poses (camera frame) of the instances in the watched tote, in the order
    /// [`PickTarget::SimInstance`] indexes them. Drops the tote if none is live yet.
    ///
    /// # Errors
    /// Not opened, [`SimToteMode::FreshEachFrame`], or the drop failed.
    pub fn ground_truth(&mut self) -> Result<Vec<Isometry3<f64>>, CameraError> {
        self.require_persistent()?;
        let scene_params = self.params.scene.clone();
        let tote = self.live_tote()?;
        let cam = SceneGenerator::camera(&scene_params, tote.seed);
        Ok(tote.drop.scene().world_t_obj.iter().map(|p| cam.cam_t_world * p).collect())
    }

    fn require_persistent(&self) -> Result<(), CameraError> {
        match self.params.tote_mode {
            SimToteMode::Persistent => Ok(()),
            SimToteMode::FreshEachFrame => Err(CameraError::Unsupported(
                "picks on a sim camera that drops a fresh tote every frame".into(),
            )),
        }
    }

    /// The next frame's simulation (no pacing).
    fn simulate(&mut self) -> Result<Frame, CameraError> {
        let (counter, interval) = (self.counter, self.params.frame_interval);
        let frame = match self.params.tote_mode {
            SimToteMode::FreshEachFrame => {
                let seed = self.params.seed.wrapping_add(counter);
                let params = &self.params.scene;
                let generator = self.generator.as_mut().ok_or(CameraError::InvalidState {
                    operation: "read a frame",
                    state: CameraState::Idle,
                })?;
                let f = generator
                    .generate(params, seed)
                    .map_err(|e| CameraError::protocol(format!("simulating tote {seed}"), e))?;
                to_frame(&f, counter, interval)
            }
            SimToteMode::Persistent => {
                self.live_tote()?;
                let (Some(tote), Some(generator)) = (self.tote.as_mut(), self.generator.as_mut())
                else {
                    return Err(CameraError::InvalidState {
                        operation: "read a frame",
                        state: CameraState::Idle,
                    });
                };
                if tote.frame.is_none() {
                    let noise = pick_noise_seed(tote.seed, tote.picks);
                    let f = generator
                        .render(&self.params.scene, tote.drop.scene(), tote.seed, noise)
                        .map_err(|e| {
                            CameraError::protocol(
                                format!("rendering simulated tote {}", tote.seed),
                                e,
                            )
                        })?;
                    tote.frame = Some(f);
                }
                match &tote.frame {
                    Some(f) => to_frame(f, counter, interval),
                    None => return Err(self.refuse("read a frame")),
                }
            }
        };
        self.counter += 1;
        Ok(frame)
    }
}

impl Camera for SimCamera {
    fn open(&mut self) -> Result<(), CameraError> {
        let generator = SceneGenerator::new(&self.mesh, &self.params.scene)
            .map_err(|e| CameraError::protocol("preparing the simulated part", e))?;
        let k = crate::geometry::pinhole::Intrinsics::d415_color_1280x720();
        let s = StreamIntrinsics::undistorted(k);
        self.intrinsics =
            Some(CameraIntrinsics { color: s, depth: s, color_t_depth: Extrinsics::identity() });
        self.generator = Some(generator);
        self.state = CameraState::Opened;
        Ok(())
    }

    fn start(&mut self) -> Result<(), CameraError> {
        if self.generator.is_none() {
            return Err(self.refuse("start"));
        }
        self.state = CameraState::Streaming;
        Ok(())
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Option<Frame>, CameraError> {
        if self.state != CameraState::Streaming {
            return Err(self.refuse("read a frame"));
        }
        if let Some(last) = self.last {
            let due = last + self.params.frame_interval;
            let now = Instant::now();
            if due > now {
                let wait = due - now;
                if wait > timeout {
                    std::thread::sleep(timeout);
                    return Ok(None);
                }
                std::thread::sleep(wait);
            }
        }
        let frame = self.simulate()?;
        self.last = Some(Instant::now());
        Ok(Some(frame))
    }

    crate::camera::camera_state_methods!();

    fn device_info(&self) -> Result<&DeviceInfo, CameraError> {
        Ok(&self.info)
    }

    fn intrinsics(&self) -> Result<&CameraIntrinsics, CameraError> {
        self.intrinsics.as_ref().ok_or_else(|| self.refuse("report intrinsics"))
    }

    fn depth_scale(&self) -> Result<f32, CameraError> {
        Ok(SIM_DEPTH_SCALE_M)
    }

    fn as_pickable(&mut self) -> Option<&mut dyn PickableCamera> {
        Some(self)
    }
}

impl PickableCamera for SimCamera {
    /// Removes the instance the request names (nearest ground-truth origin within the
    /// tolerance, or the explicit index), re-settles the rest (deterministic for the seed)
    /// and invalidates the rendering, so the next frame shows the tote after the pick.
    fn pick(&mut self, request: &PickRequest) -> Result<PickOutcome, CameraError> {
        self.require_persistent()?;
        if self.generator.is_none() {
            return Err(self.refuse("pick"));
        }
        let before = self.ground_truth()?;
        if before.is_empty() {
            return Err(PickRefusal::EmptyTote.into());
        }
        let (index, match_distance_m) = match request.target {
            PickTarget::SimInstance { index } => {
                if index >= before.len() {
                    let count = before.len();
                    return Err(PickRefusal::InstanceIndex { index, count }.into());
                }
                (index, 0.0)
            }
            PickTarget::CameraPosition { cam_t_obj_m, tolerance_m } => {
                if !cam_t_obj_m.iter().all(|v| v.is_finite()) {
                    return Err(PickRefusal::InvalidRequest("non-finite pick position").into());
                }
                if !(tolerance_m.is_finite() && tolerance_m > 0.0) {
                    return Err(PickRefusal::InvalidRequest("tolerance must be positive").into());
                }
                let at = nalgebra::Vector3::from(cam_t_obj_m);
                let (i, d) = before
                    .iter()
                    .map(|p| (p.translation.vector - at).norm())
                    .enumerate()
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .ok_or(PickRefusal::EmptyTote)?;
                if d > tolerance_m {
                    return Err(PickRefusal::NoInstanceNear { nearest_m: d, tolerance_m }.into());
                }
                (i, d)
            }
        };
        let started = Instant::now();
        let tote = self.live_tote()?;
        let resettle = pick_and_resettle(&mut tote.drop, index)
            .map_err(|e| CameraError::protocol(format!("re-settling after picking {index}"), e))?;
        let report = &resettle.report;
        tote.picks += 1;
        tote.frame = None;
        let elapsed_s = started.elapsed().as_secs_f64();
        let max_displacement_m = resettle.max_translation_m();
        let instances_after = resettle.motion.len();
        let refilled = instances_after == 0 && self.params.refill_when_empty;
        if refilled {
            self.tote = None;
        }
        Ok(PickOutcome {
            removed_index: index,
            removed_cam_t_obj_m: before.get(index).map(translation).unwrap_or_default(),
            match_distance_m,
            instances_before: before.len(),
            instances_after,
            settle: PickSettle {
                steps: report.steps,
                at_rest: report.at_rest,
                max_displacement_m,
                max_mesh_penetration_m: report.max_mesh_penetration_m,
                elapsed_s,
            },
            refilled,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_simulated_totes() {
        let part = crate::parts::by_name("zigzag").unwrap();
        let params = SimCameraParams {
            frame_interval: Duration::from_millis(1),
            tote_mode: SimToteMode::FreshEachFrame,
            ..SimCameraParams::default()
        };
        let mut cam = SimCamera::new(part.mesh, "zigzag", params);
        assert!(cam.start().is_err());
        cam.open().unwrap();
        cam.start().unwrap();
        let f = cam.next_frame(Duration::from_secs(30)).unwrap().unwrap();
        assert_eq!(f.rgb.len(), 1280 * 720 * 3);
        assert_eq!(f.depth_m.len(), 1280 * 720);
        assert!(f.depth_m.contains(&0.0) && f.depth_m.iter().any(|&d| d > 0.0));
        assert_eq!(f.frame_counter, 0);
        let g = cam.next_frame(Duration::from_secs(30)).unwrap().unwrap();
        assert_eq!(g.frame_counter, 1);
        assert_ne!(f.rgb, g.rgb, "each frame is a new drop");
        cam.stop().unwrap();
        assert_eq!(cam.state(), CameraState::Opened);
    }
}
