//! The perceptual metric on the device (issue #13 items 4–5): Rust crop preparation and ONNX
//! Runtime scores against the Python training pipeline on the same data file, clear errors for
//! a missing or wrong runtime library, and sliding-window voting on a simulated tote.
//!
//! Needs the training venv (`training/setup_venv.sh`, created by `.ci/run`) for the Python
//! reference and its onnxruntime wheel's library (`ORT_DYLIB_PATH`, else
//! `training/ort_lib_path.sh`); a missing reference fails the test rather than skipping it.

use std::path::{Path, PathBuf};
use std::process::Command;

use glint::eval::pose_error::AddsEvaluator;
use glint::metric::data::read_metric_data;
use glint::metric::vote::{vote, VoteFrame, VoteMode, VoteParams, VotePart};
use glint::metric::{CropPreparer, MetricIo, MetricModel, RuntimeOptions};
use glint::parts;
use glint::render::RenderMesh;
use glint::results::{Candidate, ObjectPose, PoseResults, PoseSource, StoredPose};
use glint::sim::scene::{SceneGenerator, SceneParams};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::support::{ort_library, repo_root, train_python};

/// Prepared inputs must equal Python's to this (they are computed bit for bit).
const INPUT_TOLERANCE: f32 = 1e-5;
/// Scores of the same model on the same inputs (issue #13: 1e-4).
const SCORE_TOLERANCE: f32 = 1e-4;

fn fixture() -> PathBuf {
    repo_root().join("training/tests/data/fixture.glmd")
}

fn model_path(name: &str) -> PathBuf {
    repo_root().join("models/metric").join(name)
}

fn load(name: &str) -> MetricModel {
    let options = RuntimeOptions { library: Some(ort_library()), ..RuntimeOptions::default() };
    MetricModel::load(&model_path(name), &options).unwrap()
}

fn read_f32(path: &Path) -> Vec<f32> {
    let bytes = std::fs::read(path).unwrap();
    bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
}

/// Python's prepared inputs and onnxruntime scores of record `window` of the fixture.
fn python_reference(model: &Path, window: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(train_python())
        .current_dir(repo_root().join("training"))
        .args(["-m", "glint_metric.export", "reference", "--model"])
        .arg(model)
        .arg("--data")
        .arg(fixture())
        .args(["--window", &window.to_string(), "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "python reference: {}", String::from_utf8_lossy(&out.stderr));
    let p = dir.path();
    (
        read_f32(&p.join("render.f32")),
        read_f32(&p.join("image.f32")),
        read_f32(&p.join("scores.f32")),
    )
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn crops_and_scores_match_the_python_pipeline() {
    let (header, records) = read_metric_data(&fixture()).unwrap();
    let io = MetricIo::pinned().unwrap();
    let prep = CropPreparer::new(&io, header.window_px).unwrap();
    for name in ["metric_fp32.onnx", "metric_int8.onnx"] {
        let model = load(name);
        for window in [0, records.len() - 1] {
            let rec = &records[window];
            let (py_render, py_image, py_scores) = python_reference(&model_path(name), window);
            let mut render = Vec::new();
            for (d, s) in rec.depth.iter().zip(&rec.shade) {
                prep.push_render(d, s, header.diameter_m, &mut render).unwrap();
            }
            let mut image = Vec::new();
            prep.push_image(&rec.gray, &mut image).unwrap();
            assert!(max_abs_diff(&render, &py_render) <= INPUT_TOLERANCE, "render {window}");
            assert!(max_abs_diff(&image, &py_image) <= INPUT_TOLERANCE, "image {window}");
            let images = image.repeat(rec.depth.len());
            let scores = model.score(&render, &images).unwrap();
            let d = max_abs_diff(&scores, &py_scores);
            assert!(d <= SCORE_TOLERANCE, "{name} window {window}: score diff {d}");
            // The scores rank the samples: not all equal.
            assert!(scores.iter().any(|&s| (s - scores[0]).abs() > 1e-3), "{name}: flat scores");
        }
    }
}

#[test]
fn batches_of_any_size_give_the_same_scores() {
    let (header, records) = read_metric_data(&fixture()).unwrap();
    let prep = CropPreparer::new(&MetricIo::pinned().unwrap(), header.window_px).unwrap();
    let rec = &records[0];
    let (mut render, mut image) = (Vec::new(), Vec::new());
    for (d, s) in rec.depth.iter().zip(&rec.shade) {
        prep.push_render(d, s, header.diameter_m, &mut render).unwrap();
        prep.push_image(&rec.gray, &mut image).unwrap();
    }
    let options = RuntimeOptions { library: Some(ort_library()), batch: 5, threads: 2 };
    let small = MetricModel::load(&model_path("metric_fp32.onnx"), &options).unwrap();
    let whole = load("metric_fp32.onnx");
    let a = small.score(&render, &image).unwrap();
    let b = whole.score(&render, &image).unwrap();
    assert!(max_abs_diff(&a, &b) <= SCORE_TOLERANCE);
    let err = whole.score(&render[1..], &image[1..]).unwrap_err().to_string();
    assert!(err.contains("multiple of"), "{err}");
}

fn glint_metric_check(extra: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_glint"))
        .arg("metric-check")
        .args(extra)
        .env_remove("ORT_DYLIB_PATH")
        .output()
        .unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stderr).to_string())
}

#[test]
fn a_missing_or_wrong_runtime_library_is_a_clear_error() {
    let model = model_path("metric_fp32.onnx");
    let model = model.to_str().unwrap();
    let (ok, err) = glint_metric_check(&["--metric", model]);
    assert!(!ok && err.contains("ORT_DYLIB_PATH") && err.contains("1.32.0"), "{err}");
    let (ok, err) =
        glint_metric_check(&["--metric", model, "--ort-library", "/nonexistent/libort.so"]);
    assert!(!ok && err.contains("/nonexistent/libort.so") && err.contains(">= 1.22"), "{err}");
    // A file that is not a shared library, and one that is not ONNX Runtime.
    let readme = repo_root().join("README.md");
    let (ok, err) =
        glint_metric_check(&["--metric", model, "--ort-library", readme.to_str().unwrap()]);
    assert!(!ok && err.contains("README.md") && err.contains(">= 1.22"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let lib = ort_library();
    let (ok, err) = glint_metric_check(&[
        "--metric",
        "/nonexistent/m.onnx",
        "--ort-library",
        lib.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("/nonexistent/m.onnx") && err.contains("no such file"), "{err}");
    let (ok, err) =
        glint_metric_check(&["--metric", model, "--ort-library", lib.to_str().unwrap()]);
    assert!(ok, "{err}");
}

/// A candidate `dist_m` from `pose`: rotated `angle_rad` about a fixed tilted axis through the
/// model origin and shifted along x.
fn moved(pose: &Isometry3<f64>, angle_rad: f64, dist_m: f64) -> Isometry3<f64> {
    let axis = nalgebra::Unit::new_normalize(Vector3::new(0.3, 1.0, 0.2));
    let delta = Isometry3::from_parts(
        Translation3::new(dist_m, 0.0, 0.0),
        UnitQuaternion::from_axis_angle(&axis, angle_rad),
    );
    pose * delta
}

#[test]
fn e2e_voting_prefers_the_true_pose_on_a_simulated_tote() {
    let part = parts::by_name("zigzag").unwrap();
    let mut scene = SceneParams::default();
    scene.drop.instance_count_min = 5;
    scene.drop.instance_count_max = 6;
    let mut generator = SceneGenerator::new(&part.mesh, &scene).unwrap();
    let f = generator.generate(&scene, 11).unwrap();
    let mesh = RenderMesh::new(&part.mesh).unwrap();
    let d = glint::geometry::model::diameter(&part.mesh.vertices);
    // Each object: MoPR's "best Ẽ" is a wrong pose, the truth is among the candidates.
    let objects: Vec<ObjectPose> = f
        .cam_t_obj
        .iter()
        .map(|gt| {
            let wrong = [moved(gt, 0.6, 0.0), moved(gt, 0.0, 0.3 * d), moved(gt, 1.2, 0.1 * d)];
            let mut o = ObjectPose::new(part.obj_id, &wrong[0], 0.5, PoseSource::Mopr);
            let c = |p: &Isometry3<f64>, elbo: f64| Candidate {
                pose: StoredPose::from_isometry(p),
                elbo,
                votes: None,
            };
            o.candidates =
                vec![c(&wrong[0], -1.0), c(&wrong[1], -2.0), c(&wrong[2], -3.0), c(gt, -4.0)];
            o
        })
        .collect();
    let model = load("metric_fp32.onnx");
    let parts = [VotePart { obj_id: part.obj_id, mesh: &mesh, diameter_m: d }];
    let frame = VoteFrame { intrinsics: f.intrinsics, rgb: &f.rgb };
    let adds = AddsEvaluator::new(&part.mesh.vertices).unwrap();
    for mode in [VoteMode::Multi, VoteMode::Single] {
        let mut results = PoseResults::new(objects.clone());
        let params = VoteParams { mode, ..VoteParams::default() };
        let summary = vote(&frame, &mut results, &parts, &model, &params).unwrap();
        assert!(summary.pairs > 0 && summary.windows > 0);
        // Visible objects only: a buried part gives the metric nothing to see.
        let visible: Vec<usize> = (0..f.cam_t_obj.len())
            .filter(|&k| {
                let v = &f.visibility[k];
                v.px_count_all > 0 && v.px_count_visib as f64 / v.px_count_all as f64 >= 0.5
            })
            .collect();
        let right = visible
            .iter()
            .filter(|&&k| adds.adds(&results.objects[k].cam_t_obj(), &f.cam_t_obj[k]) < 0.1 * d)
            .count();
        assert!(
            visible.len() >= 2 && right * 4 >= visible.len() * 3,
            "{mode:?}: the truth won for {right} of {} visible objects (votes {:?})",
            visible.len(),
            summary.votes
        );
        for (o, v) in results.objects.iter().zip(&summary.votes) {
            // Only objects that got votes are the metric's.
            let voted = v.iter().any(|&n| n > 0);
            let want = if voted { PoseSource::MoprMetric } else { PoseSource::Mopr };
            assert_eq!(o.source, want);
            assert!(o.candidates.iter().all(|c| c.votes.is_some()));
            assert!((0.0..=1.0).contains(&o.score));
        }
        for &k in &visible {
            assert!(summary.votes[k].iter().any(|&n| n > 0), "visible object {k} got no vote");
        }
        // Same inputs, same votes.
        let mut again = PoseResults::new(objects.clone());
        assert_eq!(vote(&frame, &mut again, &parts, &model, &params).unwrap(), summary);
    }
}
