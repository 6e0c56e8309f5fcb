//! Shared mesh constructions for the part library: a vertex/triangle builder with ring
//! bridging (lofts and surfaces of revolution, with poles where a profile touches the axis),
//! planar caps with holes, prism extrusion of a 2-D polygon with holes, 2-D turtle paths and
//! rounded polygons. Every part is built as ONE closed surface from these pieces, so
//! watertightness holds by construction and is re-checked by [`MeshBuilder::finish`].
//!
//! Orientation conventions (outward normals, right-hand rule):
//! * [`MeshBuilder::bridge`]`(a, b)` joins two rings of equal length with quads
//!   `(a[i], a[i+1], b[i+1], b[i])`. For rings counter-clockwise about +z, a profile walked
//!   counter-clockwise in the (r, z) half-plane (solid on its left) gives outward normals.
//! * [`MeshBuilder::cap`] orients its triangles by the given outward normal, whatever the loop
//!   order; its loops must therefore run opposite to how the adjoining bridges use them,
//!   which the conventions above guarantee.

use nalgebra::{Point2, Point3, Vector2, Vector3};

use crate::geometry::mesh::{Topology, TriMesh};
use crate::geometry::triangulate::{triangulate, TriangulateError};

/// Errors of the mesh builders.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum BuildError {
    /// Two rings to be bridged have different lengths.
    #[error("cannot bridge rings of {a} and {b} vertices")]
    RingLengths {
        /// First ring length.
        a: usize,
        /// Second ring length.
        b: usize,
    },
    /// A planar cap could not be triangulated.
    #[error("cap triangulation: {0}")]
    Cap(#[from] TriangulateError),
    /// A loop is too short or the normal is zero.
    #[error("degenerate input: {0}")]
    Degenerate(&'static str),
    /// The finished mesh is not a closed, oriented 2-manifold.
    #[error("mesh is not watertight or has degenerate triangles: {0:?}")]
    NotWatertight(Topology),
    /// The finished mesh encloses no positive volume.
    #[error("mesh encloses a non-positive volume ({0:.3e} m³)")]
    NonPositiveVolume(f64),
}

/// One station of a loft: a ring of vertices or a single pole vertex on the axis.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Station {
    /// A single vertex (where a revolved profile touches the axis).
    Pole(u32),
    /// A closed ring of vertex indices.
    Ring(Vec<u32>),
}

/// Accumulates vertices and triangles of one closed surface.
#[derive(Debug, Default)]
pub(crate) struct MeshBuilder {
    vertices: Vec<Point3<f64>>,
    triangles: Vec<[u32; 3]>,
}

impl MeshBuilder {
    /// An empty builder.
    pub(crate) fn new() -> Self {
        Self::default()
    }

    /// Adds a vertex and returns its index.
    pub(crate) fn push(&mut self, p: Point3<f64>) -> u32 {
        self.vertices.push(p);
        (self.vertices.len() - 1) as u32
    }

    /// Adds a loop of vertices and returns their indices.
    pub(crate) fn push_loop(&mut self, pts: &[Point3<f64>]) -> Vec<u32> {
        pts.iter().map(|p| self.push(*p)).collect()
    }

    /// A station from points: a pole if all points coincide (radius zero), else a ring.
    pub(crate) fn station(&mut self, pts: &[Point3<f64>]) -> Station {
        match pts.first() {
            Some(first) if pts.iter().all(|p| p == first) => Station::Pole(self.push(*first)),
            _ => Station::Ring(self.push_loop(pts)),
        }
    }

    /// The position of vertex `i`.
    pub(crate) fn vertex(&self, i: u32) -> Point3<f64> {
        self.vertices[i as usize]
    }

    /// Adds the quad `a b c d` (counter-clockwise seen from outside) as two triangles.
    pub(crate) fn quad(&mut self, a: u32, b: u32, c: u32, d: u32) {
        self.triangles.push([a, b, c]);
        self.triangles.push([a, c, d]);
    }

    /// Joins station `a` to station `b` (see the module docs for the orientation).
    ///
    /// # Errors
    /// Rings of different lengths, or two poles.
    pub(crate) fn bridge(&mut self, a: &Station, b: &Station) -> Result<(), BuildError> {
        match (a, b) {
            (Station::Ring(a), Station::Ring(b)) => {
                if a.len() != b.len() {
                    return Err(BuildError::RingLengths { a: a.len(), b: b.len() });
                }
                let n = a.len();
                for i in 0..n {
                    let j = (i + 1) % n;
                    self.quad(a[i], a[j], b[j], b[i]);
                }
            }
            (Station::Pole(p), Station::Ring(b)) => {
                let n = b.len();
                for i in 0..n {
                    self.triangles.push([*p, b[(i + 1) % n], b[i]]);
                }
            }
            (Station::Ring(a), Station::Pole(p)) => {
                let n = a.len();
                for i in 0..n {
                    self.triangles.push([a[i], a[(i + 1) % n], *p]);
                }
            }
            (Station::Pole(_), Station::Pole(_)) => {
                return Err(BuildError::Degenerate("bridge between two poles"))
            }
        }
        Ok(())
    }

    /// Bridges consecutive stations; `closed` also bridges the last back to the first.
    ///
    /// # Errors
    /// As [`Self::bridge`].
    pub(crate) fn loft(&mut self, stations: &[Station], closed: bool) -> Result<(), BuildError> {
        for w in stations.windows(2) {
            self.bridge(&w[0], &w[1])?;
        }
        if closed {
            if let (Some(last), Some(first)) = (stations.last(), stations.first()) {
                self.bridge(last, first)?;
            }
        }
        Ok(())
    }

    /// Triangulates the planar region bounded by `outer` with `holes`, facing `normal`
    /// (outward). Loops may be given in either orientation.
    ///
    /// # Errors
    /// A zero normal or a failed triangulation.
    pub(crate) fn cap(
        &mut self,
        outer: &[u32],
        holes: &[&[u32]],
        normal: &Vector3<f64>,
    ) -> Result<(), BuildError> {
        let n = normal.try_normalize(0.0).ok_or(BuildError::Degenerate("zero cap normal"))?;
        let helper = if n.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
        let e1 = helper.cross(&n).normalize();
        let e2 = n.cross(&e1);
        let loops: Vec<&[u32]> = std::iter::once(outer).chain(holes.iter().copied()).collect();
        let ids: Vec<u32> = loops.iter().flat_map(|l| l.iter().copied()).collect();
        let pts: Vec<Point2<f64>> = ids
            .iter()
            .map(|&i| {
                let p = self.vertices[i as usize].coords;
                Point2::new(p.dot(&e1), p.dot(&e2))
            })
            .collect();
        let mut offset = 0;
        let mut local: Vec<Vec<usize>> = Vec::with_capacity(loops.len());
        for l in &loops {
            local.push((offset..offset + l.len()).collect());
            offset += l.len();
        }
        let tris = triangulate(&pts, &local[0], &local[1..])?;
        self.triangles.extend(tris.iter().map(|t| [ids[t[0]], ids[t[1]], ids[t[2]]]));
        Ok(())
    }

    /// Checks the surface (closed, oriented, no degenerate triangles, positive volume) and
    /// returns it as a mesh.
    ///
    /// # Errors
    /// [`BuildError::NotWatertight`] or [`BuildError::NonPositiveVolume`].
    pub(crate) fn finish(self) -> Result<TriMesh, BuildError> {
        let mesh = TriMesh {
            vertices: self.vertices,
            triangles: self.triangles,
            normals: None,
            colors: None,
        };
        if mesh.triangles.is_empty() {
            return Err(BuildError::Degenerate("no triangles"));
        }
        let topo = mesh.topology();
        if !topo.is_watertight() || topo.degenerate_triangles > 0 {
            return Err(BuildError::NotWatertight(topo));
        }
        let volume = mesh.signed_volume();
        if volume <= 0.0 {
            return Err(BuildError::NonPositiveVolume(volume));
        }
        Ok(mesh)
    }
}

/// The mesh translated so that its bounding-box centre is the origin (for parts without a
/// symmetry axis to anchor the model frame).
pub(crate) fn centred_on_bbox(m: TriMesh) -> TriMesh {
    let (lo, hi) = m.bounding_box().unwrap_or_default();
    let c = nalgebra::center(&lo, &hi);
    m.transformed(&nalgebra::Isometry3::translation(-c.x, -c.y, -c.z))
}

/// `n` angles `2πk/n`, k = 0..n (counter-clockwise about +z).
pub(crate) fn angles(n: usize) -> Vec<f64> {
    (0..n).map(|k| std::f64::consts::TAU * k as f64 / n as f64).collect()
}

/// Points `(r(θ)·cos θ, r(θ)·sin θ, z)` for the given angles.
pub(crate) fn ring(angles: &[f64], z: f64, r: impl Fn(f64) -> f64) -> Vec<Point3<f64>> {
    angles.iter().map(|&t| Point3::new(r(t) * t.cos(), r(t) * t.sin(), z)).collect()
}

/// Radius of a regular hexagon of width `across_flats_m` at polar angle `theta` (corners at
/// multiples of 60°, starting on +x).
pub(crate) fn hex_radius(across_flats_m: f64, theta: f64) -> f64 {
    let sector = std::f64::consts::FRAC_PI_3;
    let local = theta.rem_euclid(sector) - 0.5 * sector;
    0.5 * across_flats_m / local.cos()
}

/// A profile point `(r, z)` of a surface of revolution; the radius may depend on the angle
/// (hexagons, keys), giving a loft of star-shaped rings.
pub(crate) struct ProfilePoint<'a> {
    /// Height along the axis, metres.
    pub z: f64,
    /// Radius, metres.
    pub r: Radius<'a>,
}

/// The radius of a profile point: constant (circle, or the axis if zero) or angle-dependent.
pub(crate) enum Radius<'a> {
    /// A circle (a pole when zero).
    Const(f64),
    /// A regular hexagon (corners on multiples of 60°) clipped to a circle (∞: unclipped).
    Hex {
        /// Width across flats.
        across_flats_m: f64,
        /// Clip radius (chamfer circle).
        clip_m: f64,
    },
    /// A star-shaped ring `r(θ)`.
    Shaped(&'a dyn Fn(f64) -> f64),
}

/// Chamfer angle of hex corners against the end faces (ISO 4032 nuts: about 30°).
const HEX_CHAMFER_ANGLE_RAD: f64 = std::f64::consts::PI / 6.0;

/// Height of the 30° corner chamfer of a hexagon `across_flats_m` wide cut at `clip_m`.
pub(crate) fn hex_chamfer_height(across_flats_m: f64, clip_m: f64) -> f64 {
    (across_flats_m / 3f64.sqrt() - clip_m).max(0.0) * HEX_CHAMFER_ANGLE_RAD.tan()
}

/// The four profile points of a hex prism band from `z_lo` up to `z_hi` with both corner
/// edges chamfered at `clip_m` (flat faces at `z_lo` and `z_hi`).
pub(crate) fn hex_band(
    z_lo: f64,
    z_hi: f64,
    across_flats_m: f64,
    clip_m: f64,
) -> [ProfilePoint<'static>; 4] {
    let ch = hex_chamfer_height(across_flats_m, clip_m);
    let hex = |z, clip_m| ProfilePoint { z, r: Radius::Hex { across_flats_m, clip_m } };
    [
        hex(z_lo, clip_m),
        hex(z_lo + ch, f64::INFINITY),
        hex(z_hi - ch, f64::INFINITY),
        hex(z_hi, clip_m),
    ]
}

/// The (z, r) profile of a threaded shank from its chamfered tip at `z0` upward: the axis
/// point, the chamfer, then axisymmetric V-grooves of `pitch` and `depth` over
/// `thread_length`, ending at full `radius`.
pub(crate) fn threaded_shank(
    z0: f64,
    radius: f64,
    chamfer: f64,
    thread_length: f64,
    pitch: f64,
    depth: f64,
) -> Vec<(f64, f64)> {
    let mut out = vec![(z0, 0.0), (z0, radius - chamfer), (z0 + chamfer, radius)];
    let grooves = ((thread_length - chamfer) / pitch).floor().max(0.0) as usize;
    for k in 0..grooves {
        let base = z0 + chamfer + k as f64 * pitch;
        out.push((base + 0.5 * pitch, radius - depth));
        out.push((base + pitch, radius));
    }
    out
}

/// Adds a round pin standing on a floor at height `z_base` (pointing +z, conical tip) and
/// returns its base ring (counter-clockwise about +z), to be used as a hole of the floor cap.
pub(crate) fn add_pin(
    b: &mut MeshBuilder,
    centre: Point2<f64>,
    z_base: f64,
    radius: f64,
    length: f64,
    segments: usize,
) -> Result<Vec<u32>, BuildError> {
    let lift = |z: f64, r: f64| -> Vec<Point3<f64>> {
        circle2(centre, r, segments, 0.0).iter().map(|q| Point3::new(q.x, q.y, z)).collect()
    };
    let base = b.push_loop(&lift(z_base, radius));
    let top = b.station(&lift(z_base + length - radius, radius));
    let tip = b.station(&lift(z_base + length, 0.0));
    b.loft(&[Station::Ring(base.clone()), top, tip], false)?;
    Ok(base)
}

impl<'a> ProfilePoint<'a> {
    /// A circle of radius `r` (a pole when zero) at height `z`.
    pub(crate) fn circle(z: f64, r: f64) -> Self {
        Self { z, r: Radius::Const(r) }
    }

    /// A star-shaped ring `r(θ)` at height `z`.
    pub(crate) fn shaped(z: f64, r: &'a dyn Fn(f64) -> f64) -> Self {
        Self { z, r: Radius::Shaped(r) }
    }

    fn points(&self, angles: &[f64]) -> Vec<Point3<f64>> {
        match self.r {
            Radius::Const(r) => ring(angles, self.z, |_| r),
            Radius::Hex { across_flats_m, clip_m } => {
                ring(angles, self.z, |t| hex_radius(across_flats_m, t).min(clip_m))
            }
            Radius::Shaped(f) => ring(angles, self.z, f),
        }
    }
}

/// Lofts the profile (counter-clockwise in the (r, z) half-plane) into stations over `angles`.
/// Points with zero radius become poles. Returns the stations so callers can attach caps.
pub(crate) fn revolve(
    b: &mut MeshBuilder,
    profile: &[ProfilePoint<'_>],
    angles: &[f64],
    closed: bool,
) -> Result<Vec<Station>, BuildError> {
    let stations: Vec<Station> = profile.iter().map(|p| b.station(&p.points(angles))).collect();
    b.loft(&stations, closed)?;
    Ok(stations)
}

/// Builds a whole solid of revolution from its profile (see [`revolve`]).
pub(crate) fn revolved_solid(
    profile: &[ProfilePoint<'_>],
    angles: &[f64],
    closed: bool,
) -> Result<TriMesh, BuildError> {
    let mut b = MeshBuilder::new();
    revolve(&mut b, profile, angles, closed)?;
    b.finish()
}

/// A 2-D polygon with holes in the plane of extrusion (outer and holes both counter-clockwise).
#[derive(Debug, Clone, Default)]
pub(crate) struct Polygon2 {
    /// Outer loop, counter-clockwise.
    pub outer: Vec<Point2<f64>>,
    /// Holes, each counter-clockwise.
    pub holes: Vec<Vec<Point2<f64>>>,
}

/// Extrudes `poly` along the local w axis from `w0` to `w1` (w1 > w0); `to_3d(u, v, w)` maps
/// local coordinates to the model frame and must be a proper rigid map (det +1).
pub(crate) fn extrude(
    poly: &Polygon2,
    w0: f64,
    w1: f64,
    to_3d: impl Fn(f64, f64, f64) -> Point3<f64>,
) -> Result<TriMesh, BuildError> {
    let mut b = MeshBuilder::new();
    let mut lift = |l: &[Point2<f64>], w: f64| -> Vec<u32> {
        l.iter().map(|p| b.push(to_3d(p.x, p.y, w))).collect()
    };
    let outer0 = lift(&poly.outer, w0);
    let outer1 = lift(&poly.outer, w1);
    let holes0: Vec<Vec<u32>> = poly.holes.iter().map(|h| lift(h, w0)).collect();
    let holes1: Vec<Vec<u32>> = poly.holes.iter().map(|h| lift(h, w1)).collect();
    let w_dir = to_3d(0.0, 0.0, 1.0) - to_3d(0.0, 0.0, 0.0);
    b.bridge(&Station::Ring(outer0.clone()), &Station::Ring(outer1.clone()))?;
    for (h0, h1) in holes0.iter().zip(&holes1) {
        b.bridge(&Station::Ring(h1.clone()), &Station::Ring(h0.clone()))?;
    }
    let refs0: Vec<&[u32]> = holes0.iter().map(Vec::as_slice).collect();
    let refs1: Vec<&[u32]> = holes1.iter().map(Vec::as_slice).collect();
    b.cap(&outer0, &refs0, &(-w_dir))?;
    b.cap(&outer1, &refs1, &w_dir)?;
    b.finish()
}

/// Circle of `n` points about `c`, counter-clockwise, starting at angle `phase`.
pub(crate) fn circle2(c: Point2<f64>, r: f64, n: usize, phase: f64) -> Vec<Point2<f64>> {
    angles(n).iter().map(|&t| c + r * Vector2::new((t + phase).cos(), (t + phase).sin())).collect()
}

/// A convex polygon (counter-clockwise `corners`) with every corner rounded by `radius`, then
/// offset inward by `inset` (so `radius − inset` is the new corner radius). Each corner arc has
/// `arc_points` samples; loops of the same corners and counts correspond point by point.
pub(crate) fn rounded_polygon(
    corners: &[Point2<f64>],
    radius: f64,
    inset: f64,
    arc_points: usize,
) -> Vec<Point2<f64>> {
    let n = corners.len();
    let mut out = Vec::with_capacity(n * arc_points);
    let outward = |a: Point2<f64>, b: Point2<f64>| {
        let d = (b - a).normalize();
        Vector2::new(d.y, -d.x)
    };
    for i in 0..n {
        let (prev, c, next) = (corners[(i + n - 1) % n], corners[i], corners[(i + 1) % n]);
        let (n_in, n_out) = (outward(prev, c), outward(c, next));
        // Arc centre: `radius` inside both edges.
        let bis = (n_in + n_out).normalize();
        let half = 0.5 * n_in.angle(&n_out);
        let centre = c - bis * (radius / half.cos());
        let a0 = n_in.y.atan2(n_in.x);
        let mut sweep = n_out.y.atan2(n_out.x) - a0;
        sweep = sweep.rem_euclid(std::f64::consts::TAU);
        let steps = arc_points.max(2) - 1;
        for k in 0..=steps {
            let t = a0 + sweep * k as f64 / steps as f64;
            out.push(centre + (radius - inset) * Vector2::new(t.cos(), t.sin()));
        }
    }
    out
}

/// A planar curve built like a turtle walk: straight runs and tangent circular arcs. Samples
/// carry the unit left normal so the curve can be thickened exactly (arcs stay arcs).
#[derive(Debug, Clone)]
pub(crate) struct Path2 {
    /// Sample positions.
    pub points: Vec<Point2<f64>>,
    /// Unit left normals at the samples.
    pub normals: Vec<Vector2<f64>>,
    heading: f64,
}

impl Path2 {
    /// Starts at `start` heading along `heading` (radians from +u).
    pub(crate) fn new(start: Point2<f64>, heading: f64) -> Self {
        Self { points: vec![start], normals: vec![left(heading)], heading }
    }

    fn last(&self) -> Point2<f64> {
        self.points[self.points.len() - 1]
    }

    /// Goes straight for `length`.
    pub(crate) fn line(&mut self, length: f64) -> &mut Self {
        let d = Vector2::new(self.heading.cos(), self.heading.sin());
        let p = self.last() + d * length;
        self.points.push(p);
        self.normals.push(left(self.heading));
        self
    }

    /// Turns by `angle` (positive = left) on an arc of `radius`, in `segments` pieces.
    pub(crate) fn arc(&mut self, radius: f64, angle: f64, segments: usize) -> &mut Self {
        let side = angle.signum();
        let centre = self.last() + left(self.heading) * (radius * side);
        let start = self.heading;
        for k in 1..=segments.max(1) {
            let h = start + angle * k as f64 / segments.max(1) as f64;
            let p = centre - left(h) * (radius * side);
            self.points.push(p);
            self.normals.push(left(h));
        }
        self.heading = start + angle;
        self
    }

    /// The closed outline of the curve thickened by `thickness` (half on each side),
    /// counter-clockwise.
    pub(crate) fn thickened(&self, thickness: f64) -> Vec<Point2<f64>> {
        let h = 0.5 * thickness;
        let right = self.points.iter().zip(&self.normals).map(|(p, n)| p - n * h);
        let left_side = self.points.iter().zip(&self.normals).rev().map(|(p, n)| p + n * h);
        right.chain(left_side).collect()
    }
}

fn left(heading: f64) -> Vector2<f64> {
    Vector2::new(-heading.sin(), heading.cos())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(mesh: &TriMesh) {
        assert!(mesh.topology().is_watertight(), "{:?}", mesh.topology());
        assert!(mesh.signed_volume() > 0.0);
    }

    #[test]
    fn revolved_cylinder_has_the_analytic_volume() {
        let (r, h) = (0.02, 0.05);
        let profile = [
            ProfilePoint::circle(0.0, 0.0),
            ProfilePoint::circle(0.0, r),
            ProfilePoint::circle(h, r),
            ProfilePoint::circle(h, 0.0),
        ];
        let n = 64;
        let m = revolved_solid(&profile, &angles(n), false).unwrap();
        check(&m);
        let polygon_area = 0.5 * n as f64 * r * r * (std::f64::consts::TAU / n as f64).sin();
        assert!((m.signed_volume() - polygon_area * h).abs() < 1e-12);
    }

    #[test]
    fn extruded_square_with_hole_is_a_closed_solid() {
        let poly = Polygon2 {
            outer: rounded_polygon(
                &[
                    Point2::new(-1.0, -1.0),
                    Point2::new(1.0, -1.0),
                    Point2::new(1.0, 1.0),
                    Point2::new(-1.0, 1.0),
                ],
                0.2,
                0.0,
                4,
            ),
            holes: vec![circle2(Point2::origin(), 0.5, 24, 0.0)],
        };
        let m = extrude(&poly, 0.0, 0.1, Point3::new).unwrap();
        check(&m);
        // Outer polygon area minus hole polygon area (shoelace), times height.
        let shoelace = |l: &[Point2<f64>]| {
            (0..l.len())
                .map(|i| {
                    let (a, b) = (l[i], l[(i + 1) % l.len()]);
                    0.5 * (a.x * b.y - b.x * a.y)
                })
                .sum::<f64>()
        };
        let expected = 0.1 * (shoelace(&poly.outer) - shoelace(&poly.holes[0]));
        assert!((m.signed_volume() - expected).abs() < 1e-12);
        // The rounded corners remove about (4 − π)·r² from the square.
        assert!((shoelace(&poly.outer) - (4.0 - (4.0 - std::f64::consts::PI) * 0.04)).abs() < 1e-2);
    }

    #[test]
    fn thickened_path_keeps_arcs_concentric() {
        let mut p = Path2::new(Point2::origin(), 0.0);
        p.line(1.0).arc(0.5, std::f64::consts::FRAC_PI_2, 8).line(1.0);
        let outline = p.thickened(0.2);
        assert_eq!(outline.len(), 2 * p.points.len());
        // Arc samples are at radius 0.5 ± 0.1 from the arc centre (1, 0.5).
        let c = Point2::new(1.0, 0.5);
        for q in &outline[2..=9] {
            assert!(((q - c).norm() - 0.6).abs() < 1e-12);
        }
    }

    #[test]
    fn mismatched_rings_are_rejected() {
        let mut b = MeshBuilder::new();
        let a = b.station(&ring(&angles(5), 0.0, |_| 1.0));
        let c = b.station(&ring(&angles(6), 1.0, |_| 1.0));
        assert_eq!(b.bridge(&a, &c), Err(BuildError::RingLengths { a: 5, b: 6 }));
        assert_eq!(b.finish(), Err(BuildError::Degenerate("no triangles")));
    }
}
