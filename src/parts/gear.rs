//! Spur gear with a true involute tooth profile, bore and optional keyway, extruded along the
//! model z axis (origin at its centre, a tooth centred on +x, the keyway on +x).

use nalgebra::{Point2, Point3, Vector2, Vector3};

use super::builders::{circle2, extrude, Polygon2};
use super::{make_part, Check, Part, PartSymmetry, PartsError};

/// A rectangular keyway cut into the bore on the +x side.
#[derive(Debug, Clone, PartialEq)]
pub struct KeywayParams {
    /// Keyway width; default 4 mm (DIN 6885 for a 12 mm shaft).
    pub width_m: f64,
    /// Depth beyond the bore radius; default 1.8 mm.
    pub depth_m: f64,
}

impl Default for KeywayParams {
    fn default() -> Self {
        Self { width_m: 0.004, depth_m: 0.0018 }
    }
}

/// Spur gear parameters (ISO 53 basic rack: addendum = module, dedendum = 1.25·module).
///
/// Symmetry claimed: with a keyway (default) only the half-turn about x (the keyway's axis;
/// teeth and keyway are mirror-symmetric about the xz plane and the faces are identical);
/// without one, the dihedral group D_teeth about z.
#[derive(Debug, Clone, PartialEq)]
pub struct GearParams {
    /// Number of teeth; default 20.
    pub teeth: usize,
    /// Module (pitch diameter / teeth); default 2 mm (pitch Ø 40 mm, tip Ø 44 mm).
    pub module_m: f64,
    /// Pressure angle; default 20°.
    pub pressure_angle_rad: f64,
    /// Face width (thickness); default 10 mm.
    pub face_width_m: f64,
    /// Bore radius; default 6 mm.
    pub bore_radius_m: f64,
    /// Optional keyway; default `Some(KeywayParams::default())`.
    pub keyway: Option<KeywayParams>,
    /// Samples per involute flank; default 6.
    pub flank_points: usize,
    /// Samples on the bore circle; default 40.
    pub bore_points: usize,
}

impl Default for GearParams {
    fn default() -> Self {
        Self {
            teeth: 20,
            module_m: 0.002,
            pressure_angle_rad: 20f64.to_radians(),
            face_width_m: 0.010,
            bore_radius_m: 0.006,
            keyway: Some(KeywayParams::default()),
            flank_points: 6,
            bore_points: 40,
        }
    }
}

/// Interior samples on the tooth tip arc.
const TIP_POINTS: usize = 2;
/// Interior samples on the root arc between teeth.
const ROOT_POINTS: usize = 3;
/// Addendum in modules (ISO 53).
const ADDENDUM_MODULES: f64 = 1.0;
/// Dedendum in modules (ISO 53).
const DEDENDUM_MODULES: f64 = 1.25;

/// The involute function inv(α) = tan α − α.
fn involute(alpha: f64) -> f64 {
    alpha.tan() - alpha
}

fn polar(r: f64, theta: f64) -> Point2<f64> {
    Point2::new(r * theta.cos(), r * theta.sin())
}

/// Builds the spur gear.
///
/// # Errors
/// Too few or too many teeth, non-positive sizes, a bore (with keyway) reaching the root
/// circle, a pressure angle outside (0, 45°).
pub fn gear(p: &GearParams) -> Result<Part, PartsError> {
    let c = Check("gear");
    c.count("teeth", p.teeth, 6, 100)?;
    c.count("flank_points", p.flank_points, 2, 64)?;
    c.count("bore_points", p.bore_points, 8, 1024)?;
    for (f, v) in [
        ("module_m", p.module_m),
        ("pressure_angle_rad", p.pressure_angle_rad),
        ("face_width_m", p.face_width_m),
        ("bore_radius_m", p.bore_radius_m),
    ] {
        c.positive(f, v)?;
    }
    c.below("pressure_angle_rad", p.pressure_angle_rad, std::f64::consts::FRAC_PI_4, "45°")?;
    let z = p.teeth as f64;
    let rp = 0.5 * p.module_m * z;
    let (ra, rf) = (rp + ADDENDUM_MODULES * p.module_m, rp - DEDENDUM_MODULES * p.module_m);
    let rb = rp * p.pressure_angle_rad.cos();
    let reach = p.bore_radius_m + p.keyway.as_ref().map_or(0.0, |k| k.depth_m);
    c.below("bore_radius_m", reach, rf, "the root radius")?;
    // Half the angular tooth thickness at radius r (zero backlash: half a pitch at rp).
    let half = |r: f64| {
        let alpha = (rb / r).clamp(-1.0, 1.0).acos();
        std::f64::consts::PI / (2.0 * z) + involute(p.pressure_angle_rad) - involute(alpha)
    };
    let r_start = rb.max(rf);
    if half(ra) <= 0.0 {
        return Err(c.bad("teeth", "teeth come to a point before the tip circle".into()));
    }
    let pitch = std::f64::consts::TAU / z;
    let flank: Vec<f64> = (0..p.flank_points)
        .map(|i| r_start + (ra - r_start) * i as f64 / (p.flank_points - 1) as f64)
        .collect();
    let mut outer =
        Vec::with_capacity(p.teeth * (2 * p.flank_points + TIP_POINTS + ROOT_POINTS + 2));
    for k in 0..p.teeth {
        let t = pitch * k as f64;
        if rf < rb {
            outer.push(polar(rf, t - half(rb)));
        }
        outer.extend(flank.iter().map(|&r| polar(r, t - half(r))));
        for i in 1..=TIP_POINTS {
            let s = i as f64 / (TIP_POINTS + 1) as f64;
            outer.push(polar(ra, t - half(ra) + 2.0 * half(ra) * s));
        }
        outer.extend(flank.iter().rev().map(|&r| polar(r, t + half(r))));
        if rf < rb {
            outer.push(polar(rf, t + half(rb)));
        }
        let (g0, g1) = (t + half(r_start), t + pitch - half(r_start));
        for i in 1..=ROOT_POINTS {
            let s = i as f64 / (ROOT_POINTS + 1) as f64;
            outer.push(polar(rf, g0 + (g1 - g0) * s));
        }
    }
    let bore = match &p.keyway {
        None => circle2(Point2::origin(), p.bore_radius_m, p.bore_points, 0.0),
        Some(k) => {
            c.positive("keyway.width_m", k.width_m)?;
            c.positive("keyway.depth_m", k.depth_m)?;
            c.below("keyway.width_m", k.width_m, p.bore_radius_m, "bore_radius_m")?;
            let hw = 0.5 * k.width_m;
            let a0 = (hw / p.bore_radius_m).asin();
            let n = p.bore_points;
            let mut loop_: Vec<Point2<f64>> = (0..n)
                .map(|i| {
                    let a = a0 + (std::f64::consts::TAU - 2.0 * a0) * i as f64 / (n - 1) as f64;
                    polar(p.bore_radius_m, a)
                })
                .collect();
            let x = p.bore_radius_m + k.depth_m;
            loop_.push(Point2::new(x, -hw));
            loop_.push(Point2::new(x, hw));
            loop_
        }
    };
    let poly = Polygon2 { outer, holes: vec![bore] };
    let hw = 0.5 * p.face_width_m;
    let mesh = extrude(&poly, -hw, hw, |u, v, w| Point3::from(Vector2::new(u, v).push(w)));
    let symmetry = match p.keyway {
        Some(_) => PartSymmetry::half_turn(Vector3::x()),
        None => PartSymmetry::dihedral_z(p.teeth),
    };
    make_part("gear", mesh, symmetry)
}
