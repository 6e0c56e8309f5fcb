//! The raster loop (edge functions on snapped coordinates, inverse-depth z-buffer), row-band
//! parallelism with triangles binned per band, and the resolve pass (depth, normals).

use rayon::prelude::*;

use super::buffers::{clear_rows, Region};
use super::edges::{self, BandScratch};
use super::setup::{self, InstanceScratch, TriSetup, View, SUBPIXEL_BITS};
use super::{
    CropWindow, InstanceId, RenderInput, RenderMesh, RenderOutput, RenderParams, NO_INSTANCE,
};

/// Rows per band in parallel renders (small enough to balance 16 threads on 720 rows, large
/// enough that few triangles straddle bands).
const BAND_ROWS: usize = 16;

/// Renderer scratch, reused across calls.
#[derive(Debug, Default)]
pub(crate) struct Workspace {
    instances: Vec<InstanceScratch>,
    /// Inverse depth per pixel (0 = empty), 1/m.
    inv_z: Vec<f32>,
    /// Triangle (index into its instance's setups) per pixel.
    tri: Vec<u32>,
    /// Per band: (instance, setup index) of the triangles touching it, in render order.
    bins: Vec<Vec<(u16, u32)>>,
    bands: Vec<BandScratch>,
    cursor: Vec<u32>,
    /// Buffer size and drawn region of the last render: outside that region every buffer
    /// already holds background, so the next render of the same size clears only the region.
    last: Option<(usize, usize, Region)>,
}

impl Workspace {
    pub fn reserved_bytes(&self) -> usize {
        use std::mem::size_of;
        self.instances.iter().map(InstanceScratch::reserved_bytes).sum::<usize>()
            + self.instances.capacity() * size_of::<InstanceScratch>()
            + self.inv_z.capacity() * size_of::<f32>()
            + self.tri.capacity() * size_of::<u32>()
            + self.bins.iter().map(|b| b.capacity() * size_of::<(u16, u32)>()).sum::<usize>()
            + self.bins.capacity() * size_of::<Vec<(u16, u32)>>()
            + self.bands.iter().map(BandScratch::reserved_bytes).sum::<usize>()
            + self.bands.capacity() * size_of::<BandScratch>()
            + self.cursor.capacity() * size_of::<u32>()
    }
}

/// The rows of the z-buffer one worker owns.
struct Band<'a> {
    /// First row, full-image.
    y0: i32,
    /// Last row, full-image, inclusive.
    y1: i32,
    /// Window left column, full-image.
    x0: i32,
    width: usize,
    inv_z: &'a mut [f32],
    id: &'a mut [InstanceId],
    tri: &'a mut [u32],
}

/// Calls `hit(index, inv_z)` for every pixel centre of rows `y0..=y1` (full-image) that passes
/// the three edge tests (top-left rule); `index` is relative to row `y0`, column `x0` of a
/// buffer `width` wide.
#[inline]
pub(crate) fn for_each_covered<F: FnMut(usize, f32)>(
    s: &TriSetup,
    y0: i32,
    y1: i32,
    x0: i32,
    width: usize,
    mut hit: F,
) {
    let y_lo = s.y_min.max(y0);
    let y_hi = s.y_max.min(y1);
    if y_lo > y_hi {
        return;
    }
    let (x_lo, x_hi) = (s.x_min, s.x_max);
    let px = i64::from(x_lo) << SUBPIXEL_BITS;
    let py = i64::from(y_lo) << SUBPIXEL_BITS;
    let mut r = [0i64; 3];
    let mut sx = [0i64; 3];
    let mut sy = [0i64; 3];
    for k in 0..3 {
        r[k] = s.ea[k] * px + s.eb[k] * py + s.ec[k];
        sx[k] = s.ea[k] << SUBPIXEL_BITS;
        sy[k] = s.eb[k] << SUBPIXEL_BITS;
    }
    let span = (x_hi - x_lo) as usize + 1;
    let dx0 = (x_lo - s.x_ref) as f32;
    for y in y_lo..=y_hi {
        let row = (y - y0) as usize * width + (x_lo - x0) as usize;
        let iz_row = s.iz_ref + s.iz_dy * (y - s.y_ref) as f32;
        let (mut e0, mut e1, mut e2) = (r[0], r[1], r[2]);
        for i in 0..span {
            if (e0 | e1 | e2) >= 0 {
                let iz = (iz_row + s.iz_dx * (dx0 + i as f32)).clamp(s.iz_lo, s.iz_hi);
                hit(row + i, iz);
            }
            e0 += sx[0];
            e1 += sx[1];
            e2 += sx[2];
        }
        r[0] += sy[0];
        r[1] += sy[1];
        r[2] += sy[2];
    }
}

/// Rasterizes one triangle into a band's z-buffer (nearer wins, earlier wins ties).
#[inline]
fn raster_triangle(s: &TriSetup, inst: InstanceId, local: u32, band: &mut Band<'_>) {
    let Band { y0, y1, x0, width, inv_z, id, tri } = band;
    for_each_covered(s, *y0, *y1, *x0, *width, |k, iz| {
        if iz > inv_z[k] {
            inv_z[k] = iz;
            id[k] = inst;
            tri[k] = local;
        }
    });
}

/// Renders `input` into `out` (validated by the caller).
pub(crate) fn render(
    work: &mut Workspace,
    out: &mut RenderOutput,
    input: &RenderInput<'_>,
    window: CropWindow,
    params: &RenderParams,
) {
    let k = &input.intrinsics;
    let view = View {
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
        near_m: params.near_m,
        x_lo: window.x0 as i32,
        x_hi: (window.x0 + window.width - 1) as i32,
        y_lo: window.y0 as i32,
        y_hi: (window.y0 + window.height - 1) as i32,
    };
    let n_px = window.pixel_count();
    let w = window.width as usize;
    let h = window.height as usize;
    let parallel = n_px >= params.parallel_min_pixels && rayon::current_num_threads() > 1;
    out.window = Some(window);
    out.depth_m.resize(n_px, 0.0);
    out.instance.resize(n_px, NO_INSTANCE);
    work.inv_z.resize(n_px, 0.0);
    work.tri.resize(n_px, 0);
    out.normals.resize(n_px, [0.0; 3]);
    out.edge_flags.resize(n_px, Default::default());
    out.edge_neighbour.resize(n_px, NO_INSTANCE);
    let clear = match work.last {
        Some((lw, lh, r)) if lw == w && lh == h => Some(r),
        _ => None,
    };
    out.normals_valid = params.normals;
    out.edges_valid = params.edges;

    let n = input.instances.len();
    if work.instances.len() < n {
        work.instances.resize_with(n, InstanceScratch::default);
    }
    let scratch = &mut work.instances[..n];
    if parallel && n > 1 {
        scratch
            .par_iter_mut()
            .zip(input.instances.par_iter())
            .for_each(|(s, inst)| setup::prepare(s, inst, &view, params.back_faces));
    } else {
        for (s, inst) in scratch.iter_mut().zip(input.instances) {
            setup::prepare(s, inst, &view, params.back_faces);
        }
    }
    let scratch = &work.instances[..n];
    // Union of the triangle boxes: no instance pixel lies outside it.
    let mut region = Region { x_lo: usize::MAX, x_hi: 0, y_lo: usize::MAX, y_hi: 0 };
    for s in scratch {
        for t in &s.setups {
            region.x_lo = region.x_lo.min((t.x_min - view.x_lo) as usize);
            region.x_hi = region.x_hi.max((t.x_max - view.x_lo) as usize);
            region.y_lo = region.y_lo.min((t.y_min - view.y_lo) as usize);
            region.y_hi = region.y_hi.max((t.y_max - view.y_lo) as usize);
        }
    }

    let band_rows = if parallel { BAND_ROWS } else { h };
    let n_bands = h.div_ceil(band_rows);
    let chunk = band_rows * w;
    if parallel {
        if work.bins.len() < n_bands {
            work.bins.resize_with(n_bands, Vec::new);
        }
        let bins = &mut work.bins[..n_bands];
        bins.iter_mut().for_each(Vec::clear);
        for (i, s) in scratch.iter().enumerate() {
            for (t, setup) in s.setups.iter().enumerate() {
                let b0 = (setup.y_min - view.y_lo) as usize / band_rows;
                let b1 = (setup.y_max - view.y_lo) as usize / band_rows;
                for bin in &mut bins[b0..=b1] {
                    bin.push((i as u16, t as u32));
                }
            }
        }
        let bins = &work.bins[..n_bands];
        work.inv_z
            .par_chunks_mut(chunk)
            .zip(out.instance.par_chunks_mut(chunk))
            .zip(work.tri.par_chunks_mut(chunk))
            .zip(bins.par_iter())
            .enumerate()
            .for_each(|(b, (((inv_z, id), tri), bin))| {
                clear_rows(inv_z, w, b * band_rows, clear, 0.0);
                clear_rows(id, w, b * band_rows, clear, NO_INSTANCE);
                let y0 = view.y_lo + (b * band_rows) as i32;
                let rows = inv_z.len() / w;
                let mut band =
                    Band { y0, y1: y0 + rows as i32 - 1, x0: view.x_lo, width: w, inv_z, id, tri };
                for &(i, t) in bin {
                    raster_triangle(
                        &scratch[i as usize].setups[t as usize],
                        InstanceId::from(i),
                        t,
                        &mut band,
                    );
                }
            });
    } else {
        clear_rows(&mut work.inv_z, w, 0, clear, 0.0);
        clear_rows(&mut out.instance, w, 0, clear, NO_INSTANCE);
        let mut band = Band {
            y0: view.y_lo,
            y1: view.y_hi,
            x0: view.x_lo,
            width: w,
            inv_z: &mut work.inv_z,
            id: &mut out.instance,
            tri: &mut work.tri,
        };
        for (i, s) in scratch.iter().enumerate() {
            for (t, setup) in s.setups.iter().enumerate() {
                raster_triangle(setup, i as InstanceId, t as u32, &mut band);
            }
        }
    }

    // Resolve: depth from inverse depth, normals of the visible triangle.
    let resolve = Resolve { view: &view, scratch, input, width: w, region, clear };
    if !params.normals {
        clear_rows(&mut out.normals, w, 0, clear, [0.0; 3]);
    }
    if parallel {
        let (inv_z, ids, tri) = (&work.inv_z, &out.instance, &work.tri);
        let job = |b: usize, depth: &mut [f32], normals: Option<&mut [[f32; 3]]>| {
            let start = b * chunk;
            let end = start + depth.len();
            resolve.rows(
                start,
                depth,
                normals,
                &inv_z[start..end],
                &ids[start..end],
                &tri[start..end],
            );
        };
        if params.normals {
            out.depth_m
                .par_chunks_mut(chunk)
                .zip(out.normals.par_chunks_mut(chunk))
                .enumerate()
                .for_each(|(b, (depth, normals))| job(b, depth, Some(normals)));
        } else {
            out.depth_m
                .par_chunks_mut(chunk)
                .enumerate()
                .for_each(|(b, depth)| job(b, depth, None));
        }
    } else {
        let normals = if params.normals { Some(&mut out.normals[..]) } else { None };
        resolve.rows(0, &mut out.depth_m, normals, &work.inv_z, &out.instance, &work.tri);
    }

    edges::run(
        out,
        &mut work.bands,
        &mut work.cursor,
        n,
        band_rows,
        n_bands,
        parallel,
        params,
        region,
        clear,
    );
    work.last = Some((w, h, region));
}

/// What the resolve pass reads.
struct Resolve<'a> {
    view: &'a View,
    scratch: &'a [InstanceScratch],
    input: &'a RenderInput<'a>,
    width: usize,
    region: Region,
    clear: Option<Region>,
}

impl Resolve<'_> {
    /// Resolves buffer pixels `start..start + depth.len()`.
    fn rows(
        &self,
        start: usize,
        depth: &mut [f32],
        mut normals: Option<&mut [[f32; 3]]>,
        inv_z: &[f32],
        id: &[InstanceId],
        tri: &[u32],
    ) {
        let w = self.width;
        let row0 = start / w;
        clear_rows(depth, w, row0, self.clear, 0.0);
        if let Some(ns) = normals.as_deref_mut() {
            clear_rows(ns, w, row0, self.clear, [0.0; 3]);
        }
        let r = self.region;
        if r.is_empty() || depth.is_empty() {
            return;
        }
        let rows = depth.len() / w;
        for y in row0.max(r.y_lo)..(row0 + rows).min(r.y_hi + 1) {
            for x in r.x_lo..=r.x_hi {
                let j = (y - row0) * w + x;
                let inst = id[j];
                if inst == NO_INSTANCE {
                    continue;
                }
                let z = 1.0 / inv_z[j];
                depth[j] = z;
                let Some(ns) = normals.as_deref_mut() else {
                    continue;
                };
                let s = &self.scratch[inst as usize];
                let instance = &self.input.instances[inst as usize];
                let setup = &s.setups[tri[j] as usize];
                if instance.mesh.vertex_normals.is_none() {
                    ns[j] = setup.normal;
                    continue;
                }
                let u = f64::from(self.view.x_lo) + x as f64;
                let v = f64::from(self.view.y_lo) + y as f64;
                let ray =
                    [(u - self.view.cx) / self.view.fx, (v - self.view.cy) / self.view.fy, 1.0];
                ns[j] = shading_normal(
                    s,
                    instance.mesh,
                    &instance.cam_t_obj,
                    setup.face,
                    ray,
                    f64::from(z),
                );
            }
        }
    }
}

fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn sub(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn rotate(pose: &nalgebra::Isometry3<f64>, n: &[f32; 3]) -> [f64; 3] {
    let v =
        pose.rotation * nalgebra::Vector3::new(f64::from(n[0]), f64::from(n[1]), f64::from(n[2]));
    [v.x, v.y, v.z]
}

/// Camera-frame unit normal at the pixel, facing the camera: the face normal, or the
/// barycentric (perspective-correct: barycentrics of the 3D hit point) blend of the vertex
/// normals.
fn shading_normal(
    s: &InstanceScratch,
    mesh: &RenderMesh,
    pose: &nalgebra::Isometry3<f64>,
    face: u32,
    ray: [f64; 3],
    z: f64,
) -> [f32; 3] {
    let nf = rotate(pose, &mesh.face_normals[face as usize]);
    let sign = if dot(&nf, &ray) > 0.0 { -1.0 } else { 1.0 };
    let mut n = nf;
    if let Some(vn) = &mesh.vertex_normals {
        let t = mesh.triangles[face as usize];
        let (a, b, c) = (&s.cam[t[0] as usize], &s.cam[t[1] as usize], &s.cam[t[2] as usize]);
        let p = [ray[0] * z, ray[1] * z, ray[2] * z];
        let m = cross(&sub(b, a), &sub(c, a));
        let mm = dot(&m, &m);
        if mm > 0.0 {
            let wa = dot(&cross(&sub(c, b), &sub(&p, b)), &m) / mm;
            let wb = dot(&cross(&sub(a, c), &sub(&p, c)), &m) / mm;
            let wc = 1.0 - wa - wb;
            let (na, nb, nc) = (&vn[t[0] as usize], &vn[t[1] as usize], &vn[t[2] as usize]);
            let blend: [f32; 3] = std::array::from_fn(|k| {
                (wa * f64::from(na[k]) + wb * f64::from(nb[k]) + wc * f64::from(nc[k])) as f32
            });
            let r = rotate(pose, &blend);
            let len = dot(&r, &r).sqrt();
            if len > 0.0 {
                n = [r[0] / len, r[1] / len, r[2] / len];
            }
        }
    }
    [(sign * n[0]) as f32, (sign * n[1]) as f32, (sign * n[2]) as f32]
}
