//! The parsers the daemon and the CLI expose to outside bytes, each with a seed corpus of
//! valid inputs (the test fixtures and what glint itself writes). A target's run must
//! return (any `Result` is fine) without panicking and without allocating far beyond its
//! input (checked by the harness).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::body::Body;
use axum::http::{Method, Request};
use glint::camera::Frame;
use glint::config::Config;
use glint::eval::results_csv::{parse_results_csv, BOP_RESULTS_HEADER};
use glint::geometry::mesh_io::{obj_bytes, ply_bytes, read_obj, read_ply, read_stl, stl_bytes};
use glint::geometry::mesh_io::{PlyFormat, StlFormat};
use glint::server::gate::{split_requests, ConnLimits};
use glint::server::picks::{CameraControl, CameraControlError, CameraPick, PickCapture};
use glint::server::{app, AppState, FrameCapture, HttpSettings, LiveView, MemoryRepository};
use glint::server::{PickWiring, SceneRepository};
use tower_service::Service;

/// One target's runner: called once per input.
pub type Fuzzer = Box<dyn FnMut(&[u8])>;

/// A fuzz target.
pub struct Target {
    /// Its name on the command line.
    pub name: &'static str,
    /// What it parses.
    pub what: &'static str,
    /// Valid inputs to mutate.
    pub corpus: fn() -> Vec<Vec<u8>>,
    /// A runner: called once per input.
    pub make: fn() -> Result<Fuzzer, String>,
}

/// The mesh every mesh seed is made of: a library part.
fn part_mesh() -> Option<glint::geometry::mesh::TriMesh> {
    glint::parts::by_name("zigzag").ok().map(|p| p.mesh)
}

fn mesh_corpus(fixtures: &[&[u8]], written: &[Vec<u8>]) -> Vec<Vec<u8>> {
    fixtures.iter().map(|b| b.to_vec()).chain(written.iter().cloned()).collect()
}

fn ply_corpus() -> Vec<Vec<u8>> {
    let written = part_mesh()
        .map(|m| {
            [PlyFormat::Ascii, PlyFormat::BinaryLittleEndian, PlyFormat::BinaryBigEndian]
                .map(|f| ply_bytes(&m, f))
                .to_vec()
        })
        .unwrap_or_default();
    mesh_corpus(
        &[
            include_bytes!("../../../tests/data/mesh_io/cube_quads_ascii.ply"),
            include_bytes!("../../../tests/data/mesh_io/tetra_binary_le.ply"),
            include_bytes!("../../../tests/data/mesh_io/tetra_binary_be.ply"),
            include_bytes!("../../../tests/data/mesh_io/bad_absurd_count.ply"),
            include_bytes!("../../../tests/data/mesh_io/bad_absurd_list.ply"),
        ],
        &written,
    )
}

fn obj_corpus() -> Vec<Vec<u8>> {
    let written = part_mesh().map(|m| vec![obj_bytes(&m)]).unwrap_or_default();
    mesh_corpus(&[include_bytes!("../../../tests/data/mesh_io/lprism.obj")], &written)
}

fn stl_corpus() -> Vec<Vec<u8>> {
    let written = part_mesh()
        .map(|m| vec![stl_bytes(&m, StlFormat::Ascii), stl_bytes(&m, StlFormat::Binary)])
        .unwrap_or_default();
    mesh_corpus(&[include_bytes!("../../../tests/data/mesh_io/tetra_ascii.stl")], &written)
}

fn strs(items: &[&str]) -> Vec<Vec<u8>> {
    items.iter().map(|s| s.as_bytes().to_vec()).collect()
}

fn bop_json_corpus() -> Vec<Vec<u8>> {
    strs(&[
        r#"{"0": {"cam_K": [600.0, 0.0, 320.0, 0.0, 600.0, 240.0, 0.0, 0.0, 1.0], "depth_scale": 0.1}}"#,
        r#"{"0": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 500], "obj_id": 1}], "1": []}"#,
        r#"{"3": [{"bbox_obj": [1, 2, 30, 40], "bbox_visib": [1, 2, 3, 4], "px_count_all": 100, "px_count_valid": 90, "px_count_visib": 50, "visib_fract": 0.5}]}"#,
        r#"{"1": {"diameter": 52.5, "min_x": -10, "min_y": -10, "min_z": -5, "size_x": 20, "size_y": 20, "size_z": 10, "symmetries_discrete": [[-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]], "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}}"#,
    ])
}

/// Runs the four BOP JSON readers on a file holding the input (they take paths).
fn bop_json() -> Result<Fuzzer, String> {
    let path: PathBuf =
        std::env::temp_dir().join(format!("glint-fuzz-{}-bop.json", std::process::id()));
    Ok(Box::new(move |input| {
        if std::fs::write(&path, input).is_err() {
            return;
        }
        let _ = glint::bop::scene::read_scene_camera(&path);
        let _ = glint::bop::scene::read_scene_gt(&path);
        let _ = glint::bop::scene::read_scene_gt_info(&path);
        let _ = glint::geometry::models_info::read_models_info(&path);
    }))
}

fn csv_corpus() -> Vec<Vec<u8>> {
    let row = "1,0,3,0.92,1 0 0 0 1 0 0 0 1,10.5 -3.25 600,0.5";
    vec![
        format!("{BOP_RESULTS_HEADER}\n{row}\n{row}\n").into_bytes(),
        format!("{BOP_RESULTS_HEADER}\r\n2,7,1,1.0,0 -1 0 1 0 0 0 0 1,0 0 0,-1\r\n").into_bytes(),
    ]
}

fn config_corpus() -> Vec<Vec<u8>> {
    let example = include_str!("../../../systemd/glint.example.toml")
        .replace(glint::config::EXAMPLE_TOKEN_PLACEHOLDER, "9f2c4e7a1b8d3f60c5a2e9b47d1f0c8e");
    strs(&[
        &example,
        "[server]\nauth_token = \"9f2c4e7a1b8d3f60c5a2e9b47d1f0c8e\"\n[store]\nmax_scenes = 5\n",
        "[pick]\nbase_t_cam = { r = [0, -1, 0, 1, 0, 0, 0, 0, 1], t_m = [0.5, 0, 0.8] }\n[[pick.part]]\nobj_id = 3\nobj_t_grasp = { t_m = [0, 0, 0.01] }\n",
    ])
}

/// Frame seeds: a 4-byte header (width, height as u16 LE) and the pixel bytes.
#[cfg(all(feature = "realsense", target_os = "linux"))]
fn frame_corpus() -> Vec<Vec<u8>> {
    [(4u16, 2u16), (16, 12), (2, 1)]
        .iter()
        .map(|&(w, h)| {
            let mut b = Vec::new();
            b.extend_from_slice(&w.to_le_bytes());
            b.extend_from_slice(&h.to_le_bytes());
            b.extend((0..usize::from(w) * usize::from(h) * 2).map(|i| (i * 37) as u8));
            b
        })
        .collect()
}

/// Decodes the input as a Z16 depth and a YUYV / UYVY colour frame of the header's size.
#[cfg(all(feature = "realsense", target_os = "linux"))]
fn frames() -> Result<Fuzzer, String> {
    use glint::camera::realsense::formats::{depth_m_from_z16, rgb_from_color, FourCc};
    let (mut depth, mut rgb) = (Vec::new(), Vec::new());
    Ok(Box::new(move |input| {
        let Some((head, data)) = input.split_at_checked(4) else { return };
        let w = u32::from(u16::from_le_bytes([head[0], head[1]]));
        let h = u32::from(u16::from_le_bytes([head[2], head[3]]));
        let _ = depth_m_from_z16(data, w, h, 0.001, &mut depth);
        for f in [FourCc::YUYV, FourCc::UYVY, FourCc::Z16] {
            let _ = rgb_from_color(f, data, w, h, &mut rgb);
        }
    }))
}

#[cfg(all(feature = "realsense", target_os = "linux"))]
fn metadata_corpus() -> Vec<Vec<u8>> {
    use glint::camera::realsense::metadata::{encode_d4xx_metadata, CaptureTiming};
    let timing = CaptureTiming {
        version: 1,
        flags: 0xff,
        frame_counter: 42,
        sensor_timestamp: 1_000_000,
        readout_time: 100,
        exposure_time: 8000,
        frame_interval: 33_333,
        pipe_latency: 10,
    };
    vec![encode_d4xx_metadata(123_456_789, 1_000_500, &timing), encode_d4xx_metadata(0, 0, &timing)]
}

#[cfg(all(feature = "realsense", target_os = "linux"))]
fn metadata() -> Result<Fuzzer, String> {
    Ok(Box::new(|input| {
        let _ = glint::camera::realsense::metadata::parse_metadata(input);
    }))
}

#[cfg(all(feature = "realsense", target_os = "linux"))]
fn calibration_corpus() -> Vec<Vec<u8>> {
    vec![
        include_bytes!("../../../tests/data/camera/d415_coefficients_table.bin").to_vec(),
        include_bytes!("../../../tests/data/camera/d415_rgb_calibration_table.bin").to_vec(),
    ]
}

#[cfg(all(feature = "realsense", target_os = "linux"))]
fn calibration() -> Result<Fuzzer, String> {
    use glint::camera::realsense::calibration::{
        CoefficientsTable, RgbCalibrationTable, TableHeader,
    };
    Ok(Box::new(|input| {
        let _ = TableHeader::parse(input);
        let _ = CoefficientsTable::parse(input);
        let _ = RgbCalibrationTable::parse(input);
    }))
}

fn http_framing_corpus() -> Vec<Vec<u8>> {
    strs(&[
        "GET /api/v1/scenes?offset=0&limit=10 HTTP/1.1\r\nHost: glint\r\nAccept: */*\r\n\r\n",
        "POST /api/v1/picks HTTP/1.1\r\nHost: x\r\nContent-Length: 28\r\nAuthorization: Bearer t\r\n\r\n{\"scene_id\":1,\"instance\":0}\nGET / HTTP/1.0\r\n\r\n",
        "POST /api/v1/capture HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n5;ext=1\r\n{\"a\":\r\n2\r\n1}\r\n0\r\nTrailer: x\r\n\r\n",
        "\r\nDELETE /api/v1/scenes/3 HTTP/1.1\r\nAuthorization: bearer abc\r\n\r\n",
    ])
}

/// Limits of the framing target (the daemon's defaults).
const FRAMING_LIMITS: ConnLimits = ConnLimits {
    header_read_timeout: Duration::from_secs(10),
    idle_timeout: Duration::from_secs(60),
    max_head_bytes: glint::config::DEFAULT_MAX_REQUEST_HEAD_BYTES,
    max_headers: glint::config::DEFAULT_MAX_REQUEST_HEADERS,
    max_uri_bytes: glint::config::DEFAULT_MAX_URI_BYTES,
};

fn http_framing() -> Result<Fuzzer, String> {
    Ok(Box::new(|input| {
        let _ = split_requests(input, &FRAMING_LIMITS);
    }))
}

/// Bearer token of the HTTP-body target.
const TOKEN: &str = "fuzz-token-9f2c4e7a1b8d3f60c5a2e9b47d1f0c8e";

fn http_bodies_corpus() -> Vec<Vec<u8>> {
    // First byte: which request; the rest: the body, or the path and query.
    let with = |route: u8, rest: &str| {
        let mut v = vec![route];
        v.extend_from_slice(rest.as_bytes());
        v
    };
    vec![
        with(0, r#"{"note": "bin 3"}"#),
        with(0, ""),
        with(1, r#"{"scene_id": 1, "instance": 0, "success": true}"#),
        with(1, r#"{"scene_id": 1, "position_m": [0.1, -0.2, 0.7], "frame": "camera"}"#),
        with(1, r#"{"scene_id": 1, "sim_instance": 2, "success": false}"#),
        with(2, "/api/v1/scenes?offset=1&limit=2"),
        with(2, "/api/v1/scenes/1/rgb.png?max_width=16"),
        with(2, "/api/v1/scenes/1/poses/0"),
        with(2, "/api/v1/picks?limit=5"),
        with(3, "/api/v1/scenes/1"),
    ]
}

/// A camera control that observes only (the pick path without a camera thread).
struct Observer;

impl CameraControl for Observer {
    fn pick_and_capture(&self, pick: CameraPick) -> Result<PickCapture, CameraControlError> {
        if pick.request.is_some() && !pick.observe_if_unsupported {
            return Err(CameraControlError::Camera(glint::camera::CameraError::Unsupported(
                "picks".into(),
            )));
        }
        Ok(PickCapture { outcome: None, frame: Some(Frame::test_pattern(8, 6)) })
    }
}

/// Sends the input through the router: a capture or pick body, or a GET / DELETE path.
fn http_bodies() -> Result<Fuzzer, String> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| e.to_string())?;
    let repo = Arc::new(MemoryRepository::new());
    let live = Arc::new(LiveView::new());
    live.publish(Frame::test_pattern(8, 6), Instant::now());
    let slot = live.clone();
    let trigger = FrameCapture::new(
        move || slot.latest().map(|f| (*f).clone()),
        repo.clone() as Arc<dyn SceneRepository>,
    );
    let settings = HttpSettings {
        auth_token: TOKEN.into(),
        body_limit_bytes: glint::config::DEFAULT_BODY_LIMIT_BYTES,
        request_timeout: Duration::from_secs(10),
        event_buffer: 4,
    };
    let state = AppState::new(settings, repo.clone(), Arc::new(trigger), live);
    state.set_picks(PickWiring { config: Default::default(), camera: Arc::new(Observer) });
    let router = app(state);
    let mut runs = 0u64;
    Ok(Box::new(move |input| {
        let Some((&route, rest)) = input.split_first() else { return };
        let auth = format!("Bearer {TOKEN}");
        let req = match route % 4 {
            0 => Request::post("/api/v1/capture")
                .header("authorization", auth)
                .body(Body::from(rest.to_vec())),
            1 => Request::post("/api/v1/picks")
                .header("authorization", auth)
                .body(Body::from(rest.to_vec())),
            r => {
                let Ok(uri) = std::str::from_utf8(rest) else { return };
                let method = if r == 2 { Method::GET } else { Method::DELETE };
                Request::builder()
                    .method(method)
                    .uri(uri)
                    .header("authorization", auth)
                    .body(Body::empty())
            }
        };
        let Ok(req) = req else { return };
        rt.block_on(async {
            // The router is always ready: no `poll_ready` needed before `call`.
            let Ok(r) = router.clone().call(req).await;
            let _ = axum::body::to_bytes(r.into_body(), 64 << 20).await;
        });
        // Keep the repository small: every so often, a fresh start.
        runs += 1;
        if runs.is_multiple_of(256) {
            if let Ok(page) = repo.list(0, 1000) {
                for s in page.scenes {
                    let _ = repo.delete(s.id);
                }
            }
        }
    }))
}

/// Every target.
pub fn all() -> Vec<Target> {
    // Extended by the V4L2 targets only with the RealSense backend.
    #[cfg_attr(not(all(feature = "realsense", target_os = "linux")), allow(unused_mut))]
    let mut t = vec![
        Target {
            name: "ply",
            what: "PLY meshes (ASCII, binary LE/BE)",
            corpus: ply_corpus,
            make: || {
                Ok(Box::new(|i| {
                    let _ = read_ply(i, "fuzz.ply");
                }))
            },
        },
        Target {
            name: "obj",
            what: "OBJ meshes",
            corpus: obj_corpus,
            make: || {
                Ok(Box::new(|i| {
                    let _ = read_obj(i, "fuzz.obj");
                }))
            },
        },
        Target {
            name: "stl",
            what: "STL meshes (ASCII, binary)",
            corpus: stl_corpus,
            make: || {
                Ok(Box::new(|i| {
                    let _ = read_stl(i, "fuzz.stl");
                }))
            },
        },
        Target {
            name: "bop-json",
            what: "BOP scene_camera / scene_gt / scene_gt_info / models_info JSON",
            corpus: bop_json_corpus,
            make: bop_json,
        },
        Target {
            name: "results-csv",
            what: "BOP results CSV",
            corpus: csv_corpus,
            make: || {
                Ok(Box::new(|i| {
                    let _ = parse_results_csv(&String::from_utf8_lossy(i), Path::new("fuzz.csv"));
                }))
            },
        },
        Target {
            name: "config-toml",
            what: "the daemon's TOML config",
            corpus: config_corpus,
            make: || {
                Ok(Box::new(|i| {
                    let _ = Config::from_toml_str(&String::from_utf8_lossy(i));
                }))
            },
        },
        Target {
            name: "http-framing",
            what: "HTTP/1.1 request heads and body framing (the connection guard)",
            corpus: http_framing_corpus,
            make: http_framing,
        },
        Target {
            name: "http-bodies",
            what: "API request bodies, paths and queries through the router",
            corpus: http_bodies_corpus,
            make: http_bodies,
        },
    ];
    #[cfg(all(feature = "realsense", target_os = "linux"))]
    t.extend([
        Target {
            name: "v4l2-frames",
            what: "V4L2 Z16 / YUYV / UYVY frames",
            corpus: frame_corpus,
            make: frames,
        },
        Target {
            name: "v4l2-metadata",
            what: "V4L2 D4xx / UVC frame metadata",
            corpus: metadata_corpus,
            make: metadata,
        },
        Target {
            name: "calibration",
            what: "D4xx calibration tables",
            corpus: calibration_corpus,
            make: calibration,
        },
    ]);
    t
}
