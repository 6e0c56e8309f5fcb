//! `glint eval-hypotheses`: how often the GT rotation is among the top-K LINE-2D hypotheses
//! on simulated totes, with and without the occlusion mask (issue #4;
//! `glint::experiments::hypotheses`).

use std::path::PathBuf;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use glint::experiments::hypotheses::{
    evaluate_frame, summarize, EvalScratch, FrameOutcome, GroupRecall, HypothesisEvalParams,
    HypothesisEvalSummary, MaskSource, PartUnderTest, RecallCounts,
};
use glint::linemod::templates::{TemplateSet, TemplateSetParams};
use glint::parts::by_name;
use glint::render::RenderMesh;
use glint::sim::drop::DropError;
use glint::sim::scene::{SceneError, SceneGenerator};

use super::scene_args::SceneArgs;

/// Step of the discretized continuous symmetries used by the hit test, degrees.
const SYMMETRY_STEP_DEG: f64 = 2.0;

/// Options of `glint eval-hypotheses`.
#[derive(Debug, Clone, clap::Args)]
pub struct EvalHypothesesArgs {
    /// Library parts, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "zigzag")]
    pub parts: Vec<String>,
    /// Scenes per part.
    #[arg(long, default_value_t = 3)]
    pub scenes: u32,
    /// First scene seed (scene i uses seed + i).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// K hypotheses per instance.
    #[arg(long, default_value_t = 50)]
    pub k: usize,
    /// ROI and occluders from the GT instance map instead of the predicted masks.
    #[arg(long)]
    pub gt_masks: bool,
    /// Template icosahedron subdivisions (default: the library's).
    #[arg(long)]
    pub subdivisions: Option<u32>,
    /// Template in-plane step, degrees (default: the library's).
    #[arg(long)]
    pub in_plane_deg: Option<f64>,
    /// Template distances, metres, comma-separated (default: the library's).
    #[arg(long = "distances", value_name = "DISTANCES", value_delimiter = ',')]
    pub distances_m: Option<Vec<f64>>,
    /// Smallest visible area of an evaluated instance, px (default: the library's).
    #[arg(long)]
    pub min_visible_px: Option<u64>,
    /// Match only templates within this relative distance of the median depth
    /// (default: the library's; 0 matches every distance).
    #[arg(long)]
    pub scale_tolerance: Option<f64>,
    /// ROI margin around the mask's bounding box, px (default: the library's).
    #[arg(long = "roi-margin", value_name = "ROI_MARGIN")]
    pub roi_margin_px: Option<usize>,
    /// Drop a hypothesis whose template rotation is within this angle of a better one,
    /// degrees (default: the library's; 0 keeps all).
    #[arg(long)]
    pub rotation_nms_deg: Option<f64>,
    /// Tote density and LC model.
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Template cache folder.
    #[arg(long, default_value = "target/glint-templates")]
    pub cache: PathBuf,
    /// Also write summaries and per-instance outcomes as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

fn pct(c: &RecallCounts, rank: usize, depth: bool) -> String {
    if c.instances == 0 {
        "-".into()
    } else {
        format!("{:.0}", 100.0 * c.rate(rank, depth))
    }
}

fn row(name: &str, g: &GroupRecall, k: usize) -> String {
    let mode = |c: &RecallCounts| {
        format!(
            "{:>5} {:>5} {:>5} | {:>5} {:>5}",
            pct(c, 1, false),
            pct(c, 10, false),
            pct(c, k, false),
            pct(c, 1, true),
            pct(c, 10, true)
        )
    };
    format!(
        "{name:>14} {:>5} || {} || {}",
        g.unmasked.instances,
        mode(&g.unmasked),
        mode(&g.masked)
    )
}

fn header(k: usize) -> String {
    let cols =
        format!("{:>5} {:>5} {:>5} | {:>5} {:>5}", "@1", "@10", format!("@{k}"), "d@1", "d@10");
    format!(
        "{:>14} {:>5} || {cols} || {cols}\n{:>20} || {:^35} || {:^35}",
        "group", "n", "", "unmasked", "masked"
    )
}

fn print_summary(title: &str, groups: &[(String, &HypothesisEvalSummary)], k: usize) {
    println!("\n{title}");
    println!("{}", header(k));
    for (name, s) in groups {
        println!("{}", row(name, &s.overall, k));
    }
}

/// `glint eval-hypotheses`.
pub fn eval_hypotheses(args: &EvalHypothesesArgs) -> anyhow::Result<()> {
    let mut tp = TemplateSetParams::default();
    if let Some(s) = args.subdivisions {
        tp.subdivisions = s;
    }
    if let Some(d) = args.in_plane_deg {
        tp.in_plane_step_rad = d.to_radians();
    }
    if let Some(d) = &args.distances_m {
        tp.distances_m.clone_from(d);
    }
    let mut params = HypothesisEvalParams {
        top_k: args.k,
        masks: if args.gt_masks { MaskSource::GroundTruth } else { MaskSource::Predicted },
        ..HypothesisEvalParams::default()
    };
    if let Some(v) = args.min_visible_px {
        params.min_visible_px = v;
    }
    if let Some(t) = args.scale_tolerance {
        params.hypothesis.scale_tolerance = (t > 0.0).then_some(t);
    }
    if let Some(m) = args.roi_margin_px {
        params.roi_margin_px = m;
    }
    if let Some(a) = args.rotation_nms_deg {
        params.hypothesis.rotation_nms_rad = (a > 0.0).then(|| a.to_radians());
    }
    params.validate()?;
    let scene_params = args.scene.scene_params()?;
    let bar = ProgressBar::new(u64::from(args.scenes) * args.parts.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} scenes, {elapsed} elapsed, eta {eta} {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_prefix("eval-hypotheses");
    let mut per_part: Vec<(String, Vec<FrameOutcome>)> = Vec::new();
    let mut stats = Vec::new();
    let mut failed_drops: Vec<String> = Vec::new();
    for name in &args.parts {
        let part = by_name(name)?;
        bar.set_message(format!("{name}: templates"));
        let set = TemplateSet::load_or_build(&part.mesh, &tp, &args.cache)
            .with_context(|| format!("templates of {name}"))?;
        stats.push(serde_json::json!({
            "part": name,
            "templates": set.stats().templates,
            "views": set.stats().views,
            "from_cache": set.stats().from_cache,
            "build_seconds": set.stats().build_seconds,
        }));
        let symmetry = part.symmetry_set(SYMMETRY_STEP_DEG.to_radians())?;
        let mesh = RenderMesh::new(&part.mesh)?;
        let under_test =
            PartUnderTest { name: part.name, mesh: &mesh, symmetry: &symmetry, templates: &set };
        let mut generator = SceneGenerator::new(&part.mesh, &scene_params)
            .with_context(|| format!("preparing {name} for simulation"))?;
        let mut scratch = EvalScratch::new();
        let mut frames = Vec::new();
        for i in 0..args.scenes {
            let seed = args.seed.wrapping_add(u64::from(i));
            bar.set_message(format!("{name}: scene {i}"));
            let frame = match generator.generate(&scene_params, seed) {
                Ok(f) => f,
                // Dense piles (`--instances`, `--spawn-fraction`) sometimes find no resting
                // pose without interpenetration: skip that seed, counted and reported.
                Err(SceneError::Drop(DropError::NoValidScene { .. })) => {
                    failed_drops.push(format!("{name}:{seed}"));
                    bar.inc(1);
                    continue;
                }
                Err(e) => {
                    return Err(e).with_context(|| format!("{name} scene seed {seed}"));
                }
            };
            let out = evaluate_frame(&frame, seed, &under_test, &params, &mut scratch)
                .with_context(|| format!("{name} scene seed {seed}"))?;
            frames.push(out);
            bar.inc(1);
        }
        per_part.push((name.clone(), frames));
    }
    bar.finish_and_clear();
    let all: Vec<&FrameOutcome> = per_part.iter().flat_map(|(_, f)| f).collect();
    let overall = summarize(&all, &params);
    let summaries: Vec<(String, HypothesisEvalSummary)> = per_part
        .iter()
        .map(|(n, f)| (n.clone(), summarize(&f.iter().collect::<Vec<_>>(), &params)))
        .collect();
    let masks = match params.masks {
        MaskSource::Predicted => "predicted (degraded) masks",
        MaskSource::GroundTruth => "GT masks",
    };
    println!(
        "GT rotation among the top-{} hypotheses (hit: rotation error ≤ {:.0}° modulo symmetry); \
         ROI and occluders from {masks}; occlusion state u_ij from the GT silhouettes",
        args.k,
        params.hit_threshold_rad.to_degrees()
    );
    println!(
        "columns: hit rate % at rank 1 / 10 / K in LINE-2D order, then at 1 / 10 after depth \
         re-ranking (d@); LC model {}",
        scene_params.lc_model()
    );
    let mut groups: Vec<(String, &HypothesisEvalSummary)> =
        summaries.iter().map(|(n, s)| (n.clone(), s)).collect();
    groups.push(("all".into(), &overall));
    print_summary("per part", &groups, args.k);
    let vis: Vec<(String, HypothesisEvalSummary)> = overall
        .by_visibility
        .iter()
        .map(|b| {
            let s = HypothesisEvalSummary { overall: b.recall.clone(), ..overall.clone() };
            (format!("vis {:.2}-{:.2}", b.min_fraction, b.max_fraction), s)
        })
        .collect();
    let mut vgroups: Vec<(String, &HypothesisEvalSummary)> =
        vis.iter().map(|(n, s)| (n.clone(), s)).collect();
    let occ = HypothesisEvalSummary { overall: overall.occluded.clone(), ..overall.clone() };
    vgroups.push(("occluded>0".into(), &occ));
    print_summary("all parts by visibility fraction", &vgroups, args.k);
    let med = |c: &RecallCounts| {
        format!(
            "first-hit rank {}, first-hit translation error {} mm",
            c.median_first_hit_rank.map_or("-".into(), |r| format!("{r:.1}")),
            c.median_translation_error_m.map_or("-".into(), |t| format!("{:.1}", t * 1e3))
        )
    };
    println!("\nmedians, unmasked: {}", med(&overall.overall.unmasked));
    println!("medians, masked:   {}", med(&overall.overall.masked));
    println!(
        "instances: {} evaluated, {} skipped (< {} visible px), {} without a covering mask",
        overall.overall.unmasked.instances,
        overall.skipped_small,
        params.min_visible_px,
        overall.missed_mask
    );
    if !failed_drops.is_empty() {
        println!("scenes skipped, no valid resting pile (part:seed): {}", failed_drops.join(", "));
    }
    if let Some(path) = &args.json {
        let instances: Vec<_> = all.iter().flat_map(|f| &f.instances).collect();
        let per: serde_json::Map<String, serde_json::Value> = summaries
            .iter()
            .map(|(n, s)| Ok((n.clone(), serde_json::to_value(s)?)))
            .collect::<Result<_, serde_json::Error>>()?;
        let obj = serde_json::json!({
            "parts": args.parts,
            "template_params": format!("{tp:?}"),
            "eval_params": format!("{params:?}"),
            "scenes": args.scenes,
            "seed": args.seed,
            "failed_drops": failed_drops,
            "instances_per_drop": [
                scene_params.drop.instance_count_min,
                scene_params.drop.instance_count_max
            ],
            "spawn_region_fraction": scene_params.drop.spawn_region_fraction,
            "lc_model": scene_params.lc_model().name(),
            "templates": stats,
            "overall": overall,
            "per_part": per,
            "instances": instances,
        });
        std::fs::write(path, serde_json::to_string_pretty(&obj)?)
            .with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
