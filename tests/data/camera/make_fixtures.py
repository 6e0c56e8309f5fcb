"""Builds the D4xx calibration-table fixtures independently of the Rust code.

Layouts from reference/realsense.md §3 (librealsense ds-private.h / d400-private.h):
table_header {u16 version BE, u16 type, u32 size, u32 param, u32 crc32}, CRC-32 (zlib)
over every byte after the header, float3x3 column-major. Run: python3 make_fixtures.py
"""
import struct
import zlib


def seal(body: bytearray, version: int, table_type: int) -> bytes:
    crc = zlib.crc32(bytes(body[16:])) & 0xFFFFFFFF
    header = struct.pack(">H", version) + struct.pack("<HIII", table_type, len(body) - 16, 0, crc)
    body[0:16] = header
    return bytes(body)


def coefficients() -> bytes:
    b = bytearray(576)
    struct.pack_into("<9f", b, 16, 1.1, 0, 0, 0, 1.2, 0, 0.01, -0.02, 1)  # intrinsic_left
    struct.pack_into("<9f", b, 52, 1.3, 0, 0, 0, 1.4, 0, 0.03, -0.04, 1)  # intrinsic_right
    struct.pack_into("<9f", b, 88, 1, 0, 0, 0, 1, 0, 0, 0, 1)  # world2left_rot
    struct.pack_into("<9f", b, 124, 1, 0, 0, 0, 1, 0, 0, 0, 1)  # world2right_rot
    struct.pack_into("<f", b, 160, -55.0741)  # baseline mm
    struct.pack_into("<I", b, 164, 1)  # brown_model
    # rect_params[i] = (fx, fy, ppx, ppy): index 0 = 1080p, 3 = 848x480, 5 = 424x240.
    struct.pack_into("<4f", b, 256 + 16 * 0, 1380.5, 1380.25, 962.75, 538.5)
    struct.pack_into("<4f", b, 256 + 16 * 3, 421.0, 421.0, 424.5, 238.2398)
    struct.pack_into("<4f", b, 256 + 16 * 5, 210.5, 210.5, 212.25, 119.12)
    return seal(b, 0x0201, 25)


def rgb() -> bytes:
    b = bytearray(256)
    # Normalised intrinsics of the test-distortion.cpp camera at 1280x720:
    # fxn = fx / (w/2), pxn = ppx / (w/2) - 1, same for y.
    fxn, fyn = 904.170471 / 640, 905.155090 / 360
    pxn, pyn = 643.720581 / 640 - 1, 357.821259 / 360 - 1
    struct.pack_into("<9f", b, 16, fxn, 0, pxn, 0, fyn, pyn, 0, 0, 1)
    struct.pack_into("<5f", b, 52, 0.180086836, -0.534179211, -0.00139013783, 0.000118769123, 0.470662683)
    struct.pack_into("<3f", b, 72, 0.001, -0.002, 0.003)  # Rodrigues
    struct.pack_into("<3f", b, 84, -14.7, 0.1, 0.3)  # translation mm
    struct.pack_into("<HH", b, 144, 1920, 1080)
    # rotation_matrix_rect, column-major: a small rotation about z (cos, sin).
    c, s = 0.99995, 0.0099998
    struct.pack_into("<9f", b, 184, c, s, 0, -s, c, 0, 0, 0, 1)
    struct.pack_into("<3f", b, 220, -14.7, 0.1, 0.3)
    return seal(b, 0x0300, 32)


if __name__ == "__main__":
    open("d415_coefficients_table.bin", "wb").write(coefficients())
    open("d415_rgb_calibration_table.bin", "wb").write(rgb())
