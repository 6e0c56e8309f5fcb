//! Part library: every part is a closed outward solid of realistic size, and its claimed
//! symmetry group is verified numerically — every claimed element maps the surface onto itself
//! and a battery of unclaimed rotations does not.

use glint::geometry::mesh::TriMesh;
use glint::geometry::models_info::{read_models_info, write_models_info, ModelsInfoMm, MM_PER_M};
use glint::geometry::symmetry::SymmetrySet;
use glint::parts::{self, GearParams, Part, PART_NAMES};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Surface samples per part for the symmetry checks.
const SAMPLES: usize = 3000;
/// A claimed symmetry must move no sample farther than this from the surface (m). Exact
/// discrete symmetries give ~1e-15; continuous ones the chord sagitta of the rings (≤ 10 µm).
const ON_SURFACE_TOL_M: f64 = 2e-5;
/// An unclaimed rotation must move some sample at least this far off the surface (m); 3× the
/// on-surface tolerance (the tightest case, the screw turned 5° where only its socket differs,
/// measures 0.13 mm).
const OFF_SURFACE_MIN_M: f64 = 6e-5;
/// Continuous symmetries are checked at this discretization step (rad).
const CHECK_STEP_RAD: f64 = 0.37;
/// Grid cell of the triangle index (m); queries never look farther than one cell.
const GRID_CELL_M: f64 = 1e-3;

/// Area-weighted, seeded surface samples.
fn sample_surface(mesh: &TriMesh, n: usize, seed: u64) -> Vec<Point3<f64>> {
    let mut cum = Vec::with_capacity(mesh.triangles.len());
    let mut total = 0.0;
    for t in 0..mesh.triangles.len() {
        total += 0.5 * mesh.face_normal_scaled(t).norm();
        cum.push(total);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let x = rng.random::<f64>() * total;
            let t = cum.partition_point(|&c| c < x).min(cum.len() - 1);
            let [a, b, c] = mesh.corners(t);
            let (r1, r2) = (rng.random::<f64>().sqrt(), rng.random::<f64>());
            Point3::from(
                a.coords * (1.0 - r1) + b.coords * (r1 * (1.0 - r2)) + c.coords * (r1 * r2),
            )
        })
        .collect()
}

/// Exact distance from `p` to triangle `abc` (Ericson, Real-Time Collision Detection §5.1.5).
fn point_triangle_distance(
    p: &Point3<f64>,
    a: &Point3<f64>,
    b: &Point3<f64>,
    c: &Point3<f64>,
) -> f64 {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return ap.norm();
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return bp.norm();
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (ap - ab * v).norm();
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return cp.norm();
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (ap - ac * w).norm();
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (bp - (c - b) * w).norm();
    }
    let denom = 1.0 / (va + vb + vc);
    let (v, w) = (vb * denom, vc * denom);
    (ap - ab * v - ac * w).norm()
}

/// Uniform grid of triangles for capped point-to-surface distances.
struct TriangleGrid<'a> {
    mesh: &'a TriMesh,
    lo: Point3<f64>,
    dims: [usize; 3],
    cells: Vec<Vec<u32>>,
}

impl<'a> TriangleGrid<'a> {
    fn new(mesh: &'a TriMesh) -> Self {
        let (lo, hi) = mesh.bounding_box().unwrap_or_default();
        let lo = lo - Vector3::repeat(2.0 * GRID_CELL_M);
        let hi = hi + Vector3::repeat(2.0 * GRID_CELL_M);
        let dims = [0, 1, 2].map(|k| ((hi[k] - lo[k]) / GRID_CELL_M).ceil() as usize + 1);
        let mut cells = vec![Vec::new(); dims[0] * dims[1] * dims[2]];
        for t in 0..mesh.triangles.len() {
            let [a, b, c] = mesh.corners(t);
            let (tlo, thi) = (a.inf(&b).inf(&c), a.sup(&b).sup(&c));
            let i0 = [0, 1, 2].map(|k| ((tlo[k] - lo[k]) / GRID_CELL_M) as usize);
            let i1 = [0, 1, 2].map(|k| ((thi[k] - lo[k]) / GRID_CELL_M) as usize);
            for x in i0[0]..=i1[0] {
                for y in i0[1]..=i1[1] {
                    for z in i0[2]..=i1[2] {
                        cells[(x * dims[1] + y) * dims[2] + z].push(t as u32);
                    }
                }
            }
        }
        Self { mesh, lo, dims, cells }
    }

    /// Distance from `p` to the surface, capped at one grid cell.
    fn distance_capped(&self, p: &Point3<f64>) -> f64 {
        let mut best = GRID_CELL_M;
        let idx = [0, 1, 2].map(|k| ((p[k] - self.lo[k]) / GRID_CELL_M).floor() as isize);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let c = [idx[0] + dx, idx[1] + dy, idx[2] + dz];
                    if (0..3).any(|k| c[k] < 0 || c[k] as usize >= self.dims[k]) {
                        continue;
                    }
                    let cell = (c[0] as usize * self.dims[1] + c[1] as usize) * self.dims[2]
                        + c[2] as usize;
                    for &t in &self.cells[cell] {
                        let [a, b, cc] = self.mesh.corners(t as usize);
                        best = best.min(point_triangle_distance(p, &a, &b, &cc));
                    }
                }
            }
        }
        best
    }

    /// The largest surface distance of the transformed samples.
    fn max_distance(&self, samples: &[Point3<f64>], t: &Isometry3<f64>) -> f64 {
        samples.iter().map(|p| self.distance_capped(&(t * p))).fold(0.0, f64::max)
    }

    /// Triangles whose grid cells overlap the box `lo..hi` (may repeat).
    fn triangles_near(&self, lo: &Point3<f64>, hi: &Point3<f64>) -> Vec<u32> {
        let cell = |p: &Point3<f64>, k: usize| {
            (((p[k] - self.lo[k]) / GRID_CELL_M).max(0.0) as usize).min(self.dims[k] - 1)
        };
        let mut out = Vec::new();
        for x in cell(lo, 0)..=cell(hi, 0) {
            for y in cell(lo, 1)..=cell(hi, 1) {
                for z in cell(lo, 2)..=cell(hi, 2) {
                    out.extend_from_slice(&self.cells[(x * self.dims[1] + y) * self.dims[2] + z]);
                }
            }
        }
        out
    }

    /// Mesh edges that pierce the interior of a triangle they do not touch. A closed surface
    /// that crosses itself always has such an edge, so zero means no self-intersection (up to
    /// exactly coplanar overlaps, which the builders' planar caps cannot produce).
    fn self_intersections(&self) -> usize {
        let m = self.mesh;
        let mut edges: Vec<(u32, u32)> = m
            .triangles
            .iter()
            .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])])
            .map(|(a, b)| (a.min(b), a.max(b)))
            .collect();
        edges.sort_unstable();
        edges.dedup();
        let mut hits = 0;
        for (a, b) in edges {
            let (p, q) = (m.vertices[a as usize], m.vertices[b as usize]);
            let mut near = self.triangles_near(&p.inf(&q), &p.sup(&q));
            near.sort_unstable();
            near.dedup();
            for t in near {
                let tri = m.triangles[t as usize];
                if tri.contains(&a) || tri.contains(&b) {
                    continue;
                }
                let [x, y, z] = m.corners(t as usize);
                if segment_pierces_triangle(&p, &q, &x, &y, &z) {
                    hits += 1;
                }
            }
        }
        hits
    }
}

/// Relative margin keeping the segment/triangle test strictly inside both.
const PIERCE_EPS: f64 = 1e-9;

/// Möller–Trumbore: the open segment `p–q` crosses the open triangle `abc`.
fn segment_pierces_triangle(
    p: &Point3<f64>,
    q: &Point3<f64>,
    a: &Point3<f64>,
    b: &Point3<f64>,
    c: &Point3<f64>,
) -> bool {
    let d = q - p;
    let (e1, e2) = (b - a, c - a);
    let h = d.cross(&e2);
    let det = e1.dot(&h);
    if det.abs() < PIERCE_EPS * e1.norm() * e2.norm() * d.norm() {
        return false;
    }
    let s = p - a;
    let u = s.dot(&h) / det;
    let qv = s.cross(&e1);
    let v = d.dot(&qv) / det;
    let t = e2.dot(&qv) / det;
    u > PIERCE_EPS
        && v > PIERCE_EPS
        && u + v < 1.0 - PIERCE_EPS
        && t > PIERCE_EPS
        && t < 1.0 - PIERCE_EPS
}

fn rot(axis: Vector3<f64>, deg: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_scaled_axis(axis.normalize() * deg.to_radians()),
    )
}

/// Rotations a part must NOT map onto itself unless its group contains them: small turns and
/// quarter/half turns about each axis, and 180°/k about z (k ≤ 24), which includes 360°/(2N)
/// for every N-fold part.
fn probe_rotations() -> Vec<(String, Isometry3<f64>)> {
    let mut out = Vec::new();
    for (name, axis) in [("x", Vector3::x()), ("y", Vector3::y()), ("z", Vector3::z())] {
        for deg in [5.0, 10.0, 90.0, 180.0] {
            out.push((format!("{deg}° about {name}"), rot(axis, deg)));
        }
    }
    for k in 3..=24 {
        let deg = 180.0 / k as f64;
        out.push((format!("{deg:.3}° about z"), rot(Vector3::z(), deg)));
    }
    out.push(("120° about (1,1,1)".into(), rot(Vector3::new(1.0, 1.0, 1.0), 120.0)));
    out
}

/// Membership tolerance (rad) against the group discretized at [`MEMBERSHIP_STEP_RAD`].
const MEMBERSHIP_TOL_RAD: f64 = 0.01;
/// Discretization of continuous symmetries for the membership test (0.5°).
const MEMBERSHIP_STEP_RAD: f64 = std::f64::consts::PI / 360.0;

/// True when `t` is (within [`MEMBERSHIP_TOL_RAD`]) an element of the finely discretized group.
fn in_group(fine: &SymmetrySet, t: &Isometry3<f64>) -> bool {
    fine.transforms().iter().any(|s| {
        (s.inverse() * t).rotation.angle() < MEMBERSHIP_TOL_RAD
            && (s.translation.vector - t.translation.vector).norm() < 1e-6
    })
}

/// Every element of the claimed group (continuous ones sampled) maps the surface onto itself.
fn check_claimed(part: &Part) -> Result<(), String> {
    let samples = sample_surface(&part.mesh, SAMPLES, 7);
    let grid = TriangleGrid::new(&part.mesh);
    let set = part.symmetry_set(CHECK_STEP_RAD).map_err(|e| e.to_string())?;
    for (i, s) in set.transforms().iter().enumerate() {
        let d = grid.max_distance(&samples, s);
        if d >= ON_SURFACE_TOL_M {
            return Err(format!(
                "{}: claimed symmetry {i} ({s:?}) moves a sample {d:.2e} m off",
                part.name
            ));
        }
    }
    Ok(())
}

/// No probe rotation outside the claimed group maps the surface onto itself.
fn check_complete(part: &Part) -> Result<(), String> {
    let samples = sample_surface(&part.mesh, SAMPLES, 11);
    let grid = TriangleGrid::new(&part.mesh);
    let fine = part.symmetry_set(MEMBERSHIP_STEP_RAD).map_err(|e| e.to_string())?;
    let mut probed = 0;
    for (what, t) in probe_rotations() {
        if in_group(&fine, &t) {
            continue;
        }
        probed += 1;
        let d = grid.max_distance(&samples, &t);
        if d <= OFF_SURFACE_MIN_M {
            return Err(format!(
                "{}: {what} is not claimed but maps the part onto itself (max {d:.2e} m)",
                part.name
            ));
        }
    }
    if probed == 0 {
        return Err(format!("{}: nothing probed", part.name));
    }
    Ok(())
}

/// The library plus the long thin parts of issue #14 that are not in it (an M10×50 hex bolt,
/// a Ø3×40 dowel pin): every check a library part passes, they pass too.
fn library_and_long_thin_parts() -> Vec<Part> {
    let mut all = parts::library().unwrap();
    all.push(parts::hex_bolt(&parts::HexBoltParams::default()).unwrap());
    all.push(parts::dowel_pin(&parts::DowelPinParams::default()).unwrap());
    all
}

#[test]
fn every_part_is_a_watertight_solid_of_realistic_size() {
    for part in library_and_long_thin_parts() {
        let topo = part.mesh.topology();
        assert!(topo.is_watertight(), "{}: {topo:?}", part.name);
        assert_eq!(topo.degenerate_triangles, 0, "{}", part.name);
        assert!(part.mesh.signed_volume() > 0.0, "{}", part.name);
        let d_mm = part.diameter_m() * MM_PER_M;
        assert!((30.0..=80.0).contains(&d_mm), "{}: diameter {d_mm:.1} mm", part.name);
        let n = part.mesh.triangles.len();
        assert!((100..=8000).contains(&n), "{}: {n} triangles", part.name);
        let crossings = TriangleGrid::new(&part.mesh).self_intersections();
        assert_eq!(crossings, 0, "{}: self-intersecting surface", part.name);
    }
}

#[test]
fn self_intersection_check_catches_overlapping_shells() {
    let nut = parts::by_name("hex_nut").unwrap().mesh;
    let mut two = nut.clone();
    two.append(&nut.transformed(&Isometry3::translation(0.005, 0.0, 0.0)));
    assert!(TriangleGrid::new(&two).self_intersections() > 0);
    assert_eq!(TriangleGrid::new(&nut).self_intersections(), 0);
}

#[test]
fn claimed_symmetries_map_every_part_onto_itself() {
    for part in library_and_long_thin_parts() {
        check_claimed(&part).unwrap();
    }
}

#[test]
fn claimed_groups_are_complete_against_probe_rotations() {
    for part in library_and_long_thin_parts() {
        check_complete(&part).unwrap();
    }
}

#[test]
fn gear_without_keyway_has_the_dihedral_group() {
    let part =
        parts::gear(&GearParams { keyway: None, teeth: 17, ..GearParams::default() }).unwrap();
    assert_eq!(part.symmetry_set(0.1).unwrap().len(), 34);
    check_claimed(&part).unwrap();
    check_complete(&part).unwrap();
}

#[test]
fn wrong_symmetry_claims_are_detected() {
    use glint::parts::PartSymmetry;
    // Too much: the screw's socket end is not flippable; the keyed gear is not 20-fold.
    let mut screw = parts::by_name("screw").unwrap();
    screw.symmetry = PartSymmetry::dihedral_z(6);
    assert!(check_claimed(&screw).is_err());
    let mut gear = parts::by_name("gear").unwrap();
    gear.symmetry = PartSymmetry::cyclic_z(20);
    assert!(check_claimed(&gear).is_err());
    // Too little: the washer's continuous symmetry, the nut's 6-fold, the zigzag's half-turn.
    for name in ["washer", "hex_nut", "zigzag"] {
        let mut part = parts::by_name(name).unwrap();
        part.symmetry = PartSymmetry::none();
        assert!(check_complete(&part).is_err(), "{name}");
    }
    let mut nut = parts::by_name("hex_nut").unwrap();
    nut.symmetry = PartSymmetry::cyclic_z(6);
    assert!(check_complete(&nut).is_err(), "hex nut without its flips");
}

#[test]
fn library_is_deterministic_and_named() {
    let a = parts::library().unwrap();
    let b = parts::library().unwrap();
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.mesh, y.mesh);
    }
    let names: Vec<&str> = a.iter().map(|p| p.name).collect();
    assert_eq!(names, PART_NAMES);
    assert_eq!(parts::by_name("gear").unwrap().obj_id, 3);
}

#[test]
fn models_info_round_trips_through_bop_json() {
    let lib = parts::library().unwrap();
    let infos: ModelsInfoMm = lib.iter().map(|p| (p.obj_id, p.models_info_mm())).collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("models_info.json");
    write_models_info(&path, &infos).unwrap();
    let back = read_models_info(&path).unwrap();
    for p in &lib {
        let info = &back[&p.obj_id];
        let (lo, hi) = p.mesh.bounding_box().unwrap();
        assert!((info.min_x - lo.x * MM_PER_M).abs() < 1e-9);
        assert!((info.size_z - (hi.z - lo.z) * MM_PER_M).abs() < 1e-9);
        let step = 0.05;
        let from_bop = SymmetrySet::from_bop(info, step).unwrap();
        let direct = p.symmetry_set(step).unwrap();
        assert_eq!(from_bop.len(), direct.len(), "{}", p.name);
        for (s, t) in from_bop.transforms().iter().zip(direct.transforms()) {
            assert!((s.to_homogeneous() - t.to_homogeneous()).abs().max() < 1e-9, "{}", p.name);
        }
    }
}

#[test]
fn parameter_variants_build_closed_solids_with_valid_symmetries() {
    use glint::parts::{
        DinParams, EyeBoltParams, HexNutParams, ScrewParams, TubeFittingParams, ZigzagParams,
    };
    let variants = [
        parts::gear(&GearParams { teeth: 32, module_m: 0.0015, ..GearParams::default() }),
        parts::screw(&ScrewParams {
            shank_length_m: 0.025,
            segments: 48,
            ..ScrewParams::default()
        }),
        parts::hex_nut(&HexNutParams { segments: 36, ..HexNutParams::default() }),
        parts::zigzag(&ZigzagParams {
            hole_radius_m: None,
            bend_angle_rad: 60f64.to_radians(),
            ..ZigzagParams::default()
        }),
        parts::din_connector(&DinParams {
            pin_angles_rad: vec![0.0, std::f64::consts::FRAC_PI_2, std::f64::consts::PI],
            ..DinParams::default()
        }),
        parts::tube_fitting(&TubeFittingParams { segments: 36, ..TubeFittingParams::default() }),
        parts::eye_bolt(&EyeBoltParams { neck_cells: 2, ..EyeBoltParams::default() }),
    ];
    for part in variants {
        let part = part.unwrap();
        let topo = part.mesh.topology();
        assert!(topo.is_watertight() && topo.degenerate_triangles == 0, "{}: {topo:?}", part.name);
        assert!(part.mesh.signed_volume() > 0.0, "{}", part.name);
        check_claimed(&part).unwrap();
    }
    // Parameters that cannot make a solid are errors naming the field.
    let e = parts::screw(&ScrewParams { segments: 40, ..ScrewParams::default() }).unwrap_err();
    assert!(e.to_string().contains("segments"), "{e}");
    let e = parts::eye_bolt(&EyeBoltParams { collar_radius_m: 0.005, ..EyeBoltParams::default() })
        .unwrap_err();
    assert!(e.to_string().contains("neck_cells"), "{e}");
}
