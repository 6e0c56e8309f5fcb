use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, UnitQuaternion, Vector3};

use super::format::{read_metric_data, MetricDataWriter};
use super::perturb::Perturbation;
use super::*;
use crate::geometry::model::{ModelParams, ObjectModel};
use crate::geometry::primitives::cuboid;
use crate::geometry::SymmetrySet;

/// Width and height of the small test camera.
const W: u32 = 160;
const H: u32 = 120;

fn part(size_m: [f64; 3]) -> MetricPart {
    let mesh = cuboid(size_m[0], size_m[1], size_m[2]);
    let params = ModelParams { n_surface_samples: 300, ..ModelParams::default() };
    let model = ObjectModel::new(7, mesh, SymmetrySet::identity(), &params).unwrap();
    MetricPart::new(&model).unwrap()
}

fn intrinsics() -> Intrinsics {
    Intrinsics::new(300.0, 300.0, 79.5, 59.5, W, H).unwrap()
}

/// A deterministic RGB8 test image (a diagonal ramp with a checker).
fn rgb() -> Vec<u8> {
    (0..W * H)
        .flat_map(|i| {
            let (x, y) = (i % W, i / W);
            let v = ((x + 2 * y) % 200) as u8 + if (x / 8 + y / 8) % 2 == 0 { 40 } else { 0 };
            [v, v / 2, 255 - v]
        })
        .collect()
}

/// Three tilted boxes half a metre away.
fn poses() -> Vec<Isometry3<f64>> {
    let rot = |r, p, y| UnitQuaternion::from_euler_angles(r, p, y);
    vec![
        Isometry3::from_parts(Vector3::new(-0.04, -0.02, 0.5).into(), rot(0.3, 0.2, 0.1)),
        Isometry3::from_parts(Vector3::new(0.03, 0.01, 0.52).into(), rot(-0.2, 0.4, 1.0)),
        Isometry3::from_parts(Vector3::new(0.06, -0.05, 0.49).into(), rot(0.1, -0.3, 2.0)),
    ]
}

fn scene<'a>(rgb: &'a [u8], gt: &'a [Isometry3<f64>]) -> SceneInput<'a> {
    SceneInput {
        scene_id: 3,
        im_id: 0,
        intrinsics: intrinsics(),
        rgb,
        gt_cam_t_obj: gt,
        depth_hc_m: None,
    }
}

fn generator(variant: Variant, perturbations: usize, seed: u64) -> MetricDataGenerator {
    let params = MetricDataParams { perturbations, variant, seed, ..MetricDataParams::default() };
    MetricDataGenerator::new(part([0.02, 0.012, 0.008]), params).unwrap()
}

#[test]
fn window_size_follows_the_paper() {
    let g = generator(Variant::Multi, 4, 0);
    // d = |(20, 12, 8)| mm = 24.66 mm → S = round(800·0.02466 + 50) = 70.
    assert_eq!(g.window_px(), 70);
}

#[test]
fn zero_perturbation_gives_zero_error() {
    let g = generator(Variant::Multi, 4, 0);
    let (rgb, gt) = (rgb(), poses());
    let win = CropWindow { x0: 20, y0: 10, width: 70, height: 70 };
    let e = g.window_error(&scene(&rgb, &gt), &win, &gt, 0, &Perturbation::identity()).unwrap();
    assert_eq!(e, Some(0.0));
}

#[test]
fn error_grows_with_perturbation_size() {
    let g = generator(Variant::Multi, 4, 0);
    let (rgb, gt) = (rgb(), poses());
    let win = CropWindow { x0: 20, y0: 10, width: 70, height: 70 };
    let s = scene(&rgb, &gt);
    let along = |mm: f64, deg: f64| Perturbation {
        axis: Vector3::x_axis(),
        angle_rad: deg.to_radians(),
        translation_m: Vector3::new(0.6, 0.3, 0.74).normalize() * mm * 1e-3,
    };
    let errors: Vec<f64> = [0.5, 1.0, 2.0, 4.0, 8.0]
        .iter()
        .map(|&mm| g.window_error(&s, &win, &gt, 0, &along(mm, 0.0)).unwrap().unwrap())
        .collect();
    assert!(errors.windows(2).all(|w| w[1] > w[0]), "translation: {errors:?}");
    let errors: Vec<f64> = [2.0, 5.0, 10.0, 20.0]
        .iter()
        .map(|&deg| g.window_error(&s, &win, &gt, 0, &along(0.0, deg)).unwrap().unwrap())
        .collect();
    assert!(errors.windows(2).all(|w| w[1] > w[0]), "rotation: {errors:?}");
}

#[test]
fn multi_records_hold_t0_and_the_perturbations_of_contained_objects() {
    let g = generator(Variant::Multi, 6, 1);
    let (rgb, gt) = (rgb(), poses());
    let records = g.scene_records(&scene(&rgb, &gt), &gt).unwrap();
    assert!(!records.is_empty());
    let s2 = 70 * 70;
    for r in &records {
        assert_eq!(r.meta.samples.len(), 7);
        assert_eq!((r.gray.len(), r.depth.len(), r.shade.len()), (s2, 7, 7));
        let s0 = &r.meta.samples[0];
        assert_eq!((s0.target, s0.e_m, s0.adds_m), (None, 0.0, 0.0));
        let contained: Vec<u32> = r.meta.objects.iter().map(|o| o.index).collect();
        assert!(r.meta.objects.iter().all(|o| o.visible_px >= g.min_object_px));
        for s in &r.meta.samples[1..] {
            assert!(contained.contains(&s.target.unwrap()));
            assert!(s.e_m >= 0.0 && s.adds_m >= 0.0 && s.e_m.is_finite());
            assert!(s.translation_m < g.range.translation_max_m);
        }
        // Each contained object is moved (round robin over a shuffled order).
        for c in &contained {
            assert!(r.meta.samples.iter().any(|s| s.target == Some(*c)));
        }
        // Depth and shading agree on what is background.
        for (d, sh) in r.depth.iter().zip(&r.shade) {
            assert!(d.iter().zip(sh).all(|(&d, &s)| (d == 0) == (s == 0)));
        }
    }
    // Seeded: the same seed gives the same records, another seed other perturbations.
    assert!(records == g.scene_records(&scene(&rgb, &gt), &gt).unwrap());
    let other = generator(Variant::Multi, 6, 2).scene_records(&scene(&rgb, &gt), &gt).unwrap();
    assert!(records != other);
}

#[test]
fn single_records_render_only_their_object_in_a_centred_window() {
    let g = generator(Variant::Single, 3, 0);
    let (rgb, gt) = (rgb(), poses());
    let records = g.scene_records(&scene(&rgb, &gt), &gt).unwrap();
    assert_eq!(records.len(), 3);
    for (i, r) in records.iter().enumerate() {
        assert_eq!(r.meta.objects.len(), 1);
        assert_eq!(r.meta.objects[0].index, i as u32);
        assert!(r.meta.samples[1..].iter().all(|s| s.target == Some(i as u32)));
        // Only this object is rendered: the sample-0 pixels are its own render alone.
        let alone = generator(Variant::Multi, 1, 0);
        let win = CropWindow { x0: r.meta.x0, y0: r.meta.y0, width: 70, height: 70 };
        let out = crate::render::run(
            &RenderInput {
                intrinsics: intrinsics(),
                instances: &alone.instances(&gt[i..=i]),
                window: Some(win),
            },
            &alone.render_params,
        )
        .unwrap();
        let covered = out.depth_m().iter().filter(|&&z| z > 0.0).count();
        assert_eq!(r.depth[0].iter().filter(|&&d| d > 0).count(), covered);
    }
}

/// Writes `records` of `g` to `path` with header command `command`; the bytes written.
fn write(g: &MetricDataGenerator, records: &[WindowRecord], path: &Path, command: &str) -> u64 {
    let mut w = MetricDataWriter::new(path, g.header(command, "gt", W, H));
    for r in records {
        w.push(r).unwrap();
    }
    w.finish().unwrap()
}

#[test]
fn format_round_trips_and_rejects_damage() {
    let g = generator(Variant::Multi, 3, 5);
    let (rgb, gt) = (rgb(), poses());
    let records = g.scene_records(&scene(&rgb, &gt), &gt).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.glmd");
    let bytes = write(&g, &records, &path, "glint metric-data --test");
    let (header, back) = read_metric_data(&path).unwrap();
    assert_eq!(header.records, records.len());
    assert_eq!((header.window_px, header.samples_per_window), (70, 4));
    assert_eq!(header.command, "glint metric-data --test");
    assert!(back == records, "records differ after the round trip");
    // Truncated and foreign files are errors naming the file.
    let data = std::fs::read(&path).unwrap();
    assert_eq!(data.len() as u64, bytes);
    std::fs::write(&path, &data[..data.len() - 5]).unwrap();
    let err = read_metric_data(&path).unwrap_err().to_string();
    assert!(err.contains("a.glmd") && err.contains("truncated"), "{err}");
    std::fs::write(&path, b"PNG....").unwrap();
    assert!(read_metric_data(&path).unwrap_err().to_string().contains("magic"));
    // A record of the wrong shape is refused.
    let mut w = MetricDataWriter::new(&path, g.header("x", "gt", W, H));
    let mut bad = records[0].clone();
    bad.gray.pop();
    assert!(w.push(&bad).is_err());
}

/// Header command of the fixture.
const FIXTURE_COMMAND: &str = "cargo test (metric::data fixture)";

fn fixture_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("training/tests/data")
}

/// What the Python reader must decode from the fixture: per record the window, sums of
/// every plane and the sample errors.
fn fixture_expectation(records: &[WindowRecord]) -> String {
    let rows: Vec<serde_json::Value> = records
        .iter()
        .map(|r| {
            serde_json::json!({
                "x0": r.meta.x0,
                "y0": r.meta.y0,
                "gray_sum": r.gray.iter().map(|&v| u64::from(v)).sum::<u64>(),
                "depth_sums": r.depth.iter().map(|d| d.iter().map(|&v| u64::from(v)).sum::<u64>()).collect::<Vec<_>>(),
                "shade_sums": r.shade.iter().map(|s| s.iter().map(|&v| u64::from(v)).sum::<u64>()).collect::<Vec<_>>(),
                "e_m": r.meta.samples.iter().map(|s| s.e_m).collect::<Vec<_>>(),
                "depth_center": r.depth.iter().map(|d| d[d.len() / 2 + 35]).collect::<Vec<_>>(),
            })
        })
        .collect();
    serde_json::to_string_pretty(&rows).unwrap() + "\n"
}

/// The Python-readable fixture `training/tests/data/fixture.glmd` (+ `fixture_expect.json`,
/// what the reader must decode) is exactly what this build writes. Regenerate both with
/// `GLINT_UPDATE_FIXTURES=1 cargo test --lib metric::data::tests::python_fixture`.
#[test]
fn python_fixture_is_what_this_build_writes() {
    let g = generator(Variant::Multi, 4, 11);
    let (rgb, gt) = (rgb(), poses());
    let records = g.scene_records(&scene(&rgb, &gt), &gt).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fixture.glmd");
    write(&g, &records, &path, FIXTURE_COMMAND);
    let written = std::fs::read(&path).unwrap();
    let expect = fixture_expectation(&records);
    let (fixture, expect_path) =
        (fixture_dir().join("fixture.glmd"), fixture_dir().join("fixture_expect.json"));
    if std::env::var_os("GLINT_UPDATE_FIXTURES").is_some() {
        std::fs::create_dir_all(fixture_dir()).unwrap();
        std::fs::write(&fixture, &written).unwrap();
        std::fs::write(&expect_path, &expect).unwrap();
    }
    let committed = std::fs::read(&fixture).unwrap();
    assert!(
        committed == written,
        "fixture.glmd differs from this build's output: regenerate (see the doc comment)"
    );
    assert_eq!(std::fs::read_to_string(&expect_path).unwrap(), expect);
    // Byte-reproducible: a second run writes the same bytes.
    let again = dir.path().join("again.glmd");
    write(&g, &g.scene_records(&scene(&rgb, &gt), &gt).unwrap(), &again, FIXTURE_COMMAND);
    assert!(std::fs::read(&again).unwrap() == written);
}
