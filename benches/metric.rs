//! Perceptual metric throughput (issue #13 item 7): crops scored per second by the shipped
//! model, fp32 against int8, with 1 intra-op thread and with all cores, in one run, plus the
//! int8 deviation on the same crops (max and mean |Δscore|, how often a window's winner
//! changes).
//!
//! `cargo bench --bench metric` (ONNX Runtime from `$ORT_DYLIB_PATH`, else
//! `training/ort_lib_path.sh`; crops from `$METRIC_BENCH_DATA`, default the training test
//! fixture `training/tests/data/fixture.glmd`). The anchor is the fp32 model in the same run:
//! report int8 / fp32.

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use glint::metric::data::read_metric_data;
use glint::metric::{CropPreparer, MetricIo, MetricModel, RuntimeOptions};

/// Timed passes per configuration (the median is reported).
const PASSES: usize = 7;
/// Untimed passes first.
const WARMUP: usize = 2;
/// Crops per run.
const BATCH: usize = 32;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn ort_library() -> Result<PathBuf, String> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        return Ok(PathBuf::from(p));
    }
    let out = Command::new("bash")
        .arg(repo().join("training/ort_lib_path.sh"))
        .output()
        .map_err(|e| e.to_string())?;
    if !out.status.success() {
        return Err(String::from_utf8_lossy(&out.stderr).to_string());
    }
    Ok(PathBuf::from(String::from_utf8_lossy(&out.stdout).trim()))
}

struct Crops {
    render: Vec<f32>,
    image: Vec<f32>,
    /// Samples per window.
    k: usize,
}

fn crops(path: &std::path::Path) -> Result<Crops, String> {
    let (header, records) = read_metric_data(path).map_err(|e| e.to_string())?;
    let io = MetricIo::pinned().map_err(|e| e.to_string())?;
    let prep = CropPreparer::new(&io, header.window_px).map_err(|e| e.to_string())?;
    let (mut render, mut image) = (Vec::new(), Vec::new());
    for rec in &records {
        for (d, s) in rec.depth.iter().zip(&rec.shade) {
            prep.push_render(d, s, header.diameter_m, &mut render).map_err(|e| e.to_string())?;
            prep.push_image(&rec.gray, &mut image).map_err(|e| e.to_string())?;
        }
    }
    Ok(Crops { render, image, k: header.samples_per_window })
}

/// Median crops per second over [`PASSES`], and the scores.
fn throughput(model: &MetricModel, c: &Crops) -> Result<(f64, Vec<f32>), String> {
    let n = c.render.len() / model.input_len();
    let mut scores = Vec::new();
    for _ in 0..WARMUP {
        scores = model.score(&c.render, &c.image).map_err(|e| e.to_string())?;
    }
    let mut rates: Vec<f64> = (0..PASSES)
        .map(|_| {
            let t = Instant::now();
            let r = model.score(&c.render, &c.image);
            (r.is_ok(), n as f64 / t.elapsed().as_secs_f64())
        })
        .filter(|(ok, _)| *ok)
        .map(|(_, r)| r)
        .collect();
    rates.sort_by(f64::total_cmp);
    let median = rates.get(rates.len() / 2).copied().ok_or("every pass failed")?;
    Ok((median, scores))
}

fn main() {
    if let Err(e) = run() {
        eprintln!("metric bench: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), String> {
    let library = ort_library()?;
    let data = std::env::var_os("METRIC_BENCH_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("training/tests/data/fixture.glmd"));
    let c = crops(&data)?;
    let all = std::thread::available_parallelism().map_or(1, usize::from);
    let n = c.render.len() / (2 * 128 * 128);
    println!("metric bench: {n} crops of {} ({} per window), batch {BATCH}", data.display(), c.k);
    println!(
        "{:<6} {:>8} {:>14} {:>14} {:>12}",
        "model", "threads", "crops/s", "ms per crop", "int8/fp32"
    );
    let mut fp32_scores = Vec::new();
    let mut int8_scores = Vec::new();
    for threads in [1, all] {
        let mut fp32_rate = 0.0;
        for name in ["fp32", "int8"] {
            let options = RuntimeOptions { library: Some(library.clone()), threads, batch: BATCH };
            let path = repo().join(format!("models/metric/metric_{name}.onnx"));
            let model = MetricModel::load(&path, &options).map_err(|e| e.to_string())?;
            let (rate, scores) = throughput(&model, &c)?;
            let ratio = if name == "fp32" {
                fp32_rate = rate;
                fp32_scores = scores;
                String::from("1.00")
            } else {
                int8_scores = scores;
                format!("{:.2}", rate / fp32_rate)
            };
            println!("{name:<6} {threads:>8} {rate:>14.1} {:>14.3} {ratio:>12}", 1e3 / rate);
        }
    }
    let diffs: Vec<f32> =
        fp32_scores.iter().zip(&int8_scores).map(|(a, b)| (a - b).abs()).collect();
    let max = diffs.iter().copied().fold(0.0f32, f32::max);
    let mean = diffs.iter().sum::<f32>() / diffs.len().max(1) as f32;
    let argmax =
        |s: &[f32]| s.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map_or(0, |(i, _)| i);
    let windows = fp32_scores.len() / c.k.max(1);
    let changed = (0..windows)
        .filter(|&w| {
            let r = w * c.k..(w + 1) * c.k;
            argmax(&fp32_scores[r.clone()]) != argmax(&int8_scores[r])
        })
        .count();
    println!(
        "int8 vs fp32 on these crops: max |Δ| {max:.4}, mean |Δ| {mean:.4}, winner changed in \
         {changed} of {windows} windows"
    );
    Ok(())
}
