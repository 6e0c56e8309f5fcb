//! Stream-mode negotiation for the V4L2 backend, as pure functions over what the nodes
//! enumerate (VIDIOC_ENUM_FMT / ENUM_FRAMESIZES / ENUM_FRAMEINTERVALS): which node is
//! depth or colour, which (format, size, rate) to set, and how `poll` events read.
//!
//! Rules (reference/realsense.md §2): depth is Z16 at exactly the configured size (the
//! intrinsics are per resolution); colour is the configured format, else another 4:2:2
//! format glint decodes (YUYV ⇄ YUY2 ⇄ UYVY), at exactly the configured size. The rate is
//! the requested one when offered, else the fastest offered rate below it, else the
//! slowest above it.

use super::formats::FourCc;
use super::transport::{StreamKind, StreamRequest};

/// One (format, size) a node offers, with its discrete frame rates.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeMode {
    /// Pixel format.
    pub format: FourCc,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Frame rates (fps), any order.
    pub fps: Vec<u32>,
}

/// The mode to set on a node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChosenMode {
    /// Pixel format.
    pub format: FourCc,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Frame rate, fps.
    pub fps: u32,
}

/// What a capture node streams, judged by its formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeRole {
    /// Offers Z16.
    Depth,
    /// Offers a colour 4:2:2 format and no Z16.
    Color,
    /// Offers only infrared formats (GREY / Y8I / Y16).
    Infrared,
    /// Anything else.
    Other,
}

/// Errors of mode negotiation.
#[derive(Debug, thiserror::Error)]
pub enum ModeError {
    /// No offered mode fits the request.
    #[error(
        "{kind:?} {width}x{height} @ {fps} fps ({formats}) is not offered; offered: {offered}"
    )]
    NotOffered {
        /// Stream.
        kind: StreamKind,
        /// Requested width.
        width: u32,
        /// Requested height.
        height: u32,
        /// Requested rate.
        fps: u32,
        /// Acceptable formats, comma-separated.
        formats: String,
        /// What the node lists.
        offered: String,
    },
}

/// Formats acceptable for a request, in order of preference.
pub fn acceptable_formats(req: &StreamRequest) -> Vec<FourCc> {
    match req.kind {
        StreamKind::Depth => vec![FourCc::Z16],
        StreamKind::Color => {
            let mut out = vec![req.format];
            for f in [FourCc::YUYV, FourCc::YUY2, FourCc::UYVY] {
                if !out.contains(&f) {
                    out.push(f);
                }
            }
            out
        }
    }
}

/// The node role from its formats.
pub fn classify_node(formats: &[FourCc]) -> NodeRole {
    if formats.contains(&FourCc::Z16) {
        NodeRole::Depth
    } else if formats.iter().any(|f| [FourCc::YUYV, FourCc::YUY2, FourCc::UYVY].contains(f)) {
        NodeRole::Color
    } else if formats.iter().any(|f| [FourCc::GREY, FourCc::Y8I, FourCc::Y16].contains(f)) {
        NodeRole::Infrared
    } else {
        NodeRole::Other
    }
}

/// Rate to use among `offered` for `requested`: exact, else the fastest below, else the
/// slowest above. `None` when nothing is offered.
pub fn choose_fps(offered: &[u32], requested: u32) -> Option<u32> {
    if offered.contains(&requested) {
        return Some(requested);
    }
    let below = offered.iter().copied().filter(|&f| f > 0 && f < requested).max();
    below.or_else(|| offered.iter().copied().filter(|&f| f > requested).min())
}

fn describe(modes: &[NodeMode]) -> String {
    if modes.is_empty() {
        return "nothing".to_owned();
    }
    modes
        .iter()
        .map(|m| {
            let mut fps = m.fps.clone();
            fps.sort_unstable();
            let fps: Vec<String> = fps.iter().map(u32::to_string).collect();
            format!("{} {}x{}@{}", m.format, m.width, m.height, fps.join("/"))
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// Picks the mode for `req` among `modes` (see the module rules).
///
/// # Errors
/// [`ModeError::NotOffered`] listing what the node offers.
pub fn choose_mode(modes: &[NodeMode], req: &StreamRequest) -> Result<ChosenMode, ModeError> {
    let formats = acceptable_formats(req);
    for format in &formats {
        let found = modes
            .iter()
            .filter(|m| m.format == *format && m.width == req.width && m.height == req.height)
            .find_map(|m| choose_fps(&m.fps, req.fps));
        if let Some(fps) = found {
            return Ok(ChosenMode { format: *format, width: req.width, height: req.height, fps });
        }
    }
    Err(ModeError::NotOffered {
        kind: req.kind,
        width: req.width,
        height: req.height,
        fps: req.fps,
        formats: formats.iter().map(|f| f.to_string()).collect::<Vec<_>>().join(", "),
        offered: describe(modes),
    })
}

/// Frame rate of a frame interval `numerator/denominator` seconds, rounded (30 for
/// 1/30 s, 6 for 1/6 s); `None` for a zero interval.
pub fn fps_from_interval(numerator: u32, denominator: u32) -> Option<u32> {
    if numerator == 0 || denominator == 0 {
        return None;
    }
    let fps = (f64::from(denominator) / f64::from(numerator)).round();
    (fps >= 1.0).then_some(fps as u32)
}

/// What one `pollfd.revents` means for a streaming node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PollEvent {
    /// Nothing happened.
    Idle,
    /// A buffer can be dequeued.
    Readable,
    /// The node was unregistered (unplug): `POLLHUP` or `POLLNVAL`.
    Gone,
    /// `POLLERR` without hang-up: the queue errored; DQBUF tells why.
    Error,
}

/// `poll(2)` event bits (the same on every Linux architecture glint targets).
pub mod poll_bits {
    /// Data readable.
    pub const POLLIN: i16 = 0x001;
    /// Priority data (V4L2 events).
    pub const POLLPRI: i16 = 0x002;
    /// Error.
    pub const POLLERR: i16 = 0x008;
    /// Hang-up.
    pub const POLLHUP: i16 = 0x010;
    /// Invalid fd.
    pub const POLLNVAL: i16 = 0x020;
    /// Normal data readable.
    pub const POLLRDNORM: i16 = 0x040;
}

/// Classifies `revents` (hang-up wins over data, data over error).
pub fn classify_poll(revents: i16) -> PollEvent {
    use poll_bits::*;
    if revents & (POLLHUP | POLLNVAL) != 0 {
        PollEvent::Gone
    } else if revents & (POLLIN | POLLRDNORM) != 0 {
        PollEvent::Readable
    } else if revents & POLLERR != 0 {
        PollEvent::Error
    } else {
        PollEvent::Idle
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mode(format: FourCc, width: u32, height: u32, fps: &[u32]) -> NodeMode {
        NodeMode { format, width, height, fps: fps.to_vec() }
    }

    fn req(kind: StreamKind, format: FourCc, width: u32, height: u32, fps: u32) -> StreamRequest {
        StreamRequest { kind, format, width, height, fps }
    }

    /// The D415 depth node's list (reference/realsense.md §2, subset).
    fn depth_modes() -> Vec<NodeMode> {
        vec![
            mode(FourCc::Z16, 1280, 720, &[6, 15, 30]),
            mode(FourCc::Z16, 848, 480, &[6, 15, 30, 60, 90]),
            mode(FourCc::Z16, 640, 480, &[6, 15, 30, 60, 90]),
        ]
    }

    #[test]
    fn exact_mode_is_chosen() {
        let m = choose_mode(&depth_modes(), &req(StreamKind::Depth, FourCc::Z16, 848, 480, 60))
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(m, ChosenMode { format: FourCc::Z16, width: 848, height: 480, fps: 60 });
    }

    #[test]
    fn rate_falls_back_below_then_above() {
        // 1280x720 has no 60: the fastest below (30).
        let m = choose_mode(&depth_modes(), &req(StreamKind::Depth, FourCc::Z16, 1280, 720, 60))
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(m.fps, 30);
        assert_eq!(choose_fps(&[15, 30], 5), Some(15));
        assert_eq!(choose_fps(&[], 30), None);
    }

    #[test]
    fn size_is_never_substituted_and_the_error_lists_the_offer() {
        let e = choose_mode(&depth_modes(), &req(StreamKind::Depth, FourCc::Z16, 1920, 1080, 30))
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("1920x1080"), "{e}");
        assert!(e.contains("Z16  1280x720@6/15/30"), "{e}");
    }

    #[test]
    fn colour_falls_back_to_another_422_format() {
        let modes =
            vec![mode(FourCc::UYVY, 1280, 720, &[30]), mode(FourCc::GREY, 1280, 720, &[30])];
        let m = choose_mode(&modes, &req(StreamKind::Color, FourCc::YUYV, 1280, 720, 30))
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(m.format, FourCc::UYVY);
        // Depth never accepts a colour format.
        let depth = req(StreamKind::Depth, FourCc::Z16, 1280, 720, 30);
        assert!(choose_mode(&modes, &depth).is_err());
    }

    #[test]
    fn nodes_are_classified_by_format() {
        assert_eq!(classify_node(&[FourCc::Z16]), NodeRole::Depth);
        assert_eq!(classify_node(&[FourCc::GREY, FourCc::Y8I, FourCc::Y16]), NodeRole::Infrared);
        assert_eq!(classify_node(&[FourCc::YUYV]), NodeRole::Color);
        assert_eq!(classify_node(&[FourCc(*b"MJPG")]), NodeRole::Other);
        assert_eq!(classify_node(&[]), NodeRole::Other);
    }

    #[test]
    fn intervals_and_poll_events() {
        assert_eq!(fps_from_interval(1, 30), Some(30));
        assert_eq!(fps_from_interval(333_333, 10_000_000), Some(30));
        assert_eq!(fps_from_interval(0, 30), None);
        assert_eq!(fps_from_interval(3, 1), None);
        use poll_bits::*;
        assert_eq!(classify_poll(0), PollEvent::Idle);
        assert_eq!(classify_poll(POLLIN | POLLRDNORM), PollEvent::Readable);
        assert_eq!(classify_poll(POLLERR | POLLHUP | POLLPRI), PollEvent::Gone);
        assert_eq!(classify_poll(POLLERR), PollEvent::Error);
        assert_eq!(classify_poll(POLLNVAL), PollEvent::Gone);
    }
}
