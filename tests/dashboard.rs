//! The web dashboard in a real headless Chromium: a real daemon (simulated camera, sled store
//! in a temp folder, 127.0.0.1:0) serves the page, and `tests/browser/dashboard.mjs`
//! (playwright-core driving Debian's `chromium`) checks that it loads, paints live colour and
//! depth frames, shows status and metrics, lists a scene captured through its form with a
//! loaded thumbnail, shows that scene's poses once the reasoning worker has them (the overlay
//! painted at the colour image's size, the per-object table, the stage times), acts out a pick
//! on the sim camera with its button, and logs no console error, page error or failed
//! request. The daemon reasons with a small template set (one distance, coarse views, the
//! sim camera at that distance), as `tests/server/reasoning.rs` does, so templates are ready
//! within seconds.
//!
//! Needs `node`, `chromium` and `tests/browser/node_modules` (`npm ci` there); `.ci/run`
//! installs them and sets `GLINT_REQUIRE_BROWSER`. With that or `CI` set, a missing tool fails
//! the test; otherwise the test prints why it skipped. The screenshot goes to
//! `$GLINT_DASHBOARD_SCREENSHOT`, else `target/dashboard.png`.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::time::{Duration, Instant};

use glint::camera::sim::{SimCamera, SimCameraParams};
use glint::config::Config;
use glint::parts::by_name;
use glint::server::daemon::serve_with_parts;
use glint::server::sled_repo::SledRepository;
use glint::store::{Store, StoreConfig};

use crate::support::repo_root;

/// Bearer token of the test server (the config needs at least 32 characters).
const TOKEN: &str = "dashboard-browser-test-token-0123456789";
/// Part the simulated camera drops.
const SIM_PART: &str = "zigzag";
/// Interval between simulated frames: fast enough that the page sees fresh frames.
const SIM_FRAME_INTERVAL: Duration = Duration::from_millis(500);
/// Longest wait for one browser step (page load, first frame, capture), ms.
const STEP_TIMEOUT_MS: u64 = 90_000;
/// Longest wait for the server's first frame before the browser starts.
const FIRST_FRAME_TIMEOUT: Duration = Duration::from_secs(120);
/// The sim camera's height above the tote floor (the one template distance covers it).
const CAMERA_HEIGHT_M: f64 = 0.6;
/// Parts the simulated camera drops (few: reasoning stays quick).
const SIM_INSTANCES: std::ops::RangeInclusive<usize> = 3..=4;
/// `[reason]`: templates at one distance near the camera height, coarse views, short CEM.
const REASON_TOML: &str = "template_subdivisions = 2\ntemplate_in_plane_step_deg = 30.0\n\
    template_distances_m = [0.57]\nouter_iterations = 2\ncem_iterations = 3\nsamples = 30\n";
/// `[pick]`: limits loose enough that the sim tote has a next pick for the button.
const PICK_TOML: &str =
    "min_visible_fraction = 0.3\nmax_rotation_sigma_rad = 3.0\nmax_translation_sigma_m = 0.1\n";
/// Chromium used unless `GLINT_CHROMIUM` names another.
const DEFAULT_CHROMIUM: &str = "/usr/bin/chromium";

/// Whether a missing browser tool must fail the test rather than skip it.
fn browser_required() -> bool {
    ["GLINT_REQUIRE_BROWSER", "CI"]
        .iter()
        .any(|k| std::env::var_os(k).is_some_and(|v| !v.is_empty() && v != "0" && v != "false"))
}

/// What the browser run needs, or why it cannot run here.
struct BrowserTools {
    node: PathBuf,
    chromium: PathBuf,
    script_dir: PathBuf,
}

fn find_tools() -> Result<BrowserTools, String> {
    let node = PathBuf::from(std::env::var_os("GLINT_NODE").unwrap_or_else(|| "node".into()));
    match Command::new(&node).arg("--version").output() {
        Ok(o) if o.status.success() => {}
        _ => return Err(format!("`{}` (Node.js) does not run", node.display())),
    }
    let chromium = std::env::var_os("GLINT_CHROMIUM")
        .map_or_else(|| PathBuf::from(DEFAULT_CHROMIUM), PathBuf::from);
    if !chromium.is_file() {
        return Err(format!("no Chromium at {} (apt-get install chromium)", chromium.display()));
    }
    let script_dir = repo_root().join("tests/browser");
    if !script_dir.join("node_modules/playwright-core/package.json").is_file() {
        return Err(format!(
            "playwright-core is not installed: run `npm ci` in {}",
            script_dir.display()
        ));
    }
    Ok(BrowserTools { node, chromium, script_dir })
}

fn screenshot_path() -> PathBuf {
    std::env::var_os("GLINT_DASHBOARD_SCREENSHOT").map_or_else(
        || {
            let target = std::env::var_os("CARGO_TARGET_DIR")
                .map_or_else(|| repo_root().join("target"), PathBuf::from);
            target.join("dashboard.png")
        },
        PathBuf::from,
    )
}

/// Polls `GET /api/v1/live/rgb.png` until the server has a frame (the debug-build simulator
/// needs a moment for its first tote).
fn wait_for_first_frame(addr: std::net::SocketAddr) {
    use std::io::{Read, Write};
    let start = Instant::now();
    loop {
        let mut s = std::net::TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
        write!(s, "GET /api/v1/live/rgb.png HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
            .unwrap();
        let mut head = [0u8; 12];
        s.read_exact(&mut head).unwrap();
        if &head[9..12] == b"200" {
            return;
        }
        assert!(
            start.elapsed() < FIRST_FRAME_TIMEOUT,
            "no live frame after {FIRST_FRAME_TIMEOUT:?}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn run_browser(tools: &BrowserTools, url: &str, screenshot: &Path) -> std::process::Output {
    Command::new(&tools.node)
        .current_dir(&tools.script_dir)
        .arg("dashboard.mjs")
        .args(["--url", url, "--token", TOKEN])
        .arg("--screenshot")
        .arg(screenshot)
        .arg("--chromium")
        .arg(&tools.chromium)
        .args(["--timeout-ms", &STEP_TIMEOUT_MS.to_string()])
        .output()
        .unwrap()
}

#[test]
fn e2e_dashboard_in_headless_chromium() {
    let tools = match find_tools() {
        Ok(t) => t,
        Err(why) if browser_required() => {
            panic!("the dashboard browser test cannot run: {why} (GLINT_REQUIRE_BROWSER/CI is set)")
        }
        Err(why) => {
            eprintln!(
                "SKIPPED e2e_dashboard_in_headless_chromium: {why}; `bash .ci/run` installs it"
            );
            return;
        }
    };
    let store_dir = tempfile::tempdir().unwrap();
    let cache_dir = tempfile::tempdir().unwrap();
    let config = Config::from_toml_str(&format!(
        "[server]\nauth_token = \"{TOKEN}\"\ndrain_timeout_s = 2.0\n[pick]\n{PICK_TOML}\
         [reason]\n{REASON_TOML}template_cache_dir = \"{}\"\n",
        cache_dir.path().display()
    ))
    .unwrap();
    let store = Store::open(store_dir.path(), &StoreConfig::default()).unwrap();
    let repo = Arc::new(SledRepository::new(store));
    let part = by_name(SIM_PART).unwrap();
    let mut params =
        SimCameraParams { frame_interval: SIM_FRAME_INTERVAL, ..SimCameraParams::default() };
    params.scene.drop.instance_count_min = *SIM_INSTANCES.start();
    params.scene.drop.instance_count_max = *SIM_INSTANCES.end();
    params.scene.camera.height_min_m = CAMERA_HEIGHT_M;
    params.scene.camera.height_max_m = CAMERA_HEIGHT_M;
    let camera = Box::new(SimCamera::new(part.mesh.clone(), SIM_PART, params));

    let rt = tokio::runtime::Runtime::new().unwrap();
    let listener = rt.block_on(tokio::net::TcpListener::bind("127.0.0.1:0")).unwrap();
    let addr = listener.local_addr().unwrap();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server = rt.spawn(async move {
        serve_with_parts(listener, &config, camera, vec![part], repo, async move {
            let _ = stop_rx.await;
        })
        .await
    });
    wait_for_first_frame(addr);

    let screenshot = screenshot_path();
    if let Some(dir) = screenshot.parent() {
        std::fs::create_dir_all(dir).unwrap();
    }
    let started = Instant::now();
    let out = run_browser(&tools, &format!("http://{addr}/"), &screenshot);
    let took = started.elapsed();
    let _ = stop_tx.send(());
    rt.block_on(server).unwrap().unwrap();

    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprintln!("{stdout}{stderr}browser run took {took:?}; screenshot {}", screenshot.display());
    assert!(out.status.success(), "dashboard check failed ({}):\n{stdout}\n{stderr}", out.status);
    assert!(stdout.contains("dashboard ok"), "the script did not report success:\n{stdout}");
    assert!(screenshot.is_file(), "no screenshot at {}", screenshot.display());
}
