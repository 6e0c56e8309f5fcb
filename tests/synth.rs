//! End-to-end: a simulated tote written as BOP, read back with the BOP reader, evaluated with
//! GT as estimates; determinism of the written bytes; pick sequences and mixed totes (issue
//! #14). Heavy-ish: small scenes.

use std::collections::BTreeMap;

use glint::bop::evaluate::evaluate_dataset;
use glint::bop::images::read_depth_png;
use glint::bop::models::{write_bop_models, ModelToWrite};
use glint::bop::pick_sequence::{read_pick_sequence, PickSequenceFile, PICK_SEQUENCE_FILE};
use glint::bop::scene::read_scene_camera;
use glint::bop::BopDataset;
use glint::eval::{Estimate, GtInstance, MatchParams};
use glint::parts::by_name;
use glint::sim::depth_model::LcModel;
use glint::sim::scene::{SceneGenerator, SceneParams};
use glint::sim::sequence::{CameraJitterParams, SequenceCamera, SequenceParams};
use glint::sim::synth::{
    write_bop_scene, write_depth_error_preview, write_pick_sequence_scene, write_preview,
    write_scene_sim_info, SceneSimInfo, SceneTarget, SceneWriter, DEFAULT_DEPTH_SCALE_MM,
    SCENE_SIM_INFO,
};

fn write_dataset(root: &std::path::Path, seed: u64) {
    let part = by_name("zigzag").unwrap();
    write_bop_models(
        &root.join("models"),
        &[ModelToWrite { obj_id: part.obj_id, mesh_m: &part.mesh, info: part.models_info_mm() }],
    )
    .unwrap();
    let params = SceneParams::default();
    let mut generator = SceneGenerator::new(&part.mesh, &params).unwrap();
    let frame = generator.generate(&params, seed).unwrap();
    let dir = write_bop_scene(&root.join("test"), 0, part.obj_id, &frame, DEFAULT_DEPTH_SCALE_MM)
        .unwrap();
    let sim = SceneSimInfo {
        part: part.name.to_string(),
        obj_id: part.obj_id,
        seed,
        lc_model: params.lc_model().name().to_string(),
        instances: frame.cam_t_obj.len(),
        instance_range: [params.drop.instance_count_min, params.drop.instance_count_max],
        spawn_region_fraction: params.drop.spawn_region_fraction,
        mixed_obj_ids: Vec::new(),
        pick_sequence: None,
    };
    write_scene_sim_info(&dir, &sim).unwrap();
    write_preview(&root.join("preview.png"), &frame).unwrap();
    write_depth_error_preview(&root.join("depth_error.png"), &frame).unwrap();
}

fn files(root: &std::path::Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(root).unwrap().display().to_string();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

/// The dataset's GT instances and the same poses as estimates.
fn gt_and_estimates(ds: &BopDataset) -> (Vec<GtInstance>, Vec<Estimate>) {
    let gt = ds.gt_instances("test").unwrap();
    let est = gt
        .iter()
        .map(|g| Estimate {
            scene_id: g.scene_id,
            im_id: g.im_id,
            obj_id: g.obj_id,
            score: 1.0,
            cam_t_obj: g.cam_t_obj,
            time_s: -1.0,
        })
        .collect();
    (gt, est)
}

/// Precision and recall of the dataset's GT used as estimates (100 / 100 when GT, models and
/// obj_ids agree).
fn gt_as_estimates(ds: &BopDataset) -> (f64, f64) {
    let report = evaluate_dataset(ds, None, &gt_and_estimates(ds).1, &MatchParams::default());
    let report = report.unwrap();
    (report.overall.precision, report.overall.recall)
}

#[test]
fn e2e_synth_writes_a_bop_scene_that_reads_back_and_evaluates() {
    let tmp = tempfile::tempdir().unwrap();
    write_dataset(tmp.path(), 11);
    let ds = BopDataset::open(tmp.path()).unwrap();
    assert_eq!(ds.splits().unwrap(), vec!["test".to_string()]);
    let scene = ds.load_scene("test", 0).unwrap();
    let n = scene.gt[&0].len();
    assert!((8..=12).contains(&n), "{n} instances");
    let info = scene.gt_info.as_ref().unwrap();
    assert_eq!(info[&0].len(), n);
    // LC misses part pixels, HC does not: px_count_valid < px_count_visib overall.
    let visib: u64 = info[&0].iter().map(|i| i.px_count_visib).sum();
    let valid: u64 = info[&0].iter().map(|i| i.px_count_valid).sum();
    assert!(visib > 0 && valid < visib, "valid {valid} of {visib}");
    let hc =
        read_depth_png(&scene.depth_path("depth_hc", 0), scene.camera[&0].depth_scale).unwrap();
    assert!(hc.depth_m.iter().all(|&d| d > 0.0), "HC depth is dense");
    // GT as estimates → 100 / 100.
    let (gt, est) = gt_and_estimates(&ds);
    let report = evaluate_dataset(&ds, None, &est, &MatchParams::default()).unwrap();
    assert_eq!((report.overall.precision, report.overall.recall), (100.0, 100.0));
    assert!(scene.mask_path("mask_visib", 0, n - 1).is_file());
    assert!(scene.rgb_path(0).is_some());

    // The visibility rule: visib_fract is visible / unoccluded pixels, and recall at 0.5 is
    // over the instances at least half visible.
    for e in &info[&0] {
        assert!((0.0..=1.0).contains(&e.visib_fract));
        assert!((e.visib_fract - e.px_count_visib as f64 / e.px_count_all as f64).abs() < 1e-12);
    }
    let half = gt.iter().filter(|g| g.visib_fract.unwrap() >= 0.5).count();
    let targets = gt.iter().filter(|g| g.visib_fract.unwrap() >= 0.1).count();
    assert_eq!((report.overall.n_gt, report.overall.n_gt_targets), (half, targets));
    let visible_only: Vec<Estimate> = est
        .iter()
        .zip(&gt)
        .filter(|(_, g)| g.visib_fract.unwrap() >= 0.5)
        .map(|(e, _)| e.clone())
        .collect();
    let r = evaluate_dataset(&ds, None, &visible_only, &MatchParams::default()).unwrap();
    assert_eq!((r.overall.precision, r.overall.recall), (100.0, 100.0));
    assert_eq!(r.overall.n_found_targets, half);
    // Without scene_gt_info.json: an error naming it, unless every instance is to count.
    std::fs::remove_file(scene.dir.join("scene_gt_info.json")).unwrap();
    let e = evaluate_dataset(&ds, None, &est, &MatchParams::default()).unwrap_err();
    assert!(e.to_string().contains("000000/scene_gt_info.json"), "{e}");
    let all = MatchParams { min_visib: 0.0, ..MatchParams::default() };
    let r = evaluate_dataset(&ds, None, &est, &all).unwrap();
    assert_eq!((r.overall.n_gt, r.overall.recall), (n, 100.0));
    // glint's own record of how the scene was made.
    let sim: SceneSimInfo =
        serde_json::from_str(&std::fs::read_to_string(scene.dir.join(SCENE_SIM_INFO)).unwrap())
            .unwrap();
    assert_eq!((sim.seed, sim.lc_model.as_str(), sim.instances), (11, "realistic", n));
}

#[test]
fn e2e_synth_same_seed_gives_byte_identical_files() {
    let (a, b, c) =
        (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    write_dataset(a.path(), 5);
    write_dataset(b.path(), 5);
    write_dataset(c.path(), 6);
    let (fa, fb, fc) = (files(a.path()), files(b.path()), files(c.path()));
    assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>());
    for (k, v) in &fa {
        assert!(v == &fb[k], "{k} differs between two runs with the same seed");
    }
    assert!(fa.iter().any(|(k, v)| fc.get(k) != Some(v)), "another seed gives another scene");
}

/// Writes the pick sequence `seq` of the zigzag tote of `seed` as scene 0 under `root`.
fn write_sequence(root: &std::path::Path, seed: u64, seq: &SequenceParams) -> PickSequenceFile {
    let part = by_name("zigzag").unwrap();
    let params = SceneParams::default();
    let mut generator = SceneGenerator::new(&part.mesh, &params).unwrap();
    let target = SceneTarget {
        split_dir: &root.join("test"),
        scene_id: 0,
        part_obj_ids: &[part.obj_id],
        depth_scale_mm: DEFAULT_DEPTH_SCALE_MM,
        preview_dir: None,
    };
    write_pick_sequence_scene(&target, &mut generator, &params, seq, seed).unwrap()
}

/// Issue #14 item 1: one tote, N + 1 images in pick order, a sidecar naming each removed part
/// with stable instance ids; the parts left keep their GT poses up to the reported motion;
/// image 0 is the plain scene of the seed; two runs give identical bytes.
#[test]
fn e2e_pick_sequence_is_consistent_and_byte_reproducible() {
    let seq = SequenceParams { picks: 2, ..SequenceParams::default() };
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let file = write_sequence(a.path(), 21, &seq);
    write_sequence(b.path(), 21, &seq);
    let (fa, fb) = (files(a.path()), files(b.path()));
    assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>());
    for (k, v) in &fa {
        assert!(v == &fb[k], "{k} differs between two runs with the same seed");
    }
    let sidecar = a.path().join("test/000000").join(PICK_SEQUENCE_FILE);
    assert_eq!(read_pick_sequence(&sidecar).unwrap(), file);
    assert_eq!((file.pick_order.as_str(), file.camera.as_str()), ("top", "fixed"));

    let ds = BopDataset::open(a.path()).unwrap();
    let scene = ds.load_scene("test", 0).unwrap();
    assert_eq!(scene.image_ids(), vec![0, 1, 2]);
    let n0 = scene.gt[&0].len();
    for (k, frame) in file.frames.iter().enumerate().skip(1) {
        let im = k as u32;
        assert_eq!(scene.gt[&im].len(), n0 - k, "one part fewer per pick");
        assert_eq!(frame.inst_ids.len(), scene.gt[&im].len());
        let pick = frame.pick.as_ref().unwrap();
        // Each part left: its GT moved by the reported motion (fixed camera: camera-frame
        // distances are world distances).
        let before = &file.frames[k - 1].inst_ids;
        for (g, m) in pick.motion.iter().enumerate() {
            let prev = before.iter().position(|&i| i == m.inst_id).unwrap();
            let p0 = scene.gt[&(im - 1)][prev].pose().unwrap();
            let p1 = scene.gt[&im][g].pose().unwrap();
            let moved_mm = (p1.translation.vector - p0.translation.vector).norm() * 1e3;
            assert!(
                (moved_mm - m.translation_mm).abs() < 1e-3,
                "{moved_mm} vs {}",
                m.translation_mm
            );
        }
        assert!(scene.mask_path("mask_visib", im, frame.inst_ids.len() - 1).is_file());
    }
    // Image 0 is `glint synth`'s scene of the same seed.
    let part = by_name("zigzag").unwrap();
    let params = SceneParams::default();
    let plain = SceneGenerator::new(&part.mesh, &params).unwrap().generate(&params, 21).unwrap();
    let c = tempfile::tempdir().unwrap();
    write_bop_scene(c.path(), 0, part.obj_id, &plain, DEFAULT_DEPTH_SCALE_MM).unwrap();
    let rgb = |root: &std::path::Path| std::fs::read(root.join("000000/rgb/000000.png")).unwrap();
    assert!(rgb(&a.path().join("test")) == rgb(c.path()));
}

/// A jittered camera: every image after the first is seen from a slightly different pose,
/// written as `cam_R_w2c`/`cam_t_w2c`.
#[test]
fn e2e_pick_sequence_with_camera_jitter_records_the_camera() {
    let seq = SequenceParams {
        picks: 1,
        camera: SequenceCamera::Jitter(CameraJitterParams::default()),
        ..SequenceParams::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let file = write_sequence(dir.path(), 4, &seq);
    assert_eq!(file.camera, "jitter");
    let cams = read_scene_camera(&dir.path().join("test/000000/scene_camera.json")).unwrap();
    let t = |im: u32| cams[&im].cam_t_w2c.clone().unwrap();
    let shift_mm = t(0).iter().zip(t(1)).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
    // 5 mm at the centre plus ≤ 0.5° of a ≤ 0.9 m lever arm.
    assert!(shift_mm > 0.0 && shift_mm < 5.0 + 0.9e3 * 0.5_f64.to_radians(), "{shift_mm} mm");
}

/// Issue #14 item 4 (simulator side): a mixed tote of two part types; scene_gt carries each
/// instance's obj_id, both models are written, the split is even, masks stay per instance.
#[test]
fn e2e_mixed_tote_carries_each_instance_obj_id() {
    let parts = [by_name("zigzag").unwrap(), by_name("hex_nut").unwrap()];
    let root = tempfile::tempdir().unwrap();
    let models: Vec<ModelToWrite<'_>> = parts
        .iter()
        .map(|p| ModelToWrite { obj_id: p.obj_id, mesh_m: &p.mesh, info: p.models_info_mm() })
        .collect();
    write_bop_models(&root.path().join("models"), &models).unwrap();
    let params = SceneParams::default();
    let meshes: Vec<&glint::geometry::mesh::TriMesh> = parts.iter().map(|p| &p.mesh).collect();
    let mut generator = SceneGenerator::new_mixed(&meshes, &params).unwrap();
    let frame = generator.generate(&params, 9).unwrap();
    let obj_ids: Vec<u32> = parts.iter().map(|p| p.obj_id).collect();
    let mut writer =
        SceneWriter::create(&root.path().join("test"), 0, DEFAULT_DEPTH_SCALE_MM).unwrap();
    writer.add_image(0, &obj_ids, &frame, false).unwrap();
    writer.finish().unwrap();
    let ds = BopDataset::open(root.path()).unwrap();
    let counts = ds.object_counts("test").unwrap();
    let (z, n) = (counts[&parts[0].obj_id], counts[&parts[1].obj_id]);
    assert!(z.abs_diff(n) <= 1 && z + n == frame.cam_t_obj.len(), "{counts:?}");
    for (g, entry) in ds.load_scene("test", 0).unwrap().gt[&0].iter().enumerate() {
        assert_eq!(entry.obj_id, obj_ids[frame.part_index[g]]);
    }
    assert_eq!(gt_as_estimates(&ds), (100.0, 100.0));
}

/// Runs `glint synth` with `args` into `out`.
fn glint_synth(out: &std::path::Path, args: &[&str]) {
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_glint"))
        .arg("synth")
        .args(args)
        .arg("--out")
        .arg(out)
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(status.success(), "glint synth {args:?}");
}

/// `glint synth --parts a` writes exactly the bytes of the one-part generator and writer, and
/// `--mixed` with that one part (the mixed-tote path) the same bytes again.
#[test]
fn e2e_synth_cli_one_part_mixed_or_not_gives_the_one_part_bytes() {
    let (lib, plain, mixed) =
        (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    write_dataset(lib.path(), 5);
    let args = ["--parts", "zigzag", "--scenes", "1", "--seed", "5"];
    glint_synth(plain.path(), &args);
    glint_synth(mixed.path(), &[&args[..], &["--mixed"]].concat());
    let mut expected = files(lib.path());
    expected.retain(|k, _| k.starts_with("models") || k.starts_with("test"));
    for (name, got) in [("--parts", files(plain.path())), ("--parts --mixed", files(mixed.path()))]
    {
        assert_eq!(expected.keys().collect::<Vec<_>>(), got.keys().collect::<Vec<_>>(), "{name}");
        for (k, v) in &expected {
            assert!(v == &got[k], "{name}: {k} differs from the one-part library path");
        }
    }
}

/// `glint synth --parts a,b --mixed --pick-sequence 1`: one scene whose two images carry both
/// object ids, a sidecar, and `scene_sim.json` naming both parts.
#[test]
fn e2e_synth_cli_mixed_pick_sequence() {
    let out = tempfile::tempdir().unwrap();
    let args = ["--parts", "zigzag,hex_nut", "--mixed", "--pick-sequence", "1", "--scenes", "1"];
    glint_synth(out.path(), &args);
    let ds = BopDataset::open(out.path()).unwrap();
    let scene = ds.load_scene("test", 0).unwrap();
    assert_eq!(scene.image_ids(), vec![0, 1]);
    let ids =
        |im: u32| scene.gt[&im].iter().map(|g| g.obj_id).collect::<std::collections::BTreeSet<_>>();
    let (z, n) = (by_name("zigzag").unwrap().obj_id, by_name("hex_nut").unwrap().obj_id);
    assert_eq!(ids(0), [z, n].into_iter().collect());
    assert_eq!(scene.gt[&1].len() + 1, scene.gt[&0].len());
    let file =
        read_pick_sequence(&out.path().join("test/000000").join(PICK_SEQUENCE_FILE)).unwrap();
    assert_eq!(file.frames.len(), 2);
    let text =
        std::fs::read_to_string(out.path().join("test/000000").join(SCENE_SIM_INFO)).unwrap();
    let sim: SceneSimInfo = serde_json::from_str(&text).unwrap();
    assert_eq!(
        (sim.part.as_str(), sim.mixed_obj_ids, sim.pick_sequence),
        ("zigzag+hex_nut", vec![z, n], Some(1))
    );
    assert!(
        ds.models_info().unwrap().contains_key(&z) && ds.models_info().unwrap().contains_key(&n)
    );
}

/// FNV-1a of each buffer of a frame: rgb, LC depth, HC depth, GT ids, predicted ids.
fn frame_hashes(frame: &glint::sim::scene::SimFrame) -> [u64; 5] {
    use glint::hash::fnv1a64;
    let f32s = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let u32s = |v: &[u32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    [
        fnv1a64(&frame.rgb),
        fnv1a64(&f32s(&frame.depth_lc_m)),
        fnv1a64(&f32s(&frame.depth_hc_m)),
        fnv1a64(&u32s(&frame.gt_ids)),
        fnv1a64(&u32s(&frame.pred_ids)),
    ]
}

/// Buffer hashes of the zigzag tote of seed 5 ([`frame_hashes`] order) with the `holes` LC
/// model. First recorded from the simulator before the `realistic` LC model existed (commit
/// 2011486, where the holes model was shown byte-identical to it); re-recorded when the drop
/// physics changed for long thin parts (issue #14 item 5: every tote's poses moved), so from
/// there on it guards the holes model and the physics together.
const RECORDED_SEED5: [u64; 5] = [
    0xf65f_405d_bd34_8785,
    0xf19b_2c6d_cfe9_d005,
    0x68b2_0b78_2cdc_6f2c,
    0x0d08_a7c6_afbe_55f9,
    0xbf79_0f41_62a4_9189,
];

/// The `holes` LC model (the simulator before the wrong-depth effects) reproduces, for a
/// fixed seed, the frame recorded from that code: old datasets regenerate byte for byte.
#[test]
fn e2e_sim_holes_model_reproduces_the_recorded_frame() {
    let part = by_name("zigzag").unwrap();
    let params = SceneParams::with_lc_model(LcModel::Holes);
    let mut generator = SceneGenerator::new(&part.mesh, &params).unwrap();
    let frame = generator.generate(&params, 5).unwrap();
    let got = frame_hashes(&frame);
    assert_eq!(got, RECORDED_SEED5);
    // Merges exercised: a merge-happy segmenter on the same tote.
    let mut merging = params.clone();
    merging.segmentation.merge_prob = 0.5;
    let frame = generator.generate(&merging, 5).unwrap();
    let got = frame_hashes(&frame);
    let mut expected = RECORDED_SEED5;
    expected[4] = 0x29c3_ebb6_d26e_c4bf;
    assert_eq!(got, expected);
    // The realistic model changes only the LC depth (and maybe the masks) of the same tote.
    let realistic = SceneParams::default();
    let got = frame_hashes(&generator.generate(&realistic, 5).unwrap());
    assert_eq!([got[0], got[2], got[3]], [RECORDED_SEED5[0], RECORDED_SEED5[2], RECORDED_SEED5[3]]);
    assert_ne!(got[1], RECORDED_SEED5[1], "realistic LC depth differs");
}
