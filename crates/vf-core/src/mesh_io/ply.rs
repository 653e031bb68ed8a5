//! PLY: ascii, binary_little_endian, binary_big_endian.

use std::path::PathBuf;

use super::{MeshLoadError, RawMesh, check_finite, fan, finish, malformed};

#[derive(Clone, Copy, Debug, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }
    fn is_integer(self) -> bool {
        !matches!(self, Self::F32 | Self::F64)
    }
}

#[derive(Clone, Debug)]
enum Property {
    Scalar(Scalar),
    List { count: Scalar, item: Scalar },
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<(String, Property)>,
}

#[derive(Clone, Copy, PartialEq)]
enum Format {
    Ascii,
    Little,
    Big,
}

/// Reads values from the body, ASCII tokens or binary scalars.
struct Body<'a> {
    bytes: &'a [u8],
    pos: usize,
    format: Format,
    line: usize,
}

impl Body<'_> {
    fn location(&self) -> String {
        match self.format {
            Format::Ascii => format!("line {}", self.line),
            _ => format!("byte {}", self.pos),
        }
    }

    fn read(&mut self, ty: Scalar, source: &str) -> Result<f64, MeshLoadError> {
        if self.format == Format::Ascii {
            while self.pos < self.bytes.len() && self.bytes[self.pos].is_ascii_whitespace() {
                if self.bytes[self.pos] == b'\n' {
                    self.line += 1;
                }
                self.pos += 1;
            }
            let start = self.pos;
            while self.pos < self.bytes.len() && !self.bytes[self.pos].is_ascii_whitespace() {
                self.pos += 1;
            }
            if start == self.pos {
                return Err(malformed(source, self.location(), "unexpected end of file"));
            }
            let tok = std::str::from_utf8(&self.bytes[start..self.pos]).unwrap_or("");
            let v: f64 = tok
                .parse()
                .map_err(|_| malformed(source, self.location(), format!("bad number \"{tok}\"")))?;
            if ty.is_integer() && v.fract() != 0.0 {
                return Err(malformed(
                    source,
                    self.location(),
                    format!("\"{tok}\" is not an integer"),
                ));
            }
            return Ok(v);
        }
        let n = ty.size();
        if self.bytes.len() - self.pos < n {
            return Err(malformed(source, self.location(), "unexpected end of file"));
        }
        let mut b = [0u8; 8];
        b[..n].copy_from_slice(&self.bytes[self.pos..self.pos + n]);
        if self.format == Format::Big {
            b[..n].reverse();
        }
        self.pos += n;
        Ok(match ty {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F64 => f64::from_le_bytes(b),
        })
    }
}

/// Parses a PLY file (ascii or binary, either byte order). Vertex positions come from
/// the `vertex` element's `x`, `y`, `z`; faces from the `face` element's
/// `vertex_indices` (or `vertex_index`) list, fan triangulated. `source` names the
/// file in errors. Units and frame are the file's.
pub fn parse_ply(bytes: &[u8], source: &str) -> Result<RawMesh, MeshLoadError> {
    // --- header ---
    let mut pos = 0usize;
    let mut line_no = 0usize;
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        line_no += 1;
        let loc = format!("line {line_no}");
        let Some(len) = bytes[pos..].iter().position(|&b| b == b'\n') else {
            return Err(malformed(
                source,
                loc,
                "header does not end with \"end_header\"",
            ));
        };
        let raw = &bytes[pos..pos + len];
        pos += len + 1;
        let line = std::str::from_utf8(raw)
            .map_err(|_| malformed(source, loc.clone(), "header is not text"))?
            .trim_end_matches('\r');
        let mut tok = line.split_ascii_whitespace();
        let first = tok.next();
        if line_no == 1 {
            if first != Some("ply") || tok.next().is_some() {
                return Err(malformed(
                    source,
                    loc,
                    "not a PLY file (first line is not \"ply\")",
                ));
            }
            continue;
        }
        match first {
            Some("format") => {
                format = Some(match (tok.next(), tok.next()) {
                    (Some("ascii"), Some(_)) => Format::Ascii,
                    (Some("binary_little_endian"), Some(_)) => Format::Little,
                    (Some("binary_big_endian"), Some(_)) => Format::Big,
                    _ => return Err(malformed(source, loc, "unknown format line")),
                });
            }
            Some("comment") | Some("obj_info") | None => {}
            Some("element") => {
                let (Some(name), Some(count), None) = (tok.next(), tok.next(), tok.next()) else {
                    return Err(malformed(
                        source,
                        loc,
                        "element line needs a name and a count",
                    ));
                };
                let count: usize = count.parse().map_err(|_| {
                    malformed(source, loc.clone(), format!("bad count \"{count}\""))
                })?;
                elements.push(Element {
                    name: name.to_string(),
                    count,
                    properties: Vec::new(),
                });
            }
            Some("property") => {
                let Some(el) = elements.last_mut() else {
                    return Err(malformed(source, loc, "property before any element"));
                };
                let words: Vec<&str> = tok.collect();
                let prop = match words.as_slice() {
                    ["list", c, i, name] => match (Scalar::parse(c), Scalar::parse(i)) {
                        (Some(count), Some(item)) if count.is_integer() => {
                            (name.to_string(), Property::List { count, item })
                        }
                        _ => return Err(malformed(source, loc, "bad list property types")),
                    },
                    [t, name] => match Scalar::parse(t) {
                        Some(s) => (name.to_string(), Property::Scalar(s)),
                        None => {
                            return Err(malformed(source, loc, format!("unknown type \"{t}\"")));
                        }
                    },
                    _ => return Err(malformed(source, loc, "bad property line")),
                };
                el.properties.push(prop);
            }
            Some("end_header") => break,
            Some(other) => {
                return Err(malformed(
                    source,
                    loc,
                    format!("unknown header keyword \"{other}\""),
                ));
            }
        }
    }
    let Some(format) = format else {
        return Err(malformed(source, "line 2".to_string(), "no format line"));
    };

    // Where x, y, z and the face indices are.
    let mut mesh = RawMesh::default();
    let mut body = Body {
        bytes,
        pos,
        format,
        line: line_no + 1,
    };
    let mut polygon: Vec<u32> = Vec::with_capacity(8);
    let mut face_no = 0usize;
    let mut vertex_count: Option<usize> = None;
    for el in &elements {
        let is_vertex = el.name == "vertex";
        let is_face = el.name == "face";
        let xyz = if is_vertex {
            let find = |n: &str| {
                el.properties
                    .iter()
                    .position(|(name, p)| name == n && matches!(p, Property::Scalar(_)))
            };
            match (find("x"), find("y"), find("z")) {
                (Some(x), Some(y), Some(z)) => Some([x, y, z]),
                _ => {
                    return Err(malformed(
                        source,
                        "header".to_string(),
                        "vertex element lacks scalar x, y, z properties",
                    ));
                }
            }
        } else {
            None
        };
        let face_prop = if is_face {
            match el.properties.iter().position(|(n, p)| {
                (n == "vertex_indices" || n == "vertex_index")
                    && matches!(p, Property::List { item, .. } if item.is_integer())
            }) {
                Some(i) => Some(i),
                None => {
                    return Err(malformed(
                        source,
                        "header".to_string(),
                        "face element lacks an integer vertex_indices list",
                    ));
                }
            }
        } else {
            None
        };
        if is_vertex {
            // Cap the pre-allocation by what the file can hold.
            mesh.vertices.reserve(el.count.min(bytes.len()));
            vertex_count = Some(el.count);
        }
        if el.properties.is_empty() {
            // Nothing to read (and a huge count must not spin the loop).
            if is_vertex {
                mesh.vertices.resize(el.count.min(bytes.len()), [0.0; 3]);
            }
            continue;
        }
        for _ in 0..el.count {
            let start = body.pos;
            let mut v = [0.0f64; 3];
            for (k, (_, prop)) in el.properties.iter().enumerate() {
                match *prop {
                    Property::Scalar(ty) => {
                        let x = body.read(ty, source)?;
                        if let Some(xyz) = xyz {
                            for c in 0..3 {
                                if xyz[c] == k {
                                    v[c] = x;
                                }
                            }
                        }
                    }
                    Property::List { count, item } => {
                        let n = body.read(count, source)?;
                        if n < 0.0 {
                            return Err(malformed(source, body.location(), "negative list length"));
                        }
                        let n = n as usize;
                        let take = face_prop == Some(k);
                        polygon.clear();
                        for _ in 0..n {
                            let idx = body.read(item, source)?;
                            if take {
                                if idx < 0.0 || idx > u32::MAX as f64 {
                                    return Err(MeshLoadError::IndexOutOfRange {
                                        path: PathBuf::from(source),
                                        face: face_no,
                                        index: idx as i64,
                                        vertex_count: vertex_count.unwrap_or(0),
                                    });
                                }
                                polygon.push(idx as u32);
                            }
                        }
                        if take {
                            if n < 3 {
                                return Err(malformed(
                                    source,
                                    body.location(),
                                    format!("face {face_no} has {n} vertices, at least 3 needed"),
                                ));
                            }
                            let vc = vertex_count.unwrap_or(0);
                            if let Some(&bad) = polygon.iter().find(|&&i| i as usize >= vc) {
                                return Err(MeshLoadError::IndexOutOfRange {
                                    path: PathBuf::from(source),
                                    face: face_no,
                                    index: bad as i64,
                                    vertex_count: vc,
                                });
                            }
                            fan(&polygon, &mut mesh.triangles);
                        }
                    }
                }
            }
            if is_vertex {
                check_finite(source, v, mesh.vertices.len(), || match body.format {
                    // The line of the record's last value: its own line in the
                    // one-vertex-per-line layout every writer uses.
                    Format::Ascii => body.location(),
                    _ => format!("byte {start}"),
                })?;
                mesh.vertices.push(v);
            }
            if is_face {
                face_no += 1;
            }
        }
    }
    if elements.iter().any(|e| e.name == "face") && vertex_count.is_none() {
        return Err(malformed(
            source,
            "header".to_string(),
            "faces but no vertex element",
        ));
    }
    if mesh.vertices.len() > u32::MAX as usize {
        return Err(malformed(source, "header".to_string(), "too many vertices"));
    }
    finish(source, mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ascii_with_extra_properties_and_elements() {
        let ply = "ply\nformat ascii 1.0\ncomment hi\nelement vertex 4\nproperty float x\nproperty uchar red\nproperty float y\nproperty double z\nelement face 1\nproperty uchar flags\nproperty list uchar int vertex_indices\nelement edge 1\nproperty int a\nproperty int b\nend_header\n0 9 0 0\n1 9 0 0\n1 9 1 0\n0 9 1 0.5\n7 4 0 1 2 3\n0 1\n";
        let m = parse_ply(ply.as_bytes(), "t.ply").unwrap();
        assert_eq!(m.vertices[3], [0.0, 1.0, 0.5]);
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
    }

    #[test]
    fn big_endian_binary() {
        let mut b = b"ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\nelement face 1\nproperty list int uint vertex_index\nend_header\n".to_vec();
        for v in [[0.0f64, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]] {
            for c in v {
                b.extend_from_slice(&c.to_be_bytes());
            }
        }
        b.extend_from_slice(&3i32.to_be_bytes());
        for i in [2u32, 1, 0] {
            b.extend_from_slice(&i.to_be_bytes());
        }
        let m = parse_ply(&b, "t.ply").unwrap();
        assert_eq!(m.vertices[2], [0.0, 2.0, 0.0]);
        assert_eq!(m.triangles, vec![[2, 1, 0]]);
        // Truncation names a byte offset.
        match parse_ply(&b[..b.len() - 1], "t.ply").unwrap_err() {
            MeshLoadError::Malformed { location, .. } => assert!(location.starts_with("byte ")),
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn bad_index() {
        let ply = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n";
        assert!(matches!(
            parse_ply(ply.as_bytes(), "t.ply"),
            Err(MeshLoadError::IndexOutOfRange {
                face: 0,
                index: 3,
                vertex_count: 3,
                ..
            })
        ));
    }
}
