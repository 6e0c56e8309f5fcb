//! Integration tests of `glint::vision` and `glint::linemod`: parity with OpenCV
//! (`tests/python/linemod_opencv.py`) on seeded synthetic scenes, and occlusion-aware
//! matching (paper §III-B-1 Case 2).

#![allow(clippy::unwrap_used, clippy::expect_used)] // helpers of tests: a failure is a test failure

use std::path::Path;
use std::process::Command;

use glint::linemod::{Detector, Line2dParams, OcclusionParams, Template};
use glint::vision::{
    connected_components, dilate, erode, gaussian_blur_7x7, instance_boundaries, pyr_down,
    sobel_3x3, BoundaryParams, Connectivity, Image, Roi, SobelDirection, StructuringElement,
    NO_INSTANCE,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::support;

/// A filled shape with a colour per channel.
#[derive(Clone)]
enum Shape {
    Ellipse { cx: f64, cy: f64, rx: f64, ry: f64, angle: f64 },
    Polygon(Vec<[f64; 2]>),
}

impl Shape {
    fn contains(&self, x: f64, y: f64) -> bool {
        match self {
            Shape::Ellipse { cx, cy, rx, ry, angle } => {
                let (dx, dy) = (x - cx, y - cy);
                let (c, s) = (angle.cos(), angle.sin());
                let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
                (u / rx).powi(2) + (v / ry).powi(2) <= 1.0
            }
            Shape::Polygon(p) => {
                let mut inside = false;
                let n = p.len();
                for i in 0..n {
                    let (a, b) = (p[i], p[(i + n - 1) % n]);
                    if (a[1] > y) != (b[1] > y)
                        && x < (b[0] - a[0]) * (y - a[1]) / (b[1] - a[1]) + a[0]
                    {
                        inside = !inside;
                    }
                }
                inside
            }
        }
    }

    fn shifted(&self, dx: f64, dy: f64) -> Shape {
        match self {
            Shape::Ellipse { cx, cy, rx, ry, angle } => {
                Shape::Ellipse { cx: cx + dx, cy: cy + dy, rx: *rx, ry: *ry, angle: *angle }
            }
            Shape::Polygon(p) => Shape::Polygon(p.iter().map(|q| [q[0] + dx, q[1] + dy]).collect()),
        }
    }
}

/// Paints shapes (later ones on top) on a background, adds seeded Gaussian noise; returns
/// the image and the id map (index of the top shape, NO_INSTANCE for background).
fn render(
    w: usize,
    h: usize,
    shapes: &[(Shape, [u8; 3])],
    noise_sigma: f64,
    rng: &mut ChaCha8Rng,
) -> (Image<u8>, Image<u32>) {
    let mut im = Image::<u8>::zeros(w, h, 3).unwrap();
    let mut ids = Image::from_vec(w, h, 1, vec![NO_INSTANCE; w * h]).unwrap();
    let noise = Normal::new(0.0, noise_sigma).unwrap();
    for y in 0..h {
        for x in 0..w {
            let mut col = [40u8, 50, 60];
            for (k, (s, c)) in shapes.iter().enumerate() {
                if s.contains(x as f64, y as f64) {
                    col = *c;
                    ids.set(x, y, 0, k as u32);
                }
            }
            for (c, v) in col.iter().enumerate() {
                let n: f64 = noise.sample(rng);
                im.set(x, y, c, (f64::from(*v) + n).round().clamp(0.0, 255.0) as u8);
            }
        }
    }
    (im, ids)
}

fn mask_of(ids: &Image<u32>, id: u32) -> Image<u8> {
    let data = ids.data().iter().map(|&v| if v == id { 255 } else { 0 }).collect();
    Image::from_vec(ids.width(), ids.height(), 1, data).unwrap()
}

fn save_rgb(im: &Image<u8>, path: &Path) {
    let buf = image::RgbImage::from_raw(im.width() as u32, im.height() as u32, im.data().to_vec())
        .unwrap();
    buf.save(path).unwrap();
}

fn save_gray(im: &Image<u8>, path: &Path) {
    let buf = image::GrayImage::from_raw(im.width() as u32, im.height() as u32, im.data().to_vec())
        .unwrap();
    buf.save(path).unwrap();
}

fn read_bin(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn read_i16(path: &Path) -> Vec<i16> {
    read_bin(path).chunks_exact(2).map(|b| i16::from_le_bytes([b[0], b[1]])).collect()
}

fn read_i32(path: &Path) -> Vec<i32> {
    read_bin(path).chunks_exact(4).map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
}

/// Three objects: an ellipse, a pentagon and a rotated rectangle-ish quad.
fn objects() -> Vec<(Shape, [u8; 3])> {
    let pent: Vec<[f64; 2]> = (0..5)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 5.0 + 0.3;
            [60.0 + 38.0 * a.cos(), 60.0 + 34.0 * a.sin()]
        })
        .collect();
    vec![
        (Shape::Ellipse { cx: 60.0, cy: 60.0, rx: 42.0, ry: 26.0, angle: 0.4 }, [210, 120, 70]),
        (Shape::Polygon(pent), [90, 200, 160]),
        (
            Shape::Polygon(vec![[20.0, 40.0], [95.0, 22.0], [104.0, 70.0], [30.0, 95.0]]),
            [170, 60, 220],
        ),
    ]
}

struct Fixture {
    dir: tempfile::TempDir,
    scene: Image<u8>,
    templ_images: Vec<(Image<u8>, Image<u8>)>,
    cc_mask: Image<u8>,
    /// Level-0 top-left of each object in the scene minus in its template image.
    shifts: Vec<[f64; 2]>,
}

fn fixture() -> Fixture {
    let mut rng = ChaCha8Rng::seed_from_u64(2025);
    let dir = tempfile::tempdir().unwrap();
    let objs = objects();
    let mut templ_images = Vec::new();
    for (k, (s, c)) in objs.iter().enumerate() {
        let (im, ids) = render(120, 120, &[(s.clone(), *c)], 3.0, &mut rng);
        let mask = mask_of(&ids, 0);
        save_rgb(&im, &dir.path().join(format!("templ_{k}.png")));
        save_gray(&mask, &dir.path().join(format!("mask_{k}.png")));
        templ_images.push((im, mask));
    }
    let shifts = vec![[37.0, 41.0], [171.0, 26.0], [96.0, 113.0]];
    let mut placed: Vec<(Shape, [u8; 3])> =
        objs.iter().zip(&shifts).map(|((s, c), d)| (s.shifted(d[0], d[1]), *c)).collect();
    // Clutter: a few random ellipses behind the objects.
    for _ in 0..4 {
        let e = Shape::Ellipse {
            cx: rng.random_range(0.0..320.0),
            cy: rng.random_range(0.0..240.0),
            rx: rng.random_range(8.0..20.0),
            ry: rng.random_range(8.0..20.0),
            angle: rng.random_range(0.0..3.0),
        };
        placed.insert(0, (e, [rng.random(), rng.random(), rng.random()]));
    }
    let (scene, ids) = render(320, 240, &placed, 3.0, &mut rng);
    save_rgb(&scene, &dir.path().join("scene.png"));
    let cc = ids.data().iter().map(|&v| if v != NO_INSTANCE && v % 2 == 0 { 255 } else { 0 });
    let cc_mask = Image::from_vec(320, 240, 1, cc.collect()).unwrap();
    save_gray(&cc_mask, &dir.path().join("cc_mask.png"));
    Fixture { dir, scene, templ_images, cc_mask, shifts }
}

fn run_opencv(dir: &Path, threshold: f32) -> serde_json::Value {
    let script = support::repo_root().join("tests/python/linemod_opencv.py");
    let out = Command::new(support::python())
        .arg(&script)
        .arg(dir)
        .arg(threshold.to_string())
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "linemod_opencv.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(dir.join("result.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn features_of(v: &serde_json::Value) -> Vec<[i64; 3]> {
    v["features"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            let a = f.as_array().unwrap();
            [a[0].as_i64().unwrap(), a[1].as_i64().unwrap(), a[2].as_i64().unwrap()]
        })
        .collect()
}

#[test]
fn linemod_parity_with_opencv() {
    let fx = fixture();
    let dir = fx.dir.path();
    let threshold = 80.0;
    let cv = run_opencv(dir, threshold);

    // 1. Image filters: bit-exact.
    let blur = gaussian_blur_7x7(&fx.scene);
    assert_eq!(blur.data(), read_bin(&dir.join("blur.bin")).as_slice(), "GaussianBlur 7x7");
    let dx = sobel_3x3(&blur, SobelDirection::X);
    let dy = sobel_3x3(&blur, SobelDirection::Y);
    assert_eq!(dx.data(), read_i16(&dir.join("sobel_dx.bin")).as_slice(), "Sobel dx");
    assert_eq!(dy.data(), read_i16(&dir.join("sobel_dy.bin")).as_slice(), "Sobel dy");
    let pyr = pyr_down(&fx.scene, 160, 120).unwrap();
    assert_eq!(pyr.data(), read_bin(&dir.join("pyr.bin")).as_slice(), "pyrDown");
    let e3 = erode(&fx.cc_mask, &StructuringElement::rect(3, 3).unwrap(), 1);
    assert_eq!(e3.data(), read_bin(&dir.join("erode3.bin")).as_slice(), "erode 3x3");
    let d5 = dilate(&fx.cc_mask, &StructuringElement::rect(5, 5).unwrap(), 1);
    assert_eq!(d5.data(), read_bin(&dir.join("dilate5.bin")).as_slice(), "dilate 5x5");
    for (conn, file) in [(Connectivity::Four, "cc4.bin"), (Connectivity::Eight, "cc8.bin")] {
        let cc = connected_components(&fx.cc_mask, conn).unwrap();
        let ours: Vec<i32> = cc.labels.data().iter().map(|&v| v as i32).collect();
        assert_eq!(ours, read_i32(&dir.join(file)), "connected components {conn:?}");
    }

    // 2. Quantized orientations at both pyramid levels.
    let det = Detector::new(Line2dParams::default()).unwrap();
    let q = det.quantize(&fx.scene).unwrap();
    for (l, file) in ["quant_l0.bin", "quant_l1.bin"].iter().enumerate() {
        let theirs = read_bin(&dir.join(file));
        assert_eq!(theirs.len(), q[l].data().len());
        let same = theirs.iter().zip(q[l].data()).filter(|(a, b)| a == b).count();
        let frac = same as f64 / theirs.len() as f64;
        let edges = theirs.iter().filter(|&&v| v != 0).count();
        eprintln!("level {l}: quantized agreement {:.4}% ({edges} edge pixels)", 100.0 * frac);
        assert!(frac >= 0.99, "level {l}: only {frac} of quantized pixels agree");
        assert!(edges > 500, "level {l}: the scene has too few edges to test anything");
    }

    // 3. Templates: same feature count per level, (nearly) the same features.
    let cv_templates = cv["templates"].as_array().unwrap();
    let mut templates: Vec<Template> = Vec::new();
    for (k, (im, mask)) in fx.templ_images.iter().enumerate() {
        let t = det.extract_template(im, mask).unwrap();
        let ct = &cv_templates[k];
        assert!(!ct.is_null(), "OpenCV failed to extract template {k}");
        let bbox = ct["bbox"].as_array().unwrap();
        assert_eq!(bbox[0].as_i64().unwrap(), i64::from(t.source_x), "template {k} bbox x");
        assert_eq!(bbox[1].as_i64().unwrap(), i64::from(t.source_y), "template {k} bbox y");
        for (l, lv) in t.levels.iter().enumerate() {
            let theirs = features_of(&ct["levels"][l]);
            assert_eq!(theirs.len(), lv.features.len(), "template {k} level {l} count");
            assert_eq!(ct["levels"][l]["width"].as_i64().unwrap(), i64::from(lv.width));
            assert_eq!(ct["levels"][l]["height"].as_i64().unwrap(), i64::from(lv.height));
            let ours: Vec<[i64; 3]> = lv
                .features
                .iter()
                .map(|f| [i64::from(f.x), i64::from(f.y), i64::from(f.label)])
                .collect();
            let same = ours.iter().filter(|f| theirs.contains(f)).count();
            eprintln!("template {k} level {l}: {same}/{} identical features", ours.len());
            assert!(same * 100 >= ours.len() * 95, "template {k} level {l}: {same} identical");
        }
        templates.push(t);
    }

    // 4. Matching: best match per template within 1 px and 2 points of OpenCV's.
    let prepared = det.prepare(&fx.scene).unwrap();
    let ours = det.match_templates(&prepared, &templates, threshold, None).unwrap();
    let theirs: Vec<[f64; 4]> = cv["matches"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            let a = m.as_array().unwrap();
            [0, 1, 2, 3].map(|i| a[i].as_f64().unwrap())
        })
        .collect();
    eprintln!("matches: ours {}, OpenCV {}", ours.len(), theirs.len());
    assert_eq!(ours.len(), theirs.len(), "number of matches");
    for (k, t) in templates.iter().enumerate() {
        let mine = ours.iter().find(|m| m.template_id == k).expect("our match");
        let cvm = theirs.iter().find(|m| m[0] as usize == k).expect("OpenCV match");
        eprintln!("template {k}: ours {mine:?}, OpenCV {cvm:?}");
        assert!((f64::from(mine.x) - cvm[1]).abs() <= 1.0, "template {k} x");
        assert!((f64::from(mine.y) - cvm[2]).abs() <= 1.0, "template {k} y");
        assert!((f64::from(mine.similarity) - cvm[3]).abs() <= 2.0, "template {k} score");
        // And both found the object where it was placed (grid step T = 5).
        let expect_x = f64::from(t.source_x) + fx.shifts[k][0];
        let expect_y = f64::from(t.source_y) + fx.shifts[k][1];
        assert!((f64::from(mine.x) - expect_x).abs() <= 3.0, "template {k} at {expect_x}");
        assert!((f64::from(mine.y) - expect_y).abs() <= 3.0, "template {k} at {expect_y}");
    }
}

/// Paper §III-B-1 Case 2: an occluder covering part of the object adds an edge that does
/// not belong to it; masking the occluded boundary (O_s of the object with the occluder)
/// must raise the object's score at its true place.
#[test]
fn occluded_boundary_mask_ignores_the_occluders_gradients() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (obj, col) = objects()[2].clone();
    let (templ_im, templ_ids) = render(120, 120, &[(obj.clone(), col)], 2.0, &mut rng);
    let det = Detector::new(Line2dParams::default()).unwrap();
    let t = det.extract_template(&templ_im, &mask_of(&templ_ids, 0)).unwrap();
    let shift = [80.0, 60.0];
    // The occluder: a slanted bar over the object's right part (drawn on top).
    let occluder =
        Shape::Polygon(vec![[150.0, 60.0], [240.0, 60.0], [240.0, 200.0], [170.0, 200.0]]);
    let shapes = vec![(obj.shifted(shift[0], shift[1]), col), (occluder, [60, 180, 90])];
    let (scene, ids) = render(320, 240, &shapes, 2.0, &mut rng);
    let b = instance_boundaries(&ids, &BoundaryParams::default()).unwrap();
    // O_s(object, occluder): the visible boundary where the object (id 0) meets id 1 — the
    // occluder's contour, whose gradients do not belong to the object.
    let o = b.overlap(0, 1).expect("object and occluder touch");
    let mut occluded = b.mask_of(&o.overlapping).unwrap();
    // Plus the object's own contour hidden under the occluder (known from its unoccluded
    // silhouette, as a render at the hypothesised pose gives it): nothing can be seen there.
    let (_, alone) = render(320, 240, &shapes[..1], 0.0, &mut rng);
    let full = instance_boundaries(&alone, &BoundaryParams::default()).unwrap();
    for p in &full.boundary_of(0).unwrap().boundary {
        if ids.get(p.x as usize, p.y as usize, 0) == Some(1) {
            occluded.set(p.x as usize, p.y as usize, 0, 255);
        }
    }
    let empty = Image::<u8>::zeros(320, 240, 1).unwrap();
    let prepared = det.prepare(&scene).unwrap();
    // The instance's bounding box (visible part plus occluded part: the template's box).
    let roi = Roi {
        x: (f64::from(t.source_x) + shift[0]) as usize,
        y: (f64::from(t.source_y) + shift[1]) as usize,
        width: t.levels[0].width as usize + 1,
        height: t.levels[0].height as usize + 1,
    };
    let params = OcclusionParams::default();
    let score_at_truth = |mask: &Image<u8>| {
        let hyps = det
            .match_occlusion_aware(&prepared, std::slice::from_ref(&t), mask, roi, 0.0, &params)
            .unwrap();
        assert!(hyps.len() <= params.top_k);
        eprintln!("{} hypotheses, best {:?}", hyps.len(), hyps.first());
        let ex = f64::from(t.source_x) + shift[0];
        let ey = f64::from(t.source_y) + shift[1];
        hyps.iter()
            .filter(|h| {
                (f64::from(h.detection.x) - ex).abs() <= 5.0
                    && (f64::from(h.detection.y) - ey).abs() <= 5.0
            })
            .map(|h| (h.detection.similarity, h.visible_features))
            .fold((0.0f32, 0usize), |a, b| if b.0 > a.0 { b } else { a })
    };
    let (without, vis_without) = score_at_truth(&empty);
    let (with, vis_with) = score_at_truth(&occluded);
    eprintln!(
        "score at truth: without mask {without} ({vis_without} features), with {with} ({vis_with})"
    );
    assert_eq!(vis_without, 63);
    assert!(vis_with < 63, "the mask must hide some features");
    assert!(with > without + 5.0, "masked {with} vs unmasked {without}");
}
