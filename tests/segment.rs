//! The classical instance segmenter (issue #17) on a small simulated tote: LC depth and the
//! shaded colour image in, instance masks scored against the simulator's GT visible masks
//! with the COCO-style mask AP of `eval::mask_ap`. `GLINT_SEGMENT_PREVIEW=DIR` writes the masks
//! over the colour image as `DIR/<part>.png`.

use glint::eval::mask_ap::DEFAULT_MIN_VISIB;
use glint::eval::{ImageMasks, MaskApAccumulator, MaskApParams};
use glint::segment::classical::{self, ClassicalParams};
use glint::segment::SegmentFrame;
use glint::sim::scene::SimFrame;

/// Lowest accepted mask AP50 of the classical segmenter on the two totes below. Measured
/// 0.307 (AP75 0.208, mean IoU 0.327; the degraded GT masks: AP50 1.0): flat gears are found,
/// zigzags on edge are too thin to leave the floor plane and flat ones split at their bends.
/// The floor leaves room for small changes of the simulator.
const MIN_AP50: f64 = 0.2;

/// GT instances of `f` the mask AP ignores (less visible than `visib_fract` 0.1).
pub(super) fn ignored_gt(f: &SimFrame) -> Vec<u32> {
    f.visibility
        .iter()
        .enumerate()
        .filter(|(_, v)| {
            v.px_count_all == 0
                || (v.px_count_visib as f64 / v.px_count_all as f64) < DEFAULT_MIN_VISIB
        })
        .map(|(k, _)| k as u32)
        .collect()
}

fn tote(name: &str, seed: u64) -> SimFrame {
    super::mopr::tote_of(name, seed, (5, 6))
}

#[test]
fn classical_segmenter_finds_the_parts_of_a_simulated_tote() {
    let mut acc = MaskApAccumulator::new(MaskApParams::default()).unwrap();
    let mut pred_acc = MaskApAccumulator::new(MaskApParams::default()).unwrap();
    for (name, seed) in [("gear", 3), ("zigzag", 4)] {
        let f = tote(name, seed);
        let frame = SegmentFrame { intrinsics: f.intrinsics, rgb: &f.rgb, depth_m: &f.depth_lc_m };
        let seg = classical::run(&frame, &ClassicalParams::default()).unwrap();
        let again = classical::run(&frame, &ClassicalParams::default()).unwrap();
        assert_eq!(seg.masks, again.masks, "deterministic");
        assert!(!seg.planes.is_empty(), "the tote floor is found");
        let ignored = ignored_gt(&f);
        if let Ok(dir) = std::env::var("GLINT_SEGMENT_PREVIEW") {
            let (w, h) = (f.intrinsics.width, f.intrinsics.height);
            let mut img = image::RgbImage::from_raw(w, h, f.rgb.clone()).unwrap();
            for (px, &id) in img.pixels_mut().zip(&seg.masks) {
                if id != glint::geometry::NO_INSTANCE {
                    px.0 = glint::render::viz::instance_colour(id);
                }
            }
            img.save(format!("{dir}/{name}.png")).unwrap();
            println!("{name}: planes {:?}", seg.planes);
        }
        let scores = seg.instances.iter().map(|i| (i.id, i.score)).collect();
        acc.add_image(&ImageMasks {
            gt: &f.gt_ids,
            gt_ignored: &ignored,
            pred: &seg.masks,
            pred_scores: Some(&scores),
        })
        .unwrap();
        pred_acc
            .add_image(&ImageMasks {
                gt: &f.gt_ids,
                gt_ignored: &ignored,
                pred: &f.pred_ids,
                pred_scores: None,
            })
            .unwrap();
    }
    let r = acc.report();
    let p = pred_acc.report();
    println!(
        "classical: AP50 {:.3} AP75 {:.3} mIoU {:.3}; degraded GT: AP50 {:.3} ({} GT)",
        r.ap_at(0.5).unwrap(),
        r.ap_at(0.75).unwrap(),
        r.mean_iou,
        p.ap_at(0.5).unwrap(),
        r.n_gt
    );
    assert!(r.n_gt >= 8, "{} GT instances", r.n_gt);
    assert!(r.ap_at(0.5).unwrap() >= MIN_AP50, "AP50 {:.3}", r.ap_at(0.5).unwrap());
}
