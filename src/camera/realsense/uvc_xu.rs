//! UVC extension-unit access through the uvcvideo driver's `UVCIOC_CTRL_QUERY` ioctl
//! (`linux/uvcvideo.h`; librealsense `src/linux/backend-v4l2.cpp` `set_xu`/`get_xu`), plus
//! the errno → [`TransportError`] mapping shared by the V4L2 backend.
//!
//! `struct uvc_xu_control_query` is declared by hand ([`UvcXuControlQuery`]): the `v4l`
//! crate's bindings cover `videodev2.h` only. Its layout is pinned by compile-time asserts
//! and, in the tests, compared against the system header compiled with `cc`.

use std::os::raw::{c_int, c_ulong};

use super::transport::{TransportError, XuQuery};

/// `struct uvc_xu_control_query` (`linux/uvcvideo.h`).
#[repr(C)]
#[derive(Debug)]
pub struct UvcXuControlQuery {
    /// Extension unit id (the D4xx depth XU is 3).
    pub unit: u8,
    /// Control selector.
    pub selector: u8,
    /// UVC request code (`UVC_SET_CUR`, `UVC_GET_CUR`, ...).
    pub query: u8,
    /// Size of `data` in bytes.
    pub size: u16,
    /// User buffer the driver reads from (SET_CUR) or writes to (GET_*).
    pub data: *mut u8,
}

/// ioctl type letter of uvcvideo's private ioctls.
const UVCIOC_TYPE: u8 = b'u';
/// ioctl number of `UVCIOC_CTRL_QUERY`.
const UVCIOC_CTRL_QUERY_NR: u8 = 0x21;

/// Bits of the command number field of an ioctl request (`asm-generic/ioctl.h`).
const IOC_NRBITS: u32 = 8;
/// Bits of the type field.
const IOC_TYPEBITS: u32 = 8;
/// Bits of the argument-size field.
const IOC_SIZEBITS: u32 = 14;
/// Shift of the type field.
const IOC_TYPESHIFT: u32 = IOC_NRBITS;
/// Shift of the size field.
const IOC_SIZESHIFT: u32 = IOC_TYPESHIFT + IOC_TYPEBITS;
/// Shift of the direction field.
const IOC_DIRSHIFT: u32 = IOC_SIZESHIFT + IOC_SIZEBITS;
/// Direction bit: userspace writes the argument.
const IOC_WRITE: u32 = 1;
/// Direction bit: userspace reads the argument.
const IOC_READ: u32 = 2;

/// `_IOWR(ty, nr, size)` of the generic Linux ioctl encoding (x86, x86-64, arm, arm64,
/// riscv; not the powerpc/mips/sparc variants, which glint does not target).
pub const fn ioc_iowr(ty: u8, nr: u8, size: usize) -> u32 {
    ((IOC_READ | IOC_WRITE) << IOC_DIRSHIFT)
        | ((size as u32) << IOC_SIZESHIFT)
        | ((ty as u32) << IOC_TYPESHIFT)
        | nr as u32
}

/// `UVCIOC_CTRL_QUERY` = `_IOWR('u', 0x21, struct uvc_xu_control_query)`; 0xC0107521 on
/// 64-bit targets (reference/realsense.md §3).
pub const UVCIOC_CTRL_QUERY: u32 =
    ioc_iowr(UVCIOC_TYPE, UVCIOC_CTRL_QUERY_NR, std::mem::size_of::<UvcXuControlQuery>());

// The kernel ABI: u8 unit, selector, query at 0..3, u16 size at 4, pointer aligned after.
const _: () = assert!(std::mem::offset_of!(UvcXuControlQuery, unit) == 0);
const _: () = assert!(std::mem::offset_of!(UvcXuControlQuery, selector) == 1);
const _: () = assert!(std::mem::offset_of!(UvcXuControlQuery, query) == 2);
const _: () = assert!(std::mem::offset_of!(UvcXuControlQuery, size) == 4);
const _: () = assert!(std::mem::offset_of!(UvcXuControlQuery, data) == 8);
#[cfg(target_pointer_width = "64")]
const _: () = assert!(std::mem::size_of::<UvcXuControlQuery>() == 16);
#[cfg(target_pointer_width = "64")]
const _: () = assert!(UVCIOC_CTRL_QUERY == 0xC010_7521);
#[cfg(target_pointer_width = "32")]
const _: () = assert!(std::mem::size_of::<UvcXuControlQuery>() == 12);

/// Largest XU control the D4xx has (the 1024-byte HWMONITOR); the size field is a u16.
pub const MAX_XU_CONTROL_SIZE: usize = u16::MAX as usize;

/// Errors that mean the device is gone: ENODEV (unregistered video device), ENXIO,
/// ESHUTDOWN (USB endpoint shut down), ENOENT (node removed). EPIPE (a stalled control)
/// is not among them: it stays an I/O error.
fn is_gone(errno: i32) -> bool {
    matches!(errno, libc::ENODEV | libc::ENXIO | libc::ESHUTDOWN | libc::ENOENT)
}

/// Maps an errno of a control ioctl (XU query, S_CTRL, S_FMT, ...) to a transport error:
/// gone → `Disconnected`; EIO/EAGAIN/EBUSY/ETIMEDOUT → `Busy` (librealsense retries these);
/// EINVAL/ERANGE → `Rejected`; anything else → `Io`.
pub fn map_control_errno(errno: i32, context: &str) -> TransportError {
    match errno {
        e if is_gone(e) => TransportError::Disconnected,
        libc::EIO | libc::EAGAIN | libc::EBUSY | libc::ETIMEDOUT => TransportError::Busy,
        libc::EINVAL | libc::ERANGE => TransportError::Rejected(format!(
            "{context}: {}",
            std::io::Error::from_raw_os_error(errno)
        )),
        e => TransportError::Io {
            context: context.to_owned(),
            source: std::io::Error::from_raw_os_error(e),
        },
    }
}

/// Maps an errno of a streaming ioctl (QBUF/DQBUF/STREAMON/poll): besides the "gone"
/// codes, EIO means disconnected here, since videobuf2 fails DQBUF with EIO once uvcvideo
/// flags the queue as errored on unplug.
pub fn map_stream_errno(errno: i32, context: &str) -> TransportError {
    match errno {
        e if is_gone(e) || e == libc::EIO => TransportError::Disconnected,
        libc::EINVAL => TransportError::Rejected(format!(
            "{context}: {}",
            std::io::Error::from_raw_os_error(errno)
        )),
        e => TransportError::Io {
            context: context.to_owned(),
            source: std::io::Error::from_raw_os_error(e),
        },
    }
}

/// Maps an `io::Error` through `map` (errors without an errno become `Io`).
pub fn map_io_error(
    e: std::io::Error,
    context: &str,
    map: fn(i32, &str) -> TransportError,
) -> TransportError {
    match e.raw_os_error() {
        Some(errno) => map(errno, context),
        None => TransportError::Io { context: context.to_owned(), source: e },
    }
}

/// One `UVCIOC_CTRL_QUERY` on `fd` (an open capture node of the interface holding the
/// unit). `data` is read for `SET_CUR` and written for the GET queries.
///
/// # Errors
/// Mapped with [`map_control_errno`]; a control larger than a u16 is `Rejected`.
pub fn xu_query(
    fd: c_int,
    unit: u8,
    selector: u8,
    query: XuQuery,
    data: &mut [u8],
) -> Result<(), TransportError> {
    let context = format!("XU query 0x{:02X} unit {unit} selector {selector}", query as u8);
    let size = u16::try_from(data.len()).map_err(|_| {
        TransportError::Rejected(format!("{context}: {} bytes exceed a u16", data.len()))
    })?;
    let mut q =
        UvcXuControlQuery { unit, selector, query: query as u8, size, data: data.as_mut_ptr() };
    // SAFETY: `q` is a valid `uvc_xu_control_query` whose `data` points to `size` writable
    // bytes that outlive the call; the request number encodes exactly this struct's size.
    let rc = unsafe {
        libc::ioctl(fd, UVCIOC_CTRL_QUERY as c_ulong as _, &mut q as *mut UvcXuControlQuery)
    };
    if rc < 0 {
        let errno = std::io::Error::last_os_error().raw_os_error().unwrap_or(libc::EIO);
        return Err(map_control_errno(errno, &context));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::Command;

    #[test]
    fn request_number_matches_the_documented_value() {
        // _IOWR('u', 0x21, 16 bytes) = dir 3 << 30 | 16 << 16 | 'u' << 8 | 0x21.
        assert_eq!(ioc_iowr(b'u', 0x21, 16), 0xC010_7521);
        // VIDIOC_QUERYBUF = _IOWR('V', 9, struct v4l2_buffer (88 B on 64-bit)).
        assert_eq!(ioc_iowr(b'V', 9, 88), 0xC058_5609);
        let querybuf = ioc_iowr(b'V', 9, std::mem::size_of::<v4l::v4l_sys::v4l2_buffer>());
        assert_eq!(querybuf as v4l::v4l2::vidioc::_IOC_TYPE, v4l::v4l2::vidioc::VIDIOC_QUERYBUF);
    }

    #[test]
    fn errno_mapping() {
        assert!(matches!(map_control_errno(libc::ENODEV, "x"), TransportError::Disconnected));
        assert!(matches!(map_control_errno(libc::EIO, "x"), TransportError::Busy));
        assert!(matches!(map_control_errno(libc::EBUSY, "x"), TransportError::Busy));
        assert!(matches!(map_control_errno(libc::EINVAL, "x"), TransportError::Rejected(_)));
        assert!(matches!(map_control_errno(libc::EACCES, "x"), TransportError::Io { .. }));
        assert!(matches!(map_stream_errno(libc::EIO, "x"), TransportError::Disconnected));
        assert!(matches!(map_stream_errno(libc::ENODEV, "x"), TransportError::Disconnected));
        assert!(matches!(map_stream_errno(libc::EPERM, "x"), TransportError::Io { .. }));
        let e =
            map_io_error(std::io::Error::from_raw_os_error(libc::ESHUTDOWN), "x", map_stream_errno);
        assert!(matches!(e, TransportError::Disconnected));
    }

    #[test]
    fn xu_query_on_a_non_uvc_fd_is_an_error_not_a_crash() {
        let file = std::fs::File::open("/dev/null").unwrap_or_else(|e| panic!("/dev/null: {e}"));
        let mut buf = [0u8; 4];
        let fd = std::os::fd::AsRawFd::as_raw_fd(&file);
        let e = xu_query(fd, 3, 2, XuQuery::GetCur, &mut buf).err();
        // /dev/null has no ioctls: ENOTTY → Io.
        assert!(matches!(e, Some(TransportError::Io { .. })), "{e:?}");
        let mut huge = vec![0u8; MAX_XU_CONTROL_SIZE + 1];
        let e = xu_query(fd, 3, 1, XuQuery::GetCur, &mut huge).err();
        assert!(matches!(e, Some(TransportError::Rejected(_))), "{e:?}");
    }

    /// Compiles a C program against the system's `linux/uvcvideo.h` and compares the
    /// struct size, field offsets and request number with the Rust declaration.
    #[test]
    fn layout_matches_the_kernel_header() {
        // Compile-only C probe with static assertions, so it checks the header of the target
        // the tests are built for: `GLINT_TEST_CC` names that target's compiler (the cross
        // script sets aarch64-linux-gnu-gcc), `cc` otherwise.
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("tempdir: {e}"));
        let src = dir.path().join("abi.c");
        let obj = dir.path().join("abi.o");
        let probe = format!(
            "#include <stddef.h>\n#include <linux/types.h>\n#include <linux/uvcvideo.h>\n\
             _Static_assert(sizeof(struct uvc_xu_control_query) == {}, \"size\");\n\
             _Static_assert(offsetof(struct uvc_xu_control_query, selector) == {}, \"selector\");\n\
             _Static_assert(offsetof(struct uvc_xu_control_query, query) == {}, \"query\");\n\
             _Static_assert(offsetof(struct uvc_xu_control_query, size) == {}, \"size field\");\n\
             _Static_assert(offsetof(struct uvc_xu_control_query, data) == {}, \"data\");\n\
             _Static_assert(UVCIOC_CTRL_QUERY == {}UL, \"UVCIOC_CTRL_QUERY\");\n",
            std::mem::size_of::<UvcXuControlQuery>(),
            std::mem::offset_of!(UvcXuControlQuery, selector),
            std::mem::offset_of!(UvcXuControlQuery, query),
            std::mem::offset_of!(UvcXuControlQuery, size),
            std::mem::offset_of!(UvcXuControlQuery, data),
            UVCIOC_CTRL_QUERY
        );
        std::fs::write(&src, probe).unwrap_or_else(|e| panic!("writing {}: {e}", src.display()));
        let compiler = std::env::var("GLINT_TEST_CC").unwrap_or_else(|_| "cc".to_string());
        let out = Command::new(&compiler)
            .arg("-c")
            .arg(&src)
            .arg("-o")
            .arg(&obj)
            .output()
            .unwrap_or_else(|e| panic!("running {compiler} (needed for this test): {e}"));
        assert!(
            out.status.success(),
            "{compiler} rejected the layout of linux/uvcvideo.h (or the header is missing: \
             install linux-libc-dev):\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}
