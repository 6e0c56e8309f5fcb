//! Polygon triangulation by ear clipping: the one triangulator of the crate, used by the mesh
//! readers (OBJ/PLY faces with more than three corners) and by the part builders (planar caps
//! with holes).
//!
//! * [`triangulate`]: a planar 2-D polygon with holes, each loop in any orientation. Every hole
//!   is spliced into the outer loop through a bridge edge (the classic Eberly construction,
//!   "Triangulation by Ear Clipping", 2002), then ears are clipped. Strict: a short loop, a bad
//!   index, an unbridgeable hole or a stalled clip is an error. Output is counter-clockwise.
//! * [`triangulate_polygon`]: one 3-D mesh face (indices into the vertex array), ear-clipped in
//!   its best-fit (Newell) plane so concave faces come out right, keeping the face's winding.
//!   A corner naming a missing vertex is an error. Documented fallbacks, because a file's
//!   geometry is what it is: repeated consecutive corners are dropped (fewer than three
//!   distinct corners give no triangle), and a fan is used for a face whose Newell normal
//!   vanishes, for one with more than [`MAX_EAR_CLIP_VERTICES`] corners, and for the remainder
//!   of a face in which no ear is left (self-intersecting or collinear).
//!
//! Both share one ear test ([`is_ear`]): a corner is an ear when it turns left by more than a
//! tolerance relative to the polygon's squared size (collinear corners are not ears) and no
//! other corner lies inside or on its triangle; corners at the same position as one of the
//! ear's (the two ends of a hole bridge) do not block it. Sizes here are small (a few hundred
//! corners), so the O(n²) searches are deliberate.

use nalgebra::{Point2, Point3, Vector3};

/// Faces with more corners than this are fanned instead of ear-clipped (ear clipping is
/// O(n²)–O(n³); CAD exports with such faces are convex caps in practice).
pub const MAX_EAR_CLIP_VERTICES: usize = 512;

/// Relative tolerance under which a 2-D cross product counts as zero (collinear corners),
/// relative to the polygon's squared size (largest squared distance from its first corner).
pub const COLLINEAR_REL_TOL: f64 = 1e-14;

/// Why a polygon could not be triangulated.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum TriangulateError {
    /// A loop has fewer than three vertices.
    #[error("loop {loop_index} has {len} vertices; at least 3 are needed")]
    TooFewVertices {
        /// 0 = outer loop, k = hole k − 1.
        loop_index: usize,
        /// Its vertex count.
        len: usize,
    },
    /// A corner refers to a vertex that does not exist.
    #[error("loop {loop_index}, corner {corner}: vertex index {index} out of range ({vertex_count} vertices)")]
    IndexOutOfRange {
        /// 0 = outer loop (the face), k = hole k − 1.
        loop_index: usize,
        /// Position of the corner in its loop.
        corner: usize,
        /// The index found.
        index: usize,
        /// Vertices available.
        vertex_count: usize,
    },
    /// No vertex of the outer loop can see the hole without crossing an edge.
    #[error("hole {hole} cannot be bridged to the outer loop (holes overlap or lie outside)")]
    NoBridge {
        /// Hole index.
        hole: usize,
    },
    /// Ear clipping found no ear (self-intersecting or degenerate input).
    #[error("no ear found with {remaining} vertices left (self-intersecting or degenerate loop)")]
    NoEar {
        /// Vertices left when clipping stalled.
        remaining: usize,
    },
}

fn cross(o: &Point2<f64>, a: &Point2<f64>, b: &Point2<f64>) -> f64 {
    (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
}

fn signed_area(pts: &[Point2<f64>], idx: &[usize]) -> f64 {
    let n = idx.len();
    (0..n)
        .map(|i| {
            let (a, b) = (pts[idx[i]], pts[idx[(i + 1) % n]]);
            a.x * b.y - b.x * a.y
        })
        .sum::<f64>()
        * 0.5
}

/// The collinearity tolerance of a loop: [`COLLINEAR_REL_TOL`] × its squared size.
fn collinear_eps(pts: &[Point2<f64>], poly: &[usize]) -> f64 {
    let Some(&first) = poly.first() else { return 0.0 };
    let p0 = pts[first];
    let size_sq = poly.iter().map(|&i| (pts[i] - p0).norm_squared()).fold(0.0, f64::max);
    COLLINEAR_REL_TOL * size_sq.max(f64::MIN_POSITIVE)
}

/// Closed segments `p–q` and `a–b` intersect (touching counts).
fn segments_touch(p: &Point2<f64>, q: &Point2<f64>, a: &Point2<f64>, b: &Point2<f64>) -> bool {
    let d1 = cross(a, b, p);
    let d2 = cross(a, b, q);
    let d3 = cross(p, q, a);
    let d4 = cross(p, q, b);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    let on = |o: &Point2<f64>, e0: &Point2<f64>, e1: &Point2<f64>, d: f64| {
        d == 0.0
            && o.x >= e0.x.min(e1.x)
            && o.x <= e0.x.max(e1.x)
            && o.y >= e0.y.min(e1.y)
            && o.y <= e0.y.max(e1.y)
    };
    on(p, a, b, d1) || on(q, a, b, d2) || on(a, p, q, d3) || on(b, p, q, d4)
}

/// Triangulates the polygon `outer` (any orientation) with `holes` (any orientation), all
/// as index lists into `pts`. Returns triangles counter-clockwise in the plane of `pts`.
///
/// # Errors
/// A loop with fewer than three vertices, an index outside `pts`, a hole that cannot be
/// bridged, or a stalled clip.
pub fn triangulate(
    pts: &[Point2<f64>],
    outer: &[usize],
    holes: &[Vec<usize>],
) -> Result<Vec<[usize; 3]>, TriangulateError> {
    for (loop_index, l) in std::iter::once(outer).chain(holes.iter().map(Vec::as_slice)).enumerate()
    {
        if l.len() < 3 {
            return Err(TriangulateError::TooFewVertices { loop_index, len: l.len() });
        }
        if let Some((corner, &index)) = l.iter().enumerate().find(|(_, &i)| i >= pts.len()) {
            return Err(TriangulateError::IndexOutOfRange {
                loop_index,
                corner,
                index,
                vertex_count: pts.len(),
            });
        }
    }
    let mut poly: Vec<usize> = outer.to_vec();
    if signed_area(pts, &poly) < 0.0 {
        poly.reverse();
    }
    let mut hs: Vec<Vec<usize>> = holes
        .iter()
        .map(|h| {
            let mut h = h.clone();
            if signed_area(pts, &h) > 0.0 {
                h.reverse();
            }
            h
        })
        .collect();
    // Bridge holes in order of decreasing max x, so earlier bridges never block later ones.
    let mut order: Vec<usize> = (0..hs.len()).collect();
    let max_x = |h: &[usize]| h.iter().map(|&i| pts[i].x).fold(f64::NEG_INFINITY, f64::max);
    order.sort_by(|&a, &b| max_x(&hs[b]).total_cmp(&max_x(&hs[a])));
    let mut pending: Vec<bool> = vec![true; hs.len()];
    for &h in &order {
        pending[h] = false;
        let hole = std::mem::take(&mut hs[h]);
        let others: Vec<&[usize]> =
            hs.iter().zip(&pending).filter(|(_, &p)| p).map(|(l, _)| l.as_slice()).collect();
        poly = bridge_hole(pts, &poly, &hole, &others)
            .ok_or(TriangulateError::NoBridge { hole: h })?;
    }
    let eps = collinear_eps(pts, &poly);
    let mut out = Vec::with_capacity(poly.len().saturating_sub(2));
    if !clip_ears(pts, &mut poly, eps, &mut out) {
        return Err(TriangulateError::NoEar { remaining: poly.len() });
    }
    if cross(&pts[poly[0]], &pts[poly[1]], &pts[poly[2]]) <= eps {
        return Err(TriangulateError::NoEar { remaining: 3 });
    }
    out.push([poly[0], poly[1], poly[2]]);
    Ok(out)
}

/// Triangulates one mesh face `polygon` (indices into `positions`, in winding order) and
/// appends triangles with the face's winding to `out`; see the module docs for the fallbacks.
///
/// # Errors
/// [`TriangulateError::IndexOutOfRange`] naming the corner when an index is not a vertex
/// (nothing is appended then).
pub fn triangulate_polygon(
    positions: &[Point3<f64>],
    polygon: &[u32],
    out: &mut Vec<[u32; 3]>,
) -> Result<(), TriangulateError> {
    if let Some((corner, &index)) =
        polygon.iter().enumerate().find(|(_, &i)| i as usize >= positions.len())
    {
        return Err(TriangulateError::IndexOutOfRange {
            loop_index: 0,
            corner,
            index: index as usize,
            vertex_count: positions.len(),
        });
    }
    let mut poly: Vec<u32> = Vec::with_capacity(polygon.len());
    for &i in polygon {
        if poly.last() != Some(&i) {
            poly.push(i);
        }
    }
    while poly.len() > 1 && poly.first() == poly.last() {
        poly.pop();
    }
    let n = poly.len();
    if n < 3 {
        return Ok(());
    }
    if n == 3 {
        out.push([poly[0], poly[1], poly[2]]);
        return Ok(());
    }
    let pos = |i: u32| positions[i as usize];
    if n > MAX_EAR_CLIP_VERTICES {
        fan(&poly, out);
        return Ok(());
    }
    // Newell normal: robust best-fit plane normal of a (possibly non-planar) polygon.
    let mut normal = Vector3::<f64>::zeros();
    for k in 0..n {
        let a = pos(poly[k]);
        let b = pos(poly[(k + 1) % n]);
        normal.x += (a.y - b.y) * (a.z + b.z);
        normal.y += (a.z - b.z) * (a.x + b.x);
        normal.z += (a.x - b.x) * (a.y + b.y);
    }
    let Some(normal) = normal.try_normalize(0.0) else {
        fan(&poly, out);
        return Ok(());
    };
    // Orthonormal basis (u, v) with u × v = normal: the polygon is counter-clockwise in 2-D.
    let helper = if normal.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let u = normal.cross(&helper).normalize();
    let v = normal.cross(&u);
    let pts: Vec<Point2<f64>> = poly
        .iter()
        .map(|&i| {
            let p = pos(i).coords;
            Point2::new(p.dot(&u), p.dot(&v))
        })
        .collect();
    let mut remaining: Vec<usize> = (0..n).collect();
    let eps = collinear_eps(&pts, &remaining);
    let mut local = Vec::with_capacity(n - 2);
    let complete = clip_ears(&pts, &mut remaining, eps, &mut local);
    out.extend(local.iter().map(|t| [poly[t[0]], poly[t[1]], poly[t[2]]]));
    let rest: Vec<u32> = remaining.iter().map(|&k| poly[k]).collect();
    if complete {
        out.push([rest[0], rest[1], rest[2]]);
    } else {
        fan(&rest, out);
    }
    Ok(())
}

/// Fan triangulation around the first corner.
fn fan(poly: &[u32], out: &mut Vec<[u32; 3]>) {
    for k in 1..poly.len().saturating_sub(1) {
        out.push([poly[0], poly[k], poly[k + 1]]);
    }
}

/// Splices `hole` into `poly` through the shortest bridge from the hole's rightmost vertex to
/// a polygon vertex that crosses no edge of the polygon, the hole or the remaining holes.
fn bridge_hole(
    pts: &[Point2<f64>],
    poly: &[usize],
    hole: &[usize],
    others: &[&[usize]],
) -> Option<Vec<usize>> {
    let m_pos = (0..hole.len()).max_by(|&a, &b| pts[hole[a]].x.total_cmp(&pts[hole[b]].x))?;
    let m = pts[hole[m_pos]];
    let mut candidates: Vec<usize> = (0..poly.len()).collect();
    candidates.sort_by(|&a, &b| {
        (pts[poly[a]] - m).norm_squared().total_cmp(&(pts[poly[b]] - m).norm_squared())
    });
    let loops: Vec<&[usize]> =
        std::iter::once(poly).chain(std::iter::once(hole)).chain(others.iter().copied()).collect();
    let visible = |v_idx: usize| {
        let v = pts[v_idx];
        loops.iter().all(|l| {
            (0..l.len()).all(|i| {
                let (a, b) = (l[i], l[(i + 1) % l.len()]);
                // Edges incident to either bridge end may touch it there.
                let incident = |e: usize| pts[e] == v || pts[e] == m;
                if incident(a) || incident(b) {
                    return true;
                }
                !segments_touch(&m, &v, &pts[a], &pts[b])
            })
        })
    };
    let p_pos = candidates.into_iter().find(|&c| visible(poly[c]) && in_cone(pts, poly, c, &m))?;
    let mut out = Vec::with_capacity(poly.len() + hole.len() + 2);
    out.extend_from_slice(&poly[..=p_pos]);
    for k in 0..=hole.len() {
        out.push(hole[(m_pos + k) % hole.len()]);
    }
    out.extend_from_slice(&poly[p_pos..]);
    Some(out)
}

/// The point `m` lies strictly inside the interior angle of polygon vertex `c` (CCW polygon).
fn in_cone(pts: &[Point2<f64>], poly: &[usize], c: usize, m: &Point2<f64>) -> bool {
    let n = poly.len();
    let (a, v, b) = (pts[poly[(c + n - 1) % n]], pts[poly[c]], pts[poly[(c + 1) % n]]);
    if cross(&a, &v, &b) >= 0.0 {
        cross(&v, &b, m) > 0.0 && cross(&a, &v, m) > 0.0
    } else {
        !(cross(&v, &b, m) <= 0.0 && cross(&a, &v, m) <= 0.0)
    }
}

/// Clips ears off the counter-clockwise loop `poly` (indices into `pts`), appending them to
/// `out`, until three corners remain (returns `true`) or no corner is an ear (`false`);
/// `poly` keeps the corners left. The search resumes where the last ear was cut, which
/// spreads the triangles instead of fanning from the first corner.
fn clip_ears(
    pts: &[Point2<f64>],
    poly: &mut Vec<usize>,
    eps: f64,
    out: &mut Vec<[usize; 3]>,
) -> bool {
    let mut start = 0;
    while poly.len() > 3 {
        let n = poly.len();
        let ear = (0..n).map(|k| (start + k) % n).find(|&i| is_ear(pts, poly, i, eps));
        let Some(i) = ear else {
            return false;
        };
        out.push([poly[(i + n - 1) % n], poly[i], poly[(i + 1) % n]]);
        poly.remove(i);
        start = i % poly.len();
    }
    true
}

/// Corner `i` of the counter-clockwise loop `poly` is an ear (see the module docs).
fn is_ear(pts: &[Point2<f64>], poly: &[usize], i: usize, eps: f64) -> bool {
    let n = poly.len();
    let (ia, ib, ic) = (poly[(i + n - 1) % n], poly[i], poly[(i + 1) % n]);
    let (a, b, c) = (pts[ia], pts[ib], pts[ic]);
    if cross(&a, &b, &c) <= eps {
        return false; // reflex or collinear corner
    }
    poly.iter().all(|&j| {
        let p = pts[j];
        if p == a || p == b || p == c {
            return true;
        }
        // Strictly outside; a vertex on (or within rounding of) an edge blocks the ear, or the
        // cut could run through it and leave a zero-area sliver.
        cross(&a, &b, &p) < -eps || cross(&b, &c, &p) < -eps || cross(&c, &a, &p) < -eps
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(c: f64, r: f64) -> Vec<Point2<f64>> {
        vec![
            Point2::new(c - r, c - r),
            Point2::new(c + r, c - r),
            Point2::new(c + r, c + r),
            Point2::new(c - r, c + r),
        ]
    }

    fn area(pts: &[Point2<f64>], tris: &[[usize; 3]]) -> f64 {
        tris.iter().map(|t| 0.5 * cross(&pts[t[0]], &pts[t[1]], &pts[t[2]])).sum()
    }

    fn area_normal(p: &[Point3<f64>], tris: &[[u32; 3]]) -> Vector3<f64> {
        tris.iter()
            .map(|t| {
                let (a, b, c) = (p[t[0] as usize], p[t[1] as usize], p[t[2] as usize]);
                (b - a).cross(&(c - a)) * 0.5
            })
            .sum()
    }

    #[test]
    fn square_with_two_holes_has_the_right_area_and_orientation() {
        let mut pts = square(0.0, 2.0);
        pts.extend(square(-1.0, 0.4));
        pts.extend(square(1.0, 0.3).into_iter().rev());
        let outer: Vec<usize> = (0..4).rev().collect();
        let holes = vec![(4..8).collect::<Vec<_>>(), (8..12).collect()];
        let tris = triangulate(&pts, &outer, &holes).unwrap();
        assert_eq!(tris.len(), 12 + 2 * 2 - 2);
        for t in &tris {
            assert!(cross(&pts[t[0]], &pts[t[1]], &pts[t[2]]) > 0.0);
        }
        assert!((area(&pts, &tris) - (16.0 - 0.64 - 0.36)).abs() < 1e-12);
    }

    #[test]
    fn bad_loops_are_errors() {
        let pts = square(0.0, 1.0);
        assert!(matches!(
            triangulate(&pts, &[0, 1], &[]),
            Err(TriangulateError::TooFewVertices { loop_index: 0, len: 2 })
        ));
        assert_eq!(
            triangulate(&pts, &[0, 1, 2], &[vec![0, 1, 9]]),
            Err(TriangulateError::IndexOutOfRange {
                loop_index: 1,
                corner: 2,
                index: 9,
                vertex_count: 4
            })
        );
        let mut pts = square(0.0, 1.0);
        pts.extend(square(5.0, 0.5));
        assert!(matches!(
            triangulate(&pts, &[0, 1, 2, 3], &[vec![4, 5, 6, 7]]),
            Err(TriangulateError::NoBridge { hole: 0 })
        ));
        // A bow tie has no ear that leaves a simple polygon.
        let bow = [(0.0, 0.0), (1.0, 1.0), (1.0, 0.0), (0.0, 1.0)].map(|(x, y)| Point2::new(x, y));
        assert!(triangulate(&bow, &[0, 1, 2, 3], &[]).is_err());
    }

    #[test]
    fn collinear_corners_give_no_slivers() {
        // A 2 × 1 rectangle with an extra corner in the middle of each long edge.
        let pts = [(0., 0.), (1., 0.), (2., 0.), (2., 1.), (1., 1.), (0., 1.)]
            .map(|(x, y)| Point2::new(x, y));
        let tris = triangulate(&pts, &[0, 1, 2, 3, 4, 5], &[]).unwrap();
        assert_eq!(tris.len(), 4);
        assert!((area(&pts, &tris) - 2.0).abs() < 1e-12);
        for t in &tris {
            assert!(cross(&pts[t[0]], &pts[t[1]], &pts[t[2]]) > 1e-9, "sliver {t:?}");
        }
        // The same as a 3-D face: the collinear middle corners are kept and no sliver appears.
        let p3: Vec<Point3<f64>> = pts.iter().map(|p| Point3::new(p.x, p.y, 0.2)).collect();
        let mut tris3 = Vec::new();
        triangulate_polygon(&p3, &[0, 1, 2, 3, 4, 5], &mut tris3).unwrap();
        assert_eq!(tris3.len(), 4);
        for t in &tris3 {
            let (a, b, c) = (p3[t[0] as usize], p3[t[1] as usize], p3[t[2] as usize]);
            assert!((b - a).cross(&(c - a)).z > 1e-9, "sliver {t:?}");
        }
    }

    #[test]
    fn concave_l_shape_is_ear_clipped_with_its_area() {
        // An L in the plane x + y + z = const (tilted), area 3, counter-clockwise about n.
        let flat = [(0., 0.), (2., 0.), (2., 1.), (1., 1.), (1., 2.), (0., 2.)];
        let n = Vector3::new(1.0, 1.0, 1.0).normalize();
        let u = n.cross(&Vector3::x()).normalize();
        let v = n.cross(&u);
        let p: Vec<Point3<f64>> =
            flat.iter().map(|&(x, y)| Point3::from(u * x + v * y + n * 0.3)).collect();
        let mut tris = Vec::new();
        triangulate_polygon(&p, &[0, 1, 2, 3, 4, 5], &mut tris).unwrap();
        assert_eq!(tris.len(), 4);
        let an = area_normal(&p, &tris);
        assert!((an.norm() - 3.0).abs() < 1e-12, "{}", an.norm());
        // Every triangle keeps the polygon's orientation.
        for t in &tris {
            let (a, b, c) = (p[t[0] as usize], p[t[1] as usize], p[t[2] as usize]);
            assert!((b - a).cross(&(c - a)).dot(&an) > 0.0);
        }
        let mut tris = Vec::new();
        // Starting at corner 1, a fan would produce the flipped triangle (1, 3, 4).
        triangulate_polygon(&p, &[1, 2, 3, 4, 5, 0], &mut tris).unwrap();
        assert!((area_normal(&p, &tris).norm() - 3.0).abs() < 1e-12);
        for t in &tris {
            let (a, b, c) = (p[t[0] as usize], p[t[1] as usize], p[t[2] as usize]);
            assert!((b - a).cross(&(c - a)).dot(&an) > 0.0, "flipped triangle {t:?}");
        }
        // Reversed winding gives the reversed orientation.
        let mut tris = Vec::new();
        triangulate_polygon(&p, &[5, 4, 3, 2, 1, 0], &mut tris).unwrap();
        assert!((area_normal(&p, &tris) + an).norm() < 1e-12);
    }

    #[test]
    fn degenerate_faces_fall_back_and_bad_indices_are_errors() {
        let p = vec![Point3::origin(); 5];
        let mut tris = Vec::new();
        triangulate_polygon(&p, &[0, 1, 2, 3, 4], &mut tris).unwrap();
        assert_eq!(tris.len(), 3, "zero normal: fanned");
        tris.clear();
        triangulate_polygon(&p, &[0, 0, 1], &mut tris).unwrap();
        assert!(tris.is_empty(), "two distinct corners: no triangle");
        let e = triangulate_polygon(&p, &[0, 1, 7, 2], &mut tris).unwrap_err();
        assert_eq!(
            e,
            TriangulateError::IndexOutOfRange {
                loop_index: 0,
                corner: 2,
                index: 7,
                vertex_count: 5
            }
        );
        assert!(e.to_string().contains("corner 2") && e.to_string().contains("index 7"), "{e}");
        assert!(tris.is_empty());
    }
}
