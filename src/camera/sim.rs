//! The simulated camera, glint's embedded default: streams freshly dropped totes of one part
//! (physics drop, metal shading, D415-like LC depth; [`crate::sim::scene`]) at a set interval,
//! so the appliance runs end to end on any machine. Each frame is a new seeded drop.

use std::time::{Duration, Instant};

use super::{
    Camera, CameraError, CameraIntrinsics, CameraState, DeviceInfo, Extrinsics, Frame,
    StreamIntrinsics,
};
use crate::geometry::mesh::TriMesh;
use crate::sim::scene::{SceneGenerator, SceneParams};

/// Default interval between simulated frames (a new tote each time).
pub const DEFAULT_SIM_FRAME_INTERVAL: Duration = Duration::from_millis(1000);
/// Depth scale reported by the simulated camera, metres per unit (D4xx default, 1 mm).
const SIM_DEPTH_SCALE_M: f32 = 0.001;

/// Parameters of the simulated camera.
#[derive(Debug, Clone)]
pub struct SimCameraParams {
    /// Scene generation.
    pub scene: SceneParams,
    /// Interval between frames.
    pub frame_interval: Duration,
    /// Seed of the first frame; frame `n` uses `seed + n`.
    pub seed: u64,
}

impl Default for SimCameraParams {
    fn default() -> Self {
        Self { scene: SceneParams::default(), frame_interval: DEFAULT_SIM_FRAME_INTERVAL, seed: 0 }
    }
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
}

impl std::fmt::Debug for SimCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimCamera").field("part", &self.name).field("state", &self.state).finish()
    }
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
        }
    }

    fn refuse(&self, operation: &'static str) -> CameraError {
        CameraError::InvalidState { operation, state: self.state }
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
        let seed = self.params.seed.wrapping_add(self.counter);
        let Some(generator) = self.generator.as_mut() else {
            return Err(self.refuse("read a frame"));
        };
        let frame = generator
            .generate(&self.params.scene, seed)
            .map_err(|e| CameraError::protocol(format!("simulating tote {seed}"), e))?;
        self.last = Some(Instant::now());
        let s = StreamIntrinsics::undistorted(frame.intrinsics);
        let out = Frame {
            rgb: frame.rgb,
            depth_m: frame.depth_lc_m,
            depth_aligned_to_color: None,
            color_intrinsics: s,
            depth_intrinsics: s,
            device_timestamp_us: self
                .counter
                .saturating_mul(self.params.frame_interval.as_micros() as u64),
            frame_counter: self.counter,
        };
        self.counter += 1;
        Ok(Some(out))
    }

    fn stop(&mut self) -> Result<(), CameraError> {
        if self.state == CameraState::Streaming {
            self.state = CameraState::Opened;
        }
        Ok(())
    }

    fn state(&self) -> CameraState {
        self.state
    }

    fn device_info(&self) -> Result<&DeviceInfo, CameraError> {
        Ok(&self.info)
    }

    fn intrinsics(&self) -> Result<&CameraIntrinsics, CameraError> {
        self.intrinsics.as_ref().ok_or_else(|| self.refuse("report intrinsics"))
    }

    fn depth_scale(&self) -> Result<f32, CameraError> {
        Ok(SIM_DEPTH_SCALE_M)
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
