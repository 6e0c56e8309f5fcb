//! LINE-2D benchmarks (criterion): `prepare` (quantize, spread, response maps, linearize) of
//! a 1280×720 image, and detection (prepare + match) with 100 / 1000 templates.
//!
//! Data: the files written by `bench/linemod_vs_opencv.py` when `GLINT_LINEMOD_BENCH_DIR`
//! is set (scene.png, templ_K.png, mask_K.png; `GLINT_LINEMOD_BENCH_COUNTS`, e.g.
//! "100,1000"; `GLINT_LINEMOD_BENCH_TAG` suffixes the ids), else a seeded synthetic scene.
//! The matches of each detect run are written to `glint_matches_N.json` in that directory
//! so the script can check both libraries found the same ones.
//!
//! `GLINT_LINEMOD_PROFILE=R` skips criterion: it checks the SIMD kernels give the scalar
//! reference's matches, then runs prepare + match R times per count and prints wall and CPU
//! seconds (for callgrind / quick comparisons on a loaded machine).

#![allow(clippy::unwrap_used, clippy::expect_used)] // a benchmark aborts on bad data

use std::path::{Path, PathBuf};

use criterion::{criterion_group, criterion_main, Criterion};
use glint::linemod::simd::Kernel;
use glint::linemod::{Detector, Line2dParams, Template};
use glint::vision::Image;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Detection threshold (0–100), as in the OpenCV script.
const THRESHOLD: f32 = 80.0;

fn load_rgb(path: &Path) -> Image<u8> {
    let im = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).to_rgb8();
    Image::from_vec(im.width() as usize, im.height() as usize, 3, im.into_raw()).unwrap()
}

fn load_gray(path: &Path) -> Image<u8> {
    let im = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).to_luma8();
    Image::from_vec(im.width() as usize, im.height() as usize, 1, im.into_raw()).unwrap()
}

/// A seeded stand-in when no data directory is given: ellipses on a noisy background.
/// Template views: (image, object mask) pairs.
type Views = Vec<(Image<u8>, Image<u8>)>;

fn synthetic(n: usize) -> (Image<u8>, Views) {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let draw = |im: &mut Image<u8>,
                mask: Option<&mut Image<u8>>,
                cx: f64,
                cy: f64,
                rx: f64,
                ry: f64,
                col: [u8; 3]| {
        let mut mask = mask;
        for y in 0..im.height() {
            for x in 0..im.width() {
                let (dx, dy) = ((x as f64 - cx) / rx, (y as f64 - cy) / ry);
                if dx * dx + dy * dy <= 1.0 {
                    for (c, v) in col.iter().enumerate() {
                        im.set(x, y, c, *v);
                    }
                    if let Some(m) = mask.as_deref_mut() {
                        m.set(x, y, 0, 255);
                    }
                }
            }
        }
    };
    let mut templates = Vec::new();
    for _ in 0..n {
        let mut im = Image::from_vec(128, 128, 3, vec![50u8; 128 * 128 * 3]).unwrap();
        let mut mask = Image::<u8>::zeros(128, 128, 1).unwrap();
        let (rx, ry) = (rng.random_range(25.0..50.0), rng.random_range(15.0..40.0));
        let col = [rng.random_range(90..255), rng.random_range(90..255), rng.random_range(90..255)];
        draw(&mut im, Some(&mut mask), 64.0, 64.0, rx, ry, col);
        templates.push((im, mask));
    }
    let mut scene = Image::from_vec(1280, 720, 3, vec![50u8; 1280 * 720 * 3]).unwrap();
    for _ in 0..40 {
        let col = [rng.random(), rng.random(), rng.random()];
        let (cx, cy) = (rng.random_range(0.0..1280.0), rng.random_range(0.0..720.0));
        draw(
            &mut scene,
            None,
            cx,
            cy,
            rng.random_range(10.0..50.0),
            rng.random_range(10.0..50.0),
            col,
        );
    }
    for v in scene.data_mut() {
        *v = v.saturating_add(rng.random_range(0..6));
    }
    (scene, templates)
}

/// CPU seconds run so far by all threads of this process (Linux `schedstat`; 0 elsewhere):
/// less sensitive than wall time to other processes on a loaded machine.
fn cpu_s() -> f64 {
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else { return 0.0 };
    dir.filter_map(|e| e.ok())
        .filter_map(|e| std::fs::read_to_string(e.path().join("schedstat")).ok())
        .filter_map(|s| s.split_whitespace().next().and_then(|v| v.parse::<f64>().ok()))
        .sum::<f64>()
        * 1e-9
}

fn bench(c: &mut Criterion) {
    // Each timed iteration runs on a rayon worker (`RAYON_NUM_THREADS` threads), as an
    // application calling glint from its own pool would: the library's many short parallel
    // sections then start inline instead of each waking a worker from outside, which on a
    // loaded machine costs a scheduler wait per section (OpenCV with 1 thread runs inline).
    let pool = rayon::ThreadPoolBuilder::new().build().unwrap();
    let dir = std::env::var("GLINT_LINEMOD_BENCH_DIR").ok().map(PathBuf::from);
    let counts: Vec<usize> = std::env::var("GLINT_LINEMOD_BENCH_COUNTS")
        .unwrap_or_else(|_| "100,1000".into())
        .split(',')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    let tag = std::env::var("GLINT_LINEMOD_BENCH_TAG").unwrap_or_else(|_| "tdefault".into());
    let max_n = counts.iter().copied().max().unwrap_or(100);
    let (scene, views) = match &dir {
        Some(d) => {
            let views = (0..max_n)
                .map(|k| {
                    (
                        load_rgb(&d.join(format!("templ_{k}.png"))),
                        load_gray(&d.join(format!("mask_{k}.png"))),
                    )
                })
                .collect();
            (load_rgb(&d.join("scene.png")), views)
        }
        None => synthetic(max_n),
    };
    let det = Detector::new(Line2dParams::default()).unwrap();
    // Templates that extract (OpenCV refuses the same ones); remember their file index.
    let extracted: Vec<(usize, Template)> = views
        .iter()
        .enumerate()
        .filter_map(|(k, (im, m))| det.extract_template(im, m).ok().map(|t| (k, t)))
        .collect();
    if let Ok(reps) = std::env::var("GLINT_LINEMOD_PROFILE") {
        // Profiling mode (callgrind / quick timings): no criterion, one pass per count.
        let reps: usize = reps.parse().unwrap_or(1);
        let mut prepared = det.prepare(&scene).unwrap();
        for &n in &counts {
            let templates: Vec<Template> =
                extracted.iter().filter(|(k, _)| *k < n).map(|(_, t)| t.clone()).collect();
            println!("n {n}: {} templates extracted", templates.len());
            // The SIMD kernels must give exactly the scalar reference's matches.
            let scalar =
                Detector::new(Line2dParams::default()).unwrap().with_kernel(Kernel::Scalar);
            let ps = scalar.prepare(&scene).unwrap();
            let ms = scalar.match_templates(&ps, &templates, THRESHOLD, None).unwrap();
            let pa = det.prepare(&scene).unwrap();
            let ma = det.match_templates(&pa, &templates, THRESHOLD, None).unwrap();
            assert_eq!(ms, ma, "SIMD and scalar kernels disagree");
            println!("n {n}: SIMD == scalar ({} matches)", ma.len());
            for _ in 0..reps {
                let (t0, c0) = (std::time::Instant::now(), cpu_s());
                pool.install(|| det.prepare_into(&scene, &mut prepared).unwrap());
                let (t1, c1) = (std::time::Instant::now(), cpu_s());
                let m = pool
                    .install(|| det.match_templates(&prepared, &templates, THRESHOLD, None))
                    .unwrap();
                let (t2, c2) = (std::time::Instant::now(), cpu_s());
                println!(
                    "n {n}: prepare {:.4} s (cpu {:.4}), match {:.4} s (cpu {:.4}), {} matches",
                    (t1 - t0).as_secs_f64(),
                    c1 - c0,
                    (t2 - t1).as_secs_f64(),
                    c2 - c1,
                    m.len()
                );
            }
        }
        std::process::exit(0);
    }
    let mut group = c.benchmark_group("linemod");
    group.sample_size(10);
    let mut prepared = det.prepare(&scene).unwrap();
    group.bench_function(format!("prepare_1280x720_{tag}"), |b| {
        b.iter(|| pool.install(|| det.prepare_into(&scene, &mut prepared).unwrap()))
    });
    for &n in &counts {
        let subset: Vec<&(usize, Template)> = extracted.iter().filter(|(k, _)| *k < n).collect();
        let templates: Vec<Template> = subset.iter().map(|(_, t)| t.clone()).collect();
        let p = det.prepare(&scene).unwrap();
        let matches = det.match_templates(&p, &templates, THRESHOLD, None).unwrap();
        if let Some(d) = &dir {
            let rows: Vec<serde_json::Value> = matches
                .iter()
                .map(|m| serde_json::json!([subset[m.template_id].0, m.x, m.y, m.similarity]))
                .collect();
            let path = d.join(format!("glint_matches_{n}.json"));
            std::fs::write(&path, serde_json::to_string(&rows).unwrap()).unwrap();
        }
        group.bench_function(format!("detect_{n}_{tag}"), |b| {
            b.iter(|| {
                pool.install(|| {
                    det.prepare_into(&scene, &mut prepared).unwrap();
                    det.match_templates(&prepared, &templates, THRESHOLD, None).unwrap()
                })
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
