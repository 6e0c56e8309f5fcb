//! End-to-end: a simulated tote written as BOP, read back with the BOP reader, evaluated with
//! GT as estimates; determinism of the written bytes. Heavy-ish: one small scene.

use std::collections::BTreeMap;

use glint::bop::evaluate::evaluate_dataset;
use glint::bop::images::read_depth_png;
use glint::bop::models::{write_bop_models, ModelToWrite};
use glint::bop::BopDataset;
use glint::eval::{Estimate, MatchParams};
use glint::parts::by_name;
use glint::sim::depth_model::LcModel;
use glint::sim::scene::{SceneGenerator, SceneParams};
use glint::sim::synth::{
    write_bop_scene, write_depth_error_preview, write_preview, write_scene_sim_info, SceneSimInfo,
    DEFAULT_DEPTH_SCALE_MM, SCENE_SIM_INFO,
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
    let gt = ds.gt_instances("test").unwrap();
    let est: Vec<Estimate> = gt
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

/// Buffer hashes of the zigzag tote of seed 5 ([`frame_hashes`] order), recorded from the
/// simulator before the `realistic` LC model existed (commit 2011486).
const RECORDED_SEED5: [u64; 5] = [
    0x4831_a5b8_bbe5_3888,
    0xd12a_b6a2_0e8c_1266,
    0xd807_7252_28f4_053f,
    0x7342_8956_802b_13ba,
    0x5654_0205_1a4c_090d,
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
    expected[4] = 0x5812_146e_84c1_859c;
    assert_eq!(got, expected);
    // The realistic model changes only the LC depth (and maybe the masks) of the same tote.
    let realistic = SceneParams::default();
    let got = frame_hashes(&generator.generate(&realistic, 5).unwrap());
    assert_eq!([got[0], got[2], got[3]], [RECORDED_SEED5[0], RECORDED_SEED5[2], RECORDED_SEED5[3]]);
    assert_ne!(got[1], RECORDED_SEED5[1], "realistic LC depth differs");
}
