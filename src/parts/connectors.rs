//! Fittings and connectors: the straight reducing tube fitting (hex body between two tube
//! stubs, stepped through-bore), the DIN plug (round shell with keyed cavity and pins, on a
//! grip) and the D-sub plug (trapezoidal shell with pins on a flange with two screw holes, on a
//! rear body). Pins stand on their cavity floor, which is one planar cap with a hole per pin,
//! so each connector is one closed surface.

use nalgebra::{Point2, Point3};

use super::builders::{
    add_pin, angles, centred_on_bbox, circle2, hex_band, revolve, rounded_polygon, threaded_shank,
    BuildError, MeshBuilder, ProfilePoint, Station,
};
use super::{make_part, Check, Part, PartSymmetry, PartsError};

/// Straight reducing tube fitting, axis z, origin at mid-length: a threaded stub (−z), a hex
/// body, a plain tube stub of smaller radius (+z), stepped through-bore. The stubs differ, so
/// there is no flip: the claimed group is C6 about z.
#[derive(Debug, Clone, PartialEq)]
pub struct TubeFittingParams {
    /// Hex body width across flats; default 22 mm.
    pub hex_across_flats_m: f64,
    /// Hex body length; default 12 mm.
    pub hex_length_m: f64,
    /// Radius of the hex corner chamfer circle; default 12 mm.
    pub hex_chamfer_radius_m: f64,
    /// Threaded stub radius; default 8 mm.
    pub threaded_radius_m: f64,
    /// Threaded stub length; default 14 mm.
    pub threaded_length_m: f64,
    /// Thread pitch; default 1.5 mm.
    pub thread_pitch_m: f64,
    /// Thread groove depth; default 0.7 mm.
    pub thread_depth_m: f64,
    /// Tube stub radius; default 6 mm.
    pub tube_radius_m: f64,
    /// Tube stub length; default 18 mm.
    pub tube_length_m: f64,
    /// Bore radius through the threaded stub; default 5 mm.
    pub threaded_bore_radius_m: f64,
    /// Bore radius through the tube stub; default 4 mm.
    pub tube_bore_radius_m: f64,
    /// Edge chamfer; default 0.5 mm.
    pub chamfer_m: f64,
    /// Ring resolution, a multiple of 6; default 48.
    pub segments: usize,
}

impl Default for TubeFittingParams {
    fn default() -> Self {
        Self {
            hex_across_flats_m: 0.022,
            hex_length_m: 0.012,
            hex_chamfer_radius_m: 0.012,
            threaded_radius_m: 0.008,
            threaded_length_m: 0.014,
            thread_pitch_m: 0.0015,
            thread_depth_m: 0.0007,
            tube_radius_m: 0.006,
            tube_length_m: 0.018,
            threaded_bore_radius_m: 0.005,
            tube_bore_radius_m: 0.004,
            chamfer_m: 0.0005,
            segments: 48,
        }
    }
}

/// Builds the tube fitting.
///
/// # Errors
/// Non-positive sizes, bores that do not fit their stubs, stubs wider than the hex flats, a
/// segment count that is not a multiple of 6.
pub fn tube_fitting(p: &TubeFittingParams) -> Result<Part, PartsError> {
    let c = Check("tube_fitting");
    for (f, v) in [
        ("hex_across_flats_m", p.hex_across_flats_m),
        ("hex_length_m", p.hex_length_m),
        ("hex_chamfer_radius_m", p.hex_chamfer_radius_m),
        ("threaded_radius_m", p.threaded_radius_m),
        ("threaded_length_m", p.threaded_length_m),
        ("thread_pitch_m", p.thread_pitch_m),
        ("thread_depth_m", p.thread_depth_m),
        ("tube_radius_m", p.tube_radius_m),
        ("tube_length_m", p.tube_length_m),
        ("threaded_bore_radius_m", p.threaded_bore_radius_m),
        ("tube_bore_radius_m", p.tube_bore_radius_m),
        ("chamfer_m", p.chamfer_m),
    ] {
        c.positive(f, v)?;
    }
    c.hex_segments(p.segments)?;
    let flat = 0.5 * p.hex_across_flats_m;
    c.below("threaded_radius_m", p.threaded_radius_m, flat, "half the hex width across flats")?;
    c.below("tube_radius_m", p.tube_radius_m, flat, "half the hex width across flats")?;
    c.below(
        "hex_chamfer_radius_m",
        flat,
        p.hex_chamfer_radius_m,
        "itself: it must exceed half the flats",
    )?;
    let wall = p.chamfer_m + p.thread_depth_m;
    c.below(
        "threaded_bore_radius_m",
        p.threaded_bore_radius_m + wall,
        p.threaded_radius_m,
        "threaded_radius_m",
    )?;
    c.below(
        "tube_bore_radius_m",
        p.tube_bore_radius_m + 2.0 * p.chamfer_m,
        p.tube_radius_m,
        "tube_radius_m",
    )?;
    let total = p.threaded_length_m + p.hex_length_m + p.tube_length_m;
    let z0 = -0.5 * total;
    let (z1, z2, z3) =
        (z0 + p.threaded_length_m, z0 + p.threaded_length_m + p.hex_length_m, z0 + total);
    let z_step = 0.5 * (z1 + z2);
    let ch = p.chamfer_m;
    let mut profile = vec![ProfilePoint::circle(z0, p.threaded_bore_radius_m + ch)];
    // The thread stops one pitch short of the hex (an undercut-free run-out).
    let thread = threaded_shank(
        z0,
        p.threaded_radius_m,
        ch,
        p.threaded_length_m - p.thread_pitch_m,
        p.thread_pitch_m,
        p.thread_depth_m,
    );
    profile.extend(thread.iter().skip(1).map(|&(z, r)| ProfilePoint::circle(z, r)));
    profile.push(ProfilePoint::circle(z1, p.threaded_radius_m));
    profile.extend(hex_band(z1, z2, p.hex_across_flats_m, p.hex_chamfer_radius_m));
    profile.extend([
        ProfilePoint::circle(z2, p.tube_radius_m),
        ProfilePoint::circle(z3 - ch, p.tube_radius_m),
        ProfilePoint::circle(z3, p.tube_radius_m - ch),
        ProfilePoint::circle(z3, p.tube_bore_radius_m + ch),
        ProfilePoint::circle(z3 - ch, p.tube_bore_radius_m),
        ProfilePoint::circle(z_step, p.tube_bore_radius_m),
        ProfilePoint::circle(z_step, p.threaded_bore_radius_m),
        ProfilePoint::circle(z0 + ch, p.threaded_bore_radius_m),
    ]);
    let mut b = MeshBuilder::new();
    let mesh = revolve(&mut b, &profile, &angles(p.segments), true).and_then(|_| b.finish());
    make_part("tube_fitting", mesh, PartSymmetry::cyclic_z(6))
}

/// Male DIN plug (5-pin 180° by default), axis z, pins pointing +z, origin at mid-length:
/// cable stub, tapered grip, metal shell whose cavity has a key ridge at −y and pins on a
/// circle in the upper half. Only a mirror plane (yz) maps it to itself: no proper rotation.
#[derive(Debug, Clone, PartialEq)]
pub struct DinParams {
    /// Cable stub radius; default 3 mm.
    pub cable_radius_m: f64,
    /// Cable stub length; default 5 mm.
    pub cable_length_m: f64,
    /// Grip radius; default 9.5 mm.
    pub grip_radius_m: f64,
    /// Taper from cable to grip; default 4 mm.
    pub taper_length_m: f64,
    /// Grip length; default 20 mm.
    pub grip_length_m: f64,
    /// Shell outer radius; default 7.5 mm.
    pub shell_radius_m: f64,
    /// Shell length beyond the grip; default 12 mm.
    pub shell_length_m: f64,
    /// Shell wall thickness; default 0.7 mm.
    pub shell_wall_m: f64,
    /// Cavity depth from the shell front; default 10 mm.
    pub cavity_depth_m: f64,
    /// Angular width of the key ridge; default 20°.
    pub key_width_rad: f64,
    /// Key ridge height (inward); default 1 mm.
    pub key_height_m: f64,
    /// Pin radius; default 0.5 mm.
    pub pin_radius_m: f64,
    /// Pin length above the cavity floor; default 7.5 mm.
    pub pin_length_m: f64,
    /// Radius of the pin circle; default 3.5 mm.
    pub pin_circle_radius_m: f64,
    /// Pin angles from +x (counter-clockwise); default 0°, 45°, 90°, 135°, 180° (DIN 41524).
    pub pin_angles_rad: Vec<f64>,
    /// Shell ring resolution; default 72 (5° steps: the key edges fall on samples).
    pub segments: usize,
    /// Pin ring resolution; default 8.
    pub pin_segments: usize,
    /// Chamfer of the shell front; default 0.4 mm.
    pub chamfer_m: f64,
}

impl Default for DinParams {
    fn default() -> Self {
        Self {
            cable_radius_m: 0.003,
            cable_length_m: 0.005,
            grip_radius_m: 0.0095,
            taper_length_m: 0.004,
            grip_length_m: 0.020,
            shell_radius_m: 0.0075,
            shell_length_m: 0.012,
            shell_wall_m: 0.0007,
            cavity_depth_m: 0.010,
            key_width_rad: 20f64.to_radians(),
            key_height_m: 0.001,
            pin_radius_m: 0.0005,
            pin_length_m: 0.0075,
            pin_circle_radius_m: 0.0035,
            pin_angles_rad: [0.0, 45.0, 90.0, 135.0, 180.0]
                .iter()
                .map(|d: &f64| d.to_radians())
                .collect(),
            segments: 72,
            pin_segments: 8,
            chamfer_m: 0.0004,
        }
    }
}

/// Direction of the DIN key ridge (−y).
const DIN_KEY_ANGLE_RAD: f64 = -std::f64::consts::FRAC_PI_2;
/// Slack on the key's angular half-width so that samples exactly on its edge count as inside.
const ANGLE_SLACK_RAD: f64 = 1e-9;

/// Builds the DIN plug.
///
/// # Errors
/// Non-positive sizes, a cavity deeper than the shell, pins that leave the cavity or touch the
/// key, no pins.
pub fn din_connector(p: &DinParams) -> Result<Part, PartsError> {
    let c = Check("din_connector");
    for (f, v) in [
        ("cable_radius_m", p.cable_radius_m),
        ("cable_length_m", p.cable_length_m),
        ("grip_radius_m", p.grip_radius_m),
        ("taper_length_m", p.taper_length_m),
        ("grip_length_m", p.grip_length_m),
        ("shell_radius_m", p.shell_radius_m),
        ("shell_length_m", p.shell_length_m),
        ("shell_wall_m", p.shell_wall_m),
        ("cavity_depth_m", p.cavity_depth_m),
        ("key_width_rad", p.key_width_rad),
        ("key_height_m", p.key_height_m),
        ("pin_radius_m", p.pin_radius_m),
        ("pin_length_m", p.pin_length_m),
        ("pin_circle_radius_m", p.pin_circle_radius_m),
        ("chamfer_m", p.chamfer_m),
    ] {
        c.positive(f, v)?;
    }
    c.count("segments", p.segments, 12, 1440)?;
    c.count("pin_segments", p.pin_segments, 3, 64)?;
    c.count("pin_angles_rad", p.pin_angles_rad.len(), 1, 16)?;
    c.below("cable_radius_m", p.cable_radius_m, p.grip_radius_m, "grip_radius_m")?;
    c.below("shell_radius_m", p.shell_radius_m, p.grip_radius_m, "grip_radius_m")?;
    c.below("cavity_depth_m", p.cavity_depth_m, p.shell_length_m, "shell_length_m")?;
    c.below("chamfer_m", p.chamfer_m, p.shell_wall_m, "shell_wall_m")?;
    c.below("pin_length_m", p.pin_length_m, p.cavity_depth_m, "cavity_depth_m")?;
    c.below("pin_radius_m", 2.0 * p.pin_radius_m, p.pin_length_m, "half pin_length_m")?;
    let r_in = p.shell_radius_m - p.shell_wall_m;
    let reach = p.pin_circle_radius_m + p.pin_radius_m;
    c.below("pin_circle_radius_m", reach, r_in - p.key_height_m, "the key ridge radius")?;
    let total = p.cable_length_m + p.taper_length_m + p.grip_length_m + p.shell_length_m;
    let z0 = -0.5 * total;
    let z_grip0 = z0 + p.cable_length_m + p.taper_length_m;
    let z_grip1 = z_grip0 + p.grip_length_m;
    let z_front = z0 + total;
    let z_floor = z_front - p.cavity_depth_m;
    let half_key = 0.5 * p.key_width_rad + ANGLE_SLACK_RAD;
    let cavity = move |t: f64| {
        let d = (t - DIN_KEY_ANGLE_RAD + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        if d.abs() <= half_key {
            r_in - p.key_height_m
        } else {
            r_in
        }
    };
    let profile = [
        ProfilePoint::circle(z0, 0.0),
        ProfilePoint::circle(z0, p.cable_radius_m),
        ProfilePoint::circle(z0 + p.cable_length_m, p.cable_radius_m),
        ProfilePoint::circle(z_grip0, p.grip_radius_m),
        ProfilePoint::circle(z_grip1, p.grip_radius_m),
        ProfilePoint::circle(z_grip1, p.shell_radius_m),
        ProfilePoint::circle(z_front - p.chamfer_m, p.shell_radius_m),
        ProfilePoint::circle(z_front, p.shell_radius_m - p.chamfer_m),
        ProfilePoint::shaped(z_front, &cavity),
        ProfilePoint::shaped(z_floor, &cavity),
    ];
    let mut b = MeshBuilder::new();
    let mesh = (|| -> Result<_, BuildError> {
        let stations = revolve(&mut b, &profile, &angles(p.segments), false)?;
        let Some(Station::Ring(floor)) = stations.last() else {
            return Err(BuildError::Degenerate("cavity floor ring missing"));
        };
        let mut pins = Vec::with_capacity(p.pin_angles_rad.len());
        for &a in &p.pin_angles_rad {
            let centre =
                Point2::new(p.pin_circle_radius_m * a.cos(), p.pin_circle_radius_m * a.sin());
            pins.push(add_pin(
                &mut b,
                centre,
                z_floor,
                p.pin_radius_m,
                p.pin_length_m,
                p.pin_segments,
            )?);
        }
        let holes: Vec<&[u32]> = pins.iter().map(Vec::as_slice).collect();
        b.cap(floor, &holes, &nalgebra::Vector3::z())?;
        b.finish()
    })();
    make_part("din_connector", mesh, PartSymmetry::none())
}

/// Male D-sub plug (DE-9 by default), mating axis z (pins +z), flange in the xy plane, origin
/// at the bounding-box centre: rear body, flange with two screw holes, trapezoidal shell
/// (wide side +y) with a cavity holding two rows of pins. No proper rotation maps it to itself.
#[derive(Debug, Clone, PartialEq)]
pub struct DsubParams {
    /// Flange width (x); default 30.8 mm.
    pub flange_width_m: f64,
    /// Flange height (y); default 12.5 mm.
    pub flange_height_m: f64,
    /// Flange thickness; default 1 mm.
    pub flange_thickness_m: f64,
    /// Distance between the screw hole centres; default 25 mm.
    pub hole_spacing_m: f64,
    /// Screw hole radius; default 1.6 mm.
    pub hole_radius_m: f64,
    /// Shell outer width at the wide (+y) side; default 16.9 mm.
    pub shell_top_width_m: f64,
    /// Shell outer width at the narrow (−y) side; default 14.1 mm.
    pub shell_bottom_width_m: f64,
    /// Shell outer height (y); default 8.3 mm.
    pub shell_height_m: f64,
    /// Shell depth in front of the flange; default 6 mm.
    pub shell_depth_m: f64,
    /// Shell wall thickness; default 0.6 mm.
    pub shell_wall_m: f64,
    /// Cavity floor height above the flange front; default 0.5 mm.
    pub floor_height_m: f64,
    /// Rear body width; default 20 mm.
    pub rear_width_m: f64,
    /// Rear body height; default 10.5 mm.
    pub rear_height_m: f64,
    /// Rear body depth behind the flange; default 8 mm.
    pub rear_depth_m: f64,
    /// Pins in the wide (+y) row; the narrow row has one fewer; default 5.
    pub pins_wide_row: usize,
    /// Pin pitch within a row; default 2.77 mm.
    pub pin_pitch_m: f64,
    /// Distance between the rows; default 2.84 mm.
    pub row_spacing_m: f64,
    /// Pin radius; default 0.5 mm.
    pub pin_radius_m: f64,
    /// Pin length above the floor; default 4.5 mm.
    pub pin_length_m: f64,
    /// Corner radius of flange, shell and rear body outlines; default 1.5 mm.
    pub corner_radius_m: f64,
    /// Samples per rounded corner; default 6.
    pub corner_points: usize,
    /// Screw hole resolution; default 16.
    pub hole_segments: usize,
    /// Pin ring resolution; default 8.
    pub pin_segments: usize,
}

impl Default for DsubParams {
    fn default() -> Self {
        Self {
            flange_width_m: 0.0308,
            flange_height_m: 0.0125,
            flange_thickness_m: 0.001,
            hole_spacing_m: 0.025,
            hole_radius_m: 0.0016,
            shell_top_width_m: 0.0169,
            shell_bottom_width_m: 0.0141,
            shell_height_m: 0.0083,
            shell_depth_m: 0.006,
            shell_wall_m: 0.0006,
            floor_height_m: 0.0005,
            rear_width_m: 0.020,
            rear_height_m: 0.0105,
            rear_depth_m: 0.008,
            pins_wide_row: 5,
            pin_pitch_m: 0.00277,
            row_spacing_m: 0.00284,
            pin_radius_m: 0.0005,
            pin_length_m: 0.0045,
            corner_radius_m: 0.0015,
            corner_points: 6,
            hole_segments: 16,
            pin_segments: 8,
        }
    }
}

fn rect(w: f64, h: f64) -> [Point2<f64>; 4] {
    let (x, y) = (0.5 * w, 0.5 * h);
    [Point2::new(-x, -y), Point2::new(x, -y), Point2::new(x, y), Point2::new(-x, y)]
}

/// Builds the D-sub plug.
///
/// # Errors
/// Non-positive sizes; outlines that overlap (shell or rear body over the screw holes, pins
/// outside the cavity).
pub fn dsub_connector(p: &DsubParams) -> Result<Part, PartsError> {
    let c = Check("dsub_connector");
    for (f, v) in [
        ("flange_width_m", p.flange_width_m),
        ("flange_height_m", p.flange_height_m),
        ("flange_thickness_m", p.flange_thickness_m),
        ("hole_spacing_m", p.hole_spacing_m),
        ("hole_radius_m", p.hole_radius_m),
        ("shell_top_width_m", p.shell_top_width_m),
        ("shell_bottom_width_m", p.shell_bottom_width_m),
        ("shell_height_m", p.shell_height_m),
        ("shell_depth_m", p.shell_depth_m),
        ("shell_wall_m", p.shell_wall_m),
        ("floor_height_m", p.floor_height_m),
        ("rear_width_m", p.rear_width_m),
        ("rear_height_m", p.rear_height_m),
        ("rear_depth_m", p.rear_depth_m),
        ("pin_pitch_m", p.pin_pitch_m),
        ("row_spacing_m", p.row_spacing_m),
        ("pin_radius_m", p.pin_radius_m),
        ("pin_length_m", p.pin_length_m),
        ("corner_radius_m", p.corner_radius_m),
    ] {
        c.positive(f, v)?;
    }
    c.count("pins_wide_row", p.pins_wide_row, 2, 20)?;
    c.count("corner_points", p.corner_points, 2, 64)?;
    c.count("hole_segments", p.hole_segments, 6, 256)?;
    c.count("pin_segments", p.pin_segments, 3, 64)?;
    let hole_inner = 0.5 * p.hole_spacing_m - p.hole_radius_m;
    c.below(
        "hole_spacing_m",
        0.5 * p.hole_spacing_m + p.hole_radius_m,
        0.5 * p.flange_width_m,
        "the flange edge",
    )?;
    c.below("hole_radius_m", p.hole_radius_m, 0.5 * p.flange_height_m, "half flange_height_m")?;
    c.below("rear_width_m", 0.5 * p.rear_width_m, hole_inner, "the screw holes")?;
    c.below("shell_top_width_m", 0.5 * p.shell_top_width_m, hole_inner, "the screw holes")?;
    c.below("shell_height_m", p.shell_height_m, p.flange_height_m, "flange_height_m")?;
    c.below("rear_height_m", p.rear_height_m, p.flange_height_m, "flange_height_m")?;
    c.below("shell_wall_m", p.shell_wall_m, p.corner_radius_m, "corner_radius_m")?;
    c.below("floor_height_m", p.floor_height_m + p.pin_length_m, p.shell_depth_m, "shell_depth_m")?;
    // Pins must clear the cavity's slanted sides (outer half width at height y, minus the wall).
    let (ht, hb, hh) =
        (0.5 * p.shell_top_width_m, 0.5 * p.shell_bottom_width_m, 0.5 * p.shell_height_m);
    let cavity_half = |y: f64| hb + (ht - hb) * (y + hh) / (2.0 * hh) - p.shell_wall_m;
    for (n, y) in [(p.pins_wide_row, 0.5), (p.pins_wide_row - 1, -0.5)] {
        let reach = 0.5 * (n - 1) as f64 * p.pin_pitch_m + p.pin_radius_m;
        let y = y * p.row_spacing_m;
        c.below("pin_pitch_m", reach, cavity_half(y), "the cavity's half width at the row")?;
    }
    c.below(
        "row_spacing_m",
        p.row_spacing_m + 2.0 * p.pin_radius_m,
        p.shell_height_m - 2.0 * (p.shell_wall_m + p.corner_radius_m),
        "the cavity height",
    )?;

    let (rc, k) = (p.corner_radius_m, p.corner_points);
    let shell =
        [Point2::new(-hb, -hh), Point2::new(hb, -hh), Point2::new(ht, hh), Point2::new(-ht, hh)];
    let flange = rounded_polygon(&rect(p.flange_width_m, p.flange_height_m), rc, 0.0, k);
    let rear = rounded_polygon(&rect(p.rear_width_m, p.rear_height_m), rc, 0.0, k);
    let d_out = rounded_polygon(&shell, rc, 0.0, k);
    let d_in = rounded_polygon(&shell, rc, p.shell_wall_m, k);
    let holes: Vec<Vec<Point2<f64>>> = [-0.5, 0.5]
        .iter()
        .map(|s| {
            circle2(Point2::new(s * p.hole_spacing_m, 0.0), p.hole_radius_m, p.hole_segments, 0.0)
        })
        .collect();
    let tf = p.flange_thickness_m;
    let (z_back, z_rim, z_floor) = (-p.rear_depth_m, tf + p.shell_depth_m, tf + p.floor_height_m);
    let mut b = MeshBuilder::new();
    let mut lift = |l: &[Point2<f64>], z: f64| -> Vec<u32> {
        l.iter().map(|q| b.push(Point3::new(q.x, q.y, z))).collect()
    };
    let rear0 = lift(&rear, z_back);
    let rear1 = lift(&rear, 0.0);
    let flange0 = lift(&flange, 0.0);
    let flange1 = lift(&flange, tf);
    let holes0: Vec<Vec<u32>> = holes.iter().map(|h| lift(h, 0.0)).collect();
    let holes1: Vec<Vec<u32>> = holes.iter().map(|h| lift(h, tf)).collect();
    let out0 = lift(&d_out, tf);
    let out1 = lift(&d_out, z_rim);
    let in1 = lift(&d_in, z_rim);
    let in0 = lift(&d_in, z_floor);
    let mesh = (|| -> Result<_, BuildError> {
        let z = nalgebra::Vector3::z();
        let r = |v: &Vec<u32>| Station::Ring(v.clone());
        b.cap(&rear0, &[], &(-z))?;
        b.loft(&[r(&rear0), r(&rear1)], false)?;
        let mut back_holes: Vec<&[u32]> = holes0.iter().map(Vec::as_slice).collect();
        back_holes.push(&rear1);
        b.cap(&flange0, &back_holes, &(-z))?;
        b.loft(&[r(&flange0), r(&flange1)], false)?;
        for (h0, h1) in holes0.iter().zip(&holes1) {
            b.loft(&[r(h1), r(h0)], false)?;
        }
        let mut front_holes: Vec<&[u32]> = holes1.iter().map(Vec::as_slice).collect();
        front_holes.push(&out0);
        b.cap(&flange1, &front_holes, &z)?;
        b.loft(&[r(&out0), r(&out1), r(&in1), r(&in0)], false)?;
        let mut pins = Vec::with_capacity(2 * p.pins_wide_row);
        for (n, y) in [(p.pins_wide_row, 0.5), (p.pins_wide_row - 1, -0.5)] {
            for i in 0..n {
                let x = (i as f64 - 0.5 * (n - 1) as f64) * p.pin_pitch_m;
                let centre = Point2::new(x, y * p.row_spacing_m);
                pins.push(add_pin(
                    &mut b,
                    centre,
                    z_floor,
                    p.pin_radius_m,
                    p.pin_length_m,
                    p.pin_segments,
                )?);
            }
        }
        let pin_refs: Vec<&[u32]> = pins.iter().map(Vec::as_slice).collect();
        b.cap(&in0, &pin_refs, &z)?;
        b.finish()
    })()
    .map(centred_on_bbox);
    make_part("dsub_connector", mesh, PartSymmetry::none())
}
