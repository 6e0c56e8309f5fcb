//! Capture → stored (issue 15 item 8): committing one frame of the default simulated camera
//! (colour and depth, 1280×720 unless the sim's defaults change) into a sled scene store in a
//! temporary folder, with every-commit durability (files and folder `fsync`ed, index flushed),
//! as `POST /api/v1/capture` does. The anchor is the same commit with the old policy
//! (`balanced` PNG); the ratio `fast / balanced` is what to read, the absolute figure is the
//! issue's target (≤ 100 ms p50 on 2 cores). Also the encoding alone, to split encode from
//! disk.
//!
//! Run: `cargo bench --bench capture`.

use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use glint::bop::png::{encode_depth_png, encode_rgb_png};
use glint::camera::sim::{SimCamera, SimCameraParams};
use glint::camera::{Camera, Frame};
use glint::store::{
    FrameCompression, NewScene, Store, StoreConfig, DEFAULT_DEPTH_SCALE_MM as SCALE_MM,
};

/// Part the simulated camera drops.
const PART: &str = "zigzag";
/// Longest wait for the sim camera's first frame (a drop and a render).
const FIRST_FRAME_TIMEOUT: Duration = Duration::from_secs(120);

fn sim_frame() -> Option<Frame> {
    let part = glint::parts::by_name(PART).ok()?;
    let mut camera = SimCamera::new(part.mesh, PART, SimCameraParams::default());
    camera.open().ok()?;
    camera.start().ok()?;
    camera.next_frame(FIRST_FRAME_TIMEOUT).ok()?
}

fn bench_capture(c: &mut Criterion) {
    let Some(frame) = sim_frame() else {
        eprintln!("capture bench: the simulated camera gave no frame");
        return;
    };
    let k = frame.color_intrinsics.pinhole;
    eprintln!("capture bench: {}x{} colour + depth frame of the sim camera", k.width, k.height);
    let mut group = c.benchmark_group("capture");
    group.sample_size(20);
    for (name, compression) in
        [("balanced", FrameCompression::Balanced), ("fast", FrameCompression::Fast)]
    {
        let Ok(dir) = tempfile::tempdir() else { return };
        let config = StoreConfig { frame_compression: compression, ..StoreConfig::default() };
        let Ok(store) = Store::open(dir.path(), &config) else { return };
        let mut bytes = 0;
        group.bench_function(format!("commit_{name}"), |b| {
            b.iter(|| {
                let scene = NewScene::capture(frame.clone(), 0, "bench", None);
                let id = store.commit_scene(scene);
                if let Ok(id) = &id {
                    bytes = store.scene(*id).map_or(0, |r| {
                        r.frames.iter().map(|f| f.rgb_png.bytes + f.depth_png.bytes).sum()
                    });
                    let _ = store.delete_scene(*id);
                }
                id
            })
        });
        eprintln!("capture bench: {name}: {bytes} bytes of PNG per frame");
        group.bench_function(format!("encode_{name}"), |b| {
            b.iter(|| {
                let level = compression.png_level();
                let d = frame.depth_intrinsics.pinhole;
                let rgb = encode_rgb_png(k.width, k.height, &frame.rgb, level);
                let depth = encode_depth_png(d.width, d.height, &frame.depth_m, SCALE_MM, level);
                (rgb.map(|b| b.len()), depth.map(|b| b.len()))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_capture);
criterion_main!(benches);
