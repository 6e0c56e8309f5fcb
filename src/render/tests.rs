//! Unit tests of the rasterizer internals: fill rule, allocation-free reuse, clipping.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use nalgebra::{Isometry3, Point3};
use rand::Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::raster::for_each_covered;
use super::setup::{prepare, InstanceScratch, View};
use super::*;
use crate::geometry::TriMesh;

/// Counts heap allocations per thread, so a test can assert that a render allocates nothing.
struct CountingAlloc;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: delegates to the system allocator; only a thread-local counter is added.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

/// A planar grid at z = 1 whose vertices fall exactly on pixel centres (fx = 64: exact in
/// binary), interior vertices optionally jittered; both diagonal directions are used.
fn grid(n: usize, jitter: bool) -> TriMesh {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let step = 4.0;
    let mut v = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            let (mut u, mut w) = (i as f64 * step, j as f64 * step);
            if jitter && i > 0 && j > 0 && i < n && j < n {
                u += rng.random_range(-1.5..1.5);
                w += rng.random_range(-1.5..1.5);
            }
            v.push(Point3::new(u / 64.0, w / 64.0, 1.0));
        }
    }
    let idx = |i: usize, j: usize| (j * (n + 1) + i) as u32;
    let mut t = Vec::new();
    for j in 0..n {
        for i in 0..n {
            let (a, b, c, d) = (idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1));
            if (i + j) % 2 == 0 {
                t.extend([[a, c, b], [a, d, c]]);
            } else {
                t.extend([[a, d, b], [b, d, c]]);
            }
        }
    }
    TriMesh::new(v, t).unwrap_or_default()
}

fn view(size: i32) -> View {
    View {
        fx: 64.0,
        fy: 64.0,
        cx: 0.0,
        cy: 0.0,
        near_m: DEFAULT_NEAR_M,
        x_lo: -4,
        x_hi: size,
        y_lo: -4,
        y_hi: size,
    }
}

#[test]
fn top_left_rule_covers_shared_edges_exactly_once() {
    let n = 10;
    let extent = (n * 4) as i32;
    for jitter in [false, true] {
        let mesh = RenderMesh::new(&grid(n, jitter)).unwrap_or_else(|e| panic!("{e}"));
        let v = view(extent + 4);
        let w = (v.x_hi - v.x_lo + 1) as usize;
        let h = (v.y_hi - v.y_lo + 1) as usize;
        let mut counts = vec![0u32; w * h];
        let mut s = InstanceScratch::default();
        let inst = RenderInstance { mesh: &mesh, cam_t_obj: Isometry3::identity() };
        prepare(&mut s, &inst, &v, BackFaces::Keep);
        assert_eq!(s.setups.len(), mesh.triangle_count());
        for setup in &s.setups {
            for_each_covered(setup, v.y_lo, v.y_hi, v.x_lo, w, |k, iz| {
                assert!((iz - 1.0).abs() < 1e-6);
                counts[k] += 1;
            });
        }
        for y in v.y_lo..=v.y_hi {
            for x in v.x_lo..=v.x_hi {
                let c = counts[(y - v.y_lo) as usize * w + (x - v.x_lo) as usize];
                let inside = x > 0 && y > 0 && x < extent && y < extent;
                let outside = x < 0 || y < 0 || x > extent || y > extent;
                if inside {
                    assert_eq!(c, 1, "pixel ({x},{y}) covered {c} times (jitter {jitter})");
                } else if outside {
                    assert_eq!(c, 0, "pixel ({x},{y}) outside covered");
                } else {
                    // On the outer border: top and left edges are in, bottom and right out.
                    let expect = u32::from(x < extent && y < extent);
                    assert_eq!(c, expect, "border pixel ({x},{y})");
                }
            }
        }
    }
}

#[test]
fn rendering_again_allocates_nothing() {
    let k = crate::geometry::Intrinsics::d415_color_1280x720();
    let mesh = RenderMesh::new(&grid(20, true)).unwrap_or_else(|e| panic!("{e}"));
    let poses = [Isometry3::translation(-0.3, -0.2, 0.4), Isometry3::translation(-0.6, -0.4, 0.8)];
    let instances: Vec<RenderInstance<'_>> =
        poses.iter().map(|p| RenderInstance { mesh: &mesh, cam_t_obj: *p }).collect();
    let window = Some(CropWindow { x0: 300, y0: 200, width: 200, height: 200 });
    let input = RenderInput { intrinsics: k, instances: &instances, window };
    // Serial path (the window is below the parallel threshold): everything on this thread.
    let params = RenderParams::default();
    let mut r = Renderer::new();
    let first = r.render(&input, &params).map(|o| o.stats()[0]).unwrap_or_default();
    assert!(first.pixel_count > 1000 && first.edge_count > 0, "{first:?}");
    let before = allocations();
    for _ in 0..5 {
        let again = r.render(&input, &params).map(|o| o.stats()[0]).unwrap_or_default();
        assert_eq!(again, first);
    }
    assert_eq!(allocations() - before, 0, "repeated renders allocated");
}

#[test]
fn near_plane_clipping_keeps_the_visible_part() {
    // One vertex at z = 0.05 behind the near plane, two at z = 2.
    let tri = TriMesh::new(
        vec![Point3::new(-0.5, 0.5, 2.0), Point3::new(0.5, 0.5, 2.0), Point3::new(0.0, 0.0, 0.05)],
        vec![[0, 2, 1]],
    )
    .unwrap_or_default();
    let mesh = RenderMesh::new(&tri).unwrap_or_else(|e| panic!("{e}"));
    let mut v = view(60);
    v.near_m = 0.2;
    let mut s = InstanceScratch::default();
    let inst = RenderInstance { mesh: &mesh, cam_t_obj: Isometry3::identity() };
    prepare(&mut s, &inst, &v, BackFaces::Keep);
    // A quadrilateral after clipping: two fan triangles.
    assert_eq!(s.setups.len(), 2);
    let mut n = 0;
    for setup in &s.setups {
        assert!(setup.iz_hi <= 1.0 / 0.2 + 1e-4);
        for_each_covered(setup, v.y_lo, v.y_hi, v.x_lo, 65, |_, iz| {
            assert!(iz <= 5.0 + 1e-4);
            n += 1;
        });
    }
    assert!(n > 40, "{n}");
    // Entirely behind the near plane: nothing.
    let behind = TriMesh::new(
        vec![Point3::new(-0.5, 0.0, 0.05), Point3::new(0.5, 0.0, 0.05), Point3::new(0.0, 0.5, 0.1)],
        vec![[0, 2, 1]],
    )
    .unwrap_or_default();
    let mesh = RenderMesh::new(&behind).unwrap_or_else(|e| panic!("{e}"));
    prepare(
        &mut s,
        &RenderInstance { mesh: &mesh, cam_t_obj: Isometry3::identity() },
        &v,
        BackFaces::Keep,
    );
    assert!(s.setups.is_empty());
}
