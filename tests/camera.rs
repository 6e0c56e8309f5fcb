//! Camera layer: RealSense protocol on byte fixtures and published librealsense vectors,
//! sysfs discovery on a fake tree, and the whole [`RealSenseCamera`] on a fake transport
//! (calibration with correct CRCs, frames, an unplug mid-stream, a reconnect).

use std::collections::VecDeque;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use glint::camera::realsense::calibration::{
    crc32, CalibrationError, CoefficientsTable, Float3x3, RectParams, RgbCalibrationTable,
    TableHeader, COEFFICIENTS_TABLE_ID, RGB_CALIBRATION_TABLE_ID,
};
use glint::camera::realsense::discovery::{discover, D4xxProduct};
use glint::camera::realsense::formats::FourCc;
use glint::camera::realsense::hwm::{encode_xu_reply, HwmCommand, Opcode};
use glint::camera::realsense::intrinsics::{
    color_intrinsics, color_t_depth, depth_intrinsics, depth_t_color, rect_index,
};
use glint::camera::realsense::metadata::{encode_d4xx_metadata, CaptureTiming};
use glint::camera::realsense::{
    RawFrame, RealSenseCamera, RealSenseConfig, StreamKind, StreamProfile, StreamRequest,
    TransportError, UsbIdentity, UvcTransport,
};
use glint::camera::{Camera, CameraError, CameraState, DistortionModel, ReconnectPolicy};
use glint::geometry::pinhole::Intrinsics;
use nalgebra::Point3;

use crate::support::test_data;

mod sim_pick;

type TestResult<T> = Result<T, Box<dyn std::error::Error>>;

/// The Python-built calibration blobs (`tests/data/camera/make_fixtures.py`). Panics with
/// the path if missing: a fixture test must never pass without its fixture.
fn fixture(name: &str) -> Vec<u8> {
    let path = test_data().join("camera").join(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn coefficients() -> TestResult<CoefficientsTable> {
    Ok(CoefficientsTable::parse(&fixture("d415_coefficients_table.bin"))?)
}

fn rgb_table() -> TestResult<RgbCalibrationTable> {
    Ok(RgbCalibrationTable::parse(&fixture("d415_rgb_calibration_table.bin"))?)
}

// ---------------------------------------------------------------- calibration tables

#[test]
fn python_built_tables_parse_with_layout_fields() {
    let c = coefficients().unwrap();
    assert_eq!(c.header.version, 0x0201);
    assert_eq!(c.header.table_type, 25);
    assert_eq!(c.header.table_size, 560);
    assert_eq!(c.baseline_mm, -55.0741);
    assert_eq!(c.brown_model, 1);
    assert_eq!(c.intrinsic_left.at(0, 2), 0.01, "column-major float3x3");
    assert_eq!(c.rect_params[3], RectParams { fx: 421.0, fy: 421.0, ppx: 424.5, ppy: 238.2398 });
    let r = rgb_table().unwrap();
    assert_eq!((r.calib_width, r.calib_height), (1920, 1080));
    assert_eq!(r.distortion[0], TD_COEFFS[0] as f32);
    assert_eq!(r.translation_rect_mm, [-14.7, 0.1, 0.3]);
    assert_eq!(r.rotation_matrix_rect.at(1, 0), 0.0099998);
    // Encoding reproduces the Python bytes exactly (layout, header, CRC).
    assert_eq!(c.encode(), fixture("d415_coefficients_table.bin"));
    assert_eq!(r.encode(), fixture("d415_rgb_calibration_table.bin"));
}

#[test]
fn corrupt_tables_are_refused_with_reasons() {
    let good = fixture("d415_coefficients_table.bin");
    let mut flipped = good.clone();
    flipped[300] ^= 0x40;
    let stored = TableHeader::parse(&good).unwrap().crc32;
    assert_eq!(
        CoefficientsTable::parse(&flipped),
        Err(CalibrationError::CrcMismatch {
            table: "d400_coefficients_table",
            stored,
            computed: crc32(&flipped[16..]),
        })
    );
    assert!(matches!(
        CoefficientsTable::parse(&good[..575]),
        Err(CalibrationError::TooShort { len: 575, needed: 576, .. })
    ));
    let mut oversized = good.clone();
    oversized[4..8].copy_from_slice(&600u32.to_le_bytes());
    assert!(matches!(
        CoefficientsTable::parse(&oversized),
        Err(CalibrationError::SizeMismatch { table_size: 600, .. })
    ));
    // A non-finite field behind a valid CRC is still refused.
    let mut t = rgb_table().unwrap();
    t.distortion[2] = f32::NAN;
    assert!(matches!(
        RgbCalibrationTable::parse(&t.encode()),
        Err(CalibrationError::NonFinite { field: "distortion", .. })
    ));
}

// ---------------------------------------------------------------- intrinsics

/// `unit-tests/algo/projection/test-distortion.cpp`: the 1280×720 colour intrinsics.
const TD_PPX: f64 = 643.720581;
const TD_PPY: f64 = 357.821259;
const TD_FX: f64 = 904.170471;
const TD_FY: f64 = 905.155090;
const TD_COEFFS: [f64; 5] =
    [0.180086836, -0.534179211, -0.00139013783, 0.000118769123, 0.470662683];

#[test]
fn color_intrinsics_reproduce_test_distortion_vector() {
    let k = color_intrinsics(&rgb_table().unwrap(), 1280, 720).unwrap();
    let p = &k.pinhole;
    assert!((p.fx - TD_FX).abs() < 1e-3, "fx {}", p.fx);
    assert!((p.fy - TD_FY).abs() < 1e-3, "fy {}", p.fy);
    assert!((p.cx - TD_PPX).abs() < 1e-3, "ppx {}", p.cx);
    assert!((p.cy - TD_PPY).abs() < 1e-3, "ppy {}", p.cy);
    assert_eq!(k.model, DistortionModel::InverseBrownConrady);
    for (a, b) in k.coeffs.iter().zip(TD_COEFFS) {
        assert!((a - b).abs() < 1e-8);
    }
}

#[test]
fn deproject_project_roundtrip_test_distortion() {
    // test-distortion.cpp: deproject (1, 1) at depth 10.5, project back within 0.001 px.
    let k = glint::camera::StreamIntrinsics {
        pinhole: Intrinsics::new(TD_FX, TD_FY, TD_PPX, TD_PPY, 1280, 720).unwrap(),
        model: DistortionModel::InverseBrownConrady,
        coeffs: TD_COEFFS,
    };
    let p = k.deproject(1.0, 1.0, 10.5);
    assert_eq!(p.z, 10.5);
    let uv = k.project(&p).unwrap();
    assert!((uv.x - 1.0).abs() < 1e-3 && (uv.y - 1.0).abs() < 1e-3, "{uv}");
    // And over a grid spanning the image.
    for v in (0..720).step_by(90) {
        for u in (0..1280).step_by(160) {
            let uv = k.project(&k.deproject(u as f64, v as f64, 0.8)).unwrap();
            assert!((uv.x - u as f64).abs() < 1e-3 && (uv.y - v as f64).abs() < 1e-3);
        }
    }
}

#[test]
fn color_aspect_rule_matches_d435i_vectors() {
    // d435i.py: colour fx 227.0222 at 320x180 becomes 454.04 at 640x360 and 302.70 at
    // 320x240. Build a table whose 320x180 fx is exactly that.
    let mut t = rgb_table().unwrap();
    t.intrinsic.0[0] = (227.0222 / 160.0) as f32;
    let t = RgbCalibrationTable::parse(&t.encode()).unwrap();
    let fx = |w, h| color_intrinsics(&t, w, h).unwrap().pinhole.fx;
    assert!((fx(320, 180) - 227.0222).abs() < 1e-3);
    assert!((fx(640, 360) - 454.04).abs() < 1e-2);
    assert!((fx(320, 240) - 302.70).abs() < 1e-2);
    // A wider-than-calibration target scales y instead: fy grows by cal_ar / ar.
    let wide = color_intrinsics(&t, 1280, 480).unwrap().pinhole;
    let base = color_intrinsics(&t, 1280, 720).unwrap().pinhole;
    assert!((wide.fx - base.fx).abs() < 1e-9);
    assert!((wide.fy - base.fy * (480.0 / 720.0) * (0.5625 / 0.375)).abs() < 1e-9);
    // No calibration size → 9/16 default.
    let mut t0 = t.clone();
    (t0.calib_width, t0.calib_height) = (0, 0);
    assert_eq!(color_intrinsics(&t0, 320, 240).unwrap(), color_intrinsics(&t, 320, 240).unwrap());
    assert!(color_intrinsics(&t, 0, 240).is_err());
}

#[test]
fn depth_rules_848x100_256x144_and_unlisted() {
    let c = coefficients().unwrap();
    let k = |w, h| depth_intrinsics(&c, &[], w, h).unwrap();
    // d435i.py: ppy 238.2398 at 848x480, 48.2398 at 848x100.
    assert!((k(848, 480).pinhole.cy - 238.2398).abs() < 1e-4);
    assert!((k(848, 100).pinhole.cy - 48.2398).abs() < 1e-4);
    assert_eq!(k(848, 100).pinhole.fx, 421.0);
    assert_eq!(k(848, 480).model, DistortionModel::BrownConrady);
    assert_eq!(k(848, 480).coeffs, [0.0; 5]);
    // 256x144: 1080p focal lengths unscaled, principal point shifted by (-832, -468).
    let s = k(256, 144).pinhole;
    assert_eq!((s.fx, s.fy), (1380.5, 1380.25));
    assert!((s.cx - (962.75 - 832.0)).abs() < 1e-9 && (s.cy - (538.5 - 468.0)).abs() < 1e-9);
    // Unlisted 1024x576 scales the 1080p entry by w/1920, h/1080.
    let u = k(1024, 576).pinhole;
    assert!((u.fx - 1380.5 * 1024.0 / 1920.0).abs() < 1e-9);
    assert!((u.cy - 538.5 * 576.0 / 1080.0).abs() < 1e-9);
    // Listed entries are used as is; a zero entry (1280x720 here) is refused, not used.
    assert_eq!(rect_index(424, 240), Some(5));
    assert_eq!(k(424, 240).pinhole.cx, 212.25);
    assert!(depth_intrinsics(&c, &[], 1280, 720).is_err());
}

#[test]
fn rec_params_take_precedence() {
    let item = glint::camera::realsense::hwm::RecParam {
        width: 848,
        height: 480,
        fx: 430.0,
        fy: 431.0,
        ppx: 420.0,
        ppy: 240.0,
    };
    let k = depth_intrinsics(&coefficients().unwrap(), &[item], 848, 480).unwrap().pinhole;
    assert_eq!((k.fx, k.fy, k.cx, k.cy), (430.0, 431.0, 420.0, 240.0));
}

#[test]
fn depth_to_color_is_inverse_of_color_to_depth() {
    let t = rgb_table().unwrap();
    let d_c = depth_t_color(&t);
    let c_d = color_t_depth(&t);
    assert!((d_c.translation_m.x - 0.0147).abs() < 1e-7, "t = −0.001·translation_rect");
    assert_eq!(d_c.rotation, Float3x3(t.rotation_matrix_rect.0).to_matrix());
    let p = Point3::new(0.2, -0.1, 0.9);
    let back = d_c.transform_point(&c_d.transform_point(&p));
    assert!((back - p).norm() < 1e-6);
    let prod = d_c.rotation * c_d.rotation;
    assert!((prod - nalgebra::Matrix3::identity()).norm() < 1e-4);
}

// ---------------------------------------------------------------- discovery

#[cfg(unix)]
fn fake_sysfs(root: &Path) -> std::io::Result<()> {
    use std::os::unix::fs::symlink;
    let usb = root.join("sys/devices/pci0000:00/0000:00:14.0/usb2/2-1");
    let put = |p: &Path, name: &str, v: &str| std::fs::write(p.join(name), v);
    std::fs::create_dir_all(&usb)?;
    put(&usb, "busnum", "2\n")?;
    put(&usb, "devnum", "5\n")?;
    put(&usb, "devpath", "1\n")?;
    put(&usb, "serial", "0123456789AB\n")?;
    put(&usb, "version", " 3.20\n")?;
    let class = root.join("sys/class/video4linux");
    std::fs::create_dir_all(&class)?;
    // D415: depth, depth-md, IR, IR-md under 2-1:1.0; colour, colour-md under 2-1:1.3.
    for (idir_name, iface, nodes) in
        [("2-1:1.0", "00", [2u32, 3, 4, 5].as_slice()), ("2-1:1.3", "03", [6, 7].as_slice())]
    {
        let idir = usb.join(idir_name);
        std::fs::create_dir_all(&idir)?;
        put(&idir, "modalias", "usb:v8086p0AD3d5013dcEFdsc02dp01ic0Eisc01ip00in00\n")?;
        put(&idir, "bInterfaceNumber", &format!("{iface}\n"))?;
        for n in nodes {
            let vdir = idir.join(format!("video4linux/video{n}"));
            std::fs::create_dir_all(&vdir)?;
            symlink("../..", vdir.join("device"))?;
            symlink(&vdir, class.join(format!("video{n}")))?;
        }
    }
    // A webcam (other vendor) and a virtual loopback node: both ignored.
    let cam = root.join("sys/devices/pci0000:00/0000:00:14.0/usb1/1-4/1-4:1.0");
    let vdir = cam.join("video4linux/video0");
    std::fs::create_dir_all(&vdir)?;
    put(&cam, "modalias", "usb:v046Dp0825d0010dcEFdsc02dp01ic0Eisc01ip00in00\n")?;
    put(&cam, "bInterfaceNumber", "00\n")?;
    symlink("../..", vdir.join("device"))?;
    symlink(&vdir, class.join("video0"))?;
    let virt = root.join("sys/devices/virtual/video4linux/video9");
    std::fs::create_dir_all(&virt)?;
    put(&virt, "modalias", "usb:v8086p0AD3\n")?;
    put(&virt, "bInterfaceNumber", "00\n")?;
    symlink(&virt, virt.join("device"))?;
    symlink(&virt, class.join("video9"))
}

#[cfg(unix)]
#[test]
fn discovery_classifies_d415_nodes_from_fake_sysfs() {
    let tmp = tempfile::tempdir().unwrap();
    fake_sysfs(tmp.path()).unwrap();
    let dev_root = Path::new("/dev");
    let found = discover(&tmp.path().join("sys"), dev_root).unwrap();
    assert_eq!(found.len(), 1, "{found:#?}");
    let d = &found[0];
    assert_eq!(d.product, D4xxProduct::D415);
    assert_eq!((d.port.as_str(), d.bus, d.address), ("2-1", Some(2), Some(5)));
    assert_eq!(d.usb_serial.as_deref(), Some("0123456789AB"));
    assert_eq!(d.usb_version.as_deref(), Some("3.20"));
    let depth = d.depth.as_ref().unwrap();
    assert_eq!(depth.capture, dev_root.join("video2"));
    assert_eq!(depth.metadata.as_deref(), Some(dev_root.join("video3").as_path()));
    let ir = d.infrared.as_ref().unwrap();
    assert_eq!(
        (ir.capture.clone(), ir.metadata.clone()),
        (dev_root.join("video4"), Some(dev_root.join("video5")))
    );
    let color = d.color.as_ref().unwrap();
    assert_eq!(color.capture, dev_root.join("video6"));
    assert_eq!(color.metadata.as_deref(), Some(dev_root.join("video7").as_path()));
    assert!(d.other.is_empty());
    assert_eq!(D4xxProduct::D415.hwm_interface(), 5);
    // No video4linux class at all: no cameras, no error.
    assert!(discover(&tmp.path().join("nothing"), dev_root).unwrap().is_empty());
}

// ---------------------------------------------------------------- fake transport

const SERIAL: [u8; 6] = [0x81, 0x91, 0x12, 0x07, 0x07, 0x01];
const W: u32 = 424;
const H: u32 = 240;
const RAW_DEPTH_MM: u16 = 1000;

struct FakeDevice {
    plugged: bool,
    firmware: [u8; 4],
    advanced_depth_units_um: Option<u32>,
    coefficients: Vec<u8>,
    rgb: Vec<u8>,
    reply: Vec<u8>,
    frames: VecDeque<RawFrame>,
    opens: u32,
    streaming: Vec<StreamRequest>,
    commands: Vec<u32>,
}

#[derive(Clone)]
struct FakeTransport(Arc<Mutex<FakeDevice>>);

impl FakeTransport {
    fn new() -> Self {
        Self(Arc::new(Mutex::new(FakeDevice {
            plugged: true,
            firmware: [100, 7, 12, 5],
            advanced_depth_units_um: None,
            coefficients: fixture("d415_coefficients_table.bin"),
            rgb: fixture("d415_rgb_calibration_table.bin"),
            reply: Vec::new(),
            frames: VecDeque::new(),
            opens: 0,
            streaming: Vec::new(),
            commands: Vec::new(),
        })))
    }

    fn dev(&self) -> std::sync::MutexGuard<'_, FakeDevice> {
        // A panicking test thread poisons the lock; the data is still usable.
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Queues one depth (plane at `RAW_DEPTH_MM`, pixel 0 missing) + colour pair.
    fn push_pair(&self, counter: u32, pts_us: u32, truncate_depth: bool) {
        let mut depth = Vec::new();
        for i in 0..W * H {
            let v = if i == 0 { 0 } else { RAW_DEPTH_MM };
            depth.extend_from_slice(&v.to_le_bytes());
        }
        if truncate_depth {
            depth.truncate(depth.len() - 3);
        }
        let timing = CaptureTiming {
            version: 1,
            flags: 0,
            frame_counter: counter,
            sensor_timestamp: pts_us,
            readout_time: 0,
            exposure_time: 8000,
            frame_interval: 33333,
            pipe_latency: 0,
        };
        let mut d = self.dev();
        d.frames.push_back(RawFrame {
            kind: StreamKind::Depth,
            format: FourCc::Z16,
            width: W,
            height: H,
            data: depth,
            metadata: Some(encode_d4xx_metadata(0, pts_us, &timing)),
            sequence: counter + 1000,
            host_timestamp_us: 0,
        });
        // Colour: BT.601 limited-range pure red everywhere.
        let yuyv: Vec<u8> = (0..W * H / 2).flat_map(|_| [81u8, 90, 81, 240]).collect();
        d.frames.push_back(RawFrame {
            kind: StreamKind::Color,
            format: FourCc::YUYV,
            width: W,
            height: H,
            data: yuyv,
            metadata: None,
            sequence: counter + 1000,
            host_timestamp_us: 0,
        });
    }
}

fn gvd_payload(firmware: [u8; 4]) -> Vec<u8> {
    let mut p = vec![0u8; 256];
    p[12..16].copy_from_slice(&firmware);
    p[48..54].copy_from_slice(&SERIAL);
    p
}

impl UvcTransport for FakeTransport {
    fn open(&mut self) -> Result<UsbIdentity, TransportError> {
        let mut d = self.dev();
        if !d.plugged {
            return Err(TransportError::NotFound("no D415 on the bus".into()));
        }
        d.opens += 1;
        Ok(UsbIdentity { vendor_id: 0x8086, product_id: 0x0AD3, location: "2-1".into() })
    }

    fn close(&mut self) {
        self.dev().streaming.clear();
    }

    fn xu_set(&mut self, unit: u8, selector: u8, data: &[u8]) -> Result<(), TransportError> {
        let mut d = self.dev();
        if !d.plugged {
            return Err(TransportError::Disconnected);
        }
        assert_eq!((unit, selector, data.len()), (3, 1, 1024), "HWM over the depth XU");
        let cmd = HwmCommand::decode(data).map_err(|e| TransportError::Rejected(e.to_string()))?;
        d.commands.push(cmd.opcode);
        let reply = |echo: u32, payload: &[u8]| {
            encode_xu_reply(echo, payload).map_err(|e| TransportError::Rejected(e.to_string()))
        };
        let ok = |payload: &[u8]| reply(cmd.opcode, payload);
        d.reply = match cmd.opcode {
            x if x == Opcode::Gvd as u32 => ok(&gvd_payload(d.firmware)),
            x if x == Opcode::AdvancedModeQuery as u32 => {
                ok(&[u8::from(d.advanced_depth_units_um.is_some())])
            }
            x if x == Opcode::GetAdvanced as u32 => {
                assert_eq!(cmd.params[0], 9);
                let mut t = vec![0u8; 20];
                t[..4].copy_from_slice(&d.advanced_depth_units_um.unwrap_or(0).to_le_bytes());
                ok(&t)
            }
            x if x == Opcode::GetIntCal as u32 => match cmd.params[0] {
                COEFFICIENTS_TABLE_ID => ok(&d.coefficients.clone()),
                RGB_CALIBRATION_TABLE_ID => ok(&d.rgb.clone()),
                _ => reply((-2i32) as u32, &[]),
            },
            // This firmware does not know RECPARAMSGET: error code -1.
            _ => reply((-1i32) as u32, &[]),
        }?;
        Ok(())
    }

    fn xu_get(&mut self, _unit: u8, _selector: u8, data: &mut [u8]) -> Result<(), TransportError> {
        let d = self.dev();
        if !d.plugged {
            return Err(TransportError::Disconnected);
        }
        data.copy_from_slice(&d.reply);
        Ok(())
    }

    fn start_streams(&mut self, streams: &[StreamRequest]) -> Result<(), TransportError> {
        let mut d = self.dev();
        if !d.plugged {
            return Err(TransportError::Disconnected);
        }
        d.streaming = streams.to_vec();
        Ok(())
    }

    fn stop_streams(&mut self) -> Result<(), TransportError> {
        self.dev().streaming.clear();
        Ok(())
    }

    fn read_frame(&mut self, _timeout: Duration) -> Result<Option<RawFrame>, TransportError> {
        let mut d = self.dev();
        if !d.plugged {
            return Err(TransportError::Disconnected);
        }
        Ok(d.frames.pop_front())
    }
}

fn config() -> RealSenseConfig {
    let profile = StreamProfile { width: W, height: H, fps: 30 };
    RealSenseConfig {
        depth: profile,
        color: profile,
        reconnect: ReconnectPolicy {
            initial_delay: Duration::ZERO,
            multiplier: 2.0,
            max_delay: Duration::ZERO,
        },
        ..RealSenseConfig::default()
    }
}

const TIMEOUT: Duration = Duration::from_millis(20);

#[test]
fn camera_is_object_safe_and_send() {
    fn assert_send<T: Send>(_: &T) {}
    let cam: Box<dyn Camera> = Box::new(RealSenseCamera::new(FakeTransport::new(), config()));
    assert_send(&cam);
    assert_eq!(cam.state(), CameraState::Idle);
    assert!(matches!(cam.device_info(), Err(CameraError::InvalidState { .. })));
}

#[test]
fn fake_d415_open_stream_unplug_reconnect() {
    let fake = FakeTransport::new();
    let mut cam: Box<dyn Camera> = Box::new(RealSenseCamera::new(fake.clone(), config()));
    assert!(matches!(cam.start(), Err(CameraError::InvalidState { operation: "start", .. })));
    cam.open().unwrap();
    assert_eq!(cam.state(), CameraState::Opened);
    let info = cam.device_info().unwrap().clone();
    assert_eq!(info.serial, "819112070701");
    assert_eq!(info.firmware, "5.12.7.100");
    assert_eq!(info.name, "Intel RealSense D415");
    assert_eq!(cam.depth_scale().unwrap(), 0.001);
    let intr = *cam.intrinsics().unwrap();
    assert_eq!(intr.depth.pinhole.cx, 212.25, "424x240 rect_params entry (RECPARAMSGET refused)");
    assert_eq!(intr.color.pinhole.width, W);
    // GVD, advanced-mode query, both tables, then RECPARAMSGET (fw ≥ 5.11.9.5).
    assert_eq!(fake.dev().commands, vec![0x10, 0x30, 0x15, 0x15, 0x7E]);

    cam.start().unwrap();
    assert_eq!(cam.state(), CameraState::Streaming);
    let streams = fake.dev().streaming.clone();
    assert_eq!(streams.len(), 2);
    assert_eq!((streams[0].format, streams[1].format), (FourCc::Z16, FourCc::YUYV));

    assert!(cam.next_frame(TIMEOUT).unwrap().is_none(), "no buffers yet: timeout is Ok(None)");
    fake.push_pair(7, 1_000_000, false);
    let f = cam.next_frame(TIMEOUT).unwrap().unwrap();
    assert_eq!((f.frame_counter, f.device_timestamp_us), (7, 1_000_000));
    assert_eq!(f.depth_m.len(), (W * H) as usize);
    assert_eq!(f.depth_m[0], 0.0, "missing stays missing");
    assert!((f.depth_m[1] - 1.0).abs() < 1e-6);
    assert_eq!(f.rgb.len(), (W * H * 3) as usize);
    assert_eq!(f.rgb_at(10, 10), Some([255, 0, 0]));
    let aligned = f.depth_aligned_to_color.as_ref().unwrap();
    let hits = aligned.iter().filter(|&&z| z > 0.0).count();
    assert!(hits > aligned.len() / 2, "aligned plane covers the colour image: {hits}");
    assert!(aligned.iter().all(|&z| z == 0.0 || (z - 1.0).abs() < 1e-6));

    // A truncated depth buffer is an error naming the sizes; the stream goes on.
    fake.push_pair(8, 1_033_333, true);
    let err = cam.next_frame(TIMEOUT).unwrap_err();
    let msg = format!("{err}: {}", std::error::Error::source(&err).unwrap());
    assert!(msg.contains(&format!("expected {} bytes, got {}", W * H * 2, W * H * 2 - 3)), "{msg}");
    assert_eq!(cam.state(), CameraState::Streaming);
    fake.push_pair(9, 1_066_666, false);
    let f = cam.next_frame(TIMEOUT).unwrap().unwrap();
    assert_eq!(f.frame_counter, 9);

    // Unplug mid-stream: one Disconnected error, state change, no panic.
    fake.push_pair(10, 1_100_000, false);
    fake.dev().plugged = false;
    assert!(matches!(cam.next_frame(TIMEOUT), Err(CameraError::Disconnected { .. })));
    assert_eq!(cam.state(), CameraState::Disconnected);
    // While unplugged: reconnect attempts fail quietly, state reports them.
    assert!(cam.next_frame(TIMEOUT).unwrap().is_none());
    assert_eq!(cam.state(), CameraState::Reconnecting { attempt: 2 });
    assert!(cam.next_frame(TIMEOUT).unwrap().is_none());
    assert_eq!(cam.state(), CameraState::Reconnecting { attempt: 3 });

    // Replug: the next call reopens (GVD + calibration again), restarts, streams.
    {
        let mut d = fake.dev();
        d.plugged = true;
        d.frames.clear();
        d.commands.clear();
    }
    fake.push_pair(1, 500, false);
    let f = cam.next_frame(TIMEOUT).unwrap().unwrap();
    assert_eq!(cam.state(), CameraState::Streaming);
    assert_eq!((f.frame_counter, f.device_timestamp_us), (1, 500), "clock history reset");
    assert_eq!(fake.dev().opens, 2);
    assert_eq!(fake.dev().commands[..2], [0x10, 0x30]);
    assert_eq!(fake.dev().streaming.len(), 2);

    cam.stop().unwrap();
    assert_eq!(cam.state(), CameraState::Opened);
    assert!(fake.dev().streaming.is_empty());
}

#[test]
fn reconnect_waits_for_backoff() {
    let fake = FakeTransport::new();
    let mut cfg = config();
    cfg.reconnect = ReconnectPolicy {
        initial_delay: Duration::from_secs(60),
        multiplier: 2.0,
        max_delay: Duration::from_secs(60),
    };
    let mut cam = RealSenseCamera::new(fake.clone(), cfg);
    cam.open().unwrap();
    cam.start().unwrap();
    fake.dev().plugged = false;
    assert!(matches!(cam.next_frame(TIMEOUT), Err(CameraError::Disconnected { .. })));
    fake.dev().plugged = true;
    // The first attempt is a minute away: a 20 ms call must not reopen the device.
    assert!(cam.next_frame(TIMEOUT).unwrap().is_none());
    assert_eq!(fake.dev().opens, 1);
    assert_eq!(cam.state(), CameraState::Disconnected);
    assert_eq!(cam.stats().disconnects, 1);
    cam.stop().unwrap();
    assert_eq!(cam.state(), CameraState::Idle);
}

#[test]
fn advanced_mode_depth_units_and_bad_calibration() {
    let fake = FakeTransport::new();
    fake.dev().advanced_depth_units_um = Some(100);
    let mut cam = RealSenseCamera::new(fake.clone(), config());
    cam.open().unwrap();
    assert!((cam.depth_scale().unwrap() - 1e-4).abs() < 1e-10);
    assert_eq!(&fake.dev().commands[..3], &[0x10, 0x30, 0x2C]);

    // A device whose RGB table fails its CRC refuses to open, with the table named.
    let fake = FakeTransport::new();
    fake.dev().rgb[100] ^= 1;
    let mut cam = RealSenseCamera::new(fake, config());
    let err = cam.open().unwrap_err();
    let source = std::error::Error::source(&err).unwrap().to_string();
    assert!(source.contains("d400_rgb_calibration_table") && source.contains("CRC32"), "{source}");
    assert_eq!(cam.state(), CameraState::Idle);
}

// ---------------------------------------------------------------- replay

#[test]
fn replay_serves_a_bop_folder_in_order_and_loops() {
    use glint::bop::images::{write_depth_png, DepthImage};
    use glint::bop::scene::{write_scene_camera, CameraEntryMm, SceneCamera};
    use glint::camera::replay::{ReplayCamera, ReplayConfig};

    let tmp = tempfile::tempdir().unwrap();
    let scene = tmp.path().join("test/000001");
    std::fs::create_dir_all(scene.join("rgb")).unwrap();
    std::fs::create_dir_all(scene.join("depth")).unwrap();
    let (w, h) = (4u32, 3u32);
    let mut cams = SceneCamera::new();
    for im_id in [0u32, 5] {
        cams.insert(
            im_id,
            CameraEntryMm {
                cam_k: vec![500.0 + f64::from(im_id), 0.0, 1.5, 0.0, 500.0, 1.0, 0.0, 0.0, 1.0],
                depth_scale: 0.1,
                cam_r_w2c: None,
                cam_t_w2c: None,
                depth_cam_k: None,
            },
        );
        let rgb = image::RgbImage::from_pixel(w, h, image::Rgb([im_id as u8, 20, 30]));
        rgb.save(scene.join(format!("rgb/{im_id:06}.png"))).unwrap();
        let mut depth_m = vec![0.5 + 0.1 * im_id as f32; (w * h) as usize];
        depth_m[0] = 0.0;
        let depth = DepthImage { width: w, height: h, depth_m };
        write_depth_png(&scene.join(format!("depth/{im_id:06}.png")), &depth, 0.1).unwrap();
    }
    write_scene_camera(&scene.join("scene_camera.json"), &cams).unwrap();

    let mut cfg = ReplayConfig::new("test");
    cfg.looping = true;
    let mut cam: Box<dyn Camera> = Box::new(ReplayCamera::new(tmp.path(), cfg));
    assert!(matches!(cam.next_frame(TIMEOUT), Err(CameraError::InvalidState { .. })));
    cam.open().unwrap();
    assert!((cam.depth_scale().unwrap() - 1e-4).abs() < 1e-12);
    assert_eq!(cam.intrinsics().unwrap().color.pinhole.fx, 500.0);
    cam.start().unwrap();
    let mut seen = Vec::new();
    for _ in 0..3 {
        let f = cam.next_frame(TIMEOUT).unwrap().unwrap();
        assert_eq!(f.rgb.len(), (w * h * 3) as usize);
        assert_eq!(f.depth_m[0], 0.0);
        assert_eq!(f.depth_aligned_to_color.as_ref(), Some(&f.depth_m));
        seen.push((f.rgb[0], f.depth_intrinsics.pinhole.fx, f.frame_counter, f.depth_m[1]));
    }
    assert_eq!(
        seen.iter().map(|s| (s.0, s.1, s.2)).collect::<Vec<_>>(),
        vec![(0, 500.0, 0), (5, 505.0, 1), (0, 500.0, 2)]
    );
    assert!((seen[1].3 - 1.0).abs() < 1e-4);

    // Without looping the replay ends with Ok(None); a missing depth file is an error.
    let mut once = ReplayCamera::new(tmp.path(), ReplayConfig::new("test"));
    once.open().unwrap();
    once.start().unwrap();
    assert!(once.next_frame(TIMEOUT).unwrap().is_some());
    std::fs::remove_file(scene.join("depth/000005.png")).unwrap();
    let err = once.next_frame(TIMEOUT).unwrap_err();
    assert!(std::error::Error::source(&err).unwrap().to_string().contains("000005.png"));
    assert!(once.next_frame(TIMEOUT).unwrap().is_none());
}
