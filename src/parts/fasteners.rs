//! Fasteners: socket-head cap screw, hex nut, washer, eye bolt. All are lofts of star-shaped
//! rings about the model z axis (see [`super::builders::revolve`]); the eye bolt joins a torus
//! to its collar and shank through a stitched neck, as one closed surface.

use nalgebra::{Point3, Vector3};

use super::builders::{
    angles, hex_band, hex_chamfer_height, hex_radius, revolved_solid, ring, threaded_shank,
    MeshBuilder, ProfilePoint, Station,
};
use super::{make_part, Check, Part, PartSymmetry, PartsError};

/// Socket-head cap screw (ISO 4762 M8×35 by default), axis z, head up, origin at the middle of
/// its length. The thread is modelled as axisymmetric V-grooves (not helical), so the hex
/// socket's 6-fold symmetry is exact: the claimed group is C6 about z.
#[derive(Debug, Clone, PartialEq)]
pub struct ScrewParams {
    /// Shank (major thread) radius; default 4 mm.
    pub shank_radius_m: f64,
    /// Shank length under the head; default 35 mm.
    pub shank_length_m: f64,
    /// Head radius; default 6.5 mm.
    pub head_radius_m: f64,
    /// Head height; default 8 mm.
    pub head_height_m: f64,
    /// Hex socket width across flats; default 6 mm.
    pub socket_across_flats_m: f64,
    /// Depth of the socket's hex walls (a 118° drill cone follows); default 4 mm.
    pub socket_depth_m: f64,
    /// Threaded length from the tip; default 22 mm.
    pub thread_length_m: f64,
    /// Thread pitch; default 1.25 mm.
    pub thread_pitch_m: f64,
    /// Groove depth; default 0.6 mm.
    pub thread_depth_m: f64,
    /// Chamfer at the tip and the head's top edge; default 0.5 mm.
    pub chamfer_m: f64,
    /// Ring resolution, a multiple of 6 (hex corners on samples); default 36.
    pub segments: usize,
}

impl Default for ScrewParams {
    fn default() -> Self {
        Self {
            shank_radius_m: 0.004,
            shank_length_m: 0.035,
            head_radius_m: 0.0065,
            head_height_m: 0.008,
            socket_across_flats_m: 0.006,
            socket_depth_m: 0.004,
            thread_length_m: 0.022,
            thread_pitch_m: 0.00125,
            thread_depth_m: 0.0006,
            chamfer_m: 0.0005,
            segments: 36,
        }
    }
}

/// The threaded shank of a headed fastener (cap screw, hex bolt): axis z, tip down, model
/// origin at the middle of shank + head.
struct HeadedShank {
    radius_m: f64,
    length_m: f64,
    head_height_m: f64,
    thread_length_m: f64,
    pitch_m: f64,
    depth_m: f64,
    chamfer_m: f64,
}

/// What [`HeadedShank::profile`] gives: the heights of the head's underside and top, and the
/// (z, r) profile of the shank from its tip.
struct ShankProfile {
    head_underside_z_m: f64,
    head_top_z_m: f64,
    rz: Vec<(f64, f64)>,
}

impl HeadedShank {
    /// Checks the thread against the shank; the shank's profile.
    fn profile(&self, c: &Check) -> Result<ShankProfile, PartsError> {
        c.below(
            "thread_depth_m",
            self.depth_m.max(self.chamfer_m),
            self.radius_m,
            "shank_radius_m",
        )?;
        c.below("thread_length_m", self.thread_length_m, self.length_m, "shank_length_m")?;
        let total = self.length_m + self.head_height_m;
        let z0 = -0.5 * total;
        let rz = threaded_shank(
            z0,
            self.radius_m,
            self.chamfer_m,
            self.thread_length_m,
            self.pitch_m,
            self.depth_m,
        );
        Ok(ShankProfile { head_underside_z_m: z0 + self.length_m, head_top_z_m: z0 + total, rz })
    }
}

/// Half the 118° drill-point angle: the socket's bottom cone makes this angle with the axis.
const DRILL_HALF_ANGLE_RAD: f64 = 59.0 * std::f64::consts::PI / 180.0;

/// Builds the socket-head cap screw.
///
/// # Errors
/// Non-positive sizes, a socket wider than the head or deeper than it, grooves deeper than the
/// shank, a segment count that is not a multiple of 6.
pub fn screw(p: &ScrewParams) -> Result<Part, PartsError> {
    let c = Check("screw");
    for (f, v) in [
        ("shank_radius_m", p.shank_radius_m),
        ("shank_length_m", p.shank_length_m),
        ("head_radius_m", p.head_radius_m),
        ("head_height_m", p.head_height_m),
        ("socket_across_flats_m", p.socket_across_flats_m),
        ("socket_depth_m", p.socket_depth_m),
        ("thread_pitch_m", p.thread_pitch_m),
        ("thread_depth_m", p.thread_depth_m),
        ("chamfer_m", p.chamfer_m),
    ] {
        c.positive(f, v)?;
    }
    c.hex_segments(p.segments)?;
    let socket_corner = p.socket_across_flats_m / 3f64.sqrt();
    let cone = socket_corner / DRILL_HALF_ANGLE_RAD.tan();
    c.below("shank_radius_m", p.shank_radius_m, p.head_radius_m, "head_radius_m")?;
    c.below(
        "socket_across_flats_m",
        socket_corner + p.chamfer_m,
        p.head_radius_m,
        "head_radius_m",
    )?;
    c.below("socket_depth_m", p.socket_depth_m + cone, p.head_height_m, "head_height_m")?;
    let ShankProfile { head_underside_z_m: zh, head_top_z_m: ztop, mut rz } = HeadedShank {
        radius_m: p.shank_radius_m,
        length_m: p.shank_length_m,
        head_height_m: p.head_height_m,
        thread_length_m: p.thread_length_m,
        pitch_m: p.thread_pitch_m,
        depth_m: p.thread_depth_m,
        chamfer_m: p.chamfer_m,
    }
    .profile(&c)?;
    rz.extend([
        (zh, p.shank_radius_m),
        (zh, p.head_radius_m),
        (ztop - p.chamfer_m, p.head_radius_m),
        (ztop, p.head_radius_m - p.chamfer_m),
    ]);
    let hex = |t: f64| hex_radius(p.socket_across_flats_m, t);
    let mut profile: Vec<ProfilePoint<'_>> =
        rz.iter().map(|&(z, r)| ProfilePoint::circle(z, r)).collect();
    profile.push(ProfilePoint::shaped(ztop, &hex));
    profile.push(ProfilePoint::shaped(ztop - p.socket_depth_m, &hex));
    profile.push(ProfilePoint::circle(ztop - p.socket_depth_m - cone, 0.0));
    let mesh = revolved_solid(&profile, &angles(p.segments), false);
    make_part("screw", mesh, PartSymmetry::cyclic_z(6))
}

/// Plain hex nut (ISO 4032 M20 by default), axis z, origin at its centre, both faces
/// chamfered alike: the claimed group is D6 (6-fold about z × half-turn flips).
#[derive(Debug, Clone, PartialEq)]
pub struct HexNutParams {
    /// Width across flats; default 30 mm.
    pub across_flats_m: f64,
    /// Height; default 16 mm.
    pub height_m: f64,
    /// Bore radius (thread minor radius, plain bore); default 8.65 mm.
    pub bore_radius_m: f64,
    /// Radius of the 30° corner chamfer circle, between the flats and the corners; default
    /// 16.3 mm.
    pub chamfer_radius_m: f64,
    /// 45° countersink of the bore; default 1 mm.
    pub countersink_m: f64,
    /// Ring resolution, a multiple of 6; default 72.
    pub segments: usize,
}

impl Default for HexNutParams {
    fn default() -> Self {
        Self {
            across_flats_m: 0.030,
            height_m: 0.016,
            bore_radius_m: 0.00865,
            chamfer_radius_m: 0.0163,
            countersink_m: 0.001,
            segments: 72,
        }
    }
}

/// Builds the hex nut.
///
/// # Errors
/// Non-positive sizes, a bore that does not fit, a chamfer circle outside the corners.
pub fn hex_nut(p: &HexNutParams) -> Result<Part, PartsError> {
    let c = Check("hex_nut");
    for (f, v) in [
        ("across_flats_m", p.across_flats_m),
        ("height_m", p.height_m),
        ("bore_radius_m", p.bore_radius_m),
        ("chamfer_radius_m", p.chamfer_radius_m),
        ("countersink_m", p.countersink_m),
    ] {
        c.positive(f, v)?;
    }
    c.hex_segments(p.segments)?;
    let corner = p.across_flats_m / 3f64.sqrt();
    c.below("chamfer_radius_m", p.chamfer_radius_m, corner, "the corner radius")?;
    c.below(
        "bore_radius_m",
        p.bore_radius_m + p.countersink_m,
        0.5 * p.across_flats_m,
        "half the width across flats",
    )?;
    let ch = hex_chamfer_height(p.across_flats_m, p.chamfer_radius_m);
    c.below("countersink_m", 2.0 * p.countersink_m.max(ch), p.height_m, "height_m")?;
    let h = 0.5 * p.height_m;
    let (sink, bore) = (p.bore_radius_m + p.countersink_m, p.bore_radius_m);
    let mut profile = vec![ProfilePoint::circle(-h, sink)];
    profile.extend(hex_band(-h, h, p.across_flats_m, p.chamfer_radius_m));
    profile.extend([
        ProfilePoint::circle(h, sink),
        ProfilePoint::circle(h - p.countersink_m, bore),
        ProfilePoint::circle(-h + p.countersink_m, bore),
    ]);
    let mesh = revolved_solid(&profile, &angles(p.segments), true);
    make_part("hex_nut", mesh, PartSymmetry::dihedral_z(6))
}

/// Flat washer (ISO 7089 size 20 by default), axis z, origin at its centre, outer edges
/// chamfered alike on both faces: continuous symmetry about z plus the half-turn flip.
#[derive(Debug, Clone, PartialEq)]
pub struct WasherParams {
    /// Hole radius; default 10.5 mm.
    pub inner_radius_m: f64,
    /// Outer radius; default 18.5 mm.
    pub outer_radius_m: f64,
    /// Thickness; default 3 mm.
    pub thickness_m: f64,
    /// 45° chamfer of the outer edges; default 0.4 mm.
    pub edge_chamfer_m: f64,
    /// Ring resolution; default 96.
    pub segments: usize,
}

impl Default for WasherParams {
    fn default() -> Self {
        Self {
            inner_radius_m: 0.0105,
            outer_radius_m: 0.0185,
            thickness_m: 0.003,
            edge_chamfer_m: 0.0004,
            segments: 96,
        }
    }
}

/// Builds the washer.
///
/// # Errors
/// Non-positive sizes, inner radius not below the outer one, a chamfer over half the thickness.
pub fn washer(p: &WasherParams) -> Result<Part, PartsError> {
    let c = Check("washer");
    for (f, v) in [
        ("inner_radius_m", p.inner_radius_m),
        ("outer_radius_m", p.outer_radius_m),
        ("thickness_m", p.thickness_m),
        ("edge_chamfer_m", p.edge_chamfer_m),
    ] {
        c.positive(f, v)?;
    }
    c.count("segments", p.segments, 8, 2048)?;
    c.below(
        "inner_radius_m",
        p.inner_radius_m + p.edge_chamfer_m,
        p.outer_radius_m,
        "outer_radius_m",
    )?;
    c.below("edge_chamfer_m", 2.0 * p.edge_chamfer_m, p.thickness_m, "thickness_m")?;
    let (h, ch) = (0.5 * p.thickness_m, p.edge_chamfer_m);
    let (ri, ro, rc) = (p.inner_radius_m, p.outer_radius_m, p.outer_radius_m - ch);
    let profile = [
        ProfilePoint::circle(-h, ri),
        ProfilePoint::circle(-h, rc),
        ProfilePoint::circle(-h + ch, ro),
        ProfilePoint::circle(h - ch, ro),
        ProfilePoint::circle(h, rc),
        ProfilePoint::circle(h, ri),
    ];
    let mesh = revolved_solid(&profile, &angles(p.segments), true);
    make_part("washer", mesh, PartSymmetry::continuous_z_with_flip())
}

/// Eye bolt (DIN 580 M8 by default): a torus ring in the model xz plane on top of a collar and
/// a grooved shank along −z; origin on the shank axis at mid-height. The ring is stitched to the
/// collar through a flared neck cut out of the torus's bottom. Proper symmetry: the half-turn
/// about z (the mirror planes are not rotations).
#[derive(Debug, Clone, PartialEq)]
pub struct EyeBoltParams {
    /// Ring centreline radius; default 14 mm (inner Ø 20, outer Ø 36).
    pub ring_radius_m: f64,
    /// Ring wire radius; default 4 mm.
    pub wire_radius_m: f64,
    /// Collar radius; default 8 mm.
    pub collar_radius_m: f64,
    /// Collar height; default 2 mm.
    pub collar_height_m: f64,
    /// Gap between the ring's lowest point and the collar top; default 0.3 mm.
    pub neck_gap_m: f64,
    /// Shank radius; default 4 mm.
    pub shank_radius_m: f64,
    /// Shank length under the collar (all threaded); default 16 mm.
    pub shank_length_m: f64,
    /// Thread pitch; default 1.25 mm.
    pub thread_pitch_m: f64,
    /// Groove depth; default 0.6 mm.
    pub thread_depth_m: f64,
    /// Tip chamfer; default 0.5 mm.
    pub chamfer_m: f64,
    /// Samples around the ring, a multiple of 4; default 48.
    pub ring_segments: usize,
    /// Samples around the wire, a multiple of 4; default 24.
    pub wire_segments: usize,
    /// Half-size of the neck cut in ring and wire cells; default 3.
    pub neck_cells: usize,
}

impl Default for EyeBoltParams {
    fn default() -> Self {
        Self {
            ring_radius_m: 0.014,
            wire_radius_m: 0.004,
            collar_radius_m: 0.008,
            collar_height_m: 0.002,
            neck_gap_m: 0.0003,
            shank_radius_m: 0.004,
            shank_length_m: 0.016,
            thread_pitch_m: 0.00125,
            thread_depth_m: 0.0006,
            chamfer_m: 0.0005,
            ring_segments: 48,
            wire_segments: 24,
            neck_cells: 3,
        }
    }
}

/// Builds the eye bolt.
///
/// # Errors
/// Non-positive sizes, a wire thicker than the ring radius, a neck cut that does not fit under
/// the collar, resolutions that are not multiples of 4.
pub fn eye_bolt(p: &EyeBoltParams) -> Result<Part, PartsError> {
    let c = Check("eye_bolt");
    for (f, v) in [
        ("ring_radius_m", p.ring_radius_m),
        ("wire_radius_m", p.wire_radius_m),
        ("collar_radius_m", p.collar_radius_m),
        ("collar_height_m", p.collar_height_m),
        ("neck_gap_m", p.neck_gap_m),
        ("shank_radius_m", p.shank_radius_m),
        ("shank_length_m", p.shank_length_m),
        ("thread_pitch_m", p.thread_pitch_m),
        ("thread_depth_m", p.thread_depth_m),
        ("chamfer_m", p.chamfer_m),
    ] {
        c.positive(f, v)?;
    }
    c.count("ring_segments", p.ring_segments, 16, 1024)?;
    c.count("wire_segments", p.wire_segments, 8, 512)?;
    if !p.ring_segments.is_multiple_of(4) || !p.wire_segments.is_multiple_of(4) {
        return Err(c.bad("ring_segments", "ring and wire segments must be multiples of 4".into()));
    }
    c.count("neck_cells", p.neck_cells, 1, p.wire_segments / 4 - 1)?;
    c.count("neck_cells", p.neck_cells, 1, p.ring_segments / 8)?;
    c.below("wire_radius_m", p.wire_radius_m, p.ring_radius_m, "ring_radius_m")?;
    c.below("shank_radius_m", p.shank_radius_m, p.collar_radius_m, "collar_radius_m")?;
    c.below(
        "thread_depth_m",
        p.thread_depth_m.max(p.chamfer_m),
        p.shank_radius_m,
        "shank_radius_m",
    )?;
    let (nu, nv, h) = (p.ring_segments, p.wire_segments, p.neck_cells);
    let outer = p.ring_radius_m + p.wire_radius_m;
    let neck_half_x = outer * (std::f64::consts::TAU * h as f64 / nu as f64).sin();
    c.below(
        "neck_cells",
        neck_half_x,
        p.collar_radius_m,
        "collar_radius_m (neck cut wider than the collar)",
    )?;

    let z_ring_bottom = -outer;
    let z_collar_top = z_ring_bottom - p.neck_gap_m;
    let z_collar_bottom = z_collar_top - p.collar_height_m;
    let z_tip = z_collar_bottom - p.shank_length_m;
    let shift = -0.5 * (outer + z_tip);
    let mut b = MeshBuilder::new();
    // Torus grid: vertex (k, j) at ring angle u_k (xz plane) and wire angle v_j.
    let grid: Vec<Vec<u32>> = angles(nu)
        .iter()
        .map(|&u| {
            let pts: Vec<Point3<f64>> = angles(nv)
                .iter()
                .map(|&v| {
                    let rr = p.ring_radius_m + p.wire_radius_m * v.cos();
                    Point3::new(rr * u.cos(), p.wire_radius_m * v.sin(), rr * u.sin() + shift)
                })
                .collect();
            b.push_loop(&pts)
        })
        .collect();
    let kb = 3 * nu / 4; // ring bottom (u = 3π/2)
    let in_cut = |k: usize, j: usize| {
        let dk = (k + nu - kb + h) % nu;
        let dj = (j + h) % nv;
        dk < 2 * h && dj < 2 * h
    };
    for k in 0..nu {
        for j in 0..nv {
            if !in_cut(k, j) {
                let (k1, j1) = ((k + 1) % nu, (j + 1) % nv);
                b.quad(grid[k][j], grid[k][j1], grid[k1][j1], grid[k1][j]);
            }
        }
    }
    // Cut boundary, clockwise in (k, j) (as the removed cells ran), i.e. clockwise about +z.
    let at = |dk: isize, dj: isize| {
        let k = (kb as isize + dk).rem_euclid(nu as isize) as usize;
        let j = dj.rem_euclid(nv as isize) as usize;
        grid[k][j]
    };
    let hi = h as isize;
    let mut cut = Vec::with_capacity(8 * h);
    cut.extend((-hi..hi).map(|dj| at(-hi, dj)));
    cut.extend((-hi..hi).map(|dk| at(dk, hi)));
    cut.extend((-hi..hi).rev().map(|dj| at(hi, dj + 1)));
    cut.extend((-hi..hi).rev().map(|dk| at(dk + 1, -hi)));
    let dirs: Vec<f64> = cut
        .iter()
        .map(|&i| {
            let v = b.vertex(i);
            v.y.atan2(v.x)
        })
        .collect();
    // Collar and shank below the neck, profile going down (clockwise rings keep it outward).
    let mut rz = vec![(z_collar_top, p.collar_radius_m), (z_collar_bottom, p.collar_radius_m)];
    let shank = threaded_shank(
        z_tip,
        p.shank_radius_m,
        p.chamfer_m,
        p.shank_length_m,
        p.thread_pitch_m,
        p.thread_depth_m,
    );
    rz.push((z_collar_bottom, p.shank_radius_m));
    rz.extend(shank.iter().rev().filter(|(z, _)| *z < z_collar_bottom));
    let mut stations = vec![Station::Ring(cut)];
    for (z, r) in rz {
        stations.push(b.station(&ring(&dirs, z + shift, |_| r)));
    }
    let mesh = b.loft(&stations, false).and_then(|_| b.finish());
    make_part("eye_bolt", mesh, PartSymmetry::half_turn(Vector3::z()))
}

/// Hex head bolt (ISO 4014 M10×50 by default: a long, thin part, shank 5× its diameter), axis
/// z, head up, origin at the middle of its length; partly threaded with axisymmetric V-grooves
/// (as [`screw`]), so the claimed group is C6 about z. Not in the [`super::library`]: it stands
/// for the long user CAD parts `glint synth --models` must drop (issue #14).
#[derive(Debug, Clone, PartialEq)]
pub struct HexBoltParams {
    /// Shank (major thread) radius; default 5 mm.
    pub shank_radius_m: f64,
    /// Shank length under the head; default 50 mm.
    pub shank_length_m: f64,
    /// Head width across flats; default 16 mm.
    pub head_across_flats_m: f64,
    /// Head height; default 6.4 mm.
    pub head_height_m: f64,
    /// Radius of the 30° corner chamfer circle of the head, between its flats and corners;
    /// default 8.7 mm.
    pub head_chamfer_radius_m: f64,
    /// Threaded length from the tip; default 26 mm.
    pub thread_length_m: f64,
    /// Thread pitch; default 1.5 mm.
    pub thread_pitch_m: f64,
    /// Groove depth; default 0.7 mm.
    pub thread_depth_m: f64,
    /// Chamfer at the tip; default 0.8 mm.
    pub chamfer_m: f64,
    /// Ring resolution, a multiple of 6; default 36.
    pub segments: usize,
}

impl Default for HexBoltParams {
    fn default() -> Self {
        Self {
            shank_radius_m: 0.005,
            shank_length_m: 0.050,
            head_across_flats_m: 0.016,
            head_height_m: 0.0064,
            head_chamfer_radius_m: 0.0087,
            thread_length_m: 0.026,
            thread_pitch_m: 0.0015,
            thread_depth_m: 0.0007,
            chamfer_m: 0.0008,
            segments: 36,
        }
    }
}

/// Builds the hex head bolt (name `hex_bolt`, `obj_id` 0: not a library part).
///
/// # Errors
/// Non-positive sizes, a shank wider than the head's flats, a head chamfer circle outside the
/// corners, grooves deeper than the shank, a segment count that is not a multiple of 6.
pub fn hex_bolt(p: &HexBoltParams) -> Result<Part, PartsError> {
    let c = Check("hex_bolt");
    for (f, v) in [
        ("shank_radius_m", p.shank_radius_m),
        ("shank_length_m", p.shank_length_m),
        ("head_across_flats_m", p.head_across_flats_m),
        ("head_height_m", p.head_height_m),
        ("head_chamfer_radius_m", p.head_chamfer_radius_m),
        ("thread_pitch_m", p.thread_pitch_m),
        ("thread_depth_m", p.thread_depth_m),
        ("chamfer_m", p.chamfer_m),
    ] {
        c.positive(f, v)?;
    }
    c.hex_segments(p.segments)?;
    let flats = 0.5 * p.head_across_flats_m;
    c.below("shank_radius_m", p.shank_radius_m, flats, "half the head's width across flats")?;
    if p.head_chamfer_radius_m <= flats {
        return Err(c.bad(
            "head_chamfer_radius_m",
            format!(
                "{} must exceed half the width across flats ({flats})",
                p.head_chamfer_radius_m
            ),
        ));
    }
    let corner = p.head_across_flats_m / 3f64.sqrt();
    c.below("head_chamfer_radius_m", p.head_chamfer_radius_m, corner, "the corner radius")?;
    let ch = hex_chamfer_height(p.head_across_flats_m, p.head_chamfer_radius_m);
    c.below("head_chamfer_radius_m", 2.0 * ch, p.head_height_m, "head_height_m")?;
    let ShankProfile { head_underside_z_m: zh, head_top_z_m: ztop, rz } = HeadedShank {
        radius_m: p.shank_radius_m,
        length_m: p.shank_length_m,
        head_height_m: p.head_height_m,
        thread_length_m: p.thread_length_m,
        pitch_m: p.thread_pitch_m,
        depth_m: p.thread_depth_m,
        chamfer_m: p.chamfer_m,
    }
    .profile(&c)?;
    let mut profile: Vec<ProfilePoint<'_>> =
        rz.iter().map(|&(z, r)| ProfilePoint::circle(z, r)).collect();
    profile.push(ProfilePoint::circle(zh, p.shank_radius_m));
    profile.extend(hex_band(zh, ztop, p.head_across_flats_m, p.head_chamfer_radius_m));
    profile.push(ProfilePoint::circle(ztop, 0.0));
    let mesh = revolved_solid(&profile, &angles(p.segments), false);
    make_part("hex_bolt", mesh, PartSymmetry::cyclic_z(6))
}

/// Parallel dowel pin (ISO 8734 Ø3×40 by default: length 13× the diameter), axis z, origin at
/// its centre, both ends chamfered alike: continuous symmetry about z plus the half-turn flip.
/// Not in the [`super::library`]: the thinnest long part `glint synth --models` must drop.
#[derive(Debug, Clone, PartialEq)]
pub struct DowelPinParams {
    /// Radius; default 1.5 mm.
    pub radius_m: f64,
    /// Length; default 40 mm.
    pub length_m: f64,
    /// 45° chamfer of both ends; default 0.3 mm.
    pub chamfer_m: f64,
    /// Ring resolution; default 24.
    pub segments: usize,
}

impl Default for DowelPinParams {
    fn default() -> Self {
        Self { radius_m: 0.0015, length_m: 0.040, chamfer_m: 0.0003, segments: 24 }
    }
}

/// Builds the dowel pin (name `dowel_pin`, `obj_id` 0: not a library part).
///
/// # Errors
/// Non-positive sizes, a chamfer not below the radius or half the length.
pub fn dowel_pin(p: &DowelPinParams) -> Result<Part, PartsError> {
    let c = Check("dowel_pin");
    for (f, v) in [("radius_m", p.radius_m), ("length_m", p.length_m), ("chamfer_m", p.chamfer_m)] {
        c.positive(f, v)?;
    }
    c.count("segments", p.segments, 8, 720)?;
    c.below("chamfer_m", p.chamfer_m, p.radius_m, "radius_m")?;
    c.below("chamfer_m", 2.0 * p.chamfer_m, p.length_m, "length_m")?;
    let (h, r, ch) = (0.5 * p.length_m, p.radius_m, p.chamfer_m);
    let profile = [
        ProfilePoint::circle(-h, 0.0),
        ProfilePoint::circle(-h, r - ch),
        ProfilePoint::circle(-h + ch, r),
        ProfilePoint::circle(h - ch, r),
        ProfilePoint::circle(h, r - ch),
        ProfilePoint::circle(h, 0.0),
    ];
    let mesh = revolved_solid(&profile, &angles(p.segments), false);
    make_part("dowel_pin", mesh, PartSymmetry::continuous_z_with_flip())
}
