//! Sheet-like parts: the zigzag bracket (a Z-bent strip: the thickened bend line extruded
//! across the strip width, with a hole through each flange) and the spoon (a thick height
//! field over a spoon outline).

use nalgebra::{Point2, Point3, Vector3};

use super::builders::{angles, centred_on_bbox, BuildError, MeshBuilder, Path2, Station};
use super::{make_part, Check, Part, PartSymmetry, PartsError};

/// Zigzag bracket: a strip bent twice in opposite directions (a "Z"), bend lines along the
/// model y axis, origin at the centre of the middle web. Proper symmetry: the half-turn about
/// y (the Z is point-symmetric in its plane); the flips about x and z map the Z to its mirror.
#[derive(Debug, Clone, PartialEq)]
pub struct ZigzagParams {
    /// Strip width (along y); default 20 mm.
    pub width_m: f64,
    /// Sheet thickness; default 2 mm.
    pub thickness_m: f64,
    /// Length of each end flange; default 18 mm.
    pub flange_length_m: f64,
    /// Length of the middle web between the bends; default 16 mm.
    pub web_length_m: f64,
    /// Inner bend radius; default 2 mm.
    pub bend_radius_m: f64,
    /// Bend angle; default 90°.
    pub bend_angle_rad: f64,
    /// Arc segments per bend; default 12.
    pub bend_segments: usize,
    /// Radius of the round hole in the middle of each flange (`None`: no holes); default
    /// 2.75 mm (M5 clearance).
    pub hole_radius_m: Option<f64>,
    /// Samples on each hole (even, so the half-turn maps samples to samples); default 24.
    pub hole_segments: usize,
}

impl Default for ZigzagParams {
    fn default() -> Self {
        Self {
            width_m: 0.020,
            thickness_m: 0.002,
            flange_length_m: 0.018,
            web_length_m: 0.016,
            bend_radius_m: 0.002,
            bend_angle_rad: std::f64::consts::FRAC_PI_2,
            bend_segments: 12,
            hole_radius_m: Some(0.00275),
            hole_segments: 24,
        }
    }
}

/// Builds the zigzag bracket.
///
/// # Errors
/// Non-positive sizes, a bend angle outside (0, 150°].
pub fn zigzag(p: &ZigzagParams) -> Result<Part, PartsError> {
    let c = Check("zigzag");
    for (f, v) in [
        ("width_m", p.width_m),
        ("thickness_m", p.thickness_m),
        ("flange_length_m", p.flange_length_m),
        ("web_length_m", p.web_length_m),
        ("bend_radius_m", p.bend_radius_m),
        ("bend_angle_rad", p.bend_angle_rad),
    ] {
        c.positive(f, v)?;
    }
    c.below("bend_angle_rad", p.bend_angle_rad, 150f64.to_radians(), "150°")?;
    c.count("bend_segments", p.bend_segments, 1, 256)?;
    let rc = p.bend_radius_m + 0.5 * p.thickness_m;
    let mut path = Path2::new(Point2::origin(), 0.0);
    path.line(p.flange_length_m)
        .arc(rc, -p.bend_angle_rad, p.bend_segments)
        .line(p.web_length_m)
        .arc(rc, p.bend_angle_rad, p.bend_segments)
        .line(p.flange_length_m);
    // The path is point-symmetric about the midpoint of its ends: put that at the origin.
    let (first, last) = (path.points[0], path.points[path.points.len() - 1]);
    let mid = nalgebra::center(&first, &last);
    let outer: Vec<Point2<f64>> =
        path.thickened(p.thickness_m).into_iter().map(|q| Point2::from(q - mid)).collect();
    let hw = 0.5 * p.width_m;
    // Profile plane (u, v) = model (x, z); extrusion w = −y keeps the map proper.
    let to_3d = |q: &Point2<f64>, w: f64| Point3::new(q.x, -w, q.y);
    let m = path.points.len();
    let n = outer.len();
    let mut b = MeshBuilder::new();
    let side0: Vec<u32> = outer.iter().map(|q| b.push(to_3d(q, -hw))).collect();
    let side1: Vec<u32> = outer.iter().map(|q| b.push(to_3d(q, hw))).collect();
    let w_dir = Vector3::new(0.0, -1.0, 0.0);
    // Outline edges of the flange faces: (bottom face, top face) per flange. The right side
    // runs over outline indices 0..m, the left side back over m..2m.
    let flanges = [(0, 2 * m - 2), (m - 2, m)];
    let holes = match p.hole_radius_m {
        None => false,
        Some(r) => {
            c.positive("hole_radius_m", r)?;
            c.below("hole_radius_m", 2.0 * r, p.width_m.min(p.flange_length_m), "the flange")?;
            c.count("hole_segments", p.hole_segments, 6, 512)?;
            if !p.hole_segments.is_multiple_of(2) {
                return Err(c.bad("hole_segments", format!("{} must be even", p.hole_segments)));
            }
            true
        }
    };
    let mesh = (|| -> Result<_, BuildError> {
        for i in 0..n {
            let j = (i + 1) % n;
            if !(holes && flanges.iter().any(|&(lo, hi)| i == lo || i == hi)) {
                b.quad(side0[i], side0[j], side1[j], side1[i]);
            }
        }
        if let (true, Some(r)) = (holes, p.hole_radius_m) {
            for &(bottom, top) in &flanges {
                // Hole axis: model z through the middle of the flange face.
                let face = |i: usize| {
                    let (a, z) = (outer[i], outer[(i + 1) % n]);
                    (
                        nalgebra::center(&a, &z),
                        [side0[i], side0[(i + 1) % n], side1[(i + 1) % n], side1[i]],
                    )
                };
                let (c_top, quad_top) = face(top);
                let (c_bot, quad_bot) = face(bottom);
                let circle = |centre: &Point2<f64>| -> Vec<Point3<f64>> {
                    angles(p.hole_segments)
                        .iter()
                        .map(|&t| Point3::new(centre.x + r * t.cos(), r * t.sin(), centre.y))
                        .collect()
                };
                let h_top = b.push_loop(&circle(&c_top));
                let h_bot = b.push_loop(&circle(&c_bot));
                b.cap(&quad_top, &[&h_top], &Vector3::z())?;
                b.cap(&quad_bot, &[&h_bot], &(-Vector3::z()))?;
                b.bridge(&Station::Ring(h_top), &Station::Ring(h_bot))?;
            }
        }
        b.cap(&side0, &[], &(-w_dir))?;
        b.cap(&side1, &[], &w_dir)?;
        b.finish()
    })();
    make_part("zigzag", mesh, PartSymmetry::half_turn(Vector3::y()))
}

/// Spoon: a thick height field over a spoon outline (bowl ellipse blended into a tapering
/// handle), length along x, bowl opening towards +z, origin at the bounding-box centre.
/// Mirror-symmetric about the xz plane only, so no proper rotation: the group is trivial.
#[derive(Debug, Clone, PartialEq)]
pub struct SpoonParams {
    /// Overall length; default 75 mm (a demitasse spoon, inside the 80 mm diameter budget).
    pub length_m: f64,
    /// Bowl length; default 28 mm.
    pub bowl_length_m: f64,
    /// Bowl width; default 18 mm.
    pub bowl_width_m: f64,
    /// Bowl depth; default 5 mm.
    pub bowl_depth_m: f64,
    /// Handle width at the neck; default 3.5 mm.
    pub neck_width_m: f64,
    /// Handle width at its end; default 7 mm.
    pub handle_end_width_m: f64,
    /// How far the handle end rises above the bowl rim; default 8 mm.
    pub handle_rise_m: f64,
    /// Metal thickness; default 1.2 mm.
    pub thickness_m: f64,
    /// Samples along the length; default 64.
    pub samples_along: usize,
    /// Samples across the width; default 13.
    pub samples_across: usize,
}

impl Default for SpoonParams {
    fn default() -> Self {
        Self {
            length_m: 0.075,
            bowl_length_m: 0.028,
            bowl_width_m: 0.018,
            bowl_depth_m: 0.005,
            neck_width_m: 0.0035,
            handle_end_width_m: 0.007,
            handle_rise_m: 0.008,
            thickness_m: 0.0012,
            samples_along: 64,
            samples_across: 13,
        }
    }
}

/// Blunt half-width at the spoon's tips, as a fraction of the neck width (keeps the outline
/// a proper quad grid: no collapsed rows).
const SPOON_TIP_FRACTION: f64 = 0.15;
/// Fraction of the bowl length at which the handle starts to widen out of the neck.
const SPOON_NECK_START: f64 = 0.85;
/// Fraction of the handle over which its end is rounded off.
const SPOON_END_ROUNDING: f64 = 0.12;
/// Exponent of the handle's rise (> 1: it leaves the bowl rim tangentially).
const SPOON_RISE_EXPONENT: f64 = 1.6;

/// Builds the spoon.
///
/// # Errors
/// Non-positive sizes, a bowl longer than the spoon, too few samples.
pub fn spoon(p: &SpoonParams) -> Result<Part, PartsError> {
    let c = Check("spoon");
    for (f, v) in [
        ("length_m", p.length_m),
        ("bowl_length_m", p.bowl_length_m),
        ("bowl_width_m", p.bowl_width_m),
        ("bowl_depth_m", p.bowl_depth_m),
        ("neck_width_m", p.neck_width_m),
        ("handle_end_width_m", p.handle_end_width_m),
        ("handle_rise_m", p.handle_rise_m),
        ("thickness_m", p.thickness_m),
    ] {
        c.positive(f, v)?;
    }
    c.below("bowl_length_m", p.bowl_length_m, p.length_m, "length_m")?;
    c.count("samples_along", p.samples_along, 8, 4096)?;
    c.count("samples_across", p.samples_across, 3, 1024)?;
    let (a, bw) = (0.5 * p.bowl_length_m, 0.5 * p.bowl_width_m);
    let x_neck = SPOON_NECK_START * p.bowl_length_m;
    let handle_len = p.length_m - x_neck;
    let x_round = p.length_m - SPOON_END_ROUNDING * handle_len;
    let half_width = |x: f64| {
        let e = ((x - a) / a).powi(2);
        let bowl = if e < 1.0 { bw * (1.0 - e).sqrt() } else { 0.0 };
        let mut handle = if x >= x_neck {
            let s = (x - x_neck) / handle_len;
            0.5 * (p.neck_width_m + (p.handle_end_width_m - p.neck_width_m) * s)
        } else {
            0.0
        };
        if x > x_round {
            let s = (x - x_round) / (p.length_m - x_round);
            handle *= (1.0 - s * s).max(0.0).sqrt();
        }
        bowl.max(handle).max(SPOON_TIP_FRACTION * 0.5 * p.neck_width_m)
    };
    let height = |x: f64, y: f64| {
        let s = ((x - a) / a).powi(2) + (y / bw).powi(2);
        let bowl = if s < 1.0 { -p.bowl_depth_m * (1.0 - s) } else { 0.0 };
        let rise = if x > p.bowl_length_m {
            p.handle_rise_m
                * ((x - p.bowl_length_m) / (p.length_m - p.bowl_length_m)).powf(SPOON_RISE_EXPONENT)
        } else {
            0.0
        };
        bowl + rise
    };
    let (na, nc) = (p.samples_along, p.samples_across);
    let mut b = MeshBuilder::new();
    let mut top = vec![vec![0u32; nc]; na];
    let mut bottom = vec![vec![0u32; nc]; na];
    let ht = 0.5 * p.thickness_m;
    for i in 0..na {
        let x = p.length_m * i as f64 / (na - 1) as f64;
        let w = half_width(x);
        for j in 0..nc {
            let y = w * (2.0 * j as f64 / (nc - 1) as f64 - 1.0);
            let z = height(x, y);
            top[i][j] = b.push(Point3::new(x, y, z + ht));
            bottom[i][j] = b.push(Point3::new(x, y, z - ht));
        }
    }
    for i in 0..na - 1 {
        for j in 0..nc - 1 {
            b.quad(top[i][j], top[i + 1][j], top[i + 1][j + 1], top[i][j + 1]);
            b.quad(bottom[i][j], bottom[i][j + 1], bottom[i + 1][j + 1], bottom[i + 1][j]);
        }
    }
    // Rim loop, counter-clockwise seen from +z.
    let rim = |g: &Vec<Vec<u32>>| -> Vec<u32> {
        let mut l: Vec<u32> = (0..na - 1).map(|i| g[i][0]).collect();
        l.extend((0..nc - 1).map(|j| g[na - 1][j]));
        l.extend((1..na).rev().map(|i| g[i][nc - 1]));
        l.extend((1..nc).rev().map(|j| g[0][j]));
        l
    };
    let mesh = b
        .bridge(&Station::Ring(rim(&bottom)), &Station::Ring(rim(&top)))
        .and_then(|_| b.finish())
        .map(centred_on_bbox);
    make_part("spoon", mesh, PartSymmetry::none())
}
