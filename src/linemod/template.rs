//! Template extraction (OpenCV `ColorGradientPyramid::extractTemplate`,
//! `selectScatteredFeatures`, `cropTemplates`): strong, scattered features on the mask
//! border at every pyramid level.

use nalgebra::{Rotation3, Vector2};
use serde::{Deserialize, Serialize};

use super::quantize::{image_pyramid, label_of, quantize_color_gradients};
use super::{Line2dParams, LinemodError};
use crate::vision::{erode, resize_nearest, Image, StructuringElement};

/// One template feature: a position relative to the template's top-left corner at its
/// pyramid level and an orientation label in 0..8.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Feature {
    /// Column at the feature's pyramid level.
    pub x: i32,
    /// Row at the feature's pyramid level.
    pub y: i32,
    /// Orientation bin 0..8.
    pub label: u8,
}

/// The features of one pyramid level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TemplateLevel {
    /// Features, in selection order.
    pub features: Vec<Feature>,
    /// Width of the features' bounding box at this level (OpenCV `Template::width`).
    pub width: i32,
    /// Height of the features' bounding box at this level.
    pub height: i32,
}

/// Per-template metadata for templates rendered from a 3-D model (filled by the renderer;
/// `None` for templates cut from images).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TemplateMetadata {
    /// Rotation of the object in the camera frame for this view.
    pub cam_r_obj: Rotation3<f64>,
    /// Camera-to-object-origin distance the view was rendered at, metres.
    pub distance_m: f64,
    /// Projected object origin minus the template's top-left corner, level-0 pixels.
    pub origin_offset_px: Vector2<f64>,
}

/// A LINE-2D template: one [`TemplateLevel`] per pyramid level (finest first).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Template {
    /// Levels, finest first.
    pub levels: Vec<TemplateLevel>,
    /// Column of the template's top-left corner in the source image (level 0); a match at
    /// (x, y) places the source image's content shifted by (x − source_x, y − source_y).
    pub source_x: i32,
    /// Row of the template's top-left corner in the source image.
    pub source_y: i32,
    /// Optional viewpoint information.
    pub metadata: Option<TemplateMetadata>,
}

struct Candidate {
    f: Feature,
    score: f32,
}

/// OpenCV's greedy selection: walk the candidates (strongest first), keeping one if it is
/// at least `distance` from every kept feature; after each full pass lower `distance` by 1.
fn select_scattered(
    candidates: &[Candidate],
    num_features: usize,
    mut distance: f32,
) -> Vec<Feature> {
    let mut features: Vec<Feature> = Vec::with_capacity(num_features);
    let mut distance_sq = distance * distance;
    let mut i = 0;
    while features.len() < num_features && !candidates.is_empty() {
        let c = &candidates[i];
        let keep = features.iter().all(|f| {
            let (dx, dy) = (c.f.x - f.x, c.f.y - f.y);
            (dx * dx + dy * dy) as f32 >= distance_sq
        });
        if keep {
            features.push(c.f);
        }
        i += 1;
        if i == candidates.len() {
            i = 0;
            distance -= 1.0;
            distance_sq = distance * distance;
        }
    }
    features
}

/// Features of one level: candidates on `mask − erode(mask)` with a label and squared
/// magnitude > `strong²`, stable-sorted by magnitude, then scattered.
fn level_features(
    image: &Image<u8>,
    mask: &Image<u8>,
    params: &Line2dParams,
    level: usize,
) -> Result<Vec<Feature>, LinemodError> {
    let q = quantize_color_gradients(image, params.weak_threshold)?;
    let eroded = erode(mask, &StructuringElement::rect(3, 3)?, 1);
    let strong_sq = params.strong_threshold * params.strong_threshold;
    let num_features = params.num_features >> level;
    let mut candidates = Vec::new();
    let w = image.width();
    for (i, ((&m, &e), (&qv, &mag))) in mask
        .data()
        .iter()
        .zip(eroded.data())
        .zip(q.quantized.data().iter().zip(q.magnitude_sq.data()))
        .enumerate()
    {
        if m.saturating_sub(e) == 0 || qv == 0 || mag <= strong_sq {
            continue;
        }
        if let Some(label) = label_of(qv) {
            let f = Feature { x: (i % w) as i32, y: (i / w) as i32, label };
            candidates.push(Candidate { f, score: mag });
        }
    }
    if candidates.len() < num_features {
        return Err(LinemodError::NotEnoughFeatures {
            level,
            found: candidates.len(),
            needed: num_features,
        });
    }
    // Stable: equal magnitudes keep raster order, as OpenCV's std::stable_sort.
    candidates.sort_by(|a, b| b.score.total_cmp(&a.score));
    let distance = (candidates.len() / num_features + 1) as f32;
    Ok(select_scattered(&candidates, num_features, distance))
}

/// Extracts a LINE-2D template from an image (1–4 channels) and a one-channel object mask
/// (nonzero = object), like `cv::linemod::Detector::addTemplate` with `getDefaultLINE()`.
///
/// # Errors
/// [`LinemodError::InvalidParams`], [`LinemodError::BadInput`] (size mismatch),
/// [`LinemodError::NotEnoughFeatures`] when a level has too few strong border gradients.
pub fn extract_template(
    image: &Image<u8>,
    mask: &Image<u8>,
    params: &Line2dParams,
) -> Result<Template, LinemodError> {
    params.validate()?;
    if !image.same_size(mask) || mask.channels() != 1 {
        return Err(LinemodError::BadInput {
            what: "mask",
            detail: format!(
                "{}x{}x{} for image {}x{}",
                mask.width(),
                mask.height(),
                mask.channels(),
                image.width(),
                image.height()
            ),
        });
    }
    let levels = params.t_pyramid.len();
    let images = image_pyramid(image, levels)?;
    let mut per_level = Vec::with_capacity(levels);
    let mut level_mask = mask.clone();
    for (l, im) in images.iter().enumerate() {
        if l > 0 {
            level_mask = resize_nearest(&level_mask, im.width(), im.height())?;
        }
        per_level.push(level_features(im, &level_mask, params, l)?);
    }
    Ok(crop_template(per_level))
}

/// OpenCV `cropTemplates`: shift all levels' features to their joint bounding box (whose
/// corner is rounded down to even level-0 coordinates).
fn crop_template(per_level: Vec<Vec<Feature>>) -> Template {
    let (mut min_x, mut min_y, mut max_x, mut max_y) = (i32::MAX, i32::MAX, i32::MIN, i32::MIN);
    for (l, fs) in per_level.iter().enumerate() {
        for f in fs {
            let (x, y) = (f.x << l, f.y << l);
            min_x = min_x.min(x);
            min_y = min_y.min(y);
            max_x = max_x.max(x);
            max_y = max_y.max(y);
        }
    }
    if min_x % 2 == 1 {
        min_x -= 1;
    }
    if min_y % 2 == 1 {
        min_y -= 1;
    }
    let levels = per_level
        .into_iter()
        .enumerate()
        .map(|(l, fs)| {
            let (ox, oy) = (min_x >> l, min_y >> l);
            TemplateLevel {
                width: (max_x - min_x) >> l,
                height: (max_y - min_y) >> l,
                features: fs
                    .into_iter()
                    .map(|f| Feature { x: f.x - ox, y: f.y - oy, label: f.label })
                    .collect(),
            }
        })
        .collect();
    Template { levels, source_x: min_x, source_y: min_y, metadata: None }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(w: usize, h: usize) -> (Image<u8>, Image<u8>) {
        let mut im = Image::<u8>::zeros(w, h, 3).unwrap();
        let mut mask = Image::<u8>::zeros(w, h, 1).unwrap();
        for y in 0..h {
            for x in 0..w {
                let (dx, dy) = (x as f64 - 60.0, y as f64 - 50.0);
                let inside = (dx / 30.0).powi(2) + (dy / 22.0).powi(2) < 1.0
                    || (x > 20 && x < 40 && y > 10 && y < 30);
                let v = if inside { 210 } else { 40 };
                for c in 0..3 {
                    im.set(x, y, c, v - 10 * c as u8);
                }
                if inside {
                    mask.set(x, y, 0, 255);
                }
            }
        }
        (im, mask)
    }

    #[test]
    fn template_has_scattered_features_on_the_border() {
        let (im, mask) = scene(120, 100);
        let p = Line2dParams::default();
        let t = extract_template(&im, &mask, &p).unwrap();
        assert_eq!(t.levels.len(), 2);
        assert_eq!(t.levels[0].features.len(), 63);
        assert_eq!(t.levels[1].features.len(), 31);
        assert_eq!(t.source_x % 2, 0);
        for (l, lv) in t.levels.iter().enumerate() {
            for f in &lv.features {
                assert!(f.x >= 0 && f.y >= 0 && f.x <= lv.width && f.y <= lv.height);
                assert!(f.label < 8);
                if l == 0 {
                    // On the mask border: the pixel is inside, a 3×3 neighbour outside.
                    let (x, y) = ((f.x + t.source_x) as usize, (f.y + t.source_y) as usize);
                    assert_eq!(mask.get(x, y, 0), Some(255));
                    let outside =
                        (0..9).any(|k| mask.get(x + k % 3 - 1, y + k / 3 - 1, 0) == Some(0));
                    assert!(outside);
                }
            }
            // Features are distinct.
            for (i, a) in lv.features.iter().enumerate() {
                assert!(lv.features[i + 1..].iter().all(|b| (a.x, a.y) != (b.x, b.y)));
            }
        }
    }

    #[test]
    fn too_small_object_is_an_error() {
        let mut im = Image::<u8>::zeros(40, 40, 3).unwrap();
        let mut mask = Image::<u8>::zeros(40, 40, 1).unwrap();
        for y in 18..21 {
            for x in 18..21 {
                mask.set(x, y, 0, 255);
                im.set(x, y, 0, 255);
            }
        }
        let r = extract_template(&im, &mask, &Line2dParams::default());
        assert!(matches!(r, Err(LinemodError::NotEnoughFeatures { level: 0, .. })));
        let bad = Image::<u8>::zeros(41, 40, 1).unwrap();
        assert!(extract_template(&im, &bad, &Line2dParams::default()).is_err());
    }

    #[test]
    fn scattered_selection_relaxes_distance() {
        let c: Vec<Candidate> = (0..10)
            .map(|i| Candidate { f: Feature { x: i, y: 0, label: 0 }, score: 10.0 - i as f32 })
            .collect();
        // Distance 3: first pass keeps x = 0, 3, 6, 9; then distance 2 adds none that are
        // ≥ 2 from all (1, 2 are within 2 of 0/3? 1 is 1 from 0) → distance 1 adds 1.
        let f = select_scattered(&c, 5, 3.0);
        let xs: Vec<i32> = f.iter().map(|f| f.x).collect();
        assert_eq!(xs, vec![0, 3, 6, 9, 1]);
    }
}
