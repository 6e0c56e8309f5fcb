//! `glint serve`: the appliance daemon (DESIGN.md §7) with the sim, replay or RealSense camera.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Context;

use glint::camera::replay::{ReplayCamera, ReplayConfig};
use glint::camera::sim::{SimCamera, SimCameraParams};
use glint::camera::Camera;
use glint::config::Config;
use glint::linemod::templates::TemplateSetParams;
use glint::parts::by_name;
use glint::parts::Part;
use glint::server::daemon::{bind, serve_with_parts, shutdown_signal, LISTEN_CONFIG_KEY};
use glint::server::sled_repo::SledRepository;
use glint::store::Store;

/// Default part of the simulated camera.
const DEFAULT_SIM_PART: &str = "zigzag";
/// Split a replay camera reads by default.
const DEFAULT_REPLAY_SPLIT: &str = "test";
/// Listen address without `--config` (local try-out: loopback only).
const LOCAL_LISTEN: &str = "127.0.0.1:8080";
/// Scene store folder without `--config` (relative to the working directory).
const LOCAL_STORE_DIR: &str = "glint-store";
/// Random bytes in the one-off token of a local run (hex-encoded: 64 characters).
const LOCAL_TOKEN_BYTES: usize = 32;
/// Where the listen address of a run without `--config` comes from (for a bind error).
const LOCAL_LISTEN_ORIGIN: &str = "the default of a run without --config; pass --config with \
server.listen to choose another";

/// The configuration of a run without `--config`: documented defaults, loopback only, and a
/// one-off bearer token drawn from the OS entropy source (a secret, so deliberately not from
/// a seeded RNG), printed so the operator can capture and pick from the dashboard.
fn local_config() -> anyhow::Result<Config> {
    use rand::Rng;
    let mut rng = rand::rng();
    let token: String =
        (0..LOCAL_TOKEN_BYTES).map(|_| format!("{:02x}", rng.random::<u8>())).collect();
    let text = format!(
        "[server]\nlisten = \"{LOCAL_LISTEN}\"\nauth_token = \"{token}\"\n\
         [store]\npath = \"{LOCAL_STORE_DIR}\"\n"
    );
    Config::from_toml_str(&text).context("building the local configuration")
}

/// Parses `--camera sim[:PART] | replay:DIR | realsense[:SERIAL]`, with the parts it shows
/// (the sim camera's part; none for the others, which the reasoning worker then skips). The
/// sim camera watches the cell `[capture] sim_layout`; unless `[reason]
/// template_distances_m` is set, the templates are fitted to that cell's working distances
/// (a pile is framed nearer than the default templates' 0.45–0.95 m).
fn camera_from_spec(
    spec: &str,
    config: &mut Config,
) -> anyhow::Result<(Box<dyn Camera>, Vec<Part>)> {
    let (kind, arg) = spec.split_once(':').map_or((spec, None), |(k, a)| (k, Some(a)));
    match kind {
        "sim" => {
            let name = arg.unwrap_or(DEFAULT_SIM_PART);
            let part = by_name(name)?;
            let layout = config.capture.sim_layout;
            let params = SimCameraParams::cell(layout, part.diameter_m());
            if !config.reason.template_distances_configured {
                let (near_m, far_m) = params.working_distances_m(layout, part.diameter_m());
                config.reason.templates.distances_m =
                    TemplateSetParams::distances_covering(near_m, far_m);
            }
            tracing::info!(
                "sim camera: {} cell of {name}, template distances {:?} m",
                layout.name(),
                config.reason.templates.distances_m
            );
            let camera = SimCamera::new(part.mesh.clone(), name, params);
            Ok((Box::new(camera), vec![part]))
        }
        "replay" => {
            let dir = arg.context("replay needs a BOP folder: --camera replay:DIR")?;
            let config = ReplayConfig { looping: true, ..ReplayConfig::new(DEFAULT_REPLAY_SPLIT) };
            Ok((Box::new(ReplayCamera::new(PathBuf::from(dir), config)), Vec::new()))
        }
        "realsense" => Ok((realsense_camera(arg.filter(|s| !s.is_empty()))?, Vec::new())),
        other => anyhow::bail!(
            "unknown camera `{other}`: use sim[:PART], replay:DIR or realsense[:SERIAL]"
        ),
    }
}

/// `realsense[:SERIAL]`: finds the camera now (so that a missing one is a clear error at
/// startup, naming the VID/PIDs, the sysfs and /dev nodes seen and what to check), then
/// hands a [`RealSenseCamera`] over V4L2 to the daemon, which opens and streams it and
/// reconnects with backoff after an unplug.
#[cfg(all(feature = "realsense", target_os = "linux"))]
fn realsense_camera(serial: Option<&str>) -> anyhow::Result<Box<dyn Camera>> {
    use glint::camera::realsense::usb::{find_cameras, RusbEnumerator, SearchRoots};
    use glint::camera::realsense::{RealSenseCamera, RealSenseConfig, V4l2Config, V4l2Transport};

    let roots = SearchRoots::default();
    let found = find_cameras(&roots, &RusbEnumerator, serial)?;
    if found.cameras.is_empty() {
        anyhow::bail!("{}", found.report.explain());
    }
    let config = V4l2Config { roots, serial: serial.map(str::to_owned), ..V4l2Config::default() };
    let transport = V4l2Transport::new(config);
    Ok(Box::new(RealSenseCamera::new(transport, RealSenseConfig::default())))
}

/// Without the `realsense` feature (or off Linux) there is no V4L2 backend.
#[cfg(not(all(feature = "realsense", target_os = "linux")))]
fn realsense_camera(_serial: Option<&str>) -> anyhow::Result<Box<dyn Camera>> {
    anyhow::bail!(
        "this glint was built without the `realsense` feature (V4L2 + libusb backend, Linux \
         only); rebuild on Linux with `cargo build --release --features realsense` (needs libclang-dev for the V4L2 bindings), or use --camera sim or replay:DIR"
    )
}

/// `glint serve`: binds the listen address first (a port in use is the first and only
/// message, naming `server.listen`), opens the store (a store in use names the other glint),
/// starts the camera, then serves until SIGTERM. Shutdown is bounded: blocking work stuck on
/// a failing disk is abandoned after `store.flush_timeout_s`, and so is the store's final
/// flush, which then says what may not be on disk.
pub fn serve(
    config_path: Option<&Path>,
    camera_spec: &str,
    store_override: Option<&Path>,
) -> anyhow::Result<()> {
    let local = config_path.is_none();
    let mut config = match config_path {
        Some(path) => Config::load(path)?,
        None => local_config()?,
    };
    if let Some(dir) = store_override {
        config.store.path = dir.to_path_buf();
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    let origin = if local { LOCAL_LISTEN_ORIGIN } else { LISTEN_CONFIG_KEY };
    let listener = runtime.block_on(bind(config.server.listen, origin))?;
    let store = Store::open(&config.store.path, &config.store.store_settings())
        .with_context(|| format!("opening the scene store at {}", config.store.path.display()))?;
    let (camera, parts) = camera_from_spec(camera_spec, &mut config)?;
    if parts.is_empty() {
        tracing::warn!("camera {camera_spec}: no known part, so scenes are stored but not posed");
    }
    if local {
        println!(
            "no --config: local run on http://{LOCAL_LISTEN}/, bearer token for capture and \
             pick: {}",
            config.server.auth_token
        );
    }
    tracing::info!("glint {} starting: camera {camera_spec}", env!("CARGO_PKG_VERSION"));
    let repo = Arc::new(SledRepository::new(store.clone()));
    let served = runtime.block_on(serve_with_parts(
        listener,
        &config,
        camera,
        parts,
        repo,
        shutdown_signal(),
    ));
    // Requests stuck in the store (a full or failing disk) do not hold the exit up.
    runtime.shutdown_timeout(config.store.flush_timeout);
    let closed = store.close(config.store.flush_timeout);
    served?;
    closed.context("closing the scene store")?;
    tracing::info!("store closed");
    Ok(())
}
