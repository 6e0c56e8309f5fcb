//! D4xx device discovery through sysfs (reference/realsense.md §1; librealsense
//! `src/linux/backend-v4l2.cpp` `get_info_from_usb_device_path`).
//!
//! For every `/sys/class/video4linux/videoN`, its `device` link is the USB interface
//! (`…/B-P/B-P:1.I`): `modalias` (`usb:vVVVVpPPPP…`) gives the vendor/product and
//! `bInterfaceNumber` (hex) the interface; the interface's parent is the USB device
//! (`busnum`, `devnum`, `devpath`, `serial`, `version`). uvcvideo creates one capture node
//! and one metadata node per stream, metadata = capture + 1, so within an interface the
//! nodes sorted by number alternate capture, metadata. Depth and IR sit under interface 0
//! (depth first), colour under 3 (D405: under 0). These roles are *provisional*: the V4L2
//! backend confirms them with VIDIOC_ENUM_FMT.
//!
//! Everything reads below a root path, so tests build a fake sysfs in a temporary folder.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Intel's USB vendor id.
pub const INTEL_VID: u16 = 0x8086;
/// Interface of depth and IR (all D4xx) and of colour on the D405.
pub const DEPTH_INTERFACE: u8 = 0;
/// Interface of the colour stream (all but D405).
pub const COLOR_INTERFACE: u8 = 3;

/// A supported RealSense product.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum D4xxProduct {
    /// D415 (PID 0x0AD3), glint's camera.
    D415,
    /// D435 (PID 0x0B07).
    D435,
    /// D435i (PID 0x0B3A).
    D435i,
    /// D405 (PID 0x0B5B).
    D405,
    /// D455 (PID 0x0B5C).
    D455,
}

impl D4xxProduct {
    /// All supported products.
    pub const ALL: [Self; 5] = [Self::D415, Self::D435, Self::D435i, Self::D405, Self::D455];

    /// USB product id.
    pub fn product_id(self) -> u16 {
        match self {
            Self::D415 => 0x0AD3,
            Self::D435 => 0x0B07,
            Self::D435i => 0x0B3A,
            Self::D405 => 0x0B5B,
            Self::D455 => 0x0B5C,
        }
    }

    /// From a USB product id.
    pub fn from_product_id(pid: u16) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.product_id() == pid)
    }

    /// Marketing name.
    pub fn name(self) -> &'static str {
        match self {
            Self::D415 => "Intel RealSense D415",
            Self::D435 => "Intel RealSense D435",
            Self::D435i => "Intel RealSense D435i",
            Self::D405 => "Intel RealSense D405",
            Self::D455 => "Intel RealSense D455",
        }
    }

    /// Interface of the colour stream.
    pub fn color_interface(self) -> u8 {
        if self == Self::D405 {
            DEPTH_INTERFACE
        } else {
            COLOR_INTERFACE
        }
    }

    /// Vendor-class interface of the bulk HWM channel.
    pub fn hwm_interface(self) -> u8 {
        match self {
            Self::D415 | Self::D435 => 5,
            Self::D435i | Self::D455 => 6,
            Self::D405 => 4,
        }
    }

    /// Metres per depth unit before advanced mode changes it.
    pub fn default_depth_scale_m(self) -> f32 {
        if self == Self::D405 {
            1e-4
        } else {
            1e-3
        }
    }
}

/// Errors of discovery.
#[derive(Debug, thiserror::Error)]
pub enum DiscoveryError {
    /// The video4linux class folder could not be listed.
    #[error("cannot list {path}")]
    ListClass {
        /// Folder.
        path: PathBuf,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
}

/// A video node and its metadata partner.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StreamNodes {
    /// Capture node, e.g. `/dev/video2`.
    pub capture: PathBuf,
    /// Metadata node (capture + 1), when present.
    pub metadata: Option<PathBuf>,
}

/// One D4xx camera found in sysfs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DiscoveredDevice {
    /// Product.
    pub product: D4xxProduct,
    /// USB port path, e.g. `2-1` (librealsense's `devpath` part of the unique id).
    pub port: String,
    /// USB bus number.
    pub bus: Option<u32>,
    /// USB device address.
    pub address: Option<u32>,
    /// USB iSerial (the ASIC serial, not the label serial).
    pub usb_serial: Option<String>,
    /// USB version string (e.g. "3.20"; "2.10" means a USB 2 link).
    pub usb_version: Option<String>,
    /// Depth stream nodes (interface 0, first pair).
    pub depth: Option<StreamNodes>,
    /// Infrared stream nodes (interface 0, second pair).
    pub infrared: Option<StreamNodes>,
    /// Colour stream nodes.
    pub color: Option<StreamNodes>,
    /// Capture nodes whose role is unknown (to be resolved with VIDIOC_ENUM_FMT).
    pub other: Vec<StreamNodes>,
}

/// Parses a USB modalias `usb:vVVVVpPPPP…` into (vendor, product).
pub fn parse_usb_modalias(s: &str) -> Option<(u16, u16)> {
    let rest = s.trim().strip_prefix("usb:v")?;
    let vid = u16::from_str_radix(rest.get(0..4)?, 16).ok()?;
    let rest = rest.get(4..)?.strip_prefix('p')?;
    let pid = u16::from_str_radix(rest.get(0..4)?, 16).ok()?;
    Some((vid, pid))
}

fn read_trimmed(path: &Path) -> Option<String> {
    std::fs::read_to_string(path).ok().map(|s| s.trim().to_owned())
}

struct Node {
    number: u32,
    interface: u8,
    product: D4xxProduct,
    usb_dir: PathBuf,
}

/// Lists the D4xx cameras visible under `sysfs_root` (normally `/sys`), naming their
/// nodes below `dev_root` (normally `/dev`). Nodes that are not Intel D4xx, are virtual,
/// or have unreadable attributes are skipped. Sorted by USB port.
///
/// # Errors
/// Only when `sysfs_root/class/video4linux` exists but cannot be listed (a missing folder
/// means no cameras).
pub fn discover(
    sysfs_root: &Path,
    dev_root: &Path,
) -> Result<Vec<DiscoveredDevice>, DiscoveryError> {
    let class = sysfs_root.join("class/video4linux");
    let entries = match std::fs::read_dir(&class) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => return Err(DiscoveryError::ListClass { path: class, source }),
    };
    let mut nodes = Vec::new();
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(number) = name.strip_prefix("video").and_then(|n| n.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(interface_dir) = std::fs::canonicalize(entry.path().join("device")) else {
            continue;
        };
        if interface_dir.components().any(|c| c.as_os_str() == "virtual") {
            continue;
        }
        let Some((vid, pid)) =
            read_trimmed(&interface_dir.join("modalias")).as_deref().and_then(parse_usb_modalias)
        else {
            continue;
        };
        let Some(product) = D4xxProduct::from_product_id(pid).filter(|_| vid == INTEL_VID) else {
            continue;
        };
        let Some(interface) = read_trimmed(&interface_dir.join("bInterfaceNumber"))
            .and_then(|s| u8::from_str_radix(&s, 16).ok())
        else {
            continue;
        };
        let Some(usb_dir) = interface_dir.parent().map(Path::to_path_buf) else {
            continue;
        };
        nodes.push(Node { number, interface, product, usb_dir });
    }

    // Group by USB device, then by interface, nodes in number order.
    let mut by_device: BTreeMap<PathBuf, (D4xxProduct, BTreeMap<u8, Vec<u32>>)> = BTreeMap::new();
    for n in nodes {
        let slot = by_device.entry(n.usb_dir).or_insert_with(|| (n.product, BTreeMap::new()));
        slot.1.entry(n.interface).or_default().push(n.number);
    }
    let mut out = Vec::new();
    for (usb_dir, (product, interfaces)) in by_device {
        let port = read_trimmed(&usb_dir.join("devpath"))
            .map(|p| {
                let bus = read_trimmed(&usb_dir.join("busnum")).unwrap_or_default();
                format!("{bus}-{p}")
            })
            .or_else(|| usb_dir.file_name().map(|f| f.to_string_lossy().into_owned()))
            .unwrap_or_default();
        let mut dev = DiscoveredDevice {
            product,
            port,
            bus: read_trimmed(&usb_dir.join("busnum")).and_then(|s| s.parse().ok()),
            address: read_trimmed(&usb_dir.join("devnum")).and_then(|s| s.parse().ok()),
            usb_serial: read_trimmed(&usb_dir.join("serial")),
            usb_version: read_trimmed(&usb_dir.join("version")),
            depth: None,
            infrared: None,
            color: None,
            other: Vec::new(),
        };
        for (interface, mut numbers) in interfaces {
            numbers.sort_unstable();
            let pairs = pair_nodes(&numbers, dev_root);
            let mut pairs = pairs.into_iter();
            if interface == DEPTH_INTERFACE {
                dev.depth = pairs.next();
                dev.infrared = pairs.next();
                if product.color_interface() == DEPTH_INTERFACE {
                    dev.color = pairs.next();
                }
            } else if interface == product.color_interface() {
                dev.color = pairs.next();
            }
            dev.other.extend(pairs);
        }
        out.push(dev);
    }
    out.sort_by(|a, b| a.port.cmp(&b.port));
    Ok(out)
}

/// Pairs sorted node numbers into (capture, metadata = capture + 1).
fn pair_nodes(numbers: &[u32], dev_root: &Path) -> Vec<StreamNodes> {
    let node = |n: u32| dev_root.join(format!("video{n}"));
    let mut out = Vec::new();
    let mut i = 0;
    while i < numbers.len() {
        let capture = numbers[i];
        let metadata = numbers.get(i + 1).copied().filter(|&m| m == capture + 1);
        i += if metadata.is_some() { 2 } else { 1 };
        out.push(StreamNodes { capture: node(capture), metadata: metadata.map(node) });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modalias() {
        assert_eq!(
            parse_usb_modalias("usb:v8086p0AD3d5013dcEFdsc02dp01ic0Eisc01ip00in00\n"),
            Some((0x8086, 0x0AD3))
        );
        assert_eq!(parse_usb_modalias("pci:v00008086d"), None);
        assert_eq!(parse_usb_modalias("usb:v80"), None);
        assert_eq!(D4xxProduct::from_product_id(0x0AD3), Some(D4xxProduct::D415));
        assert_eq!(D4xxProduct::from_product_id(0x0ADB), None);
    }

    #[test]
    fn nodes_pair_capture_with_next_number() {
        let dev = Path::new("/dev");
        let pairs = pair_nodes(&[0, 1, 2, 3, 4, 5], dev);
        assert_eq!(pairs.len(), 3);
        assert_eq!(pairs[2].capture, dev.join("video4"));
        assert_eq!(pairs[2].metadata, Some(dev.join("video5")));
        // A capture node without metadata partner (old kernel) stays alone.
        let pairs = pair_nodes(&[2, 4, 5], dev);
        assert_eq!(pairs[0], StreamNodes { capture: dev.join("video2"), metadata: None });
        assert_eq!(pairs[1].metadata, Some(dev.join("video5")));
        assert_eq!(D4xxProduct::D405.color_interface(), DEPTH_INTERFACE);
        assert_eq!(D4xxProduct::D405.default_depth_scale_m(), 1e-4);
    }
}
