//! Planar polygon-with-holes triangulation: ear clipping after splicing every hole into the
//! outer loop through a bridge edge (the classic Eberly construction, "Triangulation by Ear
//! Clipping", 2002). Sizes here are small (a few hundred vertices), so the O(n²) searches are
//! deliberate: simple and exact enough for the part builders' well-separated loops.

use nalgebra::Point2;

/// Cross products below this (m², relative to the polygon scale squared) count as collinear.
const COLLINEAR_REL_EPS: f64 = 1e-14;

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
/// A loop with fewer than three vertices, a hole that cannot be bridged, or a stalled clip.
pub(crate) fn triangulate(
    pts: &[Point2<f64>],
    outer: &[usize],
    holes: &[Vec<usize>],
) -> Result<Vec<[usize; 3]>, TriangulateError> {
    for (loop_index, l) in std::iter::once(outer).chain(holes.iter().map(Vec::as_slice)).enumerate()
    {
        if l.len() < 3 {
            return Err(TriangulateError::TooFewVertices { loop_index, len: l.len() });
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
    clip_ears(pts, poly)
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

fn clip_ears(
    pts: &[Point2<f64>],
    mut poly: Vec<usize>,
) -> Result<Vec<[usize; 3]>, TriangulateError> {
    let scale =
        poly.iter().map(|&i| pts[i].coords.amax()).fold(0.0, f64::max).max(f64::MIN_POSITIVE);
    let eps = COLLINEAR_REL_EPS * scale * scale;
    let mut out = Vec::with_capacity(poly.len().saturating_sub(2));
    let mut start = 0;
    while poly.len() > 3 {
        let n = poly.len();
        let ear = (0..n).map(|k| (start + k) % n).find(|&i| is_ear(pts, &poly, i, eps));
        let Some(i) = ear else {
            return Err(TriangulateError::NoEar { remaining: n });
        };
        out.push([poly[(i + n - 1) % n], poly[i], poly[(i + 1) % n]]);
        poly.remove(i);
        start = i % poly.len();
    }
    if cross(&pts[poly[0]], &pts[poly[1]], &pts[poly[2]]) <= eps {
        return Err(TriangulateError::NoEar { remaining: 3 });
    }
    out.push([poly[0], poly[1], poly[2]]);
    Ok(out)
}

fn is_ear(pts: &[Point2<f64>], poly: &[usize], i: usize, eps: f64) -> bool {
    let n = poly.len();
    let (ia, ib, ic) = (poly[(i + n - 1) % n], poly[i], poly[(i + 1) % n]);
    let (a, b, c) = (pts[ia], pts[ib], pts[ic]);
    if cross(&a, &b, &c) <= eps {
        return false;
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
        let mut pts = square(0.0, 1.0);
        pts.extend(square(5.0, 0.5));
        assert!(triangulate(&pts, &[0, 1, 2, 3], &[vec![4, 5, 6, 7]]).is_err());
    }
}
