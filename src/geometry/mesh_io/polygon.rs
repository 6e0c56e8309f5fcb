//! Polygon triangulation for OBJ and PLY faces with more than three vertices: ear clipping in
//! the polygon's best-fit (Newell) plane, so concave faces are triangulated correctly; a fan
//! only as a fallback for degenerate or very large polygons.

use nalgebra::{Point3, Vector2, Vector3};

/// Polygons with more vertices than this are fanned instead of ear-clipped (ear clipping is
/// O(n²)–O(n³); CAD exports with such faces are convex caps in practice).
pub const MAX_EAR_CLIP_VERTICES: usize = 512;

/// Relative tolerance under which a 2-D cross product counts as zero (collinear corners),
/// relative to the squared size of the polygon.
const COLLINEAR_REL_TOL: f64 = 1e-14;

/// Triangulates the polygon `polygon` (indices into `positions`, all in range, in winding
/// order) and appends triangles with the polygon's winding to `out`. Consecutive repeated
/// indices are dropped; fewer than three distinct corners append nothing.
pub fn triangulate_polygon(positions: &[Point3<f64>], polygon: &[u32], out: &mut Vec<[u32; 3]>) {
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
        return;
    }
    if n == 3 {
        out.push([poly[0], poly[1], poly[2]]);
        return;
    }
    let pos = |i: u32| positions.get(i as usize).copied().unwrap_or_else(Point3::origin);
    if n > MAX_EAR_CLIP_VERTICES {
        fan(&poly, out);
        return;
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
        return;
    };
    // Orthonormal basis (u, v) with u × v = normal: the polygon is counter-clockwise in 2-D.
    let helper = if normal.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let u = normal.cross(&helper).normalize();
    let v = normal.cross(&u);
    let pts: Vec<Vector2<f64>> = poly
        .iter()
        .map(|&i| {
            let p = pos(i).coords;
            Vector2::new(p.dot(&u), p.dot(&v))
        })
        .collect();
    let scale =
        pts.iter().fold(0.0_f64, |m, p| m.max((p - pts[0]).norm_squared())).max(f64::MIN_POSITIVE);
    let eps = COLLINEAR_REL_TOL * scale;
    let cross = |a: &Vector2<f64>, b: &Vector2<f64>, c: &Vector2<f64>| {
        (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x)
    };
    let mut remaining: Vec<usize> = (0..n).collect();
    while remaining.len() > 3 {
        let m = remaining.len();
        let mut clipped = false;
        for k in 0..m {
            let (ip, ic, inx) = (remaining[(k + m - 1) % m], remaining[k], remaining[(k + 1) % m]);
            let (a, b, c) = (&pts[ip], &pts[ic], &pts[inx]);
            if cross(a, b, c) <= eps {
                continue; // reflex or collinear corner: not an ear
            }
            let blocked = remaining.iter().any(|&j| {
                if j == ip || j == ic || j == inx {
                    return false;
                }
                let p = &pts[j];
                if p == a || p == b || p == c {
                    return false;
                }
                cross(a, b, p) >= -eps && cross(b, c, p) >= -eps && cross(c, a, p) >= -eps
            });
            if !blocked {
                out.push([poly[ip], poly[ic], poly[inx]]);
                remaining.remove(k);
                clipped = true;
                break;
            }
        }
        if !clipped {
            // Degenerate (self-intersecting or collinear) remainder: fan it.
            let rest: Vec<u32> = remaining.iter().map(|&k| poly[k]).collect();
            fan(&rest, out);
            return;
        }
    }
    out.push([poly[remaining[0]], poly[remaining[1]], poly[remaining[2]]]);
}

/// Fan triangulation around the first corner.
fn fan(poly: &[u32], out: &mut Vec<[u32; 3]>) {
    for k in 1..poly.len().saturating_sub(1) {
        out.push([poly[0], poly[k], poly[k + 1]]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn area_normal(p: &[Point3<f64>], tris: &[[u32; 3]]) -> Vector3<f64> {
        tris.iter()
            .map(|t| {
                let (a, b, c) = (p[t[0] as usize], p[t[1] as usize], p[t[2] as usize]);
                (b - a).cross(&(c - a)) * 0.5
            })
            .sum()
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
        triangulate_polygon(&p, &[0, 1, 2, 3, 4, 5], &mut tris);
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
        triangulate_polygon(&p, &[1, 2, 3, 4, 5, 0], &mut tris);
        assert!((area_normal(&p, &tris).norm() - 3.0).abs() < 1e-12);
        for t in &tris {
            let (a, b, c) = (p[t[0] as usize], p[t[1] as usize], p[t[2] as usize]);
            assert!((b - a).cross(&(c - a)).dot(&an) > 0.0, "flipped triangle {t:?}");
        }
    }

    #[test]
    fn degenerate_inputs_do_not_panic() {
        let p = vec![Point3::origin(); 5];
        let mut tris = Vec::new();
        triangulate_polygon(&p, &[0, 1, 2, 3, 4], &mut tris);
        assert_eq!(tris.len(), 3);
        tris.clear();
        triangulate_polygon(&p, &[0, 0, 1], &mut tris);
        assert!(tris.is_empty());
    }
}
