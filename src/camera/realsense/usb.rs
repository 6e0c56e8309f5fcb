//! Finding D4xx cameras: USB enumeration by VID/PID (libusb through `rusb`, behind the
//! small [`UsbEnumerator`] trait so tests fake it), joined on (bus, address) with the sysfs
//! walk of [`super::discovery`] that names the `/dev/video` nodes
//! (reference/realsense.md §1: librealsense's `backend-v4l2.cpp` does the same join).
//!
//! When libusb cannot enumerate (no `/dev/bus/usb` in a container, no permission), the
//! sysfs walk alone decides, and the report says so. When nothing is found,
//! [`SearchReport`] renders an error naming what was looked for.

use std::path::{Path, PathBuf};

use super::discovery::{discover, D4xxProduct, DiscoveredDevice, DiscoveryError, INTEL_VID};

/// USB product id of a D4xx in firmware-recovery mode (no video nodes).
pub const RECOVERY_PID: u16 = 0x0ADB;

/// One device on the USB bus.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UsbDeviceEntry {
    /// Bus number (sysfs `busnum`).
    pub bus: u8,
    /// Device address (sysfs `devnum`).
    pub address: u8,
    /// Vendor id.
    pub vendor_id: u16,
    /// Product id.
    pub product_id: u16,
}

/// Errors of USB enumeration.
#[derive(Debug, thiserror::Error)]
pub enum UsbError {
    /// libusb could not start or list devices.
    #[error("USB enumeration failed: {0}")]
    Enumerate(String),
}

/// Lists the USB devices on the host.
pub trait UsbEnumerator {
    /// All devices (any vendor).
    ///
    /// # Errors
    /// [`UsbError::Enumerate`] when the bus cannot be listed.
    fn list(&self) -> Result<Vec<UsbDeviceEntry>, UsbError>;
}

/// [`UsbEnumerator`] over libusb (`rusb::Context`; `rusb::devices()` panics without USB, a
/// context returns an error instead). Reads cached device descriptors only: no device is
/// opened, so no USB permissions are needed.
#[cfg(all(feature = "realsense", target_os = "linux"))]
#[derive(Debug, Clone, Copy, Default)]
pub struct RusbEnumerator;

#[cfg(all(feature = "realsense", target_os = "linux"))]
impl UsbEnumerator for RusbEnumerator {
    fn list(&self) -> Result<Vec<UsbDeviceEntry>, UsbError> {
        use rusb::UsbContext;
        let ctx = rusb::Context::new().map_err(|e| UsbError::Enumerate(format!("libusb: {e}")))?;
        let devices =
            ctx.devices().map_err(|e| UsbError::Enumerate(format!("listing devices: {e}")))?;
        let mut out = Vec::new();
        for device in devices.iter() {
            let Ok(desc) = device.device_descriptor() else {
                continue;
            };
            out.push(UsbDeviceEntry {
                bus: device.bus_number(),
                address: device.address(),
                vendor_id: desc.vendor_id(),
                product_id: desc.product_id(),
            });
        }
        Ok(out)
    }
}

/// Where to look.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SearchRoots {
    /// sysfs mount (normally `/sys`).
    pub sysfs: PathBuf,
    /// Device folder (normally `/dev`).
    pub dev: PathBuf,
}

impl Default for SearchRoots {
    fn default() -> Self {
        Self { sysfs: PathBuf::from("/sys"), dev: PathBuf::from("/dev") }
    }
}

/// What a search saw, for the "no camera" error and logs.
#[derive(Debug)]
pub struct SearchReport {
    /// The roots searched.
    pub roots: SearchRoots,
    /// USB enumeration: the D4xx (and recovery-mode) entries, or why it failed.
    pub usb: Result<Vec<UsbDeviceEntry>, String>,
    /// USB devices seen in total (0 when enumeration failed).
    pub usb_total: usize,
    /// D4xx found in sysfs (with their nodes).
    pub sysfs: Vec<DiscoveredDevice>,
    /// `videoN` nodes present under the device folder.
    pub video_nodes: Vec<PathBuf>,
    /// The serial asked for, if any.
    pub serial: Option<String>,
}

fn pid_list() -> String {
    D4xxProduct::ALL
        .iter()
        .map(|p| format!("0x{:04X} ({})", p.product_id(), p.name().trim_start_matches("Intel ")))
        .collect::<Vec<_>>()
        .join(", ")
}

impl SearchReport {
    /// A multi-part, human-readable explanation of why no camera was found.
    pub fn explain(&self) -> String {
        let mut s = format!(
            "no Intel RealSense D4xx found: looked for USB VID 0x{INTEL_VID:04X} with PID {}",
            pid_list()
        );
        if let Some(serial) = &self.serial {
            s.push_str(&format!(" and serial {serial}"));
        }
        match &self.usb {
            Ok(d4xx) => {
                s.push_str(&format!("; libusb lists {} USB devices", self.usb_total));
                let recovery: Vec<_> =
                    d4xx.iter().filter(|d| d.product_id == RECOVERY_PID).collect();
                let cameras = d4xx.len() - recovery.len();
                s.push_str(&format!(", {cameras} of them D4xx"));
                for r in recovery {
                    s.push_str(&format!(
                        "; a D4xx in firmware-recovery mode (PID 0x{RECOVERY_PID:04X}) is at bus \
                         {} address {}: reflash its firmware",
                        r.bus, r.address
                    ));
                }
            }
            Err(e) => s.push_str(&format!("; {e} (fell back to sysfs only)")),
        }
        s.push_str(&format!(
            "; {} has {} D4xx video device(s)",
            self.roots.sysfs.join("class/video4linux").display(),
            self.sysfs.len()
        ));
        s.push_str(&format!(
            "; {} has {} video node(s){}",
            self.roots.dev.display(),
            self.video_nodes.len(),
            if self.video_nodes.is_empty() {
                String::new()
            } else {
                format!(
                    " ({})",
                    self.video_nodes
                        .iter()
                        .map(|p| p.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            }
        ));
        s.push_str(
            ". Check that the camera is plugged in (a USB3 port for 1280x720), that the \
             uvcvideo module is loaded, and that this user may open /dev/video* (group \
             `video`, or librealsense's udev rules)",
        );
        s
    }
}

/// The cameras found, with what the search saw.
#[derive(Debug)]
pub struct SearchResult {
    /// Cameras with video nodes, in USB port order.
    pub cameras: Vec<DiscoveredDevice>,
    /// What was seen.
    pub report: SearchReport,
}

fn video_nodes(dev: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dev) else {
        return Vec::new();
    };
    let mut out: Vec<(u32, PathBuf)> = entries
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let n = name.strip_prefix("video")?.parse::<u32>().ok()?;
            Some((n, e.path()))
        })
        .collect();
    out.sort();
    out.into_iter().map(|(_, p)| p).collect()
}

/// Finds the D4xx cameras: USB entries with an Intel VID and a D4xx PID, joined with the
/// sysfs devices on (bus, address). Cameras whose USB serial (ASIC serial) is not `serial`
/// stay in the list: the label serial needs a GVD, which the transport does.
///
/// # Errors
/// Only when sysfs exists but cannot be listed.
pub fn find_cameras(
    roots: &SearchRoots,
    usb: &dyn UsbEnumerator,
    serial: Option<&str>,
) -> Result<SearchResult, DiscoveryError> {
    let sysfs = discover(&roots.sysfs, &roots.dev)?;
    let listed = usb.list();
    let usb_total = listed.as_ref().map_or(0, Vec::len);
    let usb = listed
        .map(|all| {
            all.into_iter()
                .filter(|d| {
                    d.vendor_id == INTEL_VID
                        && (D4xxProduct::from_product_id(d.product_id).is_some()
                            || d.product_id == RECOVERY_PID)
                })
                .collect::<Vec<_>>()
        })
        .map_err(|e| e.to_string());
    let cameras = match &usb {
        Ok(entries) => sysfs
            .iter()
            .filter(|dev| {
                entries.iter().any(|u| {
                    Some(u32::from(u.bus)) == dev.bus
                        && Some(u32::from(u.address)) == dev.address
                        && u.product_id == dev.product.product_id()
                })
            })
            .cloned()
            .collect(),
        Err(_) => sysfs.clone(),
    };
    let cameras: Vec<DiscoveredDevice> =
        cameras.into_iter().filter(|d| d.depth.is_some()).collect();
    let report = SearchReport {
        roots: roots.clone(),
        usb,
        usb_total,
        sysfs,
        video_nodes: video_nodes(&roots.dev),
        serial: serial.map(str::to_owned),
    };
    Ok(SearchResult { cameras, report })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::fs;

    /// A USB bus listing fixed devices (or failing).
    pub(crate) struct FakeUsb(pub(crate) Result<Vec<UsbDeviceEntry>, String>);

    impl UsbEnumerator for FakeUsb {
        fn list(&self) -> Result<Vec<UsbDeviceEntry>, UsbError> {
            self.0.clone().map_err(UsbError::Enumerate)
        }
    }

    fn write(path: &Path, text: &str) {
        if let Some(parent) = path.parent() {
            fs::create_dir_all(parent).unwrap_or_else(|e| panic!("{}: {e}", parent.display()));
        }
        fs::write(path, text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    }

    /// A fake sysfs with one D415 at bus 2 address 5 (port 2-1), six nodes like the real
    /// camera (depth, depth-md, IR, IR-md under :1.0; colour, colour-md under :1.3), plus a
    /// laptop webcam that must be ignored.
    pub(crate) fn fake_sysfs(root: &Path) -> SearchRoots {
        let sys = root.join("sys");
        let dev = root.join("dev");
        let usb = sys.join("devices/pci0000:00/0000:00:14.0/usb2/2-1");
        write(&usb.join("busnum"), "2\n");
        write(&usb.join("devnum"), "5\n");
        write(&usb.join("devpath"), "1\n");
        write(&usb.join("serial"), "0123456789AB\n");
        write(&usb.join("version"), " 3.20\n");
        let modalias = "usb:v8086p0AD3d5013dcEFdsc02dp01ic0Eisc01ip00in00\n";
        for (n, mi) in [(2u32, 0u8), (3, 0), (4, 0), (5, 0), (6, 3), (7, 3)] {
            let intf = usb.join(format!("2-1:1.{mi}"));
            write(&intf.join("modalias"), modalias);
            write(&intf.join("bInterfaceNumber"), &format!("{mi:02x}\n"));
            let node = intf.join(format!("video4linux/video{n}"));
            fs::create_dir_all(&node).unwrap_or_else(|e| panic!("{e}"));
            let class = sys.join("class/video4linux");
            fs::create_dir_all(&class).unwrap_or_else(|e| panic!("{e}"));
            std::os::unix::fs::symlink(&node, class.join(format!("video{n}")))
                .unwrap_or_else(|e| panic!("{e}"));
            std::os::unix::fs::symlink(&intf, node.join("device"))
                .unwrap_or_else(|e| panic!("{e}"));
            write(&dev.join(format!("video{n}")), "");
        }
        // A webcam on bus 1.
        let cam = sys.join("devices/pci0000:00/0000:00:14.0/usb1/1-4");
        write(&cam.join("busnum"), "1\n");
        write(&cam.join("devnum"), "3\n");
        let intf = cam.join("1-4:1.0");
        write(&intf.join("modalias"), "usb:v046Dp085Ed0011dcEFdsc02dp01ic0Eisc01ip00in00\n");
        write(&intf.join("bInterfaceNumber"), "00\n");
        let node = intf.join("video4linux/video0");
        fs::create_dir_all(&node).unwrap_or_else(|e| panic!("{e}"));
        std::os::unix::fs::symlink(&node, sys.join("class/video4linux/video0"))
            .unwrap_or_else(|e| panic!("{e}"));
        std::os::unix::fs::symlink(&intf, node.join("device")).unwrap_or_else(|e| panic!("{e}"));
        write(&dev.join("video0"), "");
        SearchRoots { sysfs: sys, dev }
    }

    pub(crate) fn d415_at(bus: u8, address: u8) -> UsbDeviceEntry {
        UsbDeviceEntry { bus, address, vendor_id: INTEL_VID, product_id: 0x0AD3 }
    }

    fn webcam() -> UsbDeviceEntry {
        UsbDeviceEntry { bus: 1, address: 3, vendor_id: 0x046D, product_id: 0x085E }
    }

    #[test]
    fn usb_entry_is_joined_with_its_sysfs_nodes() {
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let roots = fake_sysfs(tmp.path());
        let usb = FakeUsb(Ok(vec![webcam(), d415_at(2, 5)]));
        let found = find_cameras(&roots, &usb, None).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(found.cameras.len(), 1);
        let cam = &found.cameras[0];
        assert_eq!(cam.product, D4xxProduct::D415);
        assert_eq!(cam.port, "2-1");
        let depth = cam.depth.as_ref().map(|n| n.capture.clone());
        assert_eq!(depth, Some(roots.dev.join("video2")));
        let color = cam.color.as_ref().and_then(|n| n.metadata.clone());
        assert_eq!(color, Some(roots.dev.join("video7")));
        assert_eq!(found.report.usb_total, 2);
        assert_eq!(found.report.video_nodes.len(), 7);
    }

    #[test]
    fn a_sysfs_camera_without_a_usb_match_is_not_taken() {
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let roots = fake_sysfs(tmp.path());
        // Same bus, other address: a stale sysfs entry or another device.
        let usb = FakeUsb(Ok(vec![webcam(), d415_at(2, 6)]));
        let found =
            find_cameras(&roots, &usb, Some("725112060123")).unwrap_or_else(|e| panic!("{e}"));
        assert!(found.cameras.is_empty());
        let why = found.report.explain();
        assert!(why.contains("VID 0x8086"), "{why}");
        assert!(why.contains("0x0AD3 (RealSense D415)"), "{why}");
        assert!(why.contains("serial 725112060123"), "{why}");
        assert!(why.contains("libusb lists 2 USB devices, 1 of them D4xx"), "{why}");
        assert!(why.contains("/dev/video*"), "{why}");
    }

    #[test]
    fn sysfs_alone_decides_when_libusb_fails() {
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let roots = fake_sysfs(tmp.path());
        let usb = FakeUsb(Err("libusb: no /dev/bus/usb".into()));
        let found = find_cameras(&roots, &usb, None).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(found.cameras.len(), 1);
        assert!(found.report.explain().contains("fell back to sysfs only"));
    }

    #[test]
    fn nothing_anywhere_explains_itself() {
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let roots = SearchRoots { sysfs: tmp.path().join("sys"), dev: tmp.path().join("dev") };
        let recovery =
            UsbDeviceEntry { bus: 3, address: 9, vendor_id: INTEL_VID, product_id: RECOVERY_PID };
        let found = find_cameras(&roots, &FakeUsb(Ok(vec![recovery])), None)
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(found.cameras.is_empty());
        let why = found.report.explain();
        assert!(why.contains("firmware-recovery mode"), "{why}");
        assert!(why.contains("0 video node(s)"), "{why}");
    }
}
