//! Integration tests: mesh file formats (`glint::geometry::mesh_io`) and object models
//! (`glint::geometry::model`) on hand-written fixtures (tests/data/mesh_io, made by
//! `make_fixtures.py` there), generated variants and the real BOP meshes in
//! ../shared/models/public.

use std::path::{Path, PathBuf};

use glint::geometry::mesh::TriMesh;
use glint::geometry::mesh_io::{
    load_bop_model, obj_bytes, ply_bytes, read_mesh, read_obj, read_ply, read_stl, stl_bytes,
    write_obj, write_ply, write_stl, MeshIoError, PlyFormat, StlFormat,
};
use glint::geometry::model::{diameter, sample_surface, ModelError, ModelParams, ObjectModel};
use glint::geometry::models_info::{read_models_info, MM_PER_M};
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::support::{shared_models, test_data};

/// Agreement of our diameters with models_info.json (1e-6 mm, see its use).
const DIAMETER_TOL_M: f64 = 1e-9;

fn fixture(name: &str) -> PathBuf {
    test_data().join("mesh_io").join(name)
}

/// |Signed volume| after flipping triangles so that every edge is used once in each
/// direction (breadth-first propagation over edge neighbours; closed manifolds only).
fn consistently_oriented_volume(mesh: &TriMesh) -> f64 {
    use std::collections::{HashMap, VecDeque};
    let mut by_edge: HashMap<(u32, u32), Vec<usize>> = HashMap::new();
    for (t, tri) in mesh.triangles.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            by_edge.entry((a.min(b), a.max(b))).or_default().push(t);
        }
    }
    let mut tris: Vec<Option<[u32; 3]>> = vec![None; mesh.triangles.len()];
    let mut volume = 0.0;
    for seed in 0..tris.len() {
        if tris[seed].is_some() {
            continue;
        }
        tris[seed] = Some(mesh.triangles[seed]);
        let mut queue = VecDeque::from([seed]);
        let mut component = 0.0;
        while let Some(t) = queue.pop_front() {
            let Some(tri) = tris[t] else { continue };
            let [a, b, c] = tri.map(|i| mesh.vertices[i as usize].coords);
            component += a.dot(&b.cross(&c)) / 6.0;
            for k in 0..3 {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                for &n in &by_edge[&(a.min(b), a.max(b))] {
                    if tris[n].is_none() {
                        let mut other = mesh.triangles[n];
                        // Consistent when the neighbour walks the shared edge as b → a.
                        if (0..3).any(|j| other[j] == a && other[(j + 1) % 3] == b) {
                            other.swap(1, 2);
                        }
                        tris[n] = Some(other);
                        queue.push_back(n);
                    }
                }
            }
        }
        volume += component.abs();
    }
    volume
}

/// A mesh with every attribute, awkward coordinates (not representable in f32) included.
fn attributed_mesh() -> Result<TriMesh, MeshIoError> {
    let mut m = read_mesh(&fixture("cube_quads_ascii.ply"))?;
    for (i, v) in m.vertices.iter_mut().enumerate() {
        *v = Point3::from(v.coords * 0.1 + Vector3::new(1e-9 * i as f64, 1.0 / 3.0, -0.7));
    }
    Ok(m)
}

#[test]
fn fixtures_of_every_format_load() {
    let cube = read_mesh(&fixture("cube_quads_ascii.ply")).unwrap();
    assert_eq!((cube.vertices.len(), cube.triangles.len()), (8, 12));
    assert!(cube.topology().is_watertight(), "{:?}", cube.topology());
    assert!((cube.signed_volume() - 1.0).abs() < 1e-12);
    assert_eq!(cube.colors.as_ref().unwrap()[3], [90, 165, 7]);
    let n = cube.normals.as_ref().unwrap()[7];
    assert!((n - Vector3::new(1.0, 1.0, 1.0).normalize()).norm() < 1e-6);

    for name in ["tetra_binary_le.ply", "tetra_binary_be.ply", "tetra_ascii.stl"] {
        let t = read_mesh(&fixture(name)).unwrap();
        assert_eq!((t.vertices.len(), t.triangles.len()), (4, 4), "{name}");
        assert!(t.topology().is_watertight(), "{name}");
        assert!((t.signed_volume() - 1.0 / 6.0).abs() < 1e-12, "{name}");
    }
    let t = read_mesh(&fixture("tetra_binary_solid_header.stl")).unwrap();
    assert_eq!(t.vertices.len(), 4);
    assert!(t.topology().is_watertight());

    // Concave caps: a fan from the first corner would overlap itself; ear clipping keeps the
    // prism closed with the exact volume.
    let l = read_mesh(&fixture("lprism.obj")).unwrap();
    assert_eq!(l.vertices.len(), 12);
    assert_eq!(l.triangles.len(), 2 * 4 + 6 * 2);
    assert!(l.topology().is_watertight(), "{:?}", l.topology());
    assert_eq!(l.topology().degenerate_triangles, 0);
    assert!((l.signed_volume() - 6.0).abs() < 1e-12, "{}", l.signed_volume());
    assert!((l.area() - (2.0 * 3.0 + 2.0 * 8.0)).abs() < 1e-12);
    assert_eq!(l.normals.as_ref().unwrap()[0], Vector3::new(0.0, 0.0, -1.0));
}

/// Each malformed fixture fails with the expected variant and a message naming the file and
/// the location.
#[test]
fn malformed_fixtures_fail_naming_file_and_place() {
    type Check = fn(&MeshIoError) -> bool;
    let cases: [(&str, Check, &str); 14] = [
        ("bad_no_end_header.ply", |e| matches!(e, MeshIoError::Header { .. }), "end_header"),
        ("bad_format.ply", |e| matches!(e, MeshIoError::Unsupported { .. }), "middle"),
        ("bad_property_type.ply", |e| matches!(e, MeshIoError::Header { line: 4, .. }), "float128"),
        (
            "bad_truncated_binary.ply",
            |e| matches!(e, MeshIoError::PlyData { index: 3, .. }),
            "truncated",
        ),
        ("bad_absurd_count.ply", |e| matches!(e, MeshIoError::AbsurdCount { .. }), "vertex"),
        ("bad_absurd_list.ply", |e| matches!(e, MeshIoError::PlyData { index: 0, .. }), "255"),
        ("bad_nan.ply", |e| matches!(e, MeshIoError::PlyData { index: 1, .. }), "`y`"),
        ("bad_index.ply", |e| matches!(e, MeshIoError::IndexOutOfRange { index: 3, .. }), "face 0"),
        ("bad_index.obj", |e| matches!(e, MeshIoError::IndexOutOfRange { index: 9, .. }), "line 5"),
        ("bad_nan.obj", |e| matches!(e, MeshIoError::NonFinite { .. }), "line 2"),
        ("bad_syntax.obj", |e| matches!(e, MeshIoError::Syntax { line: 5, .. }), "vn"),
        ("bad_truncated.stl", |e| matches!(e, MeshIoError::Truncated { .. }), "5 triangles"),
        ("bad_facet.stl", |e| matches!(e, MeshIoError::Stl { triangle: 1, .. }), "4 corners"),
        ("bad_nan.stl", |e| matches!(e, MeshIoError::Stl { triangle: 0, .. }), "non-finite"),
    ];
    for (name, check, needle) in cases {
        let e = read_mesh(&fixture(name)).unwrap_err();
        let msg = e.to_string();
        assert!(check(&e), "{name}: unexpected {e:?}");
        assert!(msg.contains(name) && msg.contains(needle), "{name}: `{msg}` lacks `{needle}`");
    }
    let e = read_mesh(Path::new("/nonexistent/x.ply")).unwrap_err();
    assert!(matches!(e, MeshIoError::Io { .. }) && e.to_string().contains("/nonexistent/x.ply"));
}

#[test]
fn ply_round_trips_every_format_exactly() {
    let mesh = attributed_mesh().unwrap();
    let dir = tempfile::tempdir().unwrap();
    for format in [PlyFormat::Ascii, PlyFormat::BinaryLittleEndian, PlyFormat::BinaryBigEndian] {
        let path = dir.path().join(format!("{format:?}.ply"));
        write_ply(&path, &mesh, format).unwrap();
        assert_eq!(read_mesh(&path).unwrap(), mesh, "{format:?}");
        let mut bare = mesh.clone();
        bare.normals = None;
        bare.colors = None;
        assert_eq!(read_ply(&ply_bytes(&bare, format), "bare").unwrap(), bare, "{format:?}");
    }
    assert_eq!(PlyFormat::default(), PlyFormat::BinaryLittleEndian);
}

#[test]
fn obj_and_stl_round_trip() {
    let mut mesh = attributed_mesh().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.obj");
    write_obj(&path, &mesh).unwrap();
    assert_eq!(read_mesh(&path).unwrap(), mesh);
    mesh.normals = None;
    mesh.colors = None;
    assert_eq!(read_obj(&obj_bytes(&mesh), "m.obj").unwrap(), mesh);
    for format in [StlFormat::Ascii, StlFormat::Binary] {
        let path = dir.path().join(format!("m_{format:?}.stl"));
        write_stl(&path, &mesh, format).unwrap();
        let back = read_mesh(&path).unwrap();
        // STL stores a soup; welding restores the shared corners in first-use order.
        assert_eq!(back.vertices.len(), mesh.vertices.len(), "{format:?}");
        assert_eq!(back.triangles.len(), mesh.triangles.len(), "{format:?}");
        assert!(back.topology().is_watertight(), "{format:?}");
        let tol = if format == StlFormat::Ascii { 1e-15 } else { 1e-7 };
        for t in 0..mesh.triangles.len() {
            for (a, b) in mesh.corners(t).iter().zip(back.corners(t)) {
                assert!((a - b).norm() < tol, "{format:?} triangle {t}");
            }
        }
        assert!((back.signed_volume() / mesh.signed_volume() - 1.0).abs() < 1e-5);
    }
}

#[test]
fn generated_malformations_are_errors() {
    let mesh = read_mesh(&fixture("tetra_binary_le.ply")).unwrap();
    let bin = ply_bytes(&mesh, PlyFormat::BinaryLittleEndian);
    let text = String::from_utf8_lossy(&bin).into_owned();
    // A face count beyond the bytes left.
    let big = bin.clone();
    let at = text.find("element face 4").unwrap();
    let mut patched = big[..at].to_vec();
    patched.extend_from_slice(b"element face 99999");
    patched.extend_from_slice(&big[at + 14..]);
    let e = read_ply(&patched, "gen.ply").unwrap_err();
    assert!(matches!(e, MeshIoError::AbsurdCount { count: 99999, .. }), "{e}");
    // A face count that fits the bytes left but not the data: truncated at record 4.
    let patched = [&big[..at], b"element face 5".as_slice(), &big[at + 14..]].concat();
    let e = read_ply(&patched, "gen.ply").unwrap_err();
    assert!(matches!(e, MeshIoError::PlyData { index: 4, .. }), "{e}");
    assert!(e.to_string().contains("truncated"), "{e}");
    // Same for ascii: 10⁹ vertices in a few hundred bytes.
    let ascii = String::from_utf8(ply_bytes(&mesh, PlyFormat::Ascii)).unwrap();
    let e =
        read_ply(ascii.replace("vertex 4", "vertex 1000000000").as_bytes(), "gen.ply").unwrap_err();
    assert!(matches!(e, MeshIoError::AbsurdCount { count: 1_000_000_000, .. }), "{e}");
    // No faces at all.
    let no_faces = ascii.replace("element face 4", "element face 0");
    let e = read_ply(no_faces.as_bytes(), "gen.ply").unwrap_err();
    assert!(matches!(e, MeshIoError::InvalidMesh { .. }), "{e}");
    // A binary STL whose count claims 2³² − 1 triangles.
    let mut stl = stl_bytes(&mesh, StlFormat::Binary);
    stl[80..84].copy_from_slice(&u32::MAX.to_le_bytes());
    stl[..5].copy_from_slice(b"hello");
    assert!(read_stl(&stl, "gen.stl").is_err());
    // Short STL.
    assert!(matches!(read_stl(b"xx", "gen.stl"), Err(MeshIoError::Truncated { .. })));
    // Unknown format through read_mesh.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("m.xyz");
    std::fs::write(&p, b"\x01\x02\x03").unwrap();
    let e = read_mesh(&p).unwrap_err();
    assert!(matches!(e, MeshIoError::Unsupported { .. }) && e.to_string().contains("m.xyz"));
    // Unknown extension, PLY magic: sniffed.
    let p = dir.path().join("m.dat");
    std::fs::write(&p, &bin).unwrap();
    assert_eq!(read_mesh(&p).unwrap(), read_ply(&bin, "x").unwrap());
}

/// A format reader.
type Reader = fn(&[u8], &str) -> Result<TriMesh, MeshIoError>;

/// Fuzz-style: truncate and corrupt a valid binary PLY (and STL, OBJ) at many seeded
/// positions. Every result is an error or a mesh that validates; nothing panics.
#[test]
fn corrupted_files_never_panic() {
    let mesh = attributed_mesh().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2025);
    let inputs: [(Vec<u8>, Reader); 5] = [
        (ply_bytes(&mesh, PlyFormat::BinaryLittleEndian), read_ply),
        (ply_bytes(&mesh, PlyFormat::BinaryBigEndian), read_ply),
        (ply_bytes(&mesh, PlyFormat::Ascii), read_ply),
        (stl_bytes(&mesh, StlFormat::Binary), read_stl),
        (obj_bytes(&mesh), read_obj),
    ];
    let (mut errors, mut oks) = (0usize, 0usize);
    for (k, (bytes, read)) in inputs.iter().enumerate() {
        // Every truncation of a binary PLY is an error (the last byte is data).
        for cut in 0..bytes.len() {
            let r = read(&bytes[..cut], "fuzz");
            if k < 2 {
                assert!(r.is_err(), "input {k} cut at {cut} parsed");
            }
            if let Ok(m) = r {
                m.validate().unwrap();
            }
        }
        for _ in 0..3000 {
            let mut b = bytes.clone();
            for _ in 0..rng.random_range(1..5) {
                let i = rng.random_range(0..b.len());
                b[i] = rng.random();
            }
            let cut =
                if rng.random::<f64>() < 0.3 { rng.random_range(0..b.len()) } else { b.len() };
            match read(&b[..cut], "fuzz") {
                Ok(m) => {
                    m.validate().unwrap();
                    oks += 1;
                }
                Err(e) => {
                    assert!(e.to_string().contains("fuzz"), "{e}");
                    errors += 1;
                }
            }
        }
    }
    assert!(errors > 1000 && oks > 100, "errors {errors}, oks {oks}");
    // A real model as binary PLY: every 5th truncation is an error, corruptions never panic.
    let real = read_mesh(&shared_models().join("obj_000001.ply")).unwrap();
    let bytes = ply_bytes(&real, PlyFormat::BinaryLittleEndian);
    for cut in (0..bytes.len()).step_by(5) {
        assert!(read_ply(&bytes[..cut], "fuzz").is_err(), "cut at {cut} parsed");
    }
    for _ in 0..500 {
        let mut b = bytes.clone();
        for _ in 0..rng.random_range(1..8) {
            let i = rng.random_range(0..b.len());
            b[i] = rng.random();
        }
        if let Ok(m) = read_ply(&b, "fuzz") {
            m.validate().unwrap();
        }
    }
}

#[test]
fn every_shared_model_loads_with_its_diameter() {
    let dir = shared_models();
    let infos = read_models_info(&dir.join("models_info.json")).unwrap();
    assert_eq!(infos.len(), 5);
    for (&obj_id, info) in &infos {
        let path = dir.join(format!("obj_{obj_id:06}.ply"));
        let mm = read_mesh(&path).unwrap();
        let m = load_bop_model(&path).unwrap();
        assert_eq!(m.vertices.len(), mm.vertices.len());
        let topo = m.topology();
        println!(
            "obj {obj_id}: {} vertices, {} triangles, {topo:?}, volume {:.1} mm³",
            m.vertices.len(),
            m.triangles.len(),
            m.signed_volume() * MM_PER_M.powi(3)
        );
        // All are closed 2-manifolds; model 4 (the shoulder screw, as trimesh ships it) has
        // 155 edges whose two triangles disagree in orientation.
        assert_eq!((topo.boundary_edges, topo.non_manifold_edges), (0, 0), "obj {obj_id}");
        assert_eq!(topo.degenerate_triangles, 0, "obj {obj_id}");
        if obj_id == 4 {
            assert_eq!(topo.misoriented_edges, 155);
        } else {
            assert!(topo.is_watertight(), "obj {obj_id}: {topo:?}");
        }
        assert!(m.signed_volume() > 0.0, "obj {obj_id} is inside out");
        let d = diameter(&m.vertices);
        assert_eq!(d, glint::geometry::model::diameter_exhaustive(&m.vertices), "obj {obj_id}");
        // models_info.json was computed before the vertices were rounded to the 8 decimals
        // of the file: they agree to 10⁻⁶ mm.
        let want = info.diameter / MM_PER_M;
        assert!((d - want).abs() < DIAMETER_TOL_M, "obj {obj_id}: {d} vs {want}");
        let (lo, hi) = mm.bounding_box().unwrap();
        assert!((lo.x - info.min_x).abs() < 1e-4 && (hi.y - lo.y - info.size_y).abs() < 1e-4);
    }
}

#[test]
fn shared_object_models_have_consistent_voxels_and_samples() {
    let params = ModelParams::default();
    let infos = read_models_info(&shared_models().join("models_info.json")).unwrap();
    for (&obj_id, info) in &infos {
        let m = ObjectModel::from_bop(&shared_models(), obj_id, &params).unwrap();
        assert_eq!(m.obj_id, obj_id);
        assert!((m.diameter_m - info.diameter / MM_PER_M).abs() < DIAMETER_TOL_M);
        // Model 4 has misoriented patches, so its signed volume is wrong; reorient first.
        let (vox, vol) = (m.voxels.volume_m3(), consistently_oriented_volume(&m.mesh));
        println!(
            "obj {obj_id}: voxels {:?} occupied {} → {:.0} mm³ vs mesh {:.0} mm³ ({:+.1}%)",
            m.voxels.dims,
            m.voxels.occupied_count(),
            vox * 1e9,
            vol * 1e9,
            100.0 * (vox / vol - 1.0)
        );
        assert!((vox / vol - 1.0).abs() < 0.08, "obj {obj_id}: {vox} vs {vol}");
        assert_eq!(m.samples.points.len(), params.n_surface_samples);
        assert_eq!(m.samples, sample_surface(&m.mesh, params.n_surface_samples, params.seed));
        let outside = Point3::from(m.mesh.bounding_box().unwrap().1.coords * 1.5);
        assert!(!m.voxels.is_occupied_at(&outside));
        let expected_syms = match obj_id {
            3 | 5 => 2,
            4 => 180,
            _ => 1,
        };
        assert_eq!(m.symmetries.len(), expected_syms, "obj {obj_id}");
    }
    let e = ObjectModel::from_bop(&shared_models(), 77, &params).unwrap_err();
    assert!(matches!(e, ModelError::MissingObject { obj_id: 77, .. }), "{e}");
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(shared_models().join("models_info.json"), dir.path().join("models_info.json"))
        .unwrap();
    let e = ObjectModel::from_bop(dir.path(), 1, &params).unwrap_err();
    assert!(
        matches!(e, ModelError::MissingFile { .. }) && e.to_string().contains("obj_000001.ply"),
        "{e}"
    );
}
