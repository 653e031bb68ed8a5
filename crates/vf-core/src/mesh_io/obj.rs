//! Wavefront OBJ (`v` and `f` records).

use std::path::PathBuf;

use super::{MeshLoadError, RawMesh, check_finite, fan, finish, malformed, parse_xyz};

/// Parses a Wavefront OBJ file: `v x y z [w]` vertices and `f` polygons (fan
/// triangulated; `v`, `v/vt`, `v//vn`, `v/vt/vn` forms; one-based or negative
/// relative indices). Every other record is ignored. `source` names the file in
/// errors. Units and frame are the file's.
pub fn parse_obj(bytes: &[u8], source: &str) -> Result<RawMesh, MeshLoadError> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        malformed(
            source,
            format!("byte {}", e.valid_up_to()),
            "not UTF-8 text",
        )
    })?;
    let mut mesh = RawMesh::default();
    // Faces may (against the specification, but in practice) refer to vertices that
    // are defined later; positive indices are therefore checked at the end.
    let mut faces_to_check: Vec<(usize, i64)> = Vec::new(); // (face, largest raw index)
    let mut polygon: Vec<u32> = Vec::with_capacity(8);
    let mut raw: Vec<i64> = Vec::with_capacity(8);
    let mut face = 0usize;
    for (i, line) in text.lines().enumerate() {
        let loc = || format!("line {}", i + 1);
        let line = line.split('#').next().unwrap_or("");
        let mut tok = line.split_ascii_whitespace();
        match tok.next() {
            Some("v") => {
                let v = parse_xyz(&mut tok, source, &loc)?;
                check_finite(source, v, mesh.vertices.len(), loc)?;
                if mesh.vertices.len() >= u32::MAX as usize {
                    return Err(malformed(source, loc(), "too many vertices"));
                }
                mesh.vertices.push(v);
            }
            Some("f") => {
                polygon.clear();
                raw.clear();
                for t in tok {
                    let first = t.split('/').next().unwrap_or("");
                    let idx: i64 = first.parse().map_err(|_| {
                        malformed(source, loc(), format!("bad vertex reference \"{t}\""))
                    })?;
                    let n = mesh.vertices.len() as i64;
                    let zero_based = match idx {
                        0 => {
                            return Err(malformed(
                                source,
                                loc(),
                                "vertex index 0 (OBJ is one-based)",
                            ));
                        }
                        i if i > 0 => i - 1,
                        i => n + i,
                    };
                    if zero_based < 0 || zero_based > u32::MAX as i64 {
                        return Err(MeshLoadError::IndexOutOfRange {
                            path: PathBuf::from(source),
                            face,
                            index: idx,
                            vertex_count: mesh.vertices.len(),
                        });
                    }
                    polygon.push(zero_based as u32);
                    raw.push(idx);
                }
                if polygon.len() < 3 {
                    return Err(malformed(
                        source,
                        loc(),
                        format!("face with {} vertices, at least 3 needed", polygon.len()),
                    ));
                }
                if let Some(&max_raw) = raw.iter().max() {
                    faces_to_check.push((face, max_raw));
                }
                fan(&polygon, &mut mesh.triangles);
                face += 1;
            }
            _ => {}
        }
    }
    let n = mesh.vertices.len();
    for &(face, max_raw) in &faces_to_check {
        if max_raw > 0 && max_raw as usize > n {
            return Err(MeshLoadError::IndexOutOfRange {
                path: PathBuf::from(source),
                face,
                index: max_raw,
                vertex_count: n,
            });
        }
    }
    finish(source, mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forms_negative_indices_and_polygons() {
        let obj = "# comment\nmtllib x.mtl\no thing\nv 0 0 0\nv 1 0 0\nv 1 1 0 1.0\nv 0 1 0\nvt 0 0\nvn 0 0 1\ns off\nf 1/1 2/1/1 3//1\nf -4 -2 -1\nf 1 2 3 4 # quad\n";
        let m = parse_obj(obj.as_bytes(), "t.obj").unwrap();
        assert_eq!(m.vertices.len(), 4);
        assert_eq!(
            m.triangles,
            vec![[0, 1, 2], [0, 2, 3], [0, 1, 2], [0, 2, 3]]
        );
    }

    #[test]
    fn errors() {
        let e = parse_obj(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "t.obj").unwrap_err();
        assert!(matches!(
            e,
            MeshLoadError::IndexOutOfRange {
                face: 0,
                index: 4,
                vertex_count: 3,
                ..
            }
        ));
        let e = parse_obj(b"v 0 0 0\nf 1 -2 1\n", "t.obj").unwrap_err();
        assert!(matches!(
            e,
            MeshLoadError::IndexOutOfRange { index: -2, .. }
        ));
        let e = parse_obj(b"v 0 0 0\nv 1 0\n", "t.obj").unwrap_err();
        assert!(matches!(e, MeshLoadError::Malformed { ref location, .. } if location == "line 2"));
        let e = parse_obj(b"v 0 0 0\nv 1 0 0\nf 1 2\n", "t.obj").unwrap_err();
        assert!(matches!(e, MeshLoadError::Malformed { .. }));
        let e = parse_obj(b"v 0 0 0\n", "t.obj").unwrap_err();
        assert!(matches!(e, MeshLoadError::Empty { .. }));
        let e = parse_obj(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "t.obj").unwrap_err();
        assert!(matches!(e, MeshLoadError::Malformed { .. }));
    }
}
