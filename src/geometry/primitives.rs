//! Analytic primitive meshes (box, icosphere) for tests, benchmarks and the tote: one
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_are_closed_and_have_their_volume() {
        let b = cuboid(0.1, 0.2, 0.3);
        assert!(b.topology().is_watertight());
        assert!((b.signed_volume() - 0.006).abs() < 1e-15);
        let s = icosphere(0.05, 4);
        assert!(s.topology().is_watertight());
        assert_eq!(s.triangles.len(), 20 * 256);
        let exact = 4.0 / 3.0 * std::f64::consts::PI * 0.05f64.powi(3);
        assert!((s.signed_volume() - exact).abs() / exact < 0.01);
        assert!(s.validate().is_ok());
    }
}
