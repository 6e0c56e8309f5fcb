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
