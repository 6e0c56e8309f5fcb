//! The learned instance segmenter (issue #17) through glint's ort runtime: parity with the
//! Python pipeline of `training/glint_segment` on the same frame (prepared input bit for
//! bit, network outputs within [`OUTPUT_TOLERANCE`], decoding equal), and the shipped model
//! on a tote of a CAD part it was never trained on. Needs `GLINT_TRAIN_PYTHON` (else the
//! venv of `training/setup_venv.sh`) and its onnxruntime wheel's library; a missing one fails
//! rather than skips.

use std::path::{Path, PathBuf};
use std::process::Command;

use glint::bop::png::{decode_depth_png, encode_depth_png, encode_rgb_png, PngCompression};
use glint::eval::{ImageMasks, MaskApAccumulator, MaskApParams};
use glint::geometry::mesh_io::load_bop_model;
use glint::segment::decode::decode;
use glint::segment::model::RawOutputs;
use glint::segment::prepare::prepare;
use glint::segment::{SegmentFrame, SegmentModel, SegmentRuntime};
use glint::sim::scene::{SceneGenerator, SimFrame};

use crate::support::{ort_library, repo_root, shared_models, train_python};

/// Largest |Δ| between glint's and Python's onnxruntime outputs on the same input (the same
/// library and model: only thread scheduling may reorder sums).
const OUTPUT_TOLERANCE: f32 = 1e-4;
/// Millimetres per depth unit of the frame written for Python (BOP's usual 0.1).
const DEPTH_SCALE_MM: f64 = 0.1;
/// Lowest accepted mask AP50 of the shipped model on the two unseen CAD totes below.
/// Measured 1.000 (AP75 0.802, mean IoU 0.814, 10 GT) with the shipped fp32 model; on
/// `glint segment-eval` of 8 CAD totes it is 0.75, where the classical segmenter reaches
/// 0.36. The floor leaves room for a retrained model and small changes of the simulator.
const MIN_UNSEEN_AP50: f64 = 0.5;

fn model_path(name: &str) -> PathBuf {
    repo_root().join("models/segment").join(name)
}

fn load(name: &str) -> SegmentModel {
    let runtime = SegmentRuntime { library: Some(ort_library()), threads: 1 };
    SegmentModel::load(&model_path(name), &runtime).unwrap()
}

fn read_le<T>(path: &Path, from: fn([u8; 4]) -> T) -> Vec<T> {
    let bytes = std::fs::read(path).unwrap();
    bytes.chunks_exact(4).map(|b| from([b[0], b[1], b[2], b[3]])).collect()
}

/// A tote of 5–6 `obj_id` parts of the shared CAD models (never trained on).
fn cad_tote(obj_id: u32, seed: u64) -> SimFrame {
    let mesh = load_bop_model(&shared_models().join(format!("obj_{obj_id:06}.ply"))).unwrap();
    let scene = super::mopr::small_tote_params((5, 6));
    SceneGenerator::new(&mesh, &scene).unwrap().generate(&scene, seed).unwrap()
}

/// The tote's colour and LC depth as BOP PNGs in `dir`, and the depth as glint's BOP reader
/// reads it back (what both sides segment).
fn write_frame(f: &SimFrame, dir: &Path) -> (PathBuf, PathBuf, Vec<f32>) {
    let k = f.intrinsics;
    let rgb = encode_rgb_png(k.width, k.height, &f.rgb, PngCompression::Fast).unwrap();
    let depth =
        encode_depth_png(k.width, k.height, &f.depth_lc_m, DEPTH_SCALE_MM, PngCompression::Fast)
            .unwrap();
    let (rgb_path, depth_path) = (dir.join("rgb.png"), dir.join("depth.png"));
    std::fs::write(&rgb_path, rgb).unwrap();
    std::fs::write(&depth_path, &depth).unwrap();
    let depth_m = decode_depth_png(&depth, DEPTH_SCALE_MM).unwrap().depth_m;
    (rgb_path, depth_path, depth_m)
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn learned_segmenter_matches_the_python_pipeline() {
    let f = cad_tote(2, 11);
    let dir = tempfile::tempdir().unwrap();
    let (rgb_path, depth_path, depth_m) = write_frame(&f, dir.path());
    let frame = SegmentFrame { intrinsics: f.intrinsics, rgb: &f.rgb, depth_m: &depth_m };
    let (w, h) = (f.intrinsics.width as usize, f.intrinsics.height as usize);
    for name in ["segment_fp32.onnx", "segment_int8.onnx"] {
        let out = dir.path().join(name);
        let py = Command::new(train_python())
            .current_dir(repo_root().join("training"))
            .args(["-m", "glint_segment.export", "reference", "--model"])
            .arg(model_path(name))
            .arg("--rgb")
            .arg(&rgb_path)
            .arg("--depth")
            .arg(&depth_path)
            .args(["--depth-scale", &DEPTH_SCALE_MM.to_string(), "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(py.status.success(), "python reference: {}", String::from_utf8_lossy(&py.stderr));
        let model = load(name);
        let input = prepare(&frame, model.io()).unwrap();
        let py_input = read_le(&out.join("input.f32"), f32::from_le_bytes);
        assert!(
            input.iter().zip(&py_input).all(|(a, b)| a.to_bits() == b.to_bits())
                && input.len() == py_input.len(),
            "{name}: the prepared input differs from Python's"
        );
        let py_out = RawOutputs {
            foreground: read_le(&out.join("foreground.f32"), f32::from_le_bytes),
            center: read_le(&out.join("center.f32"), f32::from_le_bytes),
            offset: read_le(&out.join("offset.f32"), f32::from_le_bytes),
        };
        let ours = model.infer(&input).unwrap();
        for (what, a, b) in [
            ("foreground", &ours.foreground, &py_out.foreground),
            ("center", &ours.center, &py_out.center),
            ("offset", &ours.offset, &py_out.offset),
        ] {
            let d = max_abs_diff(a, b);
            assert!(d <= OUTPUT_TOLERANCE, "{name} {what}: max |Δ| {d}");
        }
        // Decoding Python's outputs gives Python's masks exactly; the whole Rust pipeline
        // gives the same instances.
        let py_masks = read_le(&out.join("masks.u32"), u32::from_le_bytes);
        let decoded = decode(&py_out.planes(), &model.io().decode, w, h).unwrap();
        assert_eq!(decoded.masks, py_masks, "{name}: decoding differs from Python's");
        let seg = model.segment(&frame).unwrap();
        let same = seg.masks.iter().zip(&py_masks).filter(|(a, b)| a == b).count();
        assert!(same as f64 >= 0.999 * (w * h) as f64, "{name}: {same} of {} pixels", w * h);
        assert!(decoded.instances.len() >= 3, "{name}: {} instances", decoded.instances.len());
    }
}

#[test]
fn shipped_segmenter_separates_parts_it_never_saw() {
    let model = load("segment_fp32.onnx");
    let mut acc = MaskApAccumulator::new(MaskApParams::default()).unwrap();
    for (obj_id, seed) in [(1, 21), (5, 22)] {
        let f = cad_tote(obj_id, seed);
        let frame = SegmentFrame { intrinsics: f.intrinsics, rgb: &f.rgb, depth_m: &f.depth_lc_m };
        let seg = model.segment(&frame).unwrap();
        let again = model.segment(&frame).unwrap();
        assert!(seg.masks == again.masks && seg.instances == again.instances, "deterministic");
        let ignored = super::segment::ignored_gt(&f);
        let scores = seg.instances.iter().map(|i| (i.id, i.score)).collect();
        acc.add_image(&ImageMasks {
            gt: &f.gt_ids,
            gt_ignored: &ignored,
            pred: &seg.masks,
            pred_scores: Some(&scores),
        })
        .unwrap();
    }
    let r = acc.report();
    println!(
        "learned (unseen CAD obj 1, 5): AP50 {:.3} AP75 {:.3} mIoU {:.3} ({} GT)",
        r.ap_at(0.5).unwrap(),
        r.ap_at(0.75).unwrap(),
        r.mean_iou,
        r.n_gt
    );
    assert!(r.n_gt >= 8, "{} GT instances", r.n_gt);
    assert!(r.ap_at(0.5).unwrap() >= MIN_UNSEEN_AP50, "AP50 {:.3}", r.ap_at(0.5).unwrap());
}

#[test]
fn a_model_for_another_contract_or_no_model_is_a_clear_error() {
    let runtime = SegmentRuntime { library: Some(ort_library()), threads: 1 };
    let metric = repo_root().join("models/metric/metric_fp32.onnx");
    let e = SegmentModel::load(&metric, &runtime).unwrap_err().to_string();
    assert!(e.contains("segment_io.json") && e.contains("rgbd"), "{e}");
    let e = SegmentModel::load(Path::new("/nonexistent/s.onnx"), &runtime).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/s.onnx"), "{e}");
}
