//! The short seeded CI run of the parser fuzzer (`src/bin/glint-fuzz`, issue #16 "Also"): a
//! fraction of a second per target, fixed seed; the long documented run is in the README.

use std::process::Command;

/// Seconds per target in CI.
const CI_SECONDS_PER_TARGET: &str = "0.3";
/// The CI seed (a failure reproduces with `glint-fuzz --seed 16 --target NAME`).
const CI_SEED: &str = "16";

#[test]
fn seeded_run_finds_nothing() {
    let crash_dir = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_glint-fuzz");
    let list = Command::new(bin).arg("--list").output().unwrap();
    assert!(list.status.success());
    let targets: Vec<String> = String::from_utf8(list.stdout)
        .unwrap()
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .collect();
    for needed in ["ply", "obj", "stl", "bop-json", "results-csv", "config-toml", "http-bodies"] {
        assert!(targets.iter().any(|t| t == needed), "no fuzz target {needed}: {targets:?}");
    }
    let out = Command::new(bin)
        .args(["--seconds", CI_SECONDS_PER_TARGET, "--seed", CI_SEED, "--crash-dir"])
        .arg(crash_dir.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    for t in &targets {
        let line = stdout.lines().find(|l| l.starts_with(t.as_str()));
        let line = line.unwrap_or_else(|| panic!("no report for {t}: {stdout}"));
        assert!(line.contains("no panic"), "{line}");
    }
    assert_eq!(std::fs::read_dir(crash_dir.path()).unwrap().count(), 0);
}
