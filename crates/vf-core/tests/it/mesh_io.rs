//! `mesh_io`: robustness (random bytes, truncations), round trips through test-only
//! writers, and the real TRIDENT files.

use std::fmt::Write as _;
use std::path::PathBuf;

use proptest::prelude::*;
use vf_core::mesh_io::*;

// ---- test-only writers ------------------------------------------------------------

fn write_binary_stl(m: &RawMesh, header: &[u8]) -> Vec<u8> {
    let mut out = vec![b' '; 80];
    out[..header.len()].copy_from_slice(header);
    out.extend_from_slice(&(m.triangles.len() as u32).to_le_bytes());
    for t in &m.triangles {
        out.extend_from_slice(&[0u8; 12]);
        for &i in t {
            for c in m.vertices[i as usize] {
                out.extend_from_slice(&(c as f32).to_le_bytes());
            }
        }
        out.extend_from_slice(&[0, 0]);
    }
    out
}

fn write_ascii_stl(m: &RawMesh) -> Vec<u8> {
    let mut s = String::from("solid test\n");
    for t in &m.triangles {
        s.push_str("  facet normal 0 0 0\n    outer loop\n");
        for &i in t {
            let v = m.vertices[i as usize];
            writeln!(s, "      vertex {:e} {:e} {:e}", v[0], v[1], v[2]).unwrap();
        }
        s.push_str("    endloop\n  endfacet\n");
    }
    s.push_str("endsolid test\n");
    s.into_bytes()
}

/// OBJ with mixed face forms and relative indices.
fn write_obj(m: &RawMesh) -> Vec<u8> {
    let mut s = String::from("# test\no t\n");
    for v in &m.vertices {
        writeln!(s, "v {:?} {:?} {:?}", v[0], v[1], v[2]).unwrap();
        s.push_str("vt 0 0\nvn 0 0 1\n");
    }
    let n = m.vertices.len() as i64;
    for (k, t) in m.triangles.iter().enumerate() {
        let r = |i: u32| match k % 4 {
            0 => format!("{}", i + 1),
            1 => format!("{}/1", i + 1),
            2 => format!("{}//1", i as i64 - n),
            _ => format!("{}/1/1", i + 1),
        };
        writeln!(s, "f {} {} {}", r(t[0]), r(t[1]), r(t[2])).unwrap();
    }
    s.into_bytes()
}

#[derive(Clone, Copy, Debug)]
enum PlyFmt {
    Ascii,
    Le,
    Be,
}

fn write_ply(m: &RawMesh, fmt: PlyFmt) -> Vec<u8> {
    let name = match fmt {
        PlyFmt::Ascii => "ascii",
        PlyFmt::Le => "binary_little_endian",
        PlyFmt::Be => "binary_big_endian",
    };
    let mut out = format!(
        "ply\nformat {name} 1.0\ncomment test\nelement vertex {}\nproperty double x\nproperty float nx\nproperty double y\nproperty double z\nelement face {}\nproperty list uchar int vertex_indices\nproperty uchar flags\nend_header\n",
        m.vertices.len(),
        m.triangles.len()
    )
    .into_bytes();
    let put = |out: &mut Vec<u8>, le: &[u8], be: &[u8], text: String| match fmt {
        PlyFmt::Ascii => out.extend_from_slice(text.as_bytes()),
        PlyFmt::Le => out.extend_from_slice(le),
        PlyFmt::Be => out.extend_from_slice(be),
    };
    for v in &m.vertices {
        put(
            &mut out,
            &v[0].to_le_bytes(),
            &v[0].to_be_bytes(),
            format!("{:?} ", v[0]),
        );
        put(
            &mut out,
            &1f32.to_le_bytes(),
            &1f32.to_be_bytes(),
            "1 ".into(),
        );
        put(
            &mut out,
            &v[1].to_le_bytes(),
            &v[1].to_be_bytes(),
            format!("{:?} ", v[1]),
        );
        put(
            &mut out,
            &v[2].to_le_bytes(),
            &v[2].to_be_bytes(),
            format!("{:?}\n", v[2]),
        );
    }
    for t in &m.triangles {
        put(&mut out, &[3], &[3], "3".into());
        for &i in t {
            let i = i as i32;
            put(
                &mut out,
                &i.to_le_bytes(),
                &i.to_be_bytes(),
                format!(" {i}"),
            );
        }
        put(&mut out, &[7], &[7], " 7\n".into());
    }
    out
}

/// Triangles as coordinate triples (independent of vertex numbering).
fn coordinate_triangles(m: &RawMesh) -> Vec<[[f64; 3]; 3]> {
    m.triangles
        .iter()
        .map(|t| t.map(|i| m.vertices[i as usize]))
        .collect()
}

fn raw_mesh_strategy() -> impl Strategy<Value = RawMesh> {
    (3usize..30).prop_flat_map(|nv| {
        (
            proptest::collection::vec(proptest::array::uniform3(-1e3f64..1e3), nv),
            proptest::collection::vec(proptest::array::uniform3(0..nv as u32), 1..40),
        )
            .prop_map(|(vertices, triangles)| RawMesh {
                vertices,
                triangles,
            })
    })
}

fn only_content_errors(r: Result<RawMesh, MeshLoadError>) -> Result<(), TestCaseError> {
    match r {
        Ok(_)
        | Err(MeshLoadError::Malformed { .. })
        | Err(MeshLoadError::Empty { .. })
        | Err(MeshLoadError::NonFiniteVertex { .. })
        | Err(MeshLoadError::IndexOutOfRange { .. }) => Ok(()),
        Err(e) => Err(TestCaseError::fail(format!("unexpected error kind {e:?}"))),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600), prefix in 0usize..4) {
        // Random bytes, and random bytes behind a plausible magic word.
        let magic: &[u8] = [&b""[..], b"solid x\n", b"ply\nformat ascii 1.0\nelement vertex 3\n", b"v 1 2 3\nf "][prefix];
        let mut input = magic.to_vec();
        input.extend_from_slice(&bytes);
        only_content_errors(parse_stl(&input, "r.stl"))?;
        only_content_errors(parse_obj(&input, "r.obj"))?;
        only_content_errors(parse_ply(&input, "r.ply"))?;
    }

    #[test]
    fn truncations_give_content_errors(mesh in raw_mesh_strategy(), cut in 0.0f64..1.0) {
        for bytes in [
            write_binary_stl(&mesh, b"solid but binary"),
            write_ascii_stl(&mesh),
            write_obj(&mesh),
            write_ply(&mesh, PlyFmt::Ascii),
            write_ply(&mesh, PlyFmt::Le),
            write_ply(&mesh, PlyFmt::Be),
        ] {
            let n = (bytes.len() as f64 * cut) as usize;
            let t = &bytes[..n];
            only_content_errors(parse_stl(t, "t.stl"))?;
            only_content_errors(parse_obj(t, "t.obj"))?;
            only_content_errors(parse_ply(t, "t.ply"))?;
        }
        // A truncated binary STL or binary PLY is always an error (size/length).
        let b = write_binary_stl(&mesh, b"x");
        let e = parse_stl(&b[..((b.len() as f64 * cut) as usize).min(b.len() - 1)], "t.stl");
        prop_assert!(matches!(e, Err(MeshLoadError::Malformed { .. })), "{:?}", e);
        let p = write_ply(&mesh, PlyFmt::Le);
        let e = parse_ply(&p[..((p.len() as f64 * cut) as usize).min(p.len() - 1)], "t.ply");
        prop_assert!(matches!(e, Err(MeshLoadError::Malformed { .. })), "{:?}", e);
    }

    #[test]
    fn round_trips_keep_the_triangles(mesh in raw_mesh_strategy()) {
        let expect = coordinate_triangles(&mesh);
        // f32 in binary STL.
        let expect32: Vec<[[f64; 3]; 3]> = expect.iter().map(|t| t.map(|v| v.map(|c| c as f32 as f64))).collect();
        for header in [&b"solid binary header"[..], b"plain header"] {
            let m = parse_stl(&write_binary_stl(&mesh, header), "r.stl").unwrap();
            prop_assert_eq!(coordinate_triangles(&m), expect32.clone());
            // Deduplication: no two vertices with identical bits.
            let mut bits: Vec<[u64; 3]> = m.vertices.iter().map(|v| v.map(f64::to_bits)).collect();
            bits.sort_unstable();
            bits.dedup();
            prop_assert_eq!(bits.len(), m.vertices.len());
        }
        let m = parse_stl(&write_ascii_stl(&mesh), "r.stl").unwrap();
        prop_assert_eq!(coordinate_triangles(&m), expect.clone());
        let m = parse_obj(&write_obj(&mesh), "r.obj").unwrap();
        prop_assert_eq!(coordinate_triangles(&m), expect.clone());
        prop_assert_eq!(&m, &mesh);
        for fmt in [PlyFmt::Ascii, PlyFmt::Le, PlyFmt::Be] {
            let m = parse_ply(&write_ply(&mesh, fmt), "r.ply").unwrap();
            prop_assert_eq!(&m, &mesh, "{:?}", fmt);
        }
    }
}

#[test]
fn load_mesh_by_extension_case_insensitive() {
    let dir = std::env::temp_dir().join(format!("vf-mesh-io-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mesh = RawMesh {
        vertices: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        triangles: vec![[0, 1, 2]],
    };
    for (name, bytes) in [
        ("a.STL", write_binary_stl(&mesh, b"")),
        ("b.Obj", write_obj(&mesh)),
        ("c.PLY", write_ply(&mesh, PlyFmt::Be)),
    ] {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        assert_eq!(load_mesh(&p).unwrap(), mesh, "{name}");
    }
    let e = load_mesh(&dir.join("x.vtk")).unwrap_err();
    assert!(matches!(e, MeshLoadError::UnsupportedFormat { .. }));
    std::fs::remove_dir_all(&dir).unwrap();
}

fn trident_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/trident")
}

#[test]
fn real_trident_files_load() {
    let dir = trident_dir();
    // (file, triangles stated in SOURCE.md, or 0 when it gives only a rounded count)
    let files = [
        ("bone_50k.stl", 49_996),
        ("bone_200k.stl", 199_998),
        ("carotids.stl", 39_452),
        ("optic_nerves.stl", 4_888),
        ("face_low.obj", 0),
        ("nose_low.obj", 0),
    ];
    for (name, triangles) in files {
        let path = dir.join(name);
        if !path.exists() {
            println!("SKIPPED: {} is absent", path.display());
            continue;
        }
        let m = load_mesh(&path).unwrap_or_else(|e| panic!("{e}"));
        if triangles > 0 {
            assert_eq!(m.triangles.len(), triangles, "{name}");
        } else {
            assert!(m.triangles.len() > 500, "{name}");
        }
        // STL vertices are shared: a closed-ish surface has about half as many
        // vertices as triangles, far fewer than 3 per triangle.
        if name.ends_with(".stl") {
            assert!(
                m.vertices.len() < m.triangles.len(),
                "{name}: {} vertices",
                m.vertices.len()
            );
        }
        // Millimetre-scale anatomy: extent between 1 cm and 50 cm.
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for v in &m.vertices {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        let extent = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
        assert!(
            extent > 10.0 && extent < 500.0,
            "{name}: extent {extent} mm"
        );
    }
}

/// Two triangles sharing two vertices, the last vertex NaN: its index among the
/// file's vertex records differs from its index after STL de-duplication (3).
fn mesh_with_a_nan_vertex() -> RawMesh {
    RawMesh {
        vertices: vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, f64::NAN, 0.0],
        ],
        triangles: vec![[0, 1, 2], [0, 2, 3]],
    }
}

/// The 1-based line of `bytes` (text) holding the first "NaN".
fn line_of_nan(bytes: &[u8]) -> usize {
    let text = std::str::from_utf8(bytes).unwrap();
    1 + text
        .lines()
        .position(|l| l.contains("NaN"))
        .expect("the writer wrote NaN")
}

fn non_finite(r: Result<RawMesh, MeshLoadError>) -> (usize, String, [f64; 3]) {
    match r {
        Err(MeshLoadError::NonFiniteVertex {
            vertex,
            location,
            position,
            ..
        }) => (vertex, location, position),
        other => panic!("expected NonFiniteVertex, got {other:?}"),
    }
}

#[test]
fn a_nan_vertex_is_named_by_its_index_and_place_in_the_file() {
    let m = mesh_with_a_nan_vertex();

    // STL: the NaN is the 6th vertex record (facet 1, corner 2), whatever the
    // de-duplication makes of it.
    let ascii = write_ascii_stl(&m);
    let (vertex, location, position) = non_finite(parse_stl(&ascii, "t.stl"));
    assert_eq!(vertex, 5);
    assert_eq!(location, format!("line {}", line_of_nan(&ascii)));
    assert!(position[1].is_nan() && position[0] == 0.0);
    let binary = write_binary_stl(&m, b"x");
    let (vertex, location, _) = non_finite(parse_stl(&binary, "t.stl"));
    assert_eq!(vertex, 5);
    // 84-byte header, 50 bytes per facet, 12 bytes of normal, 12 bytes per corner.
    assert_eq!(
        location,
        format!("triangle 1, corner 2, byte {}", 84 + 50 + 12 + 24)
    );
    let e = parse_stl(&binary, "t.stl").unwrap_err().to_string();
    assert!(e.contains("vertex 5") && e.contains("t.stl"), "{e}");

    // OBJ: the 4th `v` record, on its own line.
    let obj = write_obj(&m);
    let (vertex, location, _) = non_finite(parse_obj(&obj, "t.obj"));
    assert_eq!(vertex, 3);
    assert_eq!(location, format!("line {}", line_of_nan(&obj)));

    // PLY: the 4th vertex element; ASCII by line, binary by the record's first byte.
    let ply = write_ply(&m, PlyFmt::Ascii);
    let (vertex, location, _) = non_finite(parse_ply(&ply, "t.ply"));
    assert_eq!(vertex, 3);
    assert_eq!(location, format!("line {}", line_of_nan(&ply)));
    for fmt in [PlyFmt::Le, PlyFmt::Be] {
        let b = write_ply(&m, fmt);
        let header = b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        let (vertex, location, _) = non_finite(parse_ply(&b, "t.ply"));
        assert_eq!(vertex, 3, "{fmt:?}");
        // Each vertex record: x (f64), nx (f32), y (f64), z (f64) = 28 bytes.
        assert_eq!(location, format!("byte {}", header + 3 * 28), "{fmt:?}");
    }

    // Infinity is refused the same way.
    let mut inf = m.clone();
    inf.vertices[3] = [f64::INFINITY, 0.0, 0.0];
    let (vertex, _, position) = non_finite(parse_obj(&write_obj(&inf), "t.obj"));
    assert_eq!((vertex, position[0]), (3, f64::INFINITY));
}
