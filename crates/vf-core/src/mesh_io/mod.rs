//! Anatomy mesh loaders: STL (binary and ASCII), Wavefront OBJ and PLY.
//!
//! Load time only; nothing here runs on the per-cycle path. A loader returns a
//! [`RawMesh`] in the file's own units and frame (TRIDENT data: millimetres, volume
//! frame); [`crate::geometry::AnatomyMesh::from_raw`] converts it to metres in the
//! robot frame.
//!
//! * STL: binary or ASCII. A binary file may begin with the word `solid`, so the
//!   decision is made on the size (`84 + 50 * n` bytes for `n` triangles in the header)
//!   and, when a `solid` file also has that size, on whether it parses as ASCII.
//!   Vertices are deduplicated by exact bit equality of their three coordinates so
//!   that triangles share vertices.
//! * OBJ: `v` and `f` records (other records ignored); `f` accepts `v`, `v/vt`,
//!   `v//vn` and `v/vt/vn` forms and negative (relative) indices; polygons are
//!   fan-triangulated.
//! * PLY: `ascii`, `binary_little_endian` and `binary_big_endian`; the `vertex`
//!   element's `x`, `y`, `z` properties (any numeric type) and the `face` element's
//!   `vertex_indices` (or `vertex_index`) list; every other element and property is
//!   skipped.
//!
//! Every failure is a [`MeshLoadError`] naming the file and the line, triangle or byte
//! offset that failed. No input makes a parser panic (property-tested with random
//! bytes and truncated files).
//!
//! ```
//! use vf_core::mesh_io::parse_obj;
//! let obj = b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n";
//! let mesh = parse_obj(obj, "quad.obj").unwrap();
//! assert_eq!(mesh.triangles, vec![[0, 1, 2], [0, 2, 3]]);
//! ```

mod obj;
mod ply;
mod stl;

use std::path::{Path, PathBuf};

pub use obj::parse_obj;
pub use ply::parse_ply;
pub use stl::parse_stl;

/// A triangle mesh as read from a file: the file's units and frame, no validation
/// beyond index ranges and finiteness.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RawMesh {
    /// Vertex positions, file units (e.g. millimetres), file frame.
    pub vertices: Vec<[f64; 3]>,
    /// Triangles as zero-based indices into `vertices`.
    pub triangles: Vec<[u32; 3]>,
}

/// Why a mesh file could not be loaded. Every variant names the file (`path`; for the
/// `parse_*` functions, the `source` name the caller gave).
#[derive(Debug, thiserror::Error)]
pub enum MeshLoadError {
    /// The file could not be read.
    #[error("cannot read mesh file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error.
        source: std::io::Error,
    },
    /// The extension is none of `.stl`, `.obj`, `.ply` (case-insensitive).
    #[error("unsupported mesh format {path}: expected .stl, .obj or .ply")]
    UnsupportedFormat {
        /// The file.
        path: PathBuf,
    },
    /// The content does not follow the format.
    #[error("malformed mesh file {path} at {location}: {reason}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// Where: `"line 12"`, `"triangle 5"` or `"byte 1034"`.
        location: String,
        /// What is wrong.
        reason: String,
    },
    /// The file holds no triangle.
    #[error("mesh file {path} holds no triangle")]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// A vertex coordinate is NaN or infinite.
    #[error(
        "mesh file {path}: vertex {vertex} (zero-based, in the file's order) at {location} is not finite: ({}, {}, {})",
        position[0], position[1], position[2]
    )]
    NonFiniteVertex {
        /// The file.
        path: PathBuf,
        /// Zero-based index of the vertex among the file's vertex records, in the
        /// file's order: OBJ `v` records, PLY `vertex` elements, STL `vertex` records
        /// (`3 * facet + corner`, before any de-duplication).
        vertex: usize,
        /// Where: `"line 12"` (text formats), `"triangle 5, corner 1, byte 1034"`
        /// (binary STL) or `"byte 1034"` (binary PLY).
        location: String,
        /// The coordinates as read.
        position: [f64; 3],
    },
    /// A face refers to a vertex that does not exist.
    #[error(
        "mesh file {path}: face {face} refers to vertex {index} but the file has {vertex_count} vertices"
    )]
    IndexOutOfRange {
        /// The file.
        path: PathBuf,
        /// Zero-based index of the face (polygon) in the file.
        face: usize,
        /// The index as written in the file (OBJ: one-based or negative; PLY: zero-based).
        index: i64,
        /// How many vertices the file defines.
        vertex_count: usize,
    },
}

/// Loads a mesh file, choosing the parser by the extension (case-insensitive):
/// `.stl`, `.obj` or `.ply`. Units and frame are the file's.
pub fn load_mesh(path: &Path) -> Result<RawMesh, MeshLoadError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let parse: fn(&[u8], &str) -> Result<RawMesh, MeshLoadError> = match ext.as_deref() {
        Some("stl") => parse_stl,
        Some("obj") => parse_obj,
        Some("ply") => parse_ply,
        _ => {
            return Err(MeshLoadError::UnsupportedFormat {
                path: path.to_path_buf(),
            });
        }
    };
    let bytes = std::fs::read(path).map_err(|source| MeshLoadError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse(&bytes, &path.to_string_lossy())
}

/// Shared helpers of the parsers.
fn malformed(source: &str, location: String, reason: impl Into<String>) -> MeshLoadError {
    MeshLoadError::Malformed {
        path: PathBuf::from(source),
        location,
        reason: reason.into(),
    }
}

/// Three coordinates of a vertex line of a text format (OBJ `v`, ASCII STL `vertex`);
/// the error names the location `loc()` and the offending token.
fn parse_xyz<'a>(
    tok: &mut impl Iterator<Item = &'a str>,
    source: &str,
    loc: &impl Fn() -> String,
) -> Result<[f64; 3], MeshLoadError> {
    let mut v = [0.0f64; 3];
    for c in &mut v {
        let t = tok
            .next()
            .ok_or_else(|| malformed(source, loc(), "vertex needs 3 coordinates"))?;
        *c = t
            .parse()
            .map_err(|_| malformed(source, loc(), format!("bad coordinate \"{t}\"")))?;
    }
    Ok(v)
}

/// `NonFiniteVertex` if `v` (the file's vertex record `vertex`, at `location()`) has a
/// NaN or infinite coordinate. Each parser checks every vertex as it reads it, where
/// it knows the file's numbering and the line or byte.
fn check_finite(
    source: &str,
    v: [f64; 3],
    vertex: usize,
    location: impl FnOnce() -> String,
) -> Result<(), MeshLoadError> {
    if v.iter().all(|c| c.is_finite()) {
        Ok(())
    } else {
        Err(MeshLoadError::NonFiniteVertex {
            path: PathBuf::from(source),
            vertex,
            location: location(),
            position: v,
        })
    }
}

/// Final check shared by all formats: at least one triangle. (Index ranges and
/// finiteness are checked by each parser, which knows the file's numbering.)
fn finish(source: &str, mesh: RawMesh) -> Result<RawMesh, MeshLoadError> {
    if mesh.triangles.is_empty() {
        return Err(MeshLoadError::Empty {
            path: PathBuf::from(source),
        });
    }
    Ok(mesh)
}

/// Appends the fan triangulation `(p0, p_i, p_i+1)` of a polygon.
fn fan(polygon: &[u32], out: &mut Vec<[u32; 3]>) {
    for i in 1..polygon.len().saturating_sub(1) {
        out.push([polygon[0], polygon[i], polygon[i + 1]]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unsupported_extension_is_reported_before_reading() {
        let err = load_mesh(Path::new("/nonexistent/mesh.dae")).unwrap_err();
        assert!(matches!(err, MeshLoadError::UnsupportedFormat { .. }));
    }

    #[test]
    fn missing_file_is_an_io_error_naming_the_path() {
        let err = load_mesh(Path::new("/nonexistent/mesh.StL")).unwrap_err();
        match err {
            MeshLoadError::Io { path, .. } => assert!(path.ends_with("mesh.StL")),
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn fan_triangulates_polygons() {
        let mut out = Vec::new();
        fan(&[7, 8, 9, 10, 11], &mut out);
        assert_eq!(out, vec![[7, 8, 9], [7, 9, 10], [7, 10, 11]]);
    }
}
