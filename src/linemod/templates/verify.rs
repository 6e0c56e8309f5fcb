//! Depth verification of pose hypotheses: LINE-2D scores only the silhouette's gradients, so
//! views with near-identical outlines (a part seen from the front or the back, a flip about
//! an in-plane axis) score alike and the top match is often such a twin. Rendering each
//! hypothesis and comparing its depth with the observed depth over the instance separates
//! them (the same idea as MoPR's rendering-based evaluation, DESIGN.md §5.2, reduced to a
//! cheap pre-ranking of the K candidates).

use super::hypotheses::{PoseHypothesis, SceneDepth};
use super::TemplatesError;
use crate::geometry::Intrinsics;
use crate::render::{CropWindow, RenderInput, RenderInstance, RenderMesh, RenderParams, Renderer};
use crate::vision::Roi;

/// Parameters of [`rank_by_depth`].
#[derive(Debug, Clone, PartialEq)]
pub struct DepthCheckParams {
    /// Per-pixel residuals are clipped to this, metres; a pixel covered by only one of the
    /// observed mask and the rendered hypothesis costs this much. Default 10 mm.
    pub max_residual_m: f64,
    /// Margin around the instance ROI of the compared window, px. Default 16.
    pub margin_px: usize,
}

impl Default for DepthCheckParams {
    fn default() -> Self {
        DepthCheckParams { max_residual_m: 0.01, margin_px: 16 }
    }
}

/// Renders every hypothesis in the instance ROI (+ margin), sets its
/// [`PoseHypothesis::depth_residual_m`] to the mean clipped |z_rendered − z_observed| over the
/// union of the observed mask and the rendered silhouette, and sorts the hypotheses by it
/// (ascending; ties keep the LINE-2D order).
///
/// # Errors
/// [`TemplatesError::BadInput`] for a depth map or mask not of the intrinsics' size or an
/// empty ROI; rendering errors.
pub fn rank_by_depth(
    hypotheses: &mut [PoseHypothesis],
    mesh: &RenderMesh,
    intrinsics: &Intrinsics,
    depth: &SceneDepth<'_>,
    roi: Roi,
    params: &DepthCheckParams,
    renderer: &mut Renderer,
) -> Result<(), TemplatesError> {
    let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
    if depth.depth_m.len() != w * h
        || depth.mask.width() != w
        || depth.mask.height() != h
        || depth.mask.channels() != 1
    {
        return Err(TemplatesError::BadInput {
            what: "scene depth",
            detail: format!("depth/mask sizes do not match the {w}x{h} intrinsics"),
        });
    }
    if !(params.max_residual_m.is_finite() && params.max_residual_m > 0.0) {
        return Err(TemplatesError::InvalidParams {
            field: "max_residual_m",
            value: params.max_residual_m.to_string(),
        });
    }
    let g = roi.expanded_clipped(params.margin_px, w, h);
    if g.width == 0 || g.height == 0 {
        return Err(TemplatesError::BadInput { what: "roi", detail: format!("{roi:?} is empty") });
    }
    let window = CropWindow {
        x0: g.x as u32,
        y0: g.y as u32,
        width: g.width as u32,
        height: g.height as u32,
    };
    let rp = RenderParams { normals: false, edges: false, ..RenderParams::default() };
    let max = params.max_residual_m;
    for (i, hyp) in hypotheses.iter_mut().enumerate() {
        let instances = [RenderInstance { mesh, cam_t_obj: hyp.cam_t_obj }];
        let input =
            RenderInput { intrinsics: *intrinsics, instances: &instances, window: Some(window) };
        let out = renderer
            .render(&input, &rp)
            .map_err(|source| TemplatesError::Render { view: i, source })?;
        let (mut sum, mut n) = (0.0f64, 0usize);
        for y in 0..g.height {
            let row = (g.y + y) * w + g.x;
            for x in 0..g.width {
                let observed = depth.mask.data()[row + x] != 0;
                let zo = depth.depth_m[row + x];
                let j = y * g.width + x;
                let rendered = out.instance_ids()[j] == 0;
                if !(observed || rendered) {
                    continue;
                }
                n += 1;
                let valid = observed && rendered && zo.is_finite() && zo > 0.0;
                sum += if valid { f64::from((out.depth_m()[j] - zo).abs()).min(max) } else { max };
            }
        }
        hyp.depth_residual_m = Some(if n == 0 { max } else { sum / n as f64 });
    }
    hypotheses.sort_by(|a, b| {
        a.depth_residual_m.unwrap_or(max).total_cmp(&b.depth_residual_m.unwrap_or(max))
    });
    Ok(())
}
