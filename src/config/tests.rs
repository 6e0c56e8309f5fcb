use super::*;

const TOKEN: &str = "9f2c4e7a1b8d3f60c5a2e9b47d1f0c8e";

#[test]
fn defaults_fill_in() {
    let c = Config::from_toml_str(&format!("[server]\nauth_token = \"{TOKEN}\"\n")).unwrap();
    assert_eq!(c.server.listen, DEFAULT_LISTEN.parse().unwrap());
    assert_eq!(c.server.body_limit_bytes, DEFAULT_BODY_LIMIT_BYTES);
    assert_eq!(c.capture.frame_queue, DEFAULT_FRAME_QUEUE);
    assert_eq!(c.store.path, PathBuf::from(DEFAULT_STORE_PATH));
}

#[test]
fn bad_values_name_their_key() {
    let cases = [
        ("", "server.auth_token"),
        ("[server]\nauth_token = \"short\"", "server.auth_token"),
        (
            &format!("[server]\nauth_token = \"{TOKEN}\"\nlisten = \"nope\"") as &str,
            "server.listen",
        ),
        (
            &format!("[server]\nauth_token = \"{TOKEN}\"\ndrain_timeout_s = -1.0"),
            "server.drain_timeout_s",
        ),
        (
            &format!("[server]\nauth_token = \"{TOKEN}\"\n[capture]\nframe_queue = 0"),
            "capture.frame_queue",
        ),
    ];
    for (text, key) in cases {
        match Config::from_toml_str(text) {
            Err(ConfigError::Invalid { key: k, .. }) => assert_eq!(k, key, "{text}"),
            other => panic!("{text}: {other:?}"),
        }
    }
}

#[test]
fn placeholder_and_weak_tokens_are_refused() {
    for bad in [
        EXAMPLE_TOKEN_PLACEHOLDER,
        "please-replace-me-with-a-secret-value-0123",
        "00000000000000000000000000000000",
        "0123456789abcdef0123456789abcdef",
        "abababababababababababababababab",
        "short",
    ] {
        match check_token(bad) {
            Err(ConfigError::Invalid { key: "server.auth_token", problem }) => {
                assert!(problem.contains("openssl rand -hex 32"), "{problem}");
            }
            other => panic!("{bad}: {other:?}"),
        }
    }
    check_token(TOKEN).unwrap();
}

#[test]
fn pick_transforms_are_validated() {
    let base = format!("[server]\nauth_token = \"{TOKEN}\"\n");
    let c = Config::from_toml_str(&base).unwrap();
    assert_eq!(c.pick.policy.base_t_cam, Isometry3::identity());
    assert_eq!(c.pick.policy.obj_t_grasp(7), Isometry3::identity());
    let ok = format!(
        "{base}[pick]\nbase_t_cam = {{ r = [0, -1, 0, 1, 0, 0, 0, 0, 1], t_m = [0.5, 0, 0.8] }}\n\
         [[pick.part]]\nobj_id = 3\nobj_t_grasp = {{ t_m = [0, 0, 0.01] }}\n"
    );
    let c = Config::from_toml_str(&ok).unwrap();
    let p = c.pick.policy.base_t_cam * nalgebra::Point3::new(1.0, 0.0, 0.0);
    assert!((p - nalgebra::Point3::new(0.5, 1.0, 0.8)).norm() < 1e-12, "{p}");
    assert_eq!(c.pick.policy.obj_t_grasp(3).translation.vector.z, 0.01);
    for (pick, key) in [
        ("base_t_cam = { r = [1, 0, 0, 0, 2, 0, 0, 0, 1] }", "pick.base_t_cam"),
        ("base_t_cam = { r = [-1, 0, 0, 0, 1, 0, 0, 0, 1] }", "pick.base_t_cam"),
        ("base_t_cam = { t_m = [500.0, 0, 800.0] }", "pick.base_t_cam"),
        ("base_t_cam = { t_m = [nan, 0, 0] }", "pick.base_t_cam"),
        ("obj_t_grasp = { t_m = [0, 0, 2.0] }", "pick.obj_t_grasp"),
        ("min_score = 1.5", "pick.min_score"),
        ("approach_distance_m = 0.0", "pick.approach_distance_m"),
        ("frame_timeout_ms = 15000", "pick.frame_timeout_ms"),
    ] {
        match Config::from_toml_str(&format!("{base}[pick]\n{pick}\n")) {
            Err(ConfigError::Invalid { key: k, .. }) => assert_eq!(k, key, "{pick}"),
            other => panic!("{pick}: {other:?}"),
        }
    }
}

/// Issue #16 items 4 and 6: connection limits and retention are config keys, checked.
#[test]
fn connection_limits_and_retention_are_configurable() {
    let base = format!("[server]\nauth_token = \"{TOKEN}\"\n");
    let c = Config::from_toml_str(&base).unwrap();
    assert_eq!(c.server.max_connections, DEFAULT_MAX_CONNECTIONS);
    assert_eq!(
        c.server.header_read_timeout,
        Duration::from_secs_f64(DEFAULT_HEADER_READ_TIMEOUT_S)
    );
    assert_eq!((c.store.max_scenes, c.store.max_bytes), (None, None));
    assert_eq!(c.store.min_free_bytes, crate::store::DEFAULT_MIN_FREE_BYTES);
    let text = format!(
        "{base}max_connections = 10\nidle_timeout_s = 5.0\n[store]\nmax_scenes = 100\n\
         max_bytes = 1000000\nmin_free_bytes = 5\nballast_bytes = 0\n"
    );
    let c = Config::from_toml_str(&text).unwrap();
    assert_eq!((c.server.max_connections, c.server.idle_timeout), (10, Duration::from_secs(5)));
    let s = c.store.store_settings();
    assert_eq!(
        (s.max_scenes, s.max_bytes, s.min_free_bytes, s.ballast_bytes),
        (Some(100), Some(1_000_000), 5, 0)
    );
    for (server, tables, key) in [
        ("max_connections = 0", "", "server.max_connections"),
        ("max_request_headers = 101", "", "server.max_request_headers"),
        ("max_uri_bytes = 20000", "", "server.max_uri_bytes"),
        ("header_read_timeout_s = 0.0", "", "server.header_read_timeout_s"),
        ("", "[store]\nmax_scenes = 0", "store.max_scenes"),
        ("", "[store]\nmax_bytes = 0", "store.max_bytes"),
        ("", "[store]\nflush_timeout_s = -1.0", "store.flush_timeout_s"),
        ("", "[capture]\nframe_timeout_ms = 20000", "pick.frame_timeout_ms"),
    ] {
        let text = format!("{base}{server}\n{tables}\n");
        match Config::from_toml_str(&text) {
            Err(ConfigError::Invalid { key: k, .. }) => assert_eq!(k, key, "{text}"),
            other => panic!("{text}: {other:?}"),
        }
    }
}

#[test]
fn unknown_keys_and_types_are_parse_errors() {
    let e = Config::from_toml_str(&format!("[server]\nauth_token = \"{TOKEN}\"\nlsten = 1"));
    assert!(matches!(e, Err(ConfigError::Parse { .. })), "{e:?}");
    let e =
        Config::from_toml_str(&format!("[server]\nauth_token = \"{TOKEN}\"\nevent_buffer = \"x\""));
    assert!(matches!(e, Err(ConfigError::Parse { .. })), "{e:?}");
}

#[test]
fn reason_and_pick_geometry_keys_validate() {
    let base = format!("[server]\nauth_token = \"{TOKEN}\"\n");
    let c = Config::from_toml_str(&base).unwrap();
    assert_eq!(c.reason, ReasonConfig::default());
    assert_eq!(c.reason.queue, DEFAULT_REASON_QUEUE);
    assert!(c.pick.policy.bin_box.is_none());
    let c = Config::from_toml_str(&format!(
        "{base}[reason]\nqueue = 2\ntemplate_subdivisions = 1\ntemplate_in_plane_step_deg = 30.0\n\
         template_distances_m = [0.57]\nsamples = 20\n\
         metric_model = \"models/metric/metric_fp32.onnx\"\nmetric_threads = 2\n\
         [pick]\nbin_box = {{ min_m = [-0.2, -0.1, 0.0], max_m = [0.2, 0.1, 0.15] }}\n\
         gripper = {{ radius_m = 0.02 }}\nmax_approach_tilt_deg = 30.0\n"
    ))
    .unwrap();
    assert_eq!(c.reason.queue, 2);
    assert_eq!(c.reason.templates.subdivisions, 1);
    assert_eq!(c.reason.templates.distances_m, vec![0.57]);
    assert_eq!((c.reason.mopr.samples, c.reason.mopr.hypothesis_pool), (20, 20));
    let metric = c.reason.metric.as_ref().unwrap();
    assert_eq!(metric.model, std::path::PathBuf::from("models/metric/metric_fp32.onnx"));
    assert_eq!((metric.runtime.threads, metric.runtime.library.as_ref()), (2, None));
    assert_eq!(c.pick.policy.bin_box.map(|b| b.max_m[2]), Some(0.15));
    assert_eq!(c.pick.policy.gripper.radius_m, 0.02);
    assert!((c.pick.policy.max_approach_tilt_rad - 30f64.to_radians()).abs() < 1e-12);
    for (bad, key) in [
        ("[reason]\nqueue = 3\n", "reason.queue"),
        ("[reason]\nqueue = 0\n", "reason.queue"),
        ("[reason]\ntemplate_distances_m = []\n", "reason.template_distances_m"),
        ("[reason]\nsamples = 0\n", "reason.samples"),
        ("[reason]\nmetric_threads = 2\n", "reason.metric_model"),
        ("[reason]\nmetric_model = \"m.onnx\"\nmetric_threads = 0\n", "reason.metric_threads"),
        (
            "[pick]\nbin_box = { min_m = [0.2, 0.0, 0.0], max_m = [0.1, 0.1, 0.1] }\n",
            "pick.bin_box",
        ),
        ("[pick]\ngripper = { length_m = -1.0 }\n", "pick.gripper.length_m"),
    ] {
        match Config::from_toml_str(&format!("{base}{bad}")) {
            Err(ConfigError::Invalid { key: k, .. }) => assert_eq!(k, key, "{bad}"),
            other => panic!("{bad}: {other:?}"),
        }
    }
}

/// Issue #17 item 6: where the masks come from, the segmenter's model and session.
#[test]
fn mask_source_and_segmenter_keys_validate() {
    let base = format!("[server]\nauth_token = \"{TOKEN}\"\n");
    let c = Config::from_toml_str(&base).unwrap();
    assert_eq!(c.reason.segment.mode, MaskMode::Auto);
    assert!(c.reason.segment.model.ends_with("models/segment/segment_fp32.onnx"));
    assert_eq!(c.reason.segment.runtime.threads, crate::segment::model::DEFAULT_SEGMENT_THREADS);
    let c = Config::from_toml_str(&format!(
        "{base}[reason]\nmasks = \"model\"\nsegment_model = \"s.onnx\"\nsegment_threads = 1\n\
         metric_model = \"m.onnx\"\nmetric_ort_library = \"/lib/ort.so\"\n"
    ))
    .unwrap();
    let s = &c.reason.segment;
    assert_eq!(
        (s.mode, s.model.as_path(), s.runtime.threads),
        (MaskMode::Model, "s.onnx".as_ref(), 1)
    );
    // The segmenter shares the metric's runtime library unless it names its own.
    assert_eq!(s.runtime.library.as_deref(), Some(std::path::Path::new("/lib/ort.so")));
    assert_eq!(c.reason.priority, ReasoningPriority::Idle);
    let c = Config::from_toml_str(&format!("{base}[reason]\npriority = \"nice\"\n")).unwrap();
    assert_eq!(c.reason.priority, ReasoningPriority::Nice);
    for (bad, what) in [
        ("[reason]\npriority = \"realtime\"\n", "priority"),
        ("[reason]\nmasks = \"sam\"\n", "masks"),
        ("[reason]\nsegment_threads = 0\n", "reason.segment_threads"),
    ] {
        let e = Config::from_toml_str(&format!("{base}{bad}")).unwrap_err().to_string();
        assert!(e.contains(what), "{bad}: {e}");
    }
}

/// Issue 15 items 7 and 8: the sim camera's cell and the stored frames' compression, with
/// their defaults (pile, fast) and named parse errors for bad values.
#[test]
fn sim_layout_and_frame_compression_are_configurable() {
    use crate::sim::cell::CellLayout;
    use crate::store::FrameCompression;
    let base = format!("[server]\nauth_token = \"{TOKEN}\"\n");
    let c = Config::from_toml_str(&base).unwrap();
    assert_eq!(c.capture.sim_layout, CellLayout::Pile);
    assert_eq!(c.store.store_settings().frame_compression, FrameCompression::Fast);
    assert!(!c.reason.template_distances_configured);
    let text = format!(
        "{base}[capture]\nsim_layout = \"sparse\"\n[store]\nframe_compression = \"balanced\"\n\
         [reason]\ntemplate_distances_m = [0.5]\n"
    );
    let c = Config::from_toml_str(&text).unwrap();
    assert_eq!(c.capture.sim_layout, CellLayout::Sparse);
    assert_eq!(c.store.store_settings().frame_compression, FrameCompression::Balanced);
    assert!(c.reason.template_distances_configured);
    for bad in ["[capture]\nsim_layout = \"heap\"", "[store]\nframe_compression = \"zstd\""] {
        match Config::from_toml_str(&format!("{base}{bad}\n")) {
            Err(ConfigError::Parse { .. }) => {}
            other => panic!("{bad}: {other:?}"),
        }
    }
}
