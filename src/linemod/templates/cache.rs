//! On-disk cache of a [`TemplateSet`]: a compact little-endian binary file with a versioned
//! header, keyed by a hash of the model (vertex and triangle bytes) and every parameter that
//! changes the templates, and ending in a checksum. A file that fails any check (magic,
//! version, key, bounds, checksum, value ranges) is reported as [`CacheReject`] and rebuilt by
//! [`super::TemplateSet::load_or_build`], never trusted.
//!
//! Layout (all little-endian):
//! `b"GLNTTPL\0"`, version u32, key u64, levels u32, views u32, skipped u32, build seconds f64,
//! count u32, then per template: source x/y i32, cam_R_obj 9×f64 (row-major), distance f64,
//! origin offset x/y f64, surface offset f64, and per level: width/height i32, feature count
//! u16, features (x i16, y i16, label u8); finally FNV-1a-64 of all preceding bytes (u64).

use std::fmt;

use nalgebra::{Matrix3, Rotation3, Vector2};

use super::{TemplateSetParams, TemplateView};
use crate::geometry::TriMesh;
use crate::hash::Fnv1a64;
use crate::linemod::{Feature, Template, TemplateLevel, TemplateMetadata, MAX_FEATURES_PER_LEVEL};

/// File magic.
pub const CACHE_MAGIC: &[u8; 8] = b"GLNTTPL\0";
/// Format version; bump on any change of the layout or of how templates are rendered.
pub const CACHE_VERSION: u32 = 2;
/// Largest deviation of a cached rotation from orthonormality accepted.
const ROTATION_TOL: f64 = 1e-6;
/// Bytes of a template record without its levels (2 i32 + 13 f64).
const RECORD_FIXED_BYTES: usize = 8 + 13 * 8;
/// Bytes of one feature.
const FEATURE_BYTES: usize = 5;
/// Bytes of a level header.
const LEVEL_HEADER_BYTES: usize = 10;

/// The cache key: hash of the format version, the mesh (vertices and triangles) and every
/// parameter of `params`.
pub fn cache_key(mesh: &TriMesh, params: &TemplateSetParams) -> u64 {
    let mut h = Fnv1a64::default();
    h.u64(u64::from(CACHE_VERSION));
    h.u64(mesh.vertices.len() as u64);
    for v in &mesh.vertices {
        h.f64(v.x);
        h.f64(v.y);
        h.f64(v.z);
    }
    h.u64(mesh.triangles.len() as u64);
    for t in &mesh.triangles {
        for i in t {
            h.write(&i.to_le_bytes());
        }
    }
    params.hash_into(&mut h);
    h.finish()
}

/// Why a cache file was not used.
#[derive(Debug, Clone, PartialEq)]
pub struct CacheReject(pub String);

impl fmt::Display for CacheReject {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// Header facts stored with the templates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CachedInfo {
    pub views: u32,
    pub skipped: u32,
    pub build_seconds: f64,
}

fn put_f64(out: &mut Vec<u8>, v: f64) {
    out.extend_from_slice(&v.to_le_bytes());
}

/// Serializes templates (all with metadata) and their views.
pub(crate) fn encode(
    key: u64,
    levels: usize,
    info: CachedInfo,
    templates: &[Template],
    views: &[TemplateView],
) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(CACHE_MAGIC);
    out.extend_from_slice(&CACHE_VERSION.to_le_bytes());
    out.extend_from_slice(&key.to_le_bytes());
    out.extend_from_slice(&(levels as u32).to_le_bytes());
    out.extend_from_slice(&info.views.to_le_bytes());
    out.extend_from_slice(&info.skipped.to_le_bytes());
    put_f64(&mut out, info.build_seconds);
    out.extend_from_slice(&(templates.len() as u32).to_le_bytes());
    for (t, v) in templates.iter().zip(views) {
        out.extend_from_slice(&t.source_x.to_le_bytes());
        out.extend_from_slice(&t.source_y.to_le_bytes());
        let md = t.metadata.as_ref();
        let r = md.map_or(Matrix3::identity(), |m| *m.cam_r_obj.matrix());
        for row in 0..3 {
            for col in 0..3 {
                put_f64(&mut out, r[(row, col)]);
            }
        }
        put_f64(&mut out, md.map_or(0.0, |m| m.distance_m));
        put_f64(&mut out, md.map_or(0.0, |m| m.origin_offset_px.x));
        put_f64(&mut out, md.map_or(0.0, |m| m.origin_offset_px.y));
        put_f64(&mut out, v.surface_offset_m);
        for lv in &t.levels {
            out.extend_from_slice(&lv.width.to_le_bytes());
            out.extend_from_slice(&lv.height.to_le_bytes());
            out.extend_from_slice(&(lv.features.len() as u16).to_le_bytes());
            for f in &lv.features {
                out.extend_from_slice(&(f.x as i16).to_le_bytes());
                out.extend_from_slice(&(f.y as i16).to_le_bytes());
                out.push(f.label);
            }
        }
    }
    let mut h = Fnv1a64::default();
    h.write(&out);
    out.extend_from_slice(&h.finish().to_le_bytes());
    out
}

struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], CacheReject> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.bytes.len());
        match end {
            Some(e) => {
                let s = &self.bytes[self.pos..e];
                self.pos = e;
                Ok(s)
            }
            None => Err(CacheReject(format!("truncated at byte {} reading {what}", self.pos))),
        }
    }
    fn arr<const N: usize>(&mut self, what: &str) -> Result<[u8; N], CacheReject> {
        let s = self.take(N, what)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }
    fn u32(&mut self, what: &str) -> Result<u32, CacheReject> {
        Ok(u32::from_le_bytes(self.arr(what)?))
    }
    fn i32(&mut self, what: &str) -> Result<i32, CacheReject> {
        Ok(i32::from_le_bytes(self.arr(what)?))
    }
    fn u16(&mut self, what: &str) -> Result<u16, CacheReject> {
        Ok(u16::from_le_bytes(self.arr(what)?))
    }
    fn i16(&mut self, what: &str) -> Result<i16, CacheReject> {
        Ok(i16::from_le_bytes(self.arr(what)?))
    }
    fn u64(&mut self, what: &str) -> Result<u64, CacheReject> {
        Ok(u64::from_le_bytes(self.arr(what)?))
    }
    fn f64(&mut self, what: &str) -> Result<f64, CacheReject> {
        let v = f64::from_le_bytes(self.arr(what)?);
        if v.is_finite() {
            Ok(v)
        } else {
            Err(CacheReject(format!("{what} is not finite")))
        }
    }
    fn remaining(&self) -> usize {
        self.bytes.len() - self.pos
    }
}

/// What [`decode`] returns.
#[derive(Debug)]
pub(crate) struct Decoded {
    pub info: CachedInfo,
    pub templates: Vec<Template>,
    pub views: Vec<TemplateView>,
}

/// Parses and checks a cache file against the expected key and level count.
pub(crate) fn decode(
    bytes: &[u8],
    expected_key: u64,
    levels: usize,
) -> Result<Decoded, CacheReject> {
    let body_len = bytes
        .len()
        .checked_sub(8)
        .ok_or_else(|| CacheReject(format!("{} bytes: too short", bytes.len())))?;
    let (body, tail) = bytes.split_at(body_len);
    let mut h = Fnv1a64::default();
    h.write(body);
    let mut stored = [0u8; 8];
    stored.copy_from_slice(tail);
    if u64::from_le_bytes(stored) != h.finish() {
        return Err(CacheReject("checksum mismatch (corrupt file)".into()));
    }
    let mut r = Reader { bytes: body, pos: 0 };
    if r.take(8, "magic")? != CACHE_MAGIC {
        return Err(CacheReject("bad magic (not a glint template cache)".into()));
    }
    let version = r.u32("version")?;
    if version != CACHE_VERSION {
        return Err(CacheReject(format!("version {version}, expected {CACHE_VERSION}")));
    }
    let key = r.u64("key")?;
    if key != expected_key {
        return Err(CacheReject(format!("key {key:016x}, expected {expected_key:016x}")));
    }
    let file_levels = r.u32("levels")? as usize;
    if file_levels != levels {
        return Err(CacheReject(format!("{file_levels} pyramid levels, expected {levels}")));
    }
    let views_total = r.u32("views")?;
    let skipped = r.u32("skipped")?;
    let build_seconds = r.f64("build seconds")?;
    let count = r.u32("count")? as usize;
    let min_record = RECORD_FIXED_BYTES + levels * (LEVEL_HEADER_BYTES + FEATURE_BYTES);
    if count > r.remaining() / min_record {
        return Err(CacheReject(format!("count {count} cannot fit in {} bytes", r.remaining())));
    }
    let mut templates = Vec::with_capacity(count);
    let mut views = Vec::with_capacity(count);
    for i in 0..count {
        let source_x = r.i32("source_x")?;
        let source_y = r.i32("source_y")?;
        let mut m = Matrix3::zeros();
        for row in 0..3 {
            for col in 0..3 {
                m[(row, col)] = r.f64("cam_r_obj")?;
            }
        }
        let dev = (m.transpose() * m - Matrix3::identity()).norm();
        if !(dev < ROTATION_TOL && m.determinant() > 0.0) {
            return Err(CacheReject(format!("template {i}: cam_r_obj is not a rotation")));
        }
        let distance_m = r.f64("distance_m")?;
        let ox = r.f64("origin offset x")?;
        let oy = r.f64("origin offset y")?;
        let surface_offset_m = r.f64("surface offset")?;
        let mut lvs = Vec::with_capacity(levels);
        for l in 0..levels {
            let width = r.i32("level width")?;
            let height = r.i32("level height")?;
            let n = r.u16("feature count")? as usize;
            if n == 0 || n > MAX_FEATURES_PER_LEVEL || width < 0 || height < 0 {
                return Err(CacheReject(format!(
                    "template {i} level {l}: {n} features, size {width}x{height}"
                )));
            }
            let mut features = Vec::with_capacity(n);
            for _ in 0..n {
                let x = i32::from(r.i16("feature x")?);
                let y = i32::from(r.i16("feature y")?);
                let label = r.arr::<1>("feature label")?[0];
                if x < 0 || y < 0 || x > width || y > height || label >= 8 {
                    return Err(CacheReject(format!(
                        "template {i} level {l}: feature ({x}, {y}, {label}) out of range"
                    )));
                }
                features.push(Feature { x, y, label });
            }
            lvs.push(TemplateLevel { features, width, height });
        }
        templates.push(Template {
            levels: lvs,
            source_x,
            source_y,
            metadata: Some(TemplateMetadata {
                cam_r_obj: Rotation3::from_matrix_unchecked(m),
                distance_m,
                origin_offset_px: Vector2::new(ox, oy),
            }),
        });
        views.push(TemplateView { surface_offset_m });
    }
    if r.remaining() != 0 {
        return Err(CacheReject(format!("{} trailing bytes", r.remaining())));
    }
    Ok(Decoded {
        info: CachedInfo { views: views_total, skipped, build_seconds },
        templates,
        views,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decode_rejects_garbage_without_panicking() {
        assert!(decode(&[], 0, 2).is_err());
        assert!(decode(&[0u8; 7], 0, 2).is_err());
        let enc = encode(7, 2, CachedInfo { views: 1, skipped: 0, build_seconds: 0.5 }, &[], &[]);
        let d = decode(&enc, 7, 2).unwrap();
        assert_eq!(d.info.views, 1);
        assert!(d.templates.is_empty());
        assert!(decode(&enc, 8, 2).unwrap_err().0.contains("key"));
        assert!(decode(&enc, 7, 3).unwrap_err().0.contains("levels"));
        let mut bad = enc.clone();
        bad[20] ^= 1;
        assert!(decode(&bad, 7, 2).unwrap_err().0.contains("checksum"));
    }
}
