//! The default part library (DESIGN.md §4): parametric, watertight, outward-oriented meshes of
//! the seven ROBI-like industrial parts (zigzag bracket, chrome socket-head cap screw, spur
//! gear, eye bolt, tube fitting, DIN connector, D-sub connector) plus a hex nut, a washer and a
//! spoon, each with its proper-rotation symmetry group in the BOP convention
//! (reference/algorithms.md §7).
//!
//! Every part is ONE closed surface (no interpenetrating shells) in metres, model origin at a
//! natural centre and symmetry axes along coordinate axes. Build one with its params struct
//! (`GearParams::default()` …) or take them all from [`library`].

mod builders;
mod connectors;
mod fasteners;
mod gear;
pub mod grasp;
mod sheet;

use nalgebra::{Isometry3, Matrix4, Translation3, UnitQuaternion, Vector3};
use rayon::prelude::*;

pub use crate::geometry::triangulate::TriangulateError;
pub use builders::BuildError;
pub use connectors::{
    din_connector, dsub_connector, tube_fitting, DinParams, DsubParams, TubeFittingParams,
};
pub use fasteners::{
    dowel_pin, eye_bolt, hex_bolt, hex_nut, screw, washer, DowelPinParams, EyeBoltParams,
    HexBoltParams, HexNutParams, ScrewParams, WasherParams,
};
pub use gear::{gear, GearParams, KeywayParams};
pub use sheet::{spoon, zigzag, SpoonParams, ZigzagParams};

use crate::geometry::mesh::TriMesh;
use crate::geometry::models_info::{ContinuousSymmetryMm, ModelInfoMm, MM_PER_M};
use crate::geometry::symmetry::{ContinuousSymmetry, SymmetryError, SymmetrySet};

/// Names of the library parts in [`library`] order (`obj_id` = position + 1).
pub const PART_NAMES: [&str; 10] = [
    "zigzag",
    "screw",
    "gear",
    "eye_bolt",
    "tube_fitting",
    "din_connector",
    "dsub_connector",
    "hex_nut",
    "washer",
    "spoon",
];

/// Errors of the part library.
#[derive(Debug, thiserror::Error)]
pub enum PartsError {
    /// `by_name` got a name that is not in the library.
    #[error("unknown part `{name}`; valid names: {valid}")]
    UnknownName {
        /// The name asked for.
        name: String,
        /// Comma-separated valid names.
        valid: String,
    },
    /// A parameter is out of range.
    #[error("part `{part}`: parameter `{field}`: {problem}")]
    BadParam {
        /// Part name.
        part: &'static str,
        /// Parameter field name.
        field: &'static str,
        /// What is wrong.
        problem: String,
    },
    /// Mesh construction failed (parameters that make the surface self-intersect or degenerate).
    #[error("part `{part}`: mesh construction failed: {source}")]
    Build {
        /// Part name.
        part: &'static str,
        /// The builder error.
        source: BuildError,
    },
}

/// The proper-rotation symmetry group of a part in BOP form (model frame, metres).
///
/// BOP semantics: the group is `{I} ∪ discrete`, composed with the continuous rotations
/// (every discrete element × every continuous angle), as [`SymmetrySet::new`] builds it. The
/// `discrete` list therefore enumerates every non-identity element needed, not generators.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PartSymmetry {
    /// Discrete symmetries (identity omitted), metres.
    pub discrete: Vec<Isometry3<f64>>,
    /// Continuous symmetries (axis + a point on it, metres).
    pub continuous: Vec<ContinuousSymmetry>,
}

/// Axis-angle rotation about the origin.
fn rotation(axis: Vector3<f64>, angle: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_scaled_axis(axis.normalize() * angle),
    )
}

impl PartSymmetry {
    /// No symmetry (trivial group).
    pub fn none() -> Self {
        Self::default()
    }

    /// Cyclic group C_n about the model z axis through the origin (n − 1 rotations).
    pub fn cyclic_z(n: usize) -> Self {
        let discrete = (1..n)
            .map(|k| rotation(Vector3::z(), std::f64::consts::TAU * k as f64 / n as f64))
            .collect();
        Self { discrete, continuous: Vec::new() }
    }

    /// Dihedral group D_n: C_n about z plus the n half-turns about the in-plane axes at angles
    /// `π·j/n` from +x (2n − 1 non-identity elements).
    pub fn dihedral_z(n: usize) -> Self {
        let mut s = Self::cyclic_z(n);
        for j in 0..n {
            let a = std::f64::consts::PI * j as f64 / n as f64;
            s.discrete.push(rotation(Vector3::new(a.cos(), a.sin(), 0.0), std::f64::consts::PI));
        }
        s
    }

    /// Continuous rotation about z through the origin, plus the half-turn about x (a flat part
    /// with identical faces: washer). BOP composes the flip with every continuous angle.
    pub fn continuous_z_with_flip() -> Self {
        Self {
            discrete: vec![rotation(Vector3::x(), std::f64::consts::PI)],
            continuous: vec![ContinuousSymmetry {
                axis: Vector3::z_axis(),
                offset_m: Vector3::zeros(),
            }],
        }
    }

    /// The single half-turn about the given model axis through the origin.
    pub fn half_turn(axis: Vector3<f64>) -> Self {
        Self { discrete: vec![rotation(axis, std::f64::consts::PI)], continuous: Vec::new() }
    }
}

/// One library part: name, BOP object id, mesh (metres, model frame) and symmetry group.
#[derive(Debug, Clone)]
pub struct Part {
    /// Short name (one of [`PART_NAMES`] for library parts).
    pub name: &'static str,
    /// BOP object id (1-based).
    pub obj_id: u32,
    /// Closed, outward-oriented triangle mesh, metres.
    pub mesh: TriMesh,
    /// Proper-rotation symmetry group in the model frame.
    pub symmetry: PartSymmetry,
}

impl Part {
    /// The diameter: the largest distance between two vertices (exact, all pairs in parallel).
    pub fn diameter_m(&self) -> f64 {
        let v = &self.mesh.vertices;
        v.par_iter()
            .enumerate()
            .map(|(i, a)| v[i + 1..].iter().map(|b| (a - b).norm_squared()).fold(0.0, f64::max))
            .reduce(|| 0.0, f64::max)
            .sqrt()
    }

    /// The BOP `models_info.json` entry (millimetres): diameter, bounding box, symmetries.
    pub fn models_info_mm(&self) -> ModelInfoMm {
        let (lo, hi) = self.mesh.bounding_box().unwrap_or_default();
        let symmetries_discrete = self
            .symmetry
            .discrete
            .iter()
            .map(|s| {
                let mut m: Matrix4<f64> = s.to_homogeneous();
                for r in 0..3 {
                    m[(r, 3)] *= MM_PER_M;
                }
                // Row-major 4×4 (nalgebra stores column-major).
                m.transpose().iter().copied().collect()
            })
            .collect();
        let symmetries_continuous = self
            .symmetry
            .continuous
            .iter()
            .map(|c| ContinuousSymmetryMm {
                axis: [c.axis.x, c.axis.y, c.axis.z],
                offset: [c.offset_m.x * MM_PER_M, c.offset_m.y * MM_PER_M, c.offset_m.z * MM_PER_M],
            })
            .collect();
        ModelInfoMm {
            diameter: self.diameter_m() * MM_PER_M,
            min_x: lo.x * MM_PER_M,
            min_y: lo.y * MM_PER_M,
            min_z: lo.z * MM_PER_M,
            size_x: (hi.x - lo.x) * MM_PER_M,
            size_y: (hi.y - lo.y) * MM_PER_M,
            size_z: (hi.z - lo.z) * MM_PER_M,
            symmetries_discrete,
            symmetries_continuous,
        }
    }

    /// The symmetry group as a [`SymmetrySet`], continuous symmetries discretized by `step_rad`.
    ///
    /// # Errors
    /// A step outside (0, π).
    pub fn symmetry_set(&self, step_rad: f64) -> Result<SymmetrySet, SymmetryError> {
        SymmetrySet::new(&self.symmetry.discrete, &self.symmetry.continuous, step_rad)
    }
}

/// Every library part with default parameters, in [`PART_NAMES`] order (deterministic).
///
/// # Errors
/// Only if a default construction fails (a bug; the tests build every part).
pub fn library() -> Result<Vec<Part>, PartsError> {
    PART_NAMES.iter().map(|n| by_name(n)).collect()
}

/// The library part `name` with default parameters.
///
/// # Errors
/// [`PartsError::UnknownName`] listing the valid names.
pub fn by_name(name: &str) -> Result<Part, PartsError> {
    match name {
        "zigzag" => zigzag(&ZigzagParams::default()),
        "screw" => screw(&ScrewParams::default()),
        "gear" => gear(&GearParams::default()),
        "eye_bolt" => eye_bolt(&EyeBoltParams::default()),
        "tube_fitting" => tube_fitting(&TubeFittingParams::default()),
        "din_connector" => din_connector(&DinParams::default()),
        "dsub_connector" => dsub_connector(&DsubParams::default()),
        "hex_nut" => hex_nut(&HexNutParams::default()),
        "washer" => washer(&WasherParams::default()),
        "spoon" => spoon(&SpoonParams::default()),
        _ => Err(PartsError::UnknownName { name: name.to_string(), valid: PART_NAMES.join(", ") }),
    }
}

/// The `obj_id` of a library part name (position in [`PART_NAMES`] + 1).
fn obj_id(name: &'static str) -> u32 {
    PART_NAMES.iter().position(|n| *n == name).map_or(0, |i| i as u32 + 1)
}

/// Wraps a finished mesh into a [`Part`] with the library id of `name`.
fn make_part(
    name: &'static str,
    mesh: Result<TriMesh, BuildError>,
    symmetry: PartSymmetry,
) -> Result<Part, PartsError> {
    let mesh = mesh.map_err(|source| PartsError::Build { part: name, source })?;
    Ok(Part { name, obj_id: obj_id(name), mesh, symmetry })
}

/// Parameter checks shared by the params structs.
struct Check(&'static str);

impl Check {
    /// `value` must be finite and positive.
    fn positive(&self, field: &'static str, value: f64) -> Result<(), PartsError> {
        if value.is_finite() && value > 0.0 {
            Ok(())
        } else {
            Err(self.bad(field, format!("{value} must be a positive finite number")))
        }
    }

    /// `value` must be below `limit` (named `what`).
    fn below(
        &self,
        field: &'static str,
        value: f64,
        limit: f64,
        what: &str,
    ) -> Result<(), PartsError> {
        if value < limit {
            Ok(())
        } else {
            Err(self.bad(field, format!("{value} must be below {what} ({limit})")))
        }
    }

    /// An integer count must lie in `lo..=hi`.
    fn count(
        &self,
        field: &'static str,
        value: usize,
        lo: usize,
        hi: usize,
    ) -> Result<(), PartsError> {
        if (lo..=hi).contains(&value) {
            Ok(())
        } else {
            Err(self.bad(field, format!("{value} must be in {lo}..={hi}")))
        }
    }

    /// A ring resolution `segments` of a part with hexagonal features: 12..=720 and a
    /// multiple of 6 (hex corners on samples).
    fn hex_segments(&self, segments: usize) -> Result<(), PartsError> {
        self.count("segments", segments, 12, 720)?;
        if !segments.is_multiple_of(6) {
            return Err(self.bad("segments", format!("{segments} must be a multiple of 6")));
        }
        Ok(())
    }

    fn bad(&self, field: &'static str, problem: String) -> PartsError {
        PartsError::BadParam { part: self.0, field, problem }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn by_name_lists_valid_names_on_error() {
        let e = by_name("sprocket").unwrap_err().to_string();
        assert!(e.contains("sprocket") && e.contains("gear") && e.contains("spoon"), "{e}");
    }

    #[test]
    fn library_parts_are_closed_solids_with_ids_in_order() {
        let parts = library().unwrap();
        assert_eq!(parts.len(), PART_NAMES.len());
        for (i, p) in parts.iter().enumerate() {
            assert_eq!(p.name, PART_NAMES[i]);
            assert_eq!(p.obj_id, i as u32 + 1);
            let topo = p.mesh.topology();
            assert!(topo.is_watertight() && topo.degenerate_triangles == 0, "{}: {topo:?}", p.name);
            assert!(p.mesh.signed_volume() > 0.0, "{}", p.name);
        }
    }

    #[test]
    fn models_info_is_in_millimetres_with_row_major_matrices() {
        let p = by_name("hex_nut").unwrap();
        let info = p.models_info_mm();
        assert!((info.diameter - p.diameter_m() * MM_PER_M).abs() < 1e-9);
        assert_eq!(info.symmetries_discrete.len(), 11);
        let m = &info.symmetries_discrete[0];
        // Rz(60°): row-major, first row (cos, −sin, 0, tx).
        assert!((m[1] + (std::f64::consts::PI / 3.0).sin()).abs() < 1e-12, "{m:?}");
        assert_eq!(m[15], 1.0);
        let set = SymmetrySet::from_bop(&info, 0.1).unwrap();
        assert_eq!(set.len(), 12);
        let w = by_name("washer").unwrap();
        let set = w.symmetry_set(std::f64::consts::PI / 90.0).unwrap();
        assert_eq!(set.len(), 2 * 180);
    }

    #[test]
    fn diameter_is_the_largest_vertex_distance() {
        let p = by_name("washer").unwrap();
        let v = &p.mesh.vertices;
        let mut best: f64 = 0.0;
        for a in v {
            for b in v {
                best = best.max((a - b).norm());
            }
        }
        assert!((p.diameter_m() - best).abs() < 1e-15);
    }

    #[test]
    fn bad_params_name_the_field() {
        let e = gear(&GearParams { teeth: 2, ..GearParams::default() }).unwrap_err();
        assert!(e.to_string().contains("teeth"), "{e}");
        let e =
            washer(&WasherParams { inner_radius_m: 1.0, ..WasherParams::default() }).unwrap_err();
        assert!(e.to_string().contains("inner_radius_m"), "{e}");
    }
}
