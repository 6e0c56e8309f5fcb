//! Analytic primitive meshes (box, icosphere, prism) for tests, benchmarks and the tote: one
//! implementation shared by every caller.

use std::collections::HashMap;

use nalgebra::{Point3, Vector3};

use super::mesh::TriMesh;

/// Outward triangles of the 8-corner box with corner `i` at bit pattern (x = bit 0, y = bit 1,
/// z = bit 2).
const BOX_TRIANGLES: [[u32; 3]; 12] = [
    [0, 2, 1],
    [1, 2, 3],
    [4, 5, 6],
    [5, 7, 6],
    [0, 1, 4],
    [1, 5, 4],
    [2, 6, 3],
    [3, 6, 7],
    [0, 4, 2],
    [2, 4, 6],
    [1, 3, 5],
    [3, 7, 5],
];

/// Axis-aligned box spanning `[lo, hi]`, outward triangles.
pub fn cuboid_between(lo: Point3<f64>, hi: Point3<f64>) -> TriMesh {
    let vertices = (0..8)
        .map(|i| {
            Point3::new(
                if i & 1 == 0 { lo.x } else { hi.x },
                if i & 2 == 0 { lo.y } else { hi.y },
                if i & 4 == 0 { lo.z } else { hi.z },
            )
        })
        .collect();
    TriMesh { vertices, triangles: BOX_TRIANGLES.to_vec(), normals: None, colors: None }
}

/// Axis-aligned box of size `sx × sy × sz` centred at the origin.
pub fn cuboid(sx: f64, sy: f64, sz: f64) -> TriMesh {
    let h = Vector3::new(sx, sy, sz) / 2.0;
    cuboid_between(Point3::from(-h), Point3::from(h))
}

/// Unit directions and faces of an icosahedron subdivided `levels` times (20·4^levels faces),
/// outward triangles.
pub fn icosphere_directions(levels: usize) -> (Vec<Vector3<f64>>, Vec<[u32; 3]>) {
    let g = (1.0 + 5f64.sqrt()) / 2.0;
    let mut v: Vec<Vector3<f64>> = [
        [-1.0, g, 0.0],
        [1.0, g, 0.0],
        [-1.0, -g, 0.0],
        [1.0, -g, 0.0],
        [0.0, -1.0, g],
        [0.0, 1.0, g],
        [0.0, -1.0, -g],
        [0.0, 1.0, -g],
        [g, 0.0, -1.0],
        [g, 0.0, 1.0],
        [-g, 0.0, -1.0],
        [-g, 0.0, 1.0],
    ]
    .iter()
    .map(|p| Vector3::from(*p).normalize())
    .collect();
    let mut f: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..levels {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut next = Vec::with_capacity(f.len() * 4);
        let mut midpoint = |a: u32, b: u32, v: &mut Vec<Vector3<f64>>| {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                v.push(((v[a as usize] + v[b as usize]) / 2.0).normalize());
                (v.len() - 1) as u32
            })
        };
        for [a, b, c] in f {
            let ab = midpoint(a, b, &mut v);
            let bc = midpoint(b, c, &mut v);
            let ca = midpoint(c, a, &mut v);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        f = next;
    }
    (v, f)
}

/// Icosphere of `radius` (m) with `levels` subdivisions, with exact sphere normals as vertex
/// normals.
pub fn icosphere(radius: f64, levels: usize) -> TriMesh {
    let (dirs, triangles) = icosphere_directions(levels);
    TriMesh {
        vertices: dirs.iter().map(|d| Point3::from(d * radius)).collect(),
        triangles,
        normals: Some(dirs),
        colors: None,
    }
}

/// The closed prism of a counter-clockwise polygon (x, y in metres) extruded over
/// `z ∈ [-half_height, half_height]`, outward triangles. The caps are fans from the first
/// vertex, so the polygon must be star-shaped from it (any convex polygon, an L from its
/// inner-outer corner).
pub fn fan_prism(polygon: &[(f64, f64)], half_height: f64) -> TriMesh {
    let n = polygon.len() as u32;
    let ring = |z: f64| polygon.iter().map(move |&(x, y)| Point3::new(x, y, z));
    let vertices: Vec<Point3<f64>> = ring(-half_height).chain(ring(half_height)).collect();
    let mut triangles = Vec::new();
    for i in 0..n {
        let j = (i + 1) % n;
        triangles.push([i, j, n + j]);
        triangles.push([i, n + j, n + i]);
    }
    for i in 1..n.saturating_sub(1) {
        triangles.push([n, n + i, n + i + 1]);
        triangles.push([0, i + 1, i]);
    }
    TriMesh { vertices, triangles, normals: None, colors: None }
}

/// A regular `sides`-gon of circumradius `radius`, counter-clockwise, first vertex on +x.
pub fn regular_polygon(radius: f64, sides: usize) -> Vec<(f64, f64)> {
    (0..sides)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / sides as f64;
            (radius * a.cos(), radius * a.sin())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_are_closed_and_have_their_volume() {
        let b = cuboid(0.1, 0.2, 0.3);
        assert!(b.topology().is_watertight());
        assert!((b.signed_volume() - 0.006).abs() < 1e-15);
        // Hexagonal prism: area (3√3/2)r² times the length; an L (star-shaped from corner 0).
        let hex = fan_prism(&regular_polygon(0.01, 6), 0.02);
        assert!(hex.topology().is_watertight());
        let hex_volume = 1.5 * 3f64.sqrt() * 0.01f64.powi(2) * 0.04;
        assert!((hex.signed_volume() - hex_volume).abs() < 1e-15);
        let l = [(0.0, 0.0), (0.06, 0.0), (0.06, 0.01), (0.01, 0.01), (0.01, 0.06), (0.0, 0.06)];
        let l_prism = fan_prism(&l, 0.005);
        assert!(l_prism.topology().is_watertight());
        assert!((l_prism.signed_volume() - 0.0011 * 0.01).abs() < 1e-15);
        let s = icosphere(0.05, 4);
        assert!(s.topology().is_watertight());
        assert_eq!(s.triangles.len(), 20 * 256);
        let exact = 4.0 / 3.0 * std::f64::consts::PI * 0.05f64.powi(3);
        assert!((s.signed_volume() - exact).abs() / exact < 0.01);
        assert!(s.validate().is_ok());
    }
}
