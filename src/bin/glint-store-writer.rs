//! Test helper for the store's crash-safety test (`tests/store.rs`): commits synthetic scenes
//! (seeds 0, 1, 2, …) into the store at the given path in an endless loop (or `count` scenes)
//! and prints `ack <scene id> <seed>` on stdout after each `commit_scene` returns.
//!
//! Usage: `glint-store-writer <store dir> [count] [periodic flush ms]` (default: flush on
//! every commit). Built only with feature `test-support` (`cargo test` turns it on); never
//! part of a shipped build.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use glint::store::synthetic::{synthetic_scene, SyntheticSceneParams};
use glint::store::{FlushPolicy, Store, StoreConfig};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let path = PathBuf::from(args.next().context("usage: glint-store-writer <store dir> [count]")?);
    let count: Option<u64> = args.next().map(|c| c.parse()).transpose().context("count")?;
    let periodic_ms: Option<u64> = args.next().map(|c| c.parse()).transpose().context("ms")?;
    let flush = periodic_ms.map_or(FlushPolicy::EveryCommit, FlushPolicy::Periodic);
    let store = Store::open(&path, &StoreConfig { flush, ..StoreConfig::default() })?;
    let params = SyntheticSceneParams::default();
    let stdout = std::io::stdout();
    let mut seed = 0u64;
    while count.is_none_or(|c| seed < c) {
        let id = store.commit_scene(synthetic_scene(seed, &params))?;
        let mut out = stdout.lock();
        writeln!(out, "ack {} {seed}", id.0)?;
        out.flush()?;
        seed += 1;
    }
    Ok(())
}
