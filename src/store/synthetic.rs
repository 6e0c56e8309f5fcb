//! Deterministic synthetic scenes: content is a pure function of a seed, so a crash test (or a
//! load test) can recompute exactly what a writer committed. Not camera data.

use crate::camera::intrinsics::StreamIntrinsics;
use crate::camera::Frame;
use crate::geometry::pinhole::Intrinsics;

use super::record::NewScene;

/// Tag prefix carrying the seed: `"seed=<n>"`.
pub const SEED_TAG_PREFIX: &str = "seed=";

/// Parameters of [`synthetic_scene`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyntheticSceneParams {
    /// Image width, px (colour and depth).
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Frames per scene.
    pub frames: usize,
    /// Whether frames carry colour-registered depth.
    pub aligned_depth: bool,
}

impl Default for SyntheticSceneParams {
    /// 64×48, two frames with aligned depth: small enough for fast tests.
    fn default() -> Self {
        Self { width: 64, height: 48, frames: 2, aligned_depth: true }
    }
}

/// splitmix64: a well-mixed deterministic function of its input.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Nearest depth to the camera in the synthetic scenes, m.
const SYNTHETIC_NEAR_M: f32 = 0.3;
/// Depth step of the synthetic scenes, m (0.1 mm: exact at the default depth scale).
const SYNTHETIC_STEP_M: f32 = 1e-4;
/// Distinct depth steps (range 0.3 m .. 0.7 m).
const SYNTHETIC_STEPS: u64 = 4000;

/// The synthetic scene of `seed`: RGB bytes and depth values derived from `(seed, frame,
/// pixel)`, about one depth pixel in 16 missing, tag `"seed=<seed>"`.
pub fn synthetic_scene(seed: u64, params: &SyntheticSceneParams) -> NewScene {
    let (w, h) = (params.width, params.height);
    let n = w as usize * h as usize;
    let k = StreamIntrinsics::undistorted(Intrinsics {
        fx: f64::from(w),
        fy: f64::from(w),
        cx: f64::from(w) / 2.0 - 0.5,
        cy: f64::from(h) / 2.0 - 0.5,
        width: w,
        height: h,
    });
    let frames = (0..params.frames as u64)
        .map(|f| {
            let base = mix(seed ^ mix(f));
            let rgb = (0..3 * n as u64).map(|i| (mix(base ^ i) >> 56) as u8).collect();
            let depth = |salt: u64| -> Vec<f32> {
                (0..n as u64)
                    .map(|i| {
                        let r = mix(base ^ salt ^ (i << 20));
                        if r.is_multiple_of(16) {
                            0.0
                        } else {
                            SYNTHETIC_NEAR_M
                                + ((r >> 8) % SYNTHETIC_STEPS) as f32 * SYNTHETIC_STEP_M
                        }
                    })
                    .collect()
            };
            Frame {
                rgb,
                depth_m: depth(1),
                depth_aligned_to_color: params.aligned_depth.then(|| depth(2)),
                color_intrinsics: k,
                depth_intrinsics: k,
                device_timestamp_us: seed * 1_000_000 + f * 33_333,
                frame_counter: seed * 1000 + f,
                instance_masks: None,
            }
        })
        .collect();
    NewScene {
        created_unix_ms: Some(1_700_000_000_000 + seed),
        camera_name: "synthetic".into(),
        camera_serial: format!("SYN{seed:08}"),
        tags: vec![format!("{SEED_TAG_PREFIX}{seed}")],
        frames,
    }
}

/// The seed in a scene's tags, if it has a `"seed=<n>"` tag.
pub fn seed_of(tags: &[String]) -> Option<u64> {
    tags.iter().find_map(|t| t.strip_prefix(SEED_TAG_PREFIX)?.parse().ok())
}
