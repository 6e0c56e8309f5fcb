//! Subcommand implementations of the `glint` binary (glue over the library).

use std::path::Path;

use anyhow::Context;

use glint::bop::evaluate::evaluate_dataset;
use glint::bop::BopDataset;
use glint::eval::{read_results_csv, Counts, MatchParams};
use glint::geometry::mesh_io::read_mesh;
use glint::geometry::model::diameter;
use glint::geometry::models_info::MM_PER_M;

mod export;
mod linemod;
pub mod logging;
mod metric_data;
mod parts;
mod reason;
mod scene_args;
mod segment;
mod serve;
mod store;
mod synth;
mod vote;

pub use export::{export, ExportArgs};
pub use linemod::{eval_hypotheses, EvalHypothesesArgs};
pub use metric_data::{metric_data, MetricDataArgs};
pub use parts::{demo, parts_export, parts_list, parts_render, DEFAULT_SYNTH_PART};
pub use reason::{analyze_reason, reason, AnalyzeReasonArgs, ReasonArgs};
pub use scene_args::SceneArgs;
pub use segment::{segment_eval, SegmentEvalArgs};
pub use serve::serve;
pub use store::{store_check, store_salvage};
pub use synth::{part_sources, sequence_params, synth, PartSource, PickOrderArg, SynthJob};
pub use vote::{metric_check, vote_candidates, MetricCheckArgs, VoteArgs};

/// `glint mesh FILE`.
pub fn mesh_info(file: &Path, mm: bool) -> anyhow::Result<()> {
    let mesh = read_mesh(file)?;
    let mesh = if mm { mesh.scaled(1.0 / MM_PER_M) } else { mesh };
    let topo = mesh.topology();
    let (lo, hi) = mesh.bounding_box().context("mesh has no vertices")?;
    let size = hi - lo;
    println!("{}", file.display());
    println!("  vertices      {}", mesh.vertices.len());
    println!("  triangles     {}", mesh.triangles.len());
    println!("  normals       {}", if mesh.normals.is_some() { "yes" } else { "no" });
    println!("  colours       {}", if mesh.colors.is_some() { "yes" } else { "no" });
    println!(
        "  size (mm)     {:.3} x {:.3} x {:.3}",
        size.x * MM_PER_M,
        size.y * MM_PER_M,
        size.z * MM_PER_M
    );
    println!("  diameter (mm) {:.4}", diameter(&mesh.vertices) * MM_PER_M);
    println!("  area (mm²)    {:.2}", mesh.area() * MM_PER_M * MM_PER_M);
    println!("  volume (mm³)  {:.2}", mesh.signed_volume() * MM_PER_M.powi(3));
    println!(
        "  watertight    {} (boundary edges {}, non-manifold {}, misoriented {}, degenerate triangles {})",
        topo.is_watertight(),
        topo.boundary_edges,
        topo.non_manifold_edges,
        topo.misoriented_edges,
        topo.degenerate_triangles
    );
    Ok(())
}

fn row(name: &str, c: &Counts) -> String {
    format!(
        "{name:>8} {:>6} {:>6} {:>9} {:>10.2} {:>8.2} | {:>6} {:>8.2} | {:>7}",
        c.n_gt,
        c.n_est,
        c.n_correct,
        c.precision,
        c.recall,
        c.n_gt_targets,
        c.recall_targets,
        c.n_ignored
    )
}

/// Options of `glint eval` besides the dataset and results.
#[derive(Debug, Clone, Copy)]
pub struct EvalOptions<'a> {
    /// Only this split.
    pub split: Option<&'a str>,
    /// ADD for asymmetric parts.
    pub add_for_asymmetric: bool,
    /// Recall over instances at least this visible.
    pub min_visib: f64,
    /// ADD-S threshold as a fraction of the diameter.
    pub correct_fraction: f64,
    /// One JSON object instead of a table.
    pub json: bool,
}

/// `glint eval`.
pub fn eval(dataset: &Path, results: &Path, opts: &EvalOptions<'_>) -> anyhow::Result<()> {
    let ds = BopDataset::open(dataset)?;
    let estimates = read_results_csv(results)?;
    let params = MatchParams {
        adds_for_all: !opts.add_for_asymmetric,
        min_visib: opts.min_visib,
        correct_fraction: opts.correct_fraction,
        ..MatchParams::default()
    };
    params.validate()?;
    let report = evaluate_dataset(&ds, opts.split, &estimates, &params)?;
    let metric = if opts.add_for_asymmetric { "ADD(-S)" } else { "ADD-S" };
    if opts.json {
        let per_object: serde_json::Map<String, serde_json::Value> = report
            .per_object
            .iter()
            .map(|(k, v)| Ok((k.to_string(), serde_json::to_value(v)?)))
            .collect::<Result<_, serde_json::Error>>()?;
        let obj = serde_json::json!({
            "metric": metric,
            "correct_fraction_of_diameter": params.correct_fraction,
            "min_visib": params.min_visib,
            "ignore_below_visib": params.ignore_below_visib,
            "overall": report.overall,
            "per_object": per_object,
        });
        println!("{}", serde_json::to_string_pretty(&obj)?);
    } else {
        println!("{metric} < {:.2}·diameter", params.correct_fraction);
        println!(
            "n_gt and recall: instances ≥ {:.2} visible; n_gt≥{1:.2}, recall≥{1:.2}: the BOP \
             targets; ignored: estimates matched to instances < {1:.2} visible (counted \
             neither way)",
            params.min_visib, params.ignore_below_visib
        );
        println!(
            "{:>8} {:>6} {:>6} {:>9} {:>10} {:>8} | {:>6} {:>8} | {:>7}",
            "obj_id",
            "n_gt",
            "n_est",
            "n_correct",
            "precision%",
            "recall%",
            format!("n_gt≥{:.1}", params.ignore_below_visib),
            format!("recall≥{:.1}", params.ignore_below_visib),
            "ignored"
        );
        for (id, c) in &report.per_object {
            println!("{}", row(&id.to_string(), c));
        }
        println!("{}", row("all", &report.overall));
    }
    Ok(())
}
