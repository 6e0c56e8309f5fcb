use super::*;
use crate::sim::test_scene::{self, Scene};

const ROUGHNESS: [f32; 4] = [0.15, 0.15, 0.15, 0.15];

fn inputs<'a>(s: &'a Scene, roughness: &'a [f32]) -> DepthInputs<'a> {
    DepthInputs {
        width: s.width,
        height: s.height,
        depth_m: &s.depth_m,
        normals_cam: &s.normals_cam,
        instance_ids: &s.instance_ids,
        surface: &s.surface,
        roughness,
        intrinsics: &s.intrinsics,
    }
}

/// Valid fraction of LC pixels of the parts and of the floor.
fn valid_fractions(s: &Scene, lc: &LcDepth) -> (f64, f64) {
    let (mut part, mut part_ok, mut floor, mut floor_ok) = (0usize, 0usize, 0usize, 0usize);
    for (i, &id) in s.instance_ids.iter().enumerate() {
        let ok = lc.depth.depth_m[i] > 0.0;
        if id == NO_INSTANCE {
            floor += 1;
            floor_ok += usize::from(ok);
        } else {
            part += 1;
            part_ok += usize::from(ok);
        }
    }
    (part_ok as f64 / part as f64, floor_ok as f64 / floor as f64)
}

#[test]
fn lc_default_calibration_misses_parts_keeps_floor() {
    let s = test_scene::standard();
    let stats: Vec<(f64, f64)> = (0..6)
        .map(|seed| {
            let lc = lc_depth(&inputs(&s, &ROUGHNESS), &LcDepthParams::default(), seed).unwrap();
            valid_fractions(&s, &lc)
        })
        .collect();
    for (seed, (part, floor)) in stats.iter().enumerate() {
        eprintln!("seed {seed}: part valid {part:.3}, floor valid {floor:.3}");
    }
    for &(part, floor) in &stats {
        assert!((0.4..=0.7).contains(&part), "part valid fraction {part}");
        assert!(floor > 0.9, "floor valid fraction {floor}");
    }
    // The same at the native 1280×720.
    let full = test_scene::standard_at(1.0);
    for seed in 0..2 {
        let lc = lc_depth(&inputs(&full, &ROUGHNESS), &LcDepthParams::default(), seed).unwrap();
        let (part, floor) = valid_fractions(&full, &lc);
        eprintln!("1280×720 seed {seed}: part valid {part:.3}, floor valid {floor:.3}");
        assert!((0.4..=0.7).contains(&part) && floor > 0.9, "{part} / {floor}");
    }
    // Per-patch: the plate facing the camera (mirror of the projector) is lost far more than
    // the 50° plate.
    let lc = lc_depth(&inputs(&s, &ROUGHNESS), &LcDepthParams::default(), 7).unwrap();
    let frac = |id: u32| {
        let px: Vec<usize> =
            (0..s.instance_ids.len()).filter(|&i| s.instance_ids[i] == id).collect();
        px.iter().filter(|&&i| lc.depth.depth_m[i] > 0.0).count() as f64 / px.len() as f64
    };
    eprintln!(
        "valid per patch: facing {:.2}, 25° {:.2}, 50° {:.2}, cylinder {:.2}",
        frac(0),
        frac(1),
        frac(2),
        frac(3)
    );
    assert!(frac(0) < 0.4 && frac(2) > frac(0) + 0.3, "facing {} vs 50° {}", frac(0), frac(2));
}

#[test]
fn rougher_metal_has_fewer_holes() {
    let s = test_scene::standard();
    let p = LcDepthParams::default();
    let shiny = lc_depth(&inputs(&s, &[0.05; 4]), &p, 1).unwrap();
    let rough = lc_depth(&inputs(&s, &[0.8; 4]), &p, 1).unwrap();
    let (r, sh) = (valid_fractions(&s, &rough).0, valid_fractions(&s, &shiny).0);
    assert!(r > sh + 0.15, "rough {r} vs shiny {sh}");
}

#[test]
fn stereo_shadow_is_left_of_foreground_with_predicted_width() {
    let k = Intrinsics::d415_color_1280x720().scaled(0.5);
    let plate = test_scene::tilted_rect([0.0, 0.0, 0.6], 0.0, 0.0, 0.04, 0.04);
    let s = test_scene::render(&k, 0.8, &[plate]);
    let shadow = stereo_shadow(&s.depth_m, s.width as usize, k.fx, 0.055);
    let row = (k.cy.round() as usize) * s.width as usize;
    let left_edge = (k.cx - 0.04 / 0.6 * k.fx).ceil() as usize;
    let right_edge = (k.cx + 0.04 / 0.6 * k.fx).floor() as usize;
    let width: usize = (0..s.width as usize).filter(|&u| shadow[row + u]).count();
    let predicted = k.fx * 0.055 * (1.0 / 0.6 - 1.0 / 0.8);
    assert!((width as f64 - predicted).abs() <= 2.0, "{width} vs {predicted}");
    assert!((left_edge - width..left_edge).all(|u| shadow[row + u]));
    assert!(!(left_edge..s.width as usize).any(|u| shadow[row + u]), "right {right_edge}");
    // The LC status reports them.
    let lc = lc_depth(&inputs(&s, &[1.0]), &LcDepthParams::default(), 0).unwrap();
    assert_eq!(lc.status[row + left_edge - 2], PixelStatus::StereoShadow);
}

#[test]
fn axial_noise_grows_with_z_squared() {
    let k = Intrinsics::d415_color_1280x720().scaled(0.5);
    let p = LcDepthParams {
        correlated_noise_fraction: 0.0,
        depth_unit_m: 0.0,
        dropouts_per_mpx: 0.0,
        ..Default::default()
    };
    let sigma_at = |z: f64| {
        let s = test_scene::render(&k, z, &[]);
        let lc = lc_depth(&inputs(&s, &[]), &p, 3).unwrap();
        let d: Vec<f64> =
            lc.depth.depth_m.iter().filter(|&&x| x > 0.0).map(|&x| f64::from(x) - z).collect();
        (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt()
    };
    let (s1, s2) = (sigma_at(0.7), sigma_at(1.4));
    let expected = 0.7 * 0.7 * 0.08 / (k.fx * 0.055);
    assert!((s1 / expected - 1.0).abs() < 0.05, "{s1} vs {expected}");
    assert!((s2 / s1 - 4.0).abs() < 0.25, "ratio {}", s2 / s1);
}

#[test]
fn hc_is_dense_and_accurate() {
    let s = test_scene::standard();
    let hc = hc_depth(&inputs(&s, &ROUGHNESS), &HcDepthParams::default(), 5).unwrap();
    let err: Vec<f64> =
        hc.depth_m.iter().zip(&s.depth_m).map(|(a, b)| f64::from(*a) - f64::from(*b)).collect();
    assert!(hc.depth_m.iter().all(|&z| z > 0.0));
    let rms = (err.iter().map(|e| e * e).sum::<f64>() / err.len() as f64).sqrt();
    assert!(rms <= 0.0005 && rms > 0.0001, "rms {rms}");
}

#[test]
fn grazing_diffuse_surfaces_lose_depth() {
    let k = Intrinsics::d415_color_1280x720().scaled(0.25);
    let steep = test_scene::tilted_rect([0.0, 0.0, 0.6], 0.0, 82f64.to_radians(), 0.3, 0.3);
    let mut s = test_scene::render(&k, 0.8, &[steep]);
    s.surface.iter_mut().for_each(|c| *c = SurfaceClass::Diffuse);
    let lc = lc_depth(&inputs(&s, &[1.0]), &LcDepthParams::default(), 2).unwrap();
    let (valid, _) = valid_fractions(&s, &lc);
    assert!(valid < 0.4, "valid {valid}");
}

#[test]
fn flying_pixels_sit_between_foreground_and_background() {
    let k = Intrinsics::d415_color_1280x720().scaled(0.5);
    let plate = test_scene::tilted_rect([0.0, 0.0, 0.6], 0.0, 0.0, 0.04, 0.04);
    let s = test_scene::render(&k, 0.8, &[plate]);
    let p = LcDepthParams {
        flying_pixel_prob: 1.0,
        dropouts_per_mpx: 0.0,
        subpixel_px: 0.0,
        depth_unit_m: 0.0,
        ..Default::default()
    };
    let lc = lc_depth(&inputs(&s, &[1.0]), &p, 4).unwrap();
    let mixed = lc.depth.depth_m.iter().filter(|&&z| z > 0.605 && z < 0.795).count();
    // The right edge and the top/bottom edges (no shadow there) yield one band each side.
    assert!(mixed > 100, "mixed {mixed}");
    let p0 = LcDepthParams { flying_pixel_prob: 0.0, ..p };
    let lc0 = lc_depth(&inputs(&s, &[1.0]), &p0, 4).unwrap();
    assert_eq!(lc0.depth.depth_m.iter().filter(|&&z| z > 0.605 && z < 0.795).count(), 0);
}

#[test]
fn lc_is_deterministic_and_seeded() {
    let s = test_scene::standard();
    let p = LcDepthParams::default();
    let a = lc_depth(&inputs(&s, &ROUGHNESS), &p, 9).unwrap();
    let b = lc_depth(&inputs(&s, &ROUGHNESS), &p, 9).unwrap();
    let c = lc_depth(&inputs(&s, &ROUGHNESS), &p, 10).unwrap();
    assert_eq!(a, b);
    assert_ne!(a.depth.depth_m, c.depth.depth_m);
}

#[test]
fn bad_inputs_are_reported() {
    let s = test_scene::standard();
    let mut inp = inputs(&s, &ROUGHNESS);
    let short = &s.depth_m[1..];
    inp.depth_m = short;
    assert!(matches!(
        lc_depth(&inp, &LcDepthParams::default(), 0),
        Err(DepthModelError::Buffer(BufferError::Length { name: "depth_m", .. }))
    ));
    let inp = inputs(&s, &ROUGHNESS[..2]);
    assert!(matches!(
        hc_depth(&inp, &HcDepthParams::default(), 0),
        Err(DepthModelError::Buffer(BufferError::InstanceId { .. }))
    ));
    let p = LcDepthParams { specular_hole_prob: 1.5, ..Default::default() };
    assert!(matches!(
        lc_depth(&inputs(&s, &ROUGHNESS), &p, 0),
        Err(DepthModelError::Param { field: "specular_hole_prob", .. })
    ));
}

#[test]
fn dropouts_are_clustered_blobs() {
    let k = Intrinsics::d415_color_1280x720().scaled(0.5);
    let s = test_scene::render(&k, 0.7, &[]);
    let p = LcDepthParams { dropouts_per_mpx: 200.0, ..Default::default() };
    let lc = lc_depth(&inputs(&s, &[]), &p, 12).unwrap();
    let w = s.width as usize;
    let drops: Vec<usize> =
        (0..lc.status.len()).filter(|&i| lc.status[i] == PixelStatus::Dropout).collect();
    // ~46 blobs of radius 3–14 px: thousands of pixels, almost all with a dropped neighbour.
    assert!(drops.len() > 2000, "{} dropout pixels", drops.len());
    let clustered = drops
        .iter()
        .filter(|&&i| {
            let (u, v) = (i % w, i / w);
            (u > 0 && lc.status[i - 1] == PixelStatus::Dropout)
                || (u + 1 < w && lc.status[i + 1] == PixelStatus::Dropout)
                || (v > 0 && lc.status[i - w] == PixelStatus::Dropout)
        })
        .count();
    assert!(clustered as f64 > 0.95 * drops.len() as f64);
    assert!(drops.iter().all(|&i| lc.depth.depth_m[i] == 0.0));
    let none = LcDepthParams { dropouts_per_mpx: 0.0, ..Default::default() };
    let lc0 = lc_depth(&inputs(&s, &[]), &none, 12).unwrap();
    assert!(!lc0.status.contains(&PixelStatus::Dropout));
}

/// Realistic-model parameters with noise, holes, dropouts and flying pixels off, so one
/// wrong-depth effect can be seen alone; all R-effects off too (enable per test).
fn isolated() -> LcDepthParams {
    LcDepthParams {
        model: LcModel::Realistic,
        subpixel_px: 0.0,
        depth_unit_m: 0.0,
        dropouts_per_mpx: 0.0,
        flying_pixel_prob: 0.0,
        specular_hole_prob: 0.0,
        metal_base_hole_prob: 0.0,
        grazing_hole_prob: 0.0,
        bleed_prob: 0.0,
        mirror_prob: 0.0,
        highlight_disparity_bias_px: 0.0,
        ..Default::default()
    }
}

/// Every valid LC pixel has exactly the ideal depth.
fn exact_where_valid(lc: &LcDepth, s: &Scene) -> bool {
    lc.depth.depth_m.iter().zip(&s.depth_m).all(|(&a, &b)| a == 0.0 || a == b)
}

fn holes_of(p: &LcDepthParams) -> LcDepthParams {
    LcDepthParams { model: LcModel::Holes, ..p.clone() }
}

#[test]
fn bleeding_fattens_a_foreground_plate_by_the_window_half_size() {
    let k = Intrinsics::d415_color_1280x720().scaled(0.5);
    let plate = test_scene::tilted_rect([0.0, 0.0, 0.6], 0.0, 0.0, 0.04, 0.04);
    let s = test_scene::render(&k, 0.8, &[plate]);
    let p = LcDepthParams { bleed_prob: 1.0, ..isolated() };
    let lc = lc_depth(&inputs(&s, &[1.0]), &p, 1).unwrap();
    let w = s.width as usize;
    let (row, col) = ((k.cy.round() as usize) * w, k.cx.round() as usize);
    let near = |i: usize| lc.depth.depth_m[i] > 0.0 && lc.depth.depth_m[i] < 0.7;
    let plate_cols = (0..w).filter(|&u| s.depth_m[row + u] < 0.7).count();
    let lc_cols = (0..w).filter(|&u| near(row + u)).count();
    // Right edge: 3 px (the window half-size); left edge: stereo shadow, nothing to bleed.
    assert_eq!(lc_cols, plate_cols + 3);
    let first_plate = (0..w).find(|&u| s.depth_m[row + u] < 0.7).unwrap();
    assert!(!near(row + first_plate - 1));
    let last_plate = (0..w).rev().find(|&u| s.depth_m[row + u] < 0.7).unwrap();
    assert!((1..=3).all(|d| near(row + last_plate + d)) && !near(row + last_plate + 4));
    assert_eq!(lc.artifacts[row + last_plate + 2], DepthArtifact::Bleeding);
    assert!((lc.depth.depth_m[row + last_plate + 2] - 0.6).abs() < 1e-6);
    // Above and below too: 3 px each.
    let plate_rows = (0..s.height as usize).filter(|&v| s.depth_m[v * w + col] < 0.7).count();
    let lc_rows = (0..s.height as usize).filter(|&v| near(v * w + col)).count();
    assert_eq!(lc_rows, plate_rows + 6);
    // The holes model keeps the edge where it is.
    let old = lc_depth(&inputs(&s, &[1.0]), &holes_of(&p), 1).unwrap();
    assert_eq!(
        (0..w)
            .filter(|&u| old.depth.depth_m[row + u] > 0.0 && old.depth.depth_m[row + u] < 0.7)
            .count(),
        plate_cols
    );
    assert!(old.artifacts.iter().all(|&a| a == DepthArtifact::None));
}

#[test]
fn a_tilted_mirror_reports_the_virtual_image_of_the_floor() {
    let k = Intrinsics::d415_color_1280x720().scaled(0.5);
    let tilt = 60f64.to_radians();
    let mirror = test_scene::tilted_rect([0.0, -0.05, 0.6], tilt, 0.0, 0.03, 0.02);
    let floor_m = 0.7;
    let s = test_scene::render(&k, floor_m, &[mirror]);
    let p = LcDepthParams { mirror_prob: 1.0, ..isolated() };
    let lc = lc_depth(&inputs(&s, &[0.0]), &p, 3).unwrap();
    let plate: Vec<usize> = (0..s.depth_m.len()).filter(|&i| s.instance_ids[i] == 0).collect();
    let mirrored: Vec<usize> =
        plate.iter().copied().filter(|&i| lc.artifacts[i] == DepthArtifact::Mirror).collect();
    // p = 1 · (1 − 0)² · |n_floor · r| = cos 60° = 0.5 of the plate, drawn in patches.
    let frac = mirrored.len() as f64 / plate.len() as f64;
    assert!((0.25..=0.75).contains(&frac), "mirrored fraction {frac}");
    let w = s.width as usize;
    for &i in &mirrored {
        let (u, v) = ((i % w) as f64, (i / w) as f64);
        let pt = k.deproject(u, v, f64::from(s.depth_m[i]));
        let pt = [pt.x, pt.y, pt.z];
        let d = normalize(pt);
        let n = normalize(s.normals_cam[i].map(f64::from));
        let r = specular::reflect(d, n);
        let path = (floor_m - pt[2]) / r[2];
        let expected = pt[2] + path * pt[2] / dot(pt, pt).sqrt();
        let got = f64::from(lc.depth.depth_m[i]);
        assert!((got - expected).abs() < 0.001, "pixel {i}: {got} vs {expected}");
        // Too far by about a tenth of a metre: well behind the floor itself.
        assert!(got > floor_m + 0.05);
    }
    let old = lc_depth(&inputs(&s, &[0.0]), &holes_of(&p), 3).unwrap();
    assert!(exact_where_valid(&old, &s), "the holes model has no mirror images");
}

#[test]
fn smoothing_lowers_a_thin_ridge() {
    let k = Intrinsics::d415_color_1280x720().scaled(0.5);
    // 3 mm wide (≈ 2 px) and 4 mm proud of the floor.
    let ridge = test_scene::tilted_rect([0.0, 0.0, 0.696], 0.0, 0.0, 0.03, 0.0015);
    let s = test_scene::render(&k, 0.7, &[ridge]);
    let p = isolated();
    let lc = lc_depth(&inputs(&s, &[1.0]), &p, 0).unwrap();
    let ridge_px: Vec<usize> = (0..s.depth_m.len()).filter(|&i| s.instance_ids[i] == 0).collect();
    assert!(ridge_px.len() > 50);
    let mean =
        |d: &[f32]| ridge_px.iter().map(|&i| f64::from(d[i])).sum::<f64>() / ridge_px.len() as f64;
    let (ideal, got) = (mean(&s.depth_m), mean(&lc.depth.depth_m));
    assert!(got > ideal + 0.002 && got < 0.7, "ridge {got} vs ideal {ideal}");
    let old = lc_depth(&inputs(&s, &[1.0]), &holes_of(&p), 0).unwrap();
    assert!(exact_where_valid(&old, &s), "the holes model does not smooth");
}

#[test]
fn highlights_are_biased_too_far_by_z_squared() {
    let k = Intrinsics::d415_color_1280x720().scaled(0.5);
    let plate = test_scene::tilted_rect([0.0, 0.0, 0.6], 0.0, 0.0, 0.03, 0.03);
    let s = test_scene::render(&k, 0.8, &[plate]);
    let p = LcDepthParams { highlight_disparity_bias_px: 0.3, ..isolated() };
    let fxb = k.fx * p.baseline_m;
    let expected = fxb / (fxb / 0.6 - 0.3);
    // ≈ z² δ / (fx b) = 1.3 mm at 0.6 m with the half-resolution fx.
    assert!((expected - 0.6 - 0.36 * 0.3 / fxb).abs() < 1e-4);
    let shiny = lc_depth(&inputs(&s, &[0.0]), &p, 2).unwrap();
    let plate_px: Vec<usize> = (0..s.depth_m.len()).filter(|&i| s.instance_ids[i] == 0).collect();
    for &i in &plate_px {
        assert_eq!(shiny.artifacts[i], DepthArtifact::HighlightBias);
        let got = f64::from(shiny.depth.depth_m[i]);
        assert!((got - expected).abs() < 1e-5, "{got} vs {expected}");
    }
    // A rough part has no highlight; the floor never has one.
    let rough = lc_depth(&inputs(&s, &[0.9]), &p, 2).unwrap();
    assert!(plate_px.iter().all(|&i| rough.depth.depth_m[i] == s.depth_m[i]));
    assert!(!shiny
        .artifacts
        .iter()
        .enumerate()
        .any(|(i, &a)| { s.instance_ids[i] == NO_INSTANCE && a == DepthArtifact::HighlightBias }));
}

/// Fraction of valid part pixels whose depth is off by more than 5 mm (MoPR's depth
/// threshold).
fn wrong_fraction(s: &Scene, lc: &LcDepth) -> f64 {
    let part: Vec<usize> = (0..s.depth_m.len())
        .filter(|&i| s.instance_ids[i] != NO_INSTANCE && lc.depth.depth_m[i] > 0.0)
        .collect();
    let wrong =
        part.iter().filter(|&&i| (lc.depth.depth_m[i] - s.depth_m[i]).abs() > 0.005).count();
    wrong as f64 / part.len() as f64
}

#[test]
fn realistic_model_returns_wrong_depth_where_holes_only_removes_it() {
    let s = test_scene::standard();
    let real = LcDepthParams::default();
    assert_eq!(real.model, LcModel::Realistic);
    let holes = holes_of(&real);
    let (mut fr, mut fh) = (0.0, 0.0);
    for seed in 0..3 {
        let a = lc_depth(&inputs(&s, &ROUGHNESS), &real, seed).unwrap();
        let b = lc_depth(&inputs(&s, &ROUGHNESS), &holes, seed).unwrap();
        // Same holes: validity is decided before the wrong-depth effects.
        assert_eq!(a.status, b.status);
        fr += wrong_fraction(&s, &a) / 3.0;
        fh += wrong_fraction(&s, &b) / 3.0;
    }
    eprintln!("part pixels off by > 5 mm: realistic {fr:.3}, holes {fh:.3}");
    assert!(fh < 0.08, "holes {fh}");
    assert!(fr > fh + 0.05, "realistic {fr} vs holes {fh}");
}

#[test]
fn lc_model_names_round_trip() {
    for m in [LcModel::Holes, LcModel::Realistic] {
        assert_eq!(m.name().parse::<LcModel>().unwrap(), m);
    }
    assert!(matches!("mirror".parse::<LcModel>(), Err(DepthModelError::UnknownModel { .. })));
}
