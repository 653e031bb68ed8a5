//! STL, binary and ASCII.

use std::collections::HashMap;

use super::{MeshLoadError, RawMesh, check_finite, finish, malformed, parse_xyz};

/// Parses an STL file (binary or ASCII, detected from the content; see the module
/// docs). `source` names the file in errors. Vertices are deduplicated by exact bit
/// equality. Units and frame are the file's.
pub fn parse_stl(bytes: &[u8], source: &str) -> Result<RawMesh, MeshLoadError> {
    let binary_size_matches = bytes.len() >= 84 && {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as u64;
        84 + 50 * n == bytes.len() as u64
    };
    let starts_with_solid = {
        let start = bytes
            .iter()
            .position(|b| !b.is_ascii_whitespace())
            .unwrap_or(bytes.len());
        bytes[start..].starts_with(b"solid")
    };
    if binary_size_matches {
        if starts_with_solid {
            // Many binary exporters write "solid ..." into the 80-byte header; a real
            // ASCII file of exactly the binary size is possible but rare, so try ASCII
            // first and fall back to binary.
            if let Ok(mesh) = parse_ascii(bytes, source) {
                return Ok(mesh);
            }
        }
        return parse_binary(bytes, source);
    }
    if starts_with_solid {
        return parse_ascii(bytes, source);
    }
    if bytes.len() < 84 {
        return Err(malformed(
            source,
            format!("byte {}", bytes.len()),
            "file too short for a binary STL (84-byte header) and not ASCII (no \"solid\")",
        ));
    }
    let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as u64;
    Err(malformed(
        source,
        "byte 80".to_string(),
        format!(
            "binary STL header declares {n} triangles ({} bytes) but the file has {} bytes",
            84 + 50 * n,
            bytes.len()
        ),
    ))
}

/// Vertex deduplication by exact bit pattern.
struct Dedup {
    map: HashMap<[u64; 3], u32>,
    mesh: RawMesh,
}

impl Dedup {
    fn new(triangles_hint: usize) -> Self {
        Self {
            map: HashMap::with_capacity(triangles_hint.min(1 << 24) / 2 + 1),
            mesh: RawMesh {
                vertices: Vec::with_capacity(triangles_hint.min(1 << 24) / 2 + 1),
                triangles: Vec::with_capacity(triangles_hint.min(1 << 24)),
            },
        }
    }

    fn vertex(&mut self, v: [f64; 3]) -> u32 {
        let key = [v[0].to_bits(), v[1].to_bits(), v[2].to_bits()];
        let next = self.mesh.vertices.len() as u32;
        let id = *self.map.entry(key).or_insert(next);
        if id == next {
            self.mesh.vertices.push(v);
        }
        id
    }
}

fn parse_binary(bytes: &[u8], source: &str) -> Result<RawMesh, MeshLoadError> {
    let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
    if n > (u32::MAX / 3) as usize {
        return Err(malformed(
            source,
            "byte 80".to_string(),
            "too many triangles for 32-bit indices",
        ));
    }
    let mut d = Dedup::new(n);
    for (t, rec) in bytes[84..].chunks_exact(50).enumerate() {
        let f = |k: usize| {
            let o = 12 + 4 * k; // skip the 12-byte facet normal
            f32::from_le_bytes([rec[o], rec[o + 1], rec[o + 2], rec[o + 3]]) as f64
        };
        let mut tri = [0u32; 3];
        for (c, slot) in tri.iter_mut().enumerate() {
            let v = [f(3 * c), f(3 * c + 1), f(3 * c + 2)];
            check_finite(source, v, 3 * t + c, || {
                format!(
                    "triangle {t}, corner {c}, byte {}",
                    84 + 50 * t + 12 + 12 * c
                )
            })?;
            *slot = d.vertex(v);
        }
        if d.mesh.vertices.len() > u32::MAX as usize {
            return Err(malformed(
                source,
                format!("triangle {t}"),
                "too many vertices",
            ));
        }
        d.mesh.triangles.push(tri);
    }
    finish(source, d.mesh)
}

fn parse_ascii(bytes: &[u8], source: &str) -> Result<RawMesh, MeshLoadError> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        malformed(
            source,
            format!("byte {}", e.valid_up_to()),
            "not UTF-8 text",
        )
    })?;
    let mut d = Dedup::new(bytes.len() / 200);
    let mut loop_vertices: Option<(usize, Vec<u32>)> = None; // (line of "outer loop", vertices)
    let mut in_solid = false;
    let mut facets = 0usize;
    let mut vertex_records = 0usize;
    for (i, line) in text.lines().enumerate() {
        let line_no = i + 1;
        let loc = || format!("line {line_no}");
        let mut tok = line.split_ascii_whitespace();
        let Some(keyword) = tok.next() else { continue };
        match keyword {
            "solid" => {
                if in_solid {
                    return Err(malformed(source, loc(), "\"solid\" inside a solid"));
                }
                in_solid = true;
            }
            "endsolid" => {
                if !in_solid || loop_vertices.is_some() {
                    return Err(malformed(source, loc(), "unexpected \"endsolid\""));
                }
                in_solid = false;
            }
            "facet" | "endfacet" => {
                if !in_solid || loop_vertices.is_some() {
                    return Err(malformed(
                        source,
                        loc(),
                        format!("unexpected \"{keyword}\""),
                    ));
                }
            }
            "outer" => {
                if !in_solid || loop_vertices.is_some() || tok.next() != Some("loop") {
                    return Err(malformed(source, loc(), "unexpected \"outer\""));
                }
                loop_vertices = Some((line_no, Vec::with_capacity(3)));
            }
            "vertex" => {
                let Some((_, vs)) = loop_vertices.as_mut() else {
                    return Err(malformed(
                        source,
                        loc(),
                        "\"vertex\" outside \"outer loop\"",
                    ));
                };
                let v = parse_xyz(&mut tok, source, &loc)?;
                if tok.next().is_some() {
                    return Err(malformed(
                        source,
                        loc(),
                        "vertex has more than 3 coordinates",
                    ));
                }
                check_finite(source, v, vertex_records, loc)?;
                vertex_records += 1;
                vs.push(d.vertex(v));
                if d.mesh.vertices.len() > u32::MAX as usize {
                    return Err(malformed(source, loc(), "too many vertices"));
                }
            }
            "endloop" => {
                let Some((start, vs)) = loop_vertices.take() else {
                    return Err(malformed(source, loc(), "unexpected \"endloop\""));
                };
                if vs.len() != 3 {
                    return Err(malformed(
                        source,
                        format!("line {start}"),
                        format!("facet {facets} has {} vertices, expected 3", vs.len()),
                    ));
                }
                d.mesh.triangles.push([vs[0], vs[1], vs[2]]);
                facets += 1;
            }
            other => {
                return Err(malformed(
                    source,
                    loc(),
                    format!("unknown keyword \"{other}\""),
                ));
            }
        }
    }
    if loop_vertices.is_some() {
        return Err(malformed(
            source,
            format!("line {}", text.lines().count()),
            "file ends inside a facet",
        ));
    }
    finish(source, d.mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn binary(header: &[u8], tris: &[[[f32; 3]; 3]]) -> Vec<u8> {
        let mut out = vec![0u8; 80];
        out[..header.len()].copy_from_slice(header);
        out.extend_from_slice(&(tris.len() as u32).to_le_bytes());
        for t in tris {
            out.extend_from_slice(&[0u8; 12]);
            for v in t {
                for c in v {
                    out.extend_from_slice(&c.to_le_bytes());
                }
            }
            out.extend_from_slice(&[0u8; 2]);
        }
        out
    }

    #[test]
    fn binary_file_starting_with_solid_is_read_as_binary() {
        let tris = [
            [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            [[1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
        ];
        let bytes = binary(b"solid exported by a CAD tool", &tris);
        let m = parse_stl(&bytes, "t.stl").unwrap();
        // 4 distinct vertices shared by the 2 triangles.
        assert_eq!(m.vertices.len(), 4);
        assert_eq!(m.triangles, vec![[0, 1, 2], [1, 3, 2]]);
    }

    #[test]
    fn ascii_file_with_two_solids() {
        let text = "solid a\nfacet normal 0 0 1\n outer loop\n  vertex 0 0 0\n  vertex 1 0 0\n  vertex 0 1 0\n endloop\nendfacet\nendsolid a\nsolid b\n facet normal 0 0 1\n outer loop\n vertex 0 0 0\n vertex 0 1 0\n vertex -1 0 0\n endloop\n endfacet\nendsolid\n";
        let m = parse_stl(text.as_bytes(), "t.stl").unwrap();
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(m.vertices[3], [-1.0, 0.0, 0.0]);
    }

    #[test]
    fn ascii_errors_name_the_line() {
        let text = "solid a\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 x 0\n";
        match parse_stl(text.as_bytes(), "t.stl").unwrap_err() {
            MeshLoadError::Malformed { location, .. } => assert_eq!(location, "line 5"),
            other => panic!("unexpected {other:?}"),
        }
        let text = "solid a\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nendloop\n";
        match parse_stl(text.as_bytes(), "t.stl").unwrap_err() {
            MeshLoadError::Malformed { location, .. } => assert_eq!(location, "line 3"),
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn binary_size_mismatch_and_empty_and_nan() {
        let mut bytes = binary(b"x", &[[[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]]);
        bytes.pop();
        assert!(matches!(
            parse_stl(&bytes, "t.stl"),
            Err(MeshLoadError::Malformed { .. })
        ));
        assert!(matches!(
            parse_stl(&binary(b"x", &[]), "t.stl"),
            Err(MeshLoadError::Empty { .. })
        ));
        let bytes = binary(b"x", &[[[0.0; 3], [f32::NAN, 0.0, 0.0], [0.0, 1.0, 0.0]]]);
        assert!(matches!(
            parse_stl(&bytes, "t.stl"),
            Err(MeshLoadError::NonFiniteVertex { vertex: 1, .. })
        ));
    }
}
