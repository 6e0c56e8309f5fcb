//! `glint store check` and `glint store salvage` (issue #16 item 9): what is damaged in a
//! scene store, and a repair that keeps every readable scene. Run them with the daemon
//! stopped (a store has one user at a time; the lock error names the other one).

use std::path::{Path, PathBuf};

use anyhow::Context;

use glint::config::Config;
use glint::store::check::{inspect, salvage, Inspection};

/// The store folder: `--store`, else the config's `store.path`, else the default.
pub(super) fn store_path(
    config: Option<&Path>,
    store: Option<&Path>,
) -> anyhow::Result<(PathBuf, glint::store::StoreConfig)> {
    let settings = match config {
        Some(c) => {
            let cfg = Config::load(c)?;
            (cfg.store.path.clone(), cfg.store.store_settings())
        }
        None => {
            (PathBuf::from(glint::config::DEFAULT_STORE_PATH), glint::store::StoreConfig::default())
        }
    };
    Ok(match store {
        Some(dir) => (dir.to_path_buf(), settings.1),
        None => settings,
    })
}

/// `glint store check`: prints what is damaged; fails when anything is.
pub fn store_check(config: Option<&Path>, store: Option<&Path>, json: bool) -> anyhow::Result<()> {
    let (path, settings) = store_path(config, store)?;
    let report = inspect(&path, &settings)
        .with_context(|| format!("checking the scene store at {}", path.display()))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    }
    let problems = match &report {
        Inspection::Readable(c) => {
            if !json {
                println!(
                    "{}: index readable, {} scenes, {} frame files verified",
                    path.display(),
                    c.scenes,
                    c.frame_files
                );
                for d in &c.damaged {
                    println!("  damaged: {d}");
                }
                for d in &c.stale_mirrors {
                    println!("  stale copy (salvage rewrites it): {d}");
                }
                for id in &c.orphan_folders {
                    println!("  folder of no committed scene: scenes/{id}");
                }
                if c.bad_size_entries > 0 {
                    println!(
                        "  {} size entries without their scene (or scenes without one)",
                        c.bad_size_entries
                    );
                }
            }
            !c.is_clean()
        }
        Inspection::Unreadable { error, readable, damaged } => {
            if !json {
                println!("{}: the index does not open: {error}", path.display());
                println!("  {} scene folders are readable (salvage keeps them)", readable.len());
                for d in damaged {
                    println!("  damaged: {d}");
                }
            }
            true
        }
    };
    if problems {
        anyhow::bail!(
            "the store at {} needs repair: run `glint store salvage --store {}` (damaged files \
             are moved to its quarantine/ folder, never deleted)",
            path.display(),
            path.display()
        );
    }
    if !json {
        println!("no damage found");
    }
    Ok(())
}

/// `glint store salvage`: repairs the store, keeping every readable scene.
pub fn store_salvage(
    config: Option<&Path>,
    store: Option<&Path>,
    json: bool,
) -> anyhow::Result<()> {
    let (path, settings) = store_path(config, store)?;
    let report = salvage(&path, &settings)
        .with_context(|| format!("salvaging the scene store at {}", path.display()))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    if report.index_rebuilt {
        println!("{}: the index was damaged; rebuilt it from the scene folders", path.display());
    }
    println!("{}: {} scenes kept", path.display(), report.kept);
    for d in &report.quarantined {
        println!("  moved to quarantine: {d}");
    }
    if report.mirrors_rewritten > 0 {
        println!("  {} stale copies rewritten from the index", report.mirrors_rewritten);
    }
    if let Some(q) = &report.quarantine {
        println!("damaged files are in {} (delete it once you no longer need them)", q.display());
    }
    Ok(())
}
