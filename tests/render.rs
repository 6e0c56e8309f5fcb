//! Integration tests of the CPU rasterizer against analytic geometry and an independent
//! brute-force ray caster (Möller–Trumbore over every triangle at each pixel centre).
// Test helpers outside `#[test]` functions panic on bad fixtures by design.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use glint::geometry::{Intrinsics, TriMesh};
use glint::render::{
    self, viz, BackFaces, CropWindow, EdgeConnectivity, EdgeFlags, RenderError, RenderInput,
    RenderInstance, RenderMesh, RenderOutput, RenderParams, Renderer, NO_INSTANCE,
};
use nalgebra::{Isometry3, Point3, Vector3};
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;

mod fixtures;

use fixtures::{
    cad_meshes, compare, cuboid, icosphere, pose, random_pose, ray, raycast, DEPTH_TOL_M,
};

fn render_scene(
    k: &Intrinsics,
    meshes: &[&RenderMesh],
    poses: &[Isometry3<f64>],
    window: Option<CropWindow>,
    params: &RenderParams,
) -> RenderOutput {
    let instances: Vec<RenderInstance<'_>> =
        meshes.iter().zip(poses).map(|(m, p)| RenderInstance { mesh: m, cam_t_obj: *p }).collect();
    render::run(&RenderInput { intrinsics: *k, instances: &instances, window }, params).unwrap()
}

// ---------------------------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------------------------

#[test]
fn tilted_plane_depth_matches_ray_plane_intersection() {
    let k = Intrinsics::d415_color_1280x720();
    let half = 0.15;
    let quad = TriMesh::new(
        vec![
            Point3::new(-half, -half, 0.0),
            Point3::new(half, -half, 0.0),
            Point3::new(half, half, 0.0),
            Point3::new(-half, half, 0.0),
        ],
        vec![[0, 1, 2], [0, 2, 3]],
    )
    .unwrap();
    let mesh = RenderMesh::new(&quad).unwrap();
    assert!(!mesh.is_watertight());
    for (aa, t) in [([0.5, 0.3, 0.1], [0.02, -0.01, 0.6]), ([-0.9, 0.2, 2.0], [0.0, 0.03, 0.45])] {
        let cam_t_obj = pose(aa, t);
        let out = render_scene(&k, &[&mesh], &[cam_t_obj], None, &RenderParams::default());
        let n = cam_t_obj.rotation * Vector3::z();
        let p0 = cam_t_obj.translation.vector;
        let obj_t_cam = cam_t_obj.inverse();
        // Model-frame margin standing for ~1.5 px at this range: the inside/outside decision
        // is only required away from the quad's border.
        let margin = 1.5 * 0.8 / k.fx;
        let (mut checked, mut max_err) = (0usize, 0.0f64);
        for v in 0..k.height as usize {
            for u in 0..k.width as usize {
                let d = ray(&k, u as f64, v as f64);
                let z = n.dot(&p0) / n.dot(&d);
                let hit = obj_t_cam * Point3::from(d * z);
                let inside = hit.x.abs().max(hit.y.abs());
                let depth = f64::from(out.depth_m()[out.index(u, v)]);
                if inside < half - margin {
                    assert!(depth > 0.0, "pixel ({u},{v}) inside the plane is not covered");
                } else if inside > half + margin {
                    assert_eq!(depth, 0.0, "pixel ({u},{v}) outside the plane is covered");
                }
                if depth > 0.0 {
                    let e = (depth - z).abs();
                    max_err = max_err.max(e);
                    assert!(e < DEPTH_TOL_M, "({u},{v}): {depth} vs analytic {z}");
                    checked += 1;
                }
            }
        }
        assert!(checked > 50_000, "plane covers only {checked} px");
        // The plane depth is exact up to f32 rounding: far below the 0.1 mm requirement.
        assert!(max_err < 2e-6, "max plane depth error {max_err} m");
        // Normals are the plane normal, facing the camera.
        let nf = if n.z > 0.0 { -n } else { n };
        let p = out.index(640, 360);
        let got = Vector3::from(out.normals()[p].map(f64::from));
        assert!((got - nf).norm() < 1e-5, "{got:?} vs {nf:?}");
    }
}

#[test]
fn cube_silhouette_matches_projected_hull_area() {
    let k = Intrinsics::d415_color_1280x720();
    let cube = cuboid(0.06, 0.06, 0.06);
    let mesh = RenderMesh::new(&cube).unwrap();
    assert!(mesh.is_watertight());
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..5 {
        let p = random_pose(&mut rng, 0.4..0.8);
        let out = render_scene(&k, &[&mesh], &[p], None, &RenderParams::default());
        let pts: Vec<(f64, f64)> = cube
            .vertices
            .iter()
            .map(|v| {
                let uv = k.project(&(p * v)).unwrap();
                (uv.x, uv.y)
            })
            .collect();
        let hull = glint::geometry::hull::convex_hull(pts);
        let (mut area, mut perimeter) = (0.0, 0.0);
        for i in 0..hull.len() {
            let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
            area += a.0 * b.1 - b.0 * a.1;
            perimeter += ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
        }
        let area = area.abs() / 2.0;
        let count = out.stats()[0].pixel_count as f64;
        assert!(
            (count - area).abs() <= 0.25 * perimeter,
            "silhouette {count} px vs hull area {area:.1} (perimeter {perimeter:.1})"
        );
        assert_eq!(count as usize, out.instance_ids().iter().filter(|&&i| i == 0).count());
    }
}

#[test]
fn icosphere_matches_analytic_sphere_and_ray_caster() {
    let k = Intrinsics::d415_color_1280x720();
    let radius = 0.03;
    let levels = 4;
    let sphere = icosphere(radius, levels);
    let mesh = RenderMesh::new(&sphere).unwrap();
    assert!(mesh.is_watertight() && mesh.has_vertex_normals());
    let centre = Vector3::new(0.01, -0.02, 0.5);
    let p = pose([0.3, -0.2, 0.5], centre.into());
    let out = render_scene(&k, &[&mesh], &[p], None, &RenderParams::default());
    // Faceting bound: the deepest face plane below the sphere.
    let sagitta = (0..sphere.triangles.len())
        .map(|t| {
            radius - sphere.face_normal_scaled(t).normalize().dot(&sphere.corners(t)[0].coords)
        })
        .fold(0.0, f64::max);
    assert!(sagitta < 5e-5, "{sagitta}");
    let mut checked = 0;
    for v in 0..k.height as usize {
        for u in 0..k.width as usize {
            let i = out.index(u, v);
            let depth = f64::from(out.depth_m()[i]);
            if depth == 0.0 {
                continue;
            }
            let d = ray(&k, u as f64, v as f64);
            // |z·d − c|² = r²: nearest root.
            let (a, b, c) =
                (d.dot(&d), -2.0 * d.dot(&centre), centre.dot(&centre) - radius * radius);
            let disc = b * b - 4.0 * a * c;
            assert!(disc >= -1e-12, "({u},{v}) rendered but the ray misses the sphere");
            let z_outer = (-b - disc.max(0.0).sqrt()) / (2.0 * a);
            let point = d * depth;
            let dist = (point - centre).norm();
            assert!(
                dist <= radius + 1e-6 && dist >= radius - sagitta - 1e-6,
                "({u},{v}): rendered point at {dist} from centre, radius {radius}"
            );
            assert!(depth >= z_outer - 1e-6);
            // Interpolated normals follow the sphere normal closely.
            let n = Vector3::from(out.normals()[i].map(f64::from));
            let expect = (point - centre).normalize();
            assert!(n.dot(&expect) > 0.999, "({u},{v}) normal {n:?} vs {expect:?}");
            checked += 1;
        }
    }
    assert!(checked > 5000);
    let window = CropWindow::full(&k);
    let reference = raycast(&k, window, &[(&sphere, p)], render::DEFAULT_NEAR_M);
    let agree = compare(&out, &reference);
    assert!(
        agree.within_tol >= 0.999 && agree.iou >= 0.999,
        "{:.5} {:.5}",
        agree.within_tol,
        agree.iou
    );
}

#[test]
fn cad_meshes_match_brute_force_ray_caster() {
    let k = Intrinsics::d415_color_1280x720();
    let meshes = cad_meshes();
    let mut rng = ChaCha8Rng::seed_from_u64(2025);
    for (m, tri) in meshes.iter().enumerate() {
        let mesh = RenderMesh::new(tri).unwrap();
        for trial in 0..3 {
            let p = random_pose(&mut rng, 0.3..0.7);
            for back_faces in [BackFaces::Auto, BackFaces::Keep] {
                let params = RenderParams { back_faces, ..RenderParams::default() };
                let out = render_scene(&k, &[&mesh], &[p], None, &params);
                let reference = raycast(&k, CropWindow::full(&k), &[(tri, p)], params.near_m);
                let a = compare(&out, &reference);
                assert!(
                    a.within_tol >= 0.999 && a.iou >= 0.999,
                    "obj {} trial {trial} {back_faces:?}: {:.5} within 0.1 mm, IoU {:.5}, max err {:.2e} m",
                    m + 1,
                    a.within_tol,
                    a.iou,
                    a.max_err_m
                );
                assert!(out.stats()[0].pixel_count > 500);
            }
        }
    }
}

/// Edge flags recomputed independently from the id and depth maps.
fn expected_flags(out: &RenderOutput, x: usize, y: usize, eight: bool) -> (u8, u32) {
    let (w, h) = (out.width() as isize, out.height() as isize);
    let ids = out.instance_ids();
    let depth = out.depth_m();
    let i = ids[out.index(x, y)];
    let offs: &[(isize, isize)] = if eight {
        &[(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (1, -1), (-1, 1), (1, 1)]
    } else {
        &[(-1, 0), (1, 0), (0, -1), (0, 1)]
    };
    let (mut f, mut nb) = (0u8, NO_INSTANCE);
    for &(dx, dy) in offs {
        let (nx, ny) = (x as isize + dx, y as isize + dy);
        if nx < 0 || ny < 0 || nx >= w || ny >= h {
            continue;
        }
        let q = out.index(nx as usize, ny as usize);
        let j = ids[q];
        if j == i {
            continue;
        }
        if j == NO_INSTANCE {
            f |= EdgeFlags::BACKGROUND;
        } else if nb == NO_INSTANCE || nb == j {
            nb = j;
            f |= EdgeFlags::INSTANCE;
            let (dp, dq) = (depth[out.index(x, y)], depth[q]);
            if dp < dq {
                f |= EdgeFlags::OCCLUDING;
            } else if dp > dq {
                f |= EdgeFlags::OCCLUDED;
            }
        } else {
            f |= EdgeFlags::SEVERAL;
        }
    }
    (f, nb)
}

#[test]
fn overlapping_instances_nearer_wins_with_touching_edges() {
    let k = Intrinsics::d415_color_1280x720();
    let cube = cuboid(0.05, 0.05, 0.05);
    let mesh = RenderMesh::new(&cube).unwrap();
    // Instance 0 behind, instance 1 in front and shifted so that it covers part of 0.
    let poses =
        [pose([0.2, 0.3, 0.1], [0.0, 0.0, 0.6]), pose([-0.3, 0.5, 0.2], [0.025, 0.01, 0.5])];
    for connectivity in [EdgeConnectivity::Four, EdgeConnectivity::Eight] {
        let params = RenderParams { connectivity, ..RenderParams::default() };
        let out = render_scene(&k, &[&mesh, &mesh], &poses, None, &params);
        let reference = raycast(
            &k,
            CropWindow::full(&k),
            &[(&cube, poses[0]), (&cube, poses[1])],
            params.near_m,
        );
        let same = out.instance_ids().iter().zip(&reference.id).filter(|(a, b)| a == b).count();
        assert!(
            same as f64 >= 0.9999 * reference.id.len() as f64,
            "ids differ on {} px",
            reference.id.len() - same
        );
        let s = out.stats();
        assert!(s[0].touching_count > 20 && s[1].touching_count > 20, "{s:?}");
        // Every edge pixel of 0 touching 1 is occluded; of 1 touching 0, occluding.
        let back_touch: Vec<_> = out.touching_edges(0, 1).collect();
        let front_touch: Vec<_> = out.touching_edges(1, 0).collect();
        assert_eq!(back_touch.len() as u32, s[0].touching_count);
        assert!(back_touch.iter().all(|e| e.flags.occluded() && !e.flags.occluding()));
        assert!(front_touch.iter().all(|e| e.flags.occluding() && !e.flags.occluded()));
        // Lists, per-pixel maps and an independent recomputation agree.
        let eight = connectivity == EdgeConnectivity::Eight;
        let mut listed = 0;
        for (id, st) in s.iter().enumerate() {
            for e in out.edges(id) {
                let p = out.index(e.x as usize, e.y as usize);
                assert_eq!(out.instance_ids()[p], id as u32);
                assert_eq!(out.edge_flags()[p], e.flags);
                assert_eq!(out.edge_neighbours()[p], e.neighbour);
            }
            listed += out.edges(id).len();
            let bbox = st.bbox.unwrap();
            let mask = out.mask(id as u32);
            assert_eq!(mask.iter().filter(|&&b| b).count() as u32, st.pixel_count);
            for (p, _) in mask.iter().enumerate().filter(|(_, &b)| b) {
                let (x, y) = ((p % out.width()) as u32, (p / out.width()) as u32);
                assert!(x >= bbox.x_min && x <= bbox.x_max && y >= bbox.y_min && y <= bbox.y_max);
            }
        }
        let mut on_edges = 0;
        for y in 0..out.height() {
            for x in 0..out.width() {
                let p = out.index(x, y);
                if out.instance_ids()[p] == NO_INSTANCE {
                    assert_eq!(out.edge_flags()[p].0, 0);
                    continue;
                }
                let (f, nb) = expected_flags(&out, x, y, eight);
                assert_eq!((out.edge_flags()[p].0, out.edge_neighbours()[p]), (f, nb), "({x},{y})");
                if f != 0 {
                    on_edges += 1;
                }
            }
        }
        assert_eq!(listed, on_edges);
    }
}

#[test]
fn crop_equals_window_of_full_render() {
    let k = Intrinsics::d415_color_1280x720();
    let tris = cad_meshes();
    let meshes: Vec<RenderMesh> = tris.iter().map(|m| RenderMesh::new(m).unwrap()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let refs: Vec<&RenderMesh> = (0..8).map(|i| &meshes[i % meshes.len()]).collect();
    let poses: Vec<_> = (0..8).map(|_| random_pose(&mut rng, 0.45..0.6)).collect();
    let mut params = RenderParams::default();
    let full = render_scene(&k, &refs, &poses, None, &params);
    for (x0, y0, w, h) in
        [(500, 250, 200, 200), (613, 301, 77, 131), (0, 0, 1280, 37), (1279, 719, 1, 1)]
    {
        let window = CropWindow { x0, y0, width: w, height: h };
        for parallel_min_pixels in [0, usize::MAX] {
            params.parallel_min_pixels = parallel_min_pixels;
            let crop = render_scene(&k, &refs, &poses, Some(window), &params);
            assert_eq!(crop.window(), window);
            for y in 0..h as usize {
                for x in 0..w as usize {
                    let p = crop.index(x, y);
                    let q = full.index(x + x0 as usize, y + y0 as usize);
                    assert_eq!(
                        crop.depth_m()[p].to_bits(),
                        full.depth_m()[q].to_bits(),
                        "({x},{y})"
                    );
                    assert_eq!(crop.instance_ids()[p], full.instance_ids()[q]);
                    assert_eq!(
                        crop.normals()[p].map(f32::to_bits),
                        full.normals()[q].map(f32::to_bits)
                    );
                    // Edges agree away from the crop border (outside neighbours are unknown).
                    let interior = x > 0 && y > 0 && x + 1 < w as usize && y + 1 < h as usize;
                    if interior {
                        assert_eq!(crop.edge_flags()[p], full.edge_flags()[q]);
                    }
                }
            }
        }
    }
    assert!(full.stats().iter().filter(|s| s.pixel_count > 0).count() >= 6);
}

#[test]
fn parallel_and_serial_renders_are_identical() {
    let k = Intrinsics::d415_color_1280x720();
    let tris = cad_meshes();
    let meshes: Vec<RenderMesh> = tris.iter().map(|m| RenderMesh::new(m).unwrap()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let refs: Vec<&RenderMesh> = (0..10).map(|i| &meshes[i % meshes.len()]).collect();
    let poses: Vec<_> = (0..10).map(|_| random_pose(&mut rng, 0.45..0.6)).collect();
    let serial = RenderParams { parallel_min_pixels: usize::MAX, ..RenderParams::default() };
    let parallel = RenderParams { parallel_min_pixels: 0, ..RenderParams::default() };
    let a = render_scene(&k, &refs, &poses, None, &serial);
    let b = render_scene(&k, &refs, &poses, None, &parallel);
    assert!(a.depth_m().iter().zip(b.depth_m()).all(|(x, y)| x.to_bits() == y.to_bits()));
    assert_eq!(a.instance_ids(), b.instance_ids());
    assert_eq!(a.normals(), b.normals());
    assert_eq!(a.edge_flags(), b.edge_flags());
    assert_eq!(a.stats(), b.stats());
    for i in 0..10 {
        assert_eq!(a.edges(i), b.edges(i));
    }
}

#[test]
fn triangle_crossing_near_plane_renders_its_visible_part() {
    let k = Intrinsics::new(500.0, 500.0, 159.5, 119.5, 320, 240).unwrap();
    // A long sloping triangle from z = 0.02 m (behind the near plane) to z = 1 m.
    let tri = TriMesh::new(
        vec![
            Point3::new(-0.02, 0.0, 0.02),
            Point3::new(0.02, 0.0, 0.02),
            Point3::new(0.0, 0.1, 1.0),
        ],
        vec![[0, 1, 2]],
    )
    .unwrap();
    let mesh = RenderMesh::new(&tri).unwrap();
    let near_m = 0.1;
    let params = RenderParams { near_m, ..RenderParams::default() };
    let out = render_scene(&k, &[&mesh], &[Isometry3::identity()], None, &params);
    let reference = raycast(&k, CropWindow::full(&k), &[(&tri, Isometry3::identity())], near_m);
    let a = compare(&out, &reference);
    assert!(a.iou >= 0.995 && a.within_tol == 1.0, "IoU {} within {}", a.iou, a.within_tol);
    let covered = out.stats()[0].pixel_count;
    assert!(covered > 300, "{covered}");
    let nearest = out.depth_m().iter().copied().filter(|&d| d > 0.0).fold(f32::INFINITY, f32::min);
    assert!(f64::from(nearest) >= near_m - 1e-6 && f64::from(nearest) < near_m + 0.01, "{nearest}");
}

#[test]
fn back_faces_of_open_meshes_are_kept_unless_culled() {
    let k = Intrinsics::new(500.0, 500.0, 99.5, 99.5, 200, 200).unwrap();
    // Counter-clockwise seen from +Z: its normal points away from the camera.
    let tri = TriMesh::new(
        vec![Point3::new(-0.1, -0.1, 0.5), Point3::new(0.1, -0.1, 0.5), Point3::new(0.0, 0.1, 0.5)],
        vec![[0, 1, 2]],
    )
    .unwrap();
    let n_model = tri.face_normal_scaled(0);
    assert!(n_model.z > 0.0, "the test triangle must face away from the camera");
    let mesh = RenderMesh::new(&tri).unwrap();
    let id = Isometry3::identity();
    for (back_faces, visible) in
        [(BackFaces::Auto, true), (BackFaces::Keep, true), (BackFaces::Cull, false)]
    {
        let params = RenderParams { back_faces, ..RenderParams::default() };
        let out = render_scene(&k, &[&mesh], &[id], None, &params);
        assert_eq!(out.stats()[0].pixel_count > 0, visible, "{back_faces:?}");
        if visible {
            let n = out.normals()[out.index(100, 100)];
            assert!((n[2] + 1.0).abs() < 1e-6, "normal must face the camera: {n:?}");
            assert!((out.depth_m()[out.index(100, 100)] - 0.5).abs() < 1e-6);
        }
    }
}

#[test]
fn reusing_a_renderer_keeps_its_buffers() {
    let k = Intrinsics::d415_color_1280x720();
    let tris = cad_meshes();
    let meshes: Vec<RenderMesh> = tris.iter().map(|m| RenderMesh::new(m).unwrap()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let instances: Vec<RenderInstance<'_>> = (0..10)
        .map(|i| RenderInstance {
            mesh: &meshes[i % 5],
            cam_t_obj: random_pose(&mut rng, 0.5..0.6),
        })
        .collect();
    let mut renderer = Renderer::new();
    for parallel_min_pixels in [0, usize::MAX] {
        let params = RenderParams { parallel_min_pixels, ..RenderParams::default() };
        let input = RenderInput { intrinsics: k, instances: &instances, window: None };
        let crops: Vec<RenderInput<'_>> = (0..4)
            .map(|round| RenderInput {
                window: Some(CropWindow {
                    x0: 100 * round,
                    y0: 50 * round,
                    width: 300,
                    height: 200,
                }),
                ..input
            })
            .collect();
        let first = renderer.render(&input, &params).unwrap().depth_m().to_vec();
        // Warm-up: every window once (bins and band scratch grow to the largest need).
        for crop in &crops {
            renderer.render(crop, &params).unwrap();
        }
        let bytes = renderer.reserved_bytes();
        let ptrs = |r: &Renderer| {
            let o = r.output();
            (
                o.depth_m().as_ptr(),
                o.instance_ids().as_ptr(),
                o.normals().as_ptr(),
                o.edge_flags().as_ptr(),
            )
        };
        let before = ptrs(&renderer);
        for round in 0..3 {
            for crop in &crops {
                renderer.render(crop, &params).unwrap();
            }
            renderer.render(&input, &params).unwrap();
            assert_eq!(renderer.reserved_bytes(), bytes, "round {round}");
            assert_eq!(ptrs(&renderer), before);
            assert_eq!(renderer.output().depth_m(), &first[..]);
        }
    }
}

#[test]
fn invalid_input_is_an_error_naming_it() {
    let k = Intrinsics::new(500.0, 500.0, 99.5, 99.5, 200, 200).unwrap();
    let mesh = RenderMesh::new(&cuboid(0.1, 0.1, 0.1)).unwrap();
    let inst = [RenderInstance { mesh: &mesh, cam_t_obj: Isometry3::translation(0.0, 0.0, 0.5) }];
    let p = RenderParams::default();
    let window = Some(CropWindow { x0: 150, y0: 0, width: 60, height: 10 });
    let e = render::run(&RenderInput { intrinsics: k, instances: &inst, window }, &p).unwrap_err();
    assert!(matches!(e, RenderError::Window { x0: 150, width: 60, .. }), "{e}");
    let mut bad = inst;
    bad[0].cam_t_obj.translation.vector.x = f64::NAN;
    let e =
        render::run(&RenderInput { intrinsics: k, instances: &bad, window: None }, &p).unwrap_err();
    assert_eq!(e, RenderError::NonFinitePose { instance: 0 });
    let near = RenderParams { near_m: 0.0, ..p };
    let e = render::run(&RenderInput { intrinsics: k, instances: &inst, window: None }, &near)
        .unwrap_err();
    assert!(matches!(e, RenderError::Params { field: "near_m", .. }), "{e}");
    let huge = Intrinsics { width: 100_000, ..k };
    let e = render::run(&RenderInput { intrinsics: huge, instances: &inst, window: None }, &p)
        .unwrap_err();
    assert!(matches!(e, RenderError::ImageSize { width: 100_000, .. }));
    let nan_k = Intrinsics { fx: f64::NAN, ..k };
    let e = render::run(&RenderInput { intrinsics: nan_k, instances: &inst, window: None }, &p)
        .unwrap_err();
    assert!(matches!(e, RenderError::Intrinsics { .. }));
    assert!(RenderMesh::new(&TriMesh::default()).is_err());
    // Empty scenes are fine.
    let out =
        render::run(&RenderInput { intrinsics: k, instances: &[], window: None }, &p).unwrap();
    assert!(out.depth_m().iter().all(|&d| d == 0.0) && out.instance_count() == 0);
}

#[test]
fn viz_writes_pictures() {
    let k = Intrinsics::new(600.0, 600.0, 159.5, 119.5, 320, 240).unwrap();
    let cube = RenderMesh::new(&cuboid(0.05, 0.05, 0.05)).unwrap();
    let sphere = RenderMesh::new(&icosphere(0.03, 3)).unwrap();
    let out = render_scene(
        &k,
        &[&cube, &sphere],
        &[pose([0.4, 0.5, 0.0], [0.0, 0.0, 0.5]), pose([0.0, 0.0, 0.0], [0.03, 0.0, 0.45])],
        None,
        &RenderParams::default(),
    );
    let dir = tempfile::tempdir().unwrap();
    viz::save_all(&out, dir.path(), "scene").unwrap();
    for kind in ["depth", "normals", "ids", "edges"] {
        let img = image::open(dir.path().join(format!("scene_{kind}.png"))).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (320, 240));
        assert_eq!(img.get_pixel(0, 0).0, [0, 0, 0], "{kind}: background must be black");
        assert_ne!(img.get_pixel(160, 120).0, [0, 0, 0], "{kind}: the objects must show");
    }
    let edges = viz::edge_image(&out);
    let occluding = edges.pixels().filter(|p| p.0 == viz::EDGE_OCCLUDING_RGB).count();
    assert!(occluding > 10);
    assert_eq!(viz::turbo(0.0), [35, 23, 27]);
    assert_ne!(viz::instance_colour(0), viz::instance_colour(1));
}

#[test]
fn instances_outside_the_window_are_rejected_cheaply_but_correctly() {
    let k = Intrinsics::d415_color_1280x720();
    let mesh = RenderMesh::new(&icosphere(0.02, 2)).unwrap();
    let s = mesh.bounding_sphere();
    assert!((s.radius_m - 0.02).abs() < 1e-6);
    // One sphere straddles the window's left border: it must still be drawn.
    let window = CropWindow { x0: 600, y0: 300, width: 100, height: 100 };
    let straddle_x = (600.0 - k.cx) / k.fx * 0.5;
    let poses =
        [Isometry3::translation(straddle_x, 0.0, 0.5), Isometry3::translation(0.3, 0.0, 0.5)];
    let out = render_scene(&k, &[&mesh, &mesh], &poses, Some(window), &RenderParams::default());
    assert!(out.stats()[0].pixel_count > 100);
    assert_eq!(out.stats()[1].pixel_count, 0);
    assert_eq!(out.stats()[1].bbox, None);
}

#[test]
fn reused_renderer_equals_fresh_renders_across_scenes_windows_and_params() {
    let k = Intrinsics::d415_color_1280x720();
    let tris = cad_meshes();
    let meshes: Vec<RenderMesh> = tris.iter().map(|m| RenderMesh::new(m).unwrap()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut renderer = Renderer::new();
    let windows = [
        Some(CropWindow { x0: 540, y0: 260, width: 200, height: 200 }),
        Some(CropWindow { x0: 400, y0: 200, width: 200, height: 200 }),
        None,
        Some(CropWindow { x0: 560, y0: 300, width: 200, height: 200 }),
    ];
    for step in 0..16 {
        let n = 1 + step % 4;
        let instances: Vec<RenderInstance<'_>> = (0..n)
            .map(|i| RenderInstance {
                mesh: &meshes[(i + step) % 5],
                cam_t_obj: random_pose(&mut rng, 0.4..0.6),
            })
            .collect();
        let params = RenderParams {
            normals: step % 3 != 1,
            edges: step % 5 != 2,
            parallel_min_pixels: if step % 2 == 0 { 0 } else { usize::MAX },
            ..RenderParams::default()
        };
        let input = RenderInput { intrinsics: k, instances: &instances, window: windows[step % 4] };
        let fresh = render::run(&input, &params).unwrap();
        let reused = renderer.render(&input, &params).unwrap();
        assert_eq!(reused.depth_m(), fresh.depth_m(), "step {step}");
        assert_eq!(reused.instance_ids(), fresh.instance_ids(), "step {step}");
        assert_eq!(reused.normals(), fresh.normals(), "step {step}");
        assert_eq!(reused.edge_flags(), fresh.edge_flags(), "step {step}");
        assert_eq!(reused.edge_neighbours(), fresh.edge_neighbours(), "step {step}");
        assert_eq!(reused.stats(), fresh.stats(), "step {step}");
    }
}

/// The renderer's fused contour pass and the image-space boundary definition
/// (`vision::boundary`, issue #11 item 3) give the same pixels on the same instance map: a
/// contour pixel is a boundary pixel, a contour pixel touching another instance is in O(i, j)
/// at overlap distance 1 (4-neighbours), and the recorded neighbour is one such j. With the
/// default distances the rendered O_r/E_r are then `vision::boundary` of the rendered map, so
/// they mean what O_s/E_s mean.
#[test]
fn rendered_contours_equal_the_image_space_boundary_definition() {
    use glint::vision::{BoundaryParams, BoundaryWorkspace, InstanceBoundaries};
    let k = Intrinsics::d415_color_1280x720();
    let cube = cuboid(0.05, 0.04, 0.03);
    let mesh = RenderMesh::new(&cube).unwrap();
    let poses = [
        pose([0.2, 0.3, 0.1], [0.0, 0.0, 0.6]),
        pose([-0.3, 0.5, 0.2], [0.025, 0.01, 0.5]),
        pose([0.9, -0.2, 0.4], [-0.02, 0.02, 0.55]),
    ];
    let window = CropWindow { x0: 520, y0: 280, width: 260, height: 200 };
    for window in [None, Some(window)] {
        let out =
            render_scene(&k, &[&mesh, &mesh, &mesh], &poses, window, &RenderParams::default());
        let (w, h) = (out.width(), out.height());
        let params = BoundaryParams { overlap_distance_px: 1.0, ..BoundaryParams::default() };
        let mut b = InstanceBoundaries::empty();
        b.compute_into(out.instance_ids(), w, h, &params, &mut BoundaryWorkspace::new()).unwrap();
        let mut touching_pairs = 0;
        for id in 0..poses.len() {
            let mut contour: Vec<(u32, u32)> =
                out.edges(id).iter().map(|e| (u32::from(e.x), u32::from(e.y))).collect();
            contour.sort_unstable();
            let mut boundary: Vec<(u32, u32)> = b
                .boundary_of(id as u32)
                .map(|ib| ib.boundary.iter().map(|p| (p.x, p.y)).collect())
                .unwrap_or_default();
            boundary.sort_unstable();
            assert_eq!(contour, boundary, "instance {id}, window {window:?}");
            let mut touching: Vec<(u32, u32)> = out
                .edges(id)
                .iter()
                .filter(|e| e.flags.touches_instance())
                .map(|e| (u32::from(e.x), u32::from(e.y)))
                .collect();
            touching.sort_unstable();
            let mut overlapping: Vec<(u32, u32)> = b
                .overlaps
                .iter()
                .filter(|o| o.id == id as u32)
                .flat_map(|o| o.overlapping.iter().map(|p| (p.x, p.y)))
                .collect();
            overlapping.sort_unstable();
            overlapping.dedup();
            assert_eq!(touching, overlapping, "instance {id}, window {window:?}");
            for e in out.edges(id).iter().filter(|e| e.flags.touches_instance()) {
                let o = b.overlap(id as u32, e.neighbour).unwrap();
                assert!(o.overlapping.iter().any(|p| (p.x, p.y) == (e.x.into(), e.y.into())));
            }
            touching_pairs += b.overlaps.iter().filter(|o| o.id == id as u32).count();
        }
        assert!(touching_pairs >= 2, "the fixture must have touching instances");
    }
}
