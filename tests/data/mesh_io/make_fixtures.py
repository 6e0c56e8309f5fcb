"""Writes the small mesh_io fixtures (run once: python3 make_fixtures.py). Text fixtures are
written verbatim; binary ones are packed with struct so every byte is explained here."""
import struct

TETRA_V = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)]
TETRA_F = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]


def w(name, data):
    with open(name, "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())


# --- valid -------------------------------------------------------------------------------
# Unit cube with quad faces, per-vertex normals and colours, an extra element, `vertex_index`.
cube_v = [((i & 1), (i >> 1) & 1, (i >> 2) & 1) for i in range(8)]
cube_q = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
lines = ["ply", "format ascii 1.0", "comment hand-written fixture", "obj_info quads",
         "element vertex 8", "property float x", "property float y", "property float z",
         "property float nx", "property float ny", "property float nz",
         "property uchar red", "property uchar green", "property uchar blue", "property uchar alpha",
         "element material 1", "property list uchar float coeffs",
         "element face 6", "property list uchar int vertex_index", "property ushort stl",
         "end_header"]
for i, (x, y, z) in enumerate(cube_v):
    n = [2 * c - 1 for c in (x, y, z)]
    s = 3 ** -0.5
    lines.append(f"{x} {y} {z} {n[0]*s:.6f} {n[1]*s:.6f} {n[2]*s:.6f} {30*i} {255-30*i} 7 255")
lines.append("3 0.5 0.25 1e-3")
for q in cube_q:
    lines.append("4 " + " ".join(map(str, q)) + " 0")
w("cube_quads_ascii.ply", "\n".join(lines) + "\n")

# Tetrahedron, binary little endian, float xyz, trimesh-style `ushort stl` after each face.
hdr = ("ply\nformat binary_little_endian 1.0\ncomment trimesh-like\nelement vertex 4\n"
       "property float x\nproperty float y\nproperty float z\nelement face 4\n"
       "property list uchar int vertex_indices\nproperty ushort stl\nend_header\n").encode()
body = b"".join(struct.pack("<3f", *v) for v in TETRA_V)
body += b"".join(struct.pack("<B3iH", 3, *f, 9) for f in TETRA_F)
w("tetra_binary_le.ply", hdr + body)

# Tetrahedron, binary big endian, double xyz with an int8 property first, uint list counts,
# an extra element after the faces.
hdr = ("ply\nformat binary_big_endian 1.0\nelement vertex 4\nproperty int8 flag\n"
       "property double x\nproperty double y\nproperty double z\nelement face 4\n"
       "property list uint uint32 vertex_indices\nelement edge 2\nproperty int v1\n"
       "property int v2\nend_header\n").encode()
body = b"".join(struct.pack(">b3d", -1, *v) for v in TETRA_V)
body += b"".join(struct.pack(">I3I", 3, *f) for f in TETRA_F)
body += struct.pack(">4i", 0, 1, 2, 3)
w("tetra_binary_be.ply", hdr + body)

# L-shaped prism (concave hexagon caps, 2 units tall): area-checked ear clipping, every
# corner form, negative indices, statements that are ignored.
obj = """# L prism, volume 3 * 2 = 6
mtllib l.mtl
o lprism
g caps
v 0 0 0
v 2 0 0
v 2 1 0
v 1 1 0
v 1 2 0
v 0 2 0
v 0 0 2
v 2 0 2
v 2 1 2
v 1 1 2
v 1 2 2
v 0 2 2
vt 0 0
vt 1 0
vt 1 1
vn 0 0 -1
vn 0 0 1
usemtl steel
s off
f 6//1 5//1 4//1 3//1 2//1 1//1
f 7/1/2 8/2/2 9/3/2 10/1/2 11/2/2 12/3/2
g sides
f 1 2 8 7
f 2/1 3/2 9/3 8/1
f 3 4 10 9
f -9 -8 -2 -3
f 5 6 12 11
f 6 1 7 12
"""
w("lprism.obj", obj)

stl = "solid tetra\n"
for f in TETRA_F:
    stl += "  facet normal 0 0 0\n    outer loop\n"
    for i in f:
        stl += "      vertex %g %g %g\n" % TETRA_V[i]
    stl += "    endloop\n  endfacet\n"
stl += "endsolid tetra\n"
w("tetra_ascii.stl", stl)

def stl_bin(header, tris, count=None):
    out = header.ljust(80, b" ")[:80] + struct.pack("<I", len(tris) if count is None else count)
    for t in tris:
        out += struct.pack("<3f", 0, 0, 0)
        for v in t:
            out += struct.pack("<3f", *v)
        out += struct.pack("<H", 0)
    return out

tris = [[TETRA_V[i] for i in f] for f in TETRA_F]
w("tetra_binary_solid_header.stl", stl_bin(b"solid this header lies: the file is binary", tris))

# --- malformed ---------------------------------------------------------------------------
w("bad_no_end_header.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n")
w("bad_format.ply", "ply\nformat binary_middle_endian 1.0\nend_header\n")
w("bad_property_type.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float128 x\nend_header\n")
hdr = ("ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\n"
       "property float y\nproperty float z\nelement face 4\n"
       "property list uchar int vertex_indices\nend_header\n").encode()
full = b"".join(struct.pack("<3f", *v) for v in TETRA_V)
full += b"".join(struct.pack("<B3i", 3, *f) for f in TETRA_F)
w("bad_truncated_binary.ply", hdr + full[:-7])
w("bad_absurd_count.ply", hdr.replace(b"vertex 4", b"vertex 4000000000") + full)
w("bad_absurd_list.ply", hdr + full[:48] + struct.pack("<B3i", 255, 0, 1, 2))
w("bad_nan.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
  "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
  "0 0 0\n1 nan 0\n0 1 0\n3 0 1 2\n")
w("bad_index.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
  "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
  "0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n")
w("bad_index.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 9\n")
w("bad_nan.obj", "v 0 0 0\nv inf 0 0\nv 0 1 0\nf 1 2 3\n")
w("bad_syntax.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nvn 0 0\n")
w("bad_truncated.stl", stl_bin(b"binary", tris, count=5))
w("bad_facet.stl", stl.replace("      vertex 0 0 1\n", "      vertex 0 0 1\n      vertex 1 1 1\n", 1))
w("bad_nan.stl", stl.replace("vertex 1 0 0", "vertex 1 nan 0", 1))
