//! BOP export of one stored scene as a POSIX ustar archive (`GET scenes/{id}/bop`):
//!
//! ```text
//! scene_camera.json          {"0": {"cam_K": [...], "depth_scale": 1.0}}  (mm, BOP layout)
//! rgb/000000.png             colour
//! depth/000000.png           uint16 depth, mm = value × depth_scale
//! scene_gt.json              pseudo-labels: the scene's poses (doubtful ones withheld)
//! scene_pseudo_labels.json   sidecar: score, uncertainty, vote and pick outcomes per label
//! scene_pose_est.json        only when the pose-results slot is filled (every estimate)
//! ```
//!
//! The archive is built in memory (a scene is a few MB) and sent as one body. The label files
//! are [`crate::store::export::scene_label_files`], the serializer `glint export` writes its
//! folders with, so poses cross the millimetre boundary only in [`crate::bop`].

use super::images::{depth_u16_png, export_depth, rgb_png, ImageError};
use crate::bop::dataset::SCENE_CAMERA;
use crate::bop::scene::{scene_json_bytes, SceneCamera};
use crate::camera::Frame;
use crate::results::PoseResults;
use crate::store::export::{
    camera_entry, scene_label_files, LabelPolicy, SceneMeta, DEPTH_FILE, IMAGE_ID, RGB_FILE,
};
use crate::store::Pick;

/// Depth unit of the exported depth PNG, mm per PNG value (BOP's most common choice).
pub const EXPORT_DEPTH_SCALE_MM: f64 = 1.0;
/// Tar block size, bytes.
const BLOCK: usize = 512;
/// Longest file name the plain ustar `name` field holds.
const MAX_NAME: usize = 100;
/// Milliseconds per second (capture times are ms, tar mtimes s).
const MS_PER_S: u64 = 1000;

/// Errors of the export.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// Encoding an image failed.
    #[error(transparent)]
    Image(#[from] ImageError),
    /// JSON serialisation failed.
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// A member name does not fit a ustar header.
    #[error("tar member name `{0}` longer than {MAX_NAME} bytes")]
    Name(String),
}

/// Writes octal `value` NUL-terminated into `field` (width − 1 digits).
fn octal(field: &mut [u8], value: u64) {
    let digits = field.len() - 1;
    let text = format!("{value:0digits$o}");
    field[..digits].copy_from_slice(&text.as_bytes()[text.len() - digits..]);
    field[digits] = 0;
}

/// Appends one regular file to a ustar archive.
fn append(tar: &mut Vec<u8>, name: &str, data: &[u8], mtime_s: u64) -> Result<(), ExportError> {
    if name.len() > MAX_NAME {
        return Err(ExportError::Name(name.to_string()));
    }
    let mut h = [0u8; BLOCK];
    h[..name.len()].copy_from_slice(name.as_bytes());
    octal(&mut h[100..108], 0o644);
    octal(&mut h[108..116], 0);
    octal(&mut h[116..124], 0);
    octal(&mut h[124..136], data.len() as u64);
    octal(&mut h[136..148], mtime_s);
    h[156] = b'0';
    h[257..263].copy_from_slice(b"ustar\0");
    h[263..265].copy_from_slice(b"00");
    // Checksum: byte sum with the checksum field read as spaces; "%06o\0 ".
    h[148..156].copy_from_slice(b"        ");
    let sum: u64 = h.iter().map(|&b| u64::from(b)).sum();
    octal(&mut h[148..155], sum);
    h[155] = b' ';
    tar.extend_from_slice(&h);
    tar.extend_from_slice(data);
    tar.resize(tar.len().div_ceil(BLOCK) * BLOCK, 0);
    Ok(())
}

/// Builds the BOP archive of `frame` with its pseudo-labels (from `poses` and `picks`, the
/// scene's picks in report order) and estimates when present.
///
/// # Errors
/// Image encoding or JSON failure, never for a well-formed frame.
pub fn bop_tar(
    scene: SceneMeta,
    frame: &Frame,
    poses: Option<&PoseResults>,
    picks: &[Pick],
) -> Result<Vec<u8>, ExportError> {
    let mtime_unix_s = scene.captured_unix_ms / MS_PER_S;
    let (depth, dw, dh) = export_depth(frame);
    let k = &frame.color_intrinsics.pinhole;
    let registered = (dw, dh) == (k.width, k.height) && frame.depth_aligned_to_color.is_some();
    // Unregistered depth: its own intrinsics ride along beside the BOP fields.
    let camera = camera_entry(
        &frame.color_intrinsics,
        &frame.depth_intrinsics,
        registered,
        EXPORT_DEPTH_SCALE_MM,
    );
    let mut tar = Vec::new();
    append(
        &mut tar,
        SCENE_CAMERA,
        &scene_json_bytes(&SceneCamera::from([(IMAGE_ID, camera)]))?,
        mtime_unix_s,
    )?;
    append(&mut tar, RGB_FILE, &rgb_png(frame, None)?, mtime_unix_s)?;
    append(
        &mut tar,
        DEPTH_FILE,
        &depth_u16_png(depth, dw, dh, EXPORT_DEPTH_SCALE_MM)?,
        mtime_unix_s,
    )?;
    for (name, bytes) in scene_label_files(scene, poses, picks, &LabelPolicy::default())? {
        append(&mut tar, name, &bytes, mtime_unix_s)?;
    }
    tar.extend_from_slice(&[0u8; 2 * BLOCK]);
    Ok(tar)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bop::scene::{CameraEntryMm, EstEntryMm};
    use crate::store::{GraspResult, PickFeedback, SceneId};

    fn meta(captured_unix_ms: u64) -> SceneMeta {
        SceneMeta { id: SceneId(7), captured_unix_ms }
    }

    /// Parses a ustar archive into (name, contents), checking every header checksum.
    pub(crate) fn untar(tar: &[u8]) -> Vec<(String, Vec<u8>)> {
        let mut out = Vec::new();
        let mut at = 0;
        while at + BLOCK <= tar.len() && tar[at..at + BLOCK].iter().any(|&b| b != 0) {
            let h = &tar[at..at + BLOCK];
            let field = |r: std::ops::Range<usize>| {
                let s = std::str::from_utf8(&h[r]).unwrap();
                s.trim_matches(|c| c == '\0' || c == ' ').to_string()
            };
            let name = field(0..100);
            let size = u64::from_str_radix(&field(124..136), 8).unwrap() as usize;
            let stored = u64::from_str_radix(&field(148..156), 8).unwrap();
            let sum: u64 = h
                .iter()
                .enumerate()
                .map(|(i, &b)| if (148..156).contains(&i) { 32 } else { u64::from(b) })
                .sum();
            assert_eq!(stored, sum, "checksum of {name}");
            assert_eq!(&h[257..263], b"ustar\0");
            at += BLOCK;
            out.push((name, tar[at..at + size].to_vec()));
            at += size.div_ceil(BLOCK) * BLOCK;
        }
        assert_eq!(tar.len(), at + 2 * BLOCK, "two zero blocks end the archive");
        out
    }

    #[test]
    fn archive_holds_bop_files() {
        let f = super::super::images::tests::frame(16, 8);
        let tar = bop_tar(meta(1_700_000_000_000), &f, None, &[]).unwrap();
        let files = untar(&tar);
        let names: Vec<&str> = files.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(
            names,
            [
                "scene_camera.json",
                "rgb/000000.png",
                "depth/000000.png",
                "scene_gt.json",
                "scene_pseudo_labels.json"
            ]
        );
        // No results: no labels, and the sidecar says so.
        let gt: serde_json::Value = serde_json::from_slice(&files[3].1).unwrap();
        assert_eq!(gt, serde_json::json!({"0": []}));
        let side: serde_json::Value = serde_json::from_slice(&files[4].1).unwrap();
        assert_eq!(side["format"], crate::store::export::PSEUDO_LABEL_FORMAT);
        assert_eq!(side["images"]["0"]["has_results"], false);
        let cam: serde_json::Value = serde_json::from_slice(&files[0].1).unwrap();
        assert_eq!(cam["0"]["depth_scale"], 1.0);
        assert_eq!(cam["0"]["cam_K"][0], 500.0);
        // The test frame has no colour-registered depth: its own intrinsics ride along.
        assert_eq!(cam["0"]["depth_cam_K"][4], 500.0);
        assert_eq!(cam["0"].as_object().unwrap().len(), 3, "{cam}");
        // It reads back as the BOP layout.
        let typed: std::collections::BTreeMap<String, CameraEntryMm> =
            serde_json::from_slice(&files[0].1).unwrap();
        assert_eq!(
            typed["0"].depth_cam_k.as_deref(),
            Some(&f.depth_intrinsics.pinhole.cam_k()[..])
        );
        let depth = image::load_from_memory(&files[2].1).unwrap().into_luma16();
        assert_eq!(depth.get_pixel(1, 0).0[0], (f.depth_m[1] * 1000.0).round() as u16);
    }

    #[test]
    fn estimates_are_added_in_mm() {
        let f = super::super::images::tests::frame(4, 4);
        let cam_t_obj = nalgebra::Isometry3::translation(0.0, 0.1, 0.5);
        let poses = PoseResults::new(vec![crate::results::ObjectPose::new(
            3,
            &cam_t_obj,
            0.9,
            crate::results::PoseSource::External,
        )]);
        let files = untar(&bop_tar(meta(0), &f, Some(&poses), &[]).unwrap());
        assert_eq!(files[5].0, "scene_pose_est.json");
        let v: serde_json::Value = serde_json::from_slice(&files[5].1).unwrap();
        assert_eq!(v["0"][0]["cam_t_m2c"], serde_json::json!([0.0, 100.0, 500.0]));
        assert_eq!(v["0"][0]["cam_R_m2c"][4], 1.0);
        assert_eq!(
            (v["0"][0]["obj_id"].as_u64(), v["0"][0]["score"].as_f64()),
            (Some(3), Some(0.9))
        );
        assert_eq!(v["0"][0].as_object().unwrap().len(), 4, "{v}");
        let typed: std::collections::BTreeMap<String, Vec<EstEntryMm>> =
            serde_json::from_slice(&files[5].1).unwrap();
        let pose = typed["0"][0].pose.pose().unwrap();
        assert!((pose.translation.vector - nalgebra::Vector3::new(0.0, 0.1, 0.5)).norm() < 1e-15);
    }

    #[test]
    fn pseudo_labels_carry_the_pick_outcome() {
        let f = super::super::images::tests::frame(4, 4);
        let at = |x: f64| nalgebra::Isometry3::translation(x, 0.0, 0.5);
        let source = crate::results::PoseSource::Mopr;
        let poses = PoseResults::new(vec![
            crate::results::ObjectPose::new(1, &at(0.0), 0.9, source),
            crate::results::ObjectPose::new(2, &at(0.1), 0.8, source),
        ]);
        let mut failed = Pick::feedback(SceneId(7), 1, true, 5);
        failed.feedback = Some(PickFeedback { result: GraspResult::Failure, time_unix_ms: 6 });
        let files = untar(&bop_tar(meta(0), &f, Some(&poses), &[failed]).unwrap());
        let gt: serde_json::Value = serde_json::from_slice(&files[3].1).unwrap();
        assert_eq!(gt["0"].as_array().unwrap().len(), 1, "the failed grasp's pose is withheld");
        assert_eq!(gt["0"][0]["obj_id"], 1);
        let side: serde_json::Value = serde_json::from_slice(&files[4].1).unwrap();
        let withheld = &side["images"]["0"]["withheld"][0];
        assert_eq!(
            (withheld["instance"].as_u64(), withheld["withheld"].as_str()),
            (Some(1), Some("failed_grasp"))
        );
        assert_eq!(withheld["picks"][0]["feedback"]["result"], "failure");
        assert_eq!(side["store_scene_id"], 7);
    }

    #[test]
    fn position_picks_match_poses_as_far_as_the_daemon_doubts_them() {
        assert_eq!(
            crate::store::export::labels::PICK_MATCH_RADIUS_M,
            super::super::reasoner::DOUBT_RADIUS_M
        );
    }

    #[test]
    fn long_names_are_refused() {
        let mut tar = Vec::new();
        assert!(matches!(append(&mut tar, &"x".repeat(101), b"", 0), Err(ExportError::Name(_))));
    }
}
