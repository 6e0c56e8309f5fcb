use super::*;
use crate::sim::test_scene;

fn lamp(position_cam_m: [f64; 3]) -> PointLight {
    PointLight { position_cam_m, intensity_rgb: [1.2; 3], radius_m: 0.05 }
}

fn inputs<'a>(s: &'a test_scene::Scene, materials: &'a [MetalMaterial]) -> ShadingInputs<'a> {
    ShadingInputs {
        width: s.width,
        height: s.height,
        depth_m: &s.depth_m,
        normals_cam: &s.normals_cam,
        instance_ids: &s.instance_ids,
        materials,
        intrinsics: &s.intrinsics,
    }
}

fn luminance(c: [f32; 3]) -> f64 {
    f64::from(c[0] + c[1] + c[2]) / 3.0
}

#[test]
fn specular_peak_moves_when_the_normal_rotates() {
    let params = ShadingParams::default();
    let steel = MetalMaterial { f0_rgb: MetalKind::Steel.f0_rgb(), roughness: 0.25 };
    let lights = [lamp([0.0, -0.3, -0.2])];
    // A column of points on a plate at 0.7 m; find where the specular lobe peaks.
    let peak_row = |tilt_rad: f64| {
        let n = [0.0, tilt_rad.sin(), -tilt_rad.cos()];
        (0..200usize)
            .map(|i| {
                let y = -0.3 + 0.003 * i as f64;
                let l = shade_pixel([0.0, y, 0.7], n, Some(&steel), &lights, &params);
                (i, l[1])
            })
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map_or(0, |(i, _)| i)
    };
    let (a, b) = (peak_row(0.0), peak_row(6f64.to_radians()));
    // The untilted mirror point of the lamp is at y ≈ −0.131 m (row 56); tilting the normal by
    // 6° moves it by ~2·6° of view angle, tens of rows.
    assert!((50..=62).contains(&a), "untilted peak row {a}");
    assert!(a.abs_diff(b) > 10, "peak rows {a} → {b}");
}

#[test]
fn diffuse_tote_is_view_independent_and_metal_is_not() {
    let params = ShadingParams::default();
    let lights = [lamp([0.2, -0.2, -0.3])];
    let n = [0.0, 0.0, -1.0];
    // Same point, same light, two cameras: move the camera by shifting the point and the
    // lamp together.
    let shift = [0.15, 0.1, 0.0];
    let moved = [lamp([0.35, -0.1, -0.3])];
    let a = shade_pixel([0.0, 0.0, 0.7], n, None, &lights, &params);
    let b = shade_pixel(shift.zip_add([0.0, 0.0, 0.7]), n, None, &moved, &params);
    assert!((a[0] - b[0]).abs() < 1e-12 * a[0].max(1.0), "{a:?} vs {b:?}");
    let chrome = MetalMaterial { f0_rgb: MetalKind::Chrome.f0_rgb(), roughness: 0.05 };
    let ma = shade_pixel([0.0, 0.0, 0.7], n, Some(&chrome), &lights, &params);
    let mb = shade_pixel([0.15, 0.1, 0.7], n, Some(&chrome), &moved, &params);
    assert!((ma[0] - mb[0]).abs() > 0.01 * ma[0].max(mb[0]), "{ma:?} vs {mb:?}");
}

trait ZipAdd {
    fn zip_add(self, o: [f64; 3]) -> [f64; 3];
}

impl ZipAdd for [f64; 3] {
    fn zip_add(self, o: [f64; 3]) -> [f64; 3] {
        [self[0] + o[0], self[1] + o[1], self[2] + o[2]]
    }
}

#[test]
fn chrome_under_a_lamp_saturates_and_tote_does_not() {
    let s = test_scene::standard();
    let chrome = random_materials(MetalKind::Chrome, 4, 1);
    // A lamp whose mirror image in the facing plate (instance 0, z = 0.66 m, centre
    // (−0.08, −0.05)) lies on the camera ray through the plate centre.
    let lights = [lamp([-0.172, -0.1075, -0.1]), lamp([0.4, 0.3, -0.3])];
    let img =
        shade_with_lights(&inputs(&s, &chrome), &ShadingParams::default(), &lights, 3).unwrap();
    assert_eq!(img.rgb.len(), 3 * (s.width * s.height) as usize);
    assert!(img.radiance_rgb.iter().all(|c| c.iter().all(|x| x.is_finite() && *x >= 0.0)));
    let saturated = |id: u32| {
        (0..s.instance_ids.len())
            .filter(|&i| s.instance_ids[i] == id)
            .filter(|&i| img.rgb[3 * i..3 * i + 3].iter().all(|&c| c == 255))
            .count()
    };
    assert!(saturated(0) > 20, "saturated chrome pixels {}", saturated(0));
    assert_eq!(saturated(NO_INSTANCE), 0);
    // The floor is smooth: its luminance varies slowly (no highlight), and is mid-range.
    let floor: Vec<f64> = (0..s.instance_ids.len())
        .filter(|&i| s.instance_ids[i] == NO_INSTANCE)
        .map(|i| luminance(img.radiance_rgb[i]))
        .collect();
    let (lo, hi) = floor.iter().fold((f64::MAX, 0.0_f64), |(a, b), &x| (a.min(x), b.max(x)));
    assert!(lo > 0.03 && hi < 0.9, "floor radiance {lo}..{hi}");
}

#[test]
fn shading_is_deterministic_and_noise_is_seeded() {
    let s = test_scene::standard();
    let m = random_materials(MetalKind::Steel, 4, 2);
    let p = ShadingParams::default();
    let a = shade(&inputs(&s, &m), &p, 8).unwrap();
    let b = shade(&inputs(&s, &m), &p, 8).unwrap();
    let c = shade_with_lights(&inputs(&s, &m), &p, &a.lights, 9).unwrap();
    assert_eq!(a, b);
    assert!((2..=4).contains(&a.lights.len()));
    assert_eq!(a.radiance_rgb, c.radiance_rgb);
    assert_ne!(a.rgb, c.rgb);
    assert!(m.iter().all(|x| (0.15..=0.4).contains(&x.roughness)));
}

#[test]
fn shading_rejects_unknown_instances() {
    let s = test_scene::standard();
    let m = random_materials(MetalKind::Steel, 2, 2);
    assert!(matches!(
        shade(&inputs(&s, &m), &ShadingParams::default(), 0),
        Err(ShadingError::Buffer(BufferError::InstanceId { .. }))
    ));
}
