//! `glint export` (issue 15 item 5): a scene store as a BOP dataset of pseudo-labels
//! ([`glint::store::export`]), for training a pose network on what the appliance labelled.
//! Run it with the daemon stopped (a store has one user at a time).

use std::path::PathBuf;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use glint::store::export::{export_store, open_for_export, ExportOptions, LabelPolicy};
use glint::store::SceneId;

use super::store::store_path;

/// Options of `glint export`.
#[derive(Debug, Clone, clap::Args)]
pub struct ExportArgs {
    /// Daemon config whose `store.path` to use.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The store folder (overrides the config's).
    #[arg(long)]
    pub store: Option<PathBuf>,
    /// Output dataset root (created; must be empty if it exists).
    #[arg(long)]
    pub out: PathBuf,
    /// Split folder under the output root.
    #[arg(long, default_value = glint::store::export::DEFAULT_SPLIT)]
    pub split: String,
    /// Only scenes with at least one label.
    #[arg(long)]
    pub only_posed: bool,
    /// Only scenes with this id or later.
    #[arg(long, value_name = "ID")]
    pub since: Option<u64>,
    /// Doubtful and failed-grasp poses are labels too (flagged in the sidecar).
    #[arg(long)]
    pub include_doubtful: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `glint export`.
pub fn export(job: &ExportArgs) -> anyhow::Result<()> {
    let (path, settings) = store_path(job.config.as_deref(), job.store.as_deref())?;
    let store = open_for_export(&path, &settings)
        .with_context(|| format!("exporting the scene store at {}", path.display()))?;
    let options = ExportOptions {
        split: job.split.clone(),
        only_posed: job.only_posed,
        since: job.since.map(SceneId),
        policy: LabelPolicy { include_doubtful: job.include_doubtful },
    };
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} scenes, {elapsed} elapsed")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_prefix("export");
    let summary = export_store(&store, &job.out, &options, |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })
    .with_context(|| format!("exporting {} to {}", path.display(), job.out.display()))?;
    bar.finish_and_clear();
    for s in &summary.skipped {
        eprintln!("warning: scene {} skipped (damaged): {}", s.id, s.problem);
    }
    if job.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
        return Ok(());
    }
    let split = job.out.join(&job.split);
    println!(
        "{}: {} scenes, {} images, {} labels ({} withheld as doubtful, {} instances without a \
         pose, {} picks as weak labels), {} skipped",
        split.display(),
        summary.scenes,
        summary.images,
        summary.labels,
        summary.withheld,
        summary.unposed,
        summary.picks,
        summary.skipped.len()
    );
    if summary.without_results > 0 {
        println!(
            "  {} scenes had no pose results yet (empty scene_gt.json)",
            summary.without_results
        );
    }
    if summary.unlabelled_left_out > 0 {
        println!("  {} scenes without labels left out (--only-posed)", summary.unlabelled_left_out);
    }
    if summary.extra_frames > 0 {
        println!("  {} frames after each scene's first not exported", summary.extra_frames);
    }
    if !summary.skipped.is_empty() {
        println!(
            "  damaged scenes are named above; `glint store check --store {}` says more",
            path.display()
        );
    }
    Ok(())
}
