//! [`SceneFiles`]: a scene file and every file it references (URDF, meshes, path
//! CSV), read once so that a recording carries them and a replay rebuilds the scene
//! without the originals.
//!
//! # Decisions
//!
//! * **Attachments named by the scene's key.** The scene file is attached as
//!   `scene.toml`, byte for byte; each file it references as `scene/<key>`
//!   (`scene/robot.urdf`, `scene/anatomy[0].file`, `scene/path.file`), also byte for
//!   byte. The key, not the path, names it: paths may be absolute or climb out of the
//!   scene's folder (`../../data/bone.stl`), and two scenes may use one file name.
//! * **Rebuilt by rewriting the paths.** [`SceneFiles::materialize`] writes the files
//!   into a folder under flat names and a copy of the scene file whose path values
//!   point at them (the other values as parsed; comments are not kept in the copy).
//!   The loader then reads the same bytes as the original run did, so the rebuilt
//!   scene is the same scene; the replay checks that against the recorded
//!   registration.

use std::path::{Path, PathBuf};

/// Attachment name of the scene file.
pub const SCENE_ATTACHMENT: &str = "scene.toml";
/// Prefix of the attachment names of the files the scene references.
pub const SCENE_FILE_PREFIX: &str = "scene/";

/// The scene's files could not be read, parsed or written.
#[derive(Debug, thiserror::Error)]
pub enum SceneFilesError {
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// The scene file is not TOML, or a path key is not a string.
    #[error("{path}: {message}")]
    Parse {
        /// The scene file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A recording lacks a file its scene references.
    #[error("the recording has no attachment {name} (the scene's {key})")]
    Missing {
        /// The attachment name looked for.
        name: String,
        /// The scene key that references it.
        key: String,
    },
}

/// One file the scene references.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ReferencedFile {
    /// The scene key (`robot.urdf`, `anatomy[2].file`, `path.file`).
    pub key: String,
    /// The path as the scene file writes it.
    pub written: String,
    /// The file's bytes.
    pub data: Vec<u8>,
}

impl ReferencedFile {
    /// Its attachment name, `scene/<key>`.
    pub fn attachment_name(&self) -> String {
        format!("{SCENE_FILE_PREFIX}{}", self.key)
    }

    /// A media type from the file's extension.
    pub fn media_type(&self) -> &'static str {
        let ext = Path::new(&self.written)
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("stl") => "model/stl",
            Some("obj") => "model/obj",
            Some("ply") => "model/ply",
            Some("urdf" | "xml") => "application/xml",
            Some("csv") => "text/csv",
            _ => "application/octet-stream",
        }
    }
}

/// A scene file and the files it references.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SceneFiles {
    /// The scene file's bytes.
    pub scene: Vec<u8>,
    /// Every referenced file, in key order of the scene (robot, anatomy, path).
    pub files: Vec<ReferencedFile>,
}

/// The path keys of a parsed scene file: (key, table path, value).
fn path_keys(table: &toml::Table) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let string_at = |t: &toml::Table, section: &str, field: &str| {
        t.get(section)
            .and_then(|s| s.get(field))
            .and_then(|v| v.as_str())
            .map(str::to_owned)
    };
    if let Some(u) = string_at(table, "robot", "urdf") {
        out.push(("robot.urdf".to_owned(), u));
    }
    if let Some(list) = table.get("anatomy").and_then(|a| a.as_array()) {
        for (i, entry) in list.iter().enumerate() {
            if let Some(f) = entry.get("file").and_then(|v| v.as_str()) {
                out.push((format!("anatomy[{i}].file"), f.to_owned()));
            }
        }
    }
    if let Some(f) = string_at(table, "path", "file") {
        out.push(("path.file".to_owned(), f));
    }
    out
}

fn parse(path: &Path, bytes: &[u8]) -> Result<toml::Table, SceneFilesError> {
    let text = std::str::from_utf8(bytes).map_err(|e| SceneFilesError::Parse {
        path: path.to_owned(),
        message: format!("not UTF-8: {e}"),
    })?;
    text.parse::<toml::Table>()
        .map_err(|e| SceneFilesError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })
}

impl SceneFiles {
    /// Reads the scene file at `scene` and every file it references (resolved
    /// against the scene file's folder, as the loader does).
    pub fn collect(scene: &Path) -> Result<Self, SceneFilesError> {
        let io = |path: &Path, e: std::io::Error| SceneFilesError::Io {
            path: path.to_owned(),
            message: e.to_string(),
        };
        let bytes = std::fs::read(scene).map_err(|e| io(scene, e))?;
        let table = parse(scene, &bytes)?;
        let dir = scene.parent().unwrap_or(Path::new("."));
        let mut files = Vec::new();
        for (key, written) in path_keys(&table) {
            let p = dir.join(&written);
            let data = std::fs::read(&p).map_err(|e| io(&p, e))?;
            files.push(ReferencedFile { key, written, data });
        }
        Ok(Self {
            scene: bytes,
            files,
        })
    }

    /// The scene and its files from a recording's attachments (`name` → bytes);
    /// `source` names the recording in errors.
    pub fn from_attachments(
        source: &Path,
        mut attachment: impl FnMut(&str) -> Option<Vec<u8>>,
    ) -> Result<Self, SceneFilesError> {
        let scene = attachment(SCENE_ATTACHMENT).ok_or_else(|| SceneFilesError::Missing {
            name: SCENE_ATTACHMENT.to_owned(),
            key: "scene file".to_owned(),
        })?;
        let table = parse(&source.join(SCENE_ATTACHMENT), &scene)?;
        let mut files = Vec::new();
        for (key, written) in path_keys(&table) {
            let name = format!("{SCENE_FILE_PREFIX}{key}");
            let data = attachment(&name).ok_or_else(|| SceneFilesError::Missing {
                name: name.clone(),
                key: key.clone(),
            })?;
            files.push(ReferencedFile { key, written, data });
        }
        Ok(Self { scene, files })
    }

    /// Writes the files into `dir` (created if needed) under flat names, and a copy
    /// of the scene file pointing at them; returns the copy's path.
    pub fn materialize(&self, dir: &Path) -> Result<PathBuf, SceneFilesError> {
        let io = |path: &Path, e: std::io::Error| SceneFilesError::Io {
            path: path.to_owned(),
            message: e.to_string(),
        };
        std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
        let scene_path = dir.join(SCENE_ATTACHMENT);
        let mut table = parse(&scene_path, &self.scene)?;
        for (i, f) in self.files.iter().enumerate() {
            let base = Path::new(&f.written)
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or("file");
            let name = format!("{i}_{base}");
            let p = dir.join(&name);
            std::fs::write(&p, &f.data).map_err(|e| io(&p, e))?;
            set_path(&mut table, &f.key, &name).map_err(|message| SceneFilesError::Parse {
                path: scene_path.clone(),
                message,
            })?;
        }
        std::fs::write(&scene_path, table.to_string()).map_err(|e| io(&scene_path, e))?;
        Ok(scene_path)
    }
}

/// Sets the string at `key` (one of [`path_keys`]'s) to `value`.
fn set_path(table: &mut toml::Table, key: &str, value: &str) -> Result<(), String> {
    let missing = || format!("{key} is not in the scene file");
    let slot = if let Some(rest) = key.strip_prefix("anatomy[") {
        let i: usize = rest
            .split(']')
            .next()
            .and_then(|n| n.parse().ok())
            .ok_or_else(missing)?;
        table
            .get_mut("anatomy")
            .and_then(|a| a.as_array_mut())
            .and_then(|a| a.get_mut(i))
            .and_then(|e| e.get_mut("file"))
    } else {
        let (section, field) = key.split_once('.').ok_or_else(missing)?;
        table.get_mut(section).and_then(|s| s.get_mut(field))
    };
    *slot.ok_or_else(missing)? = toml::Value::String(value.to_owned());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repo_scene() -> PathBuf {
        PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../assets/scenes/nasal_phantom.toml"
        ))
    }

    #[test]
    fn the_bundled_scene_references_its_urdf_mesh_and_path() {
        let files = SceneFiles::collect(&repo_scene()).unwrap();
        let keys: Vec<_> = files.files.iter().map(|f| f.key.as_str()).collect();
        assert_eq!(keys, ["robot.urdf", "anatomy[0].file", "path.file"]);
        let dir = repo_scene().parent().unwrap().to_owned();
        for f in &files.files {
            assert_eq!(f.data, std::fs::read(dir.join(&f.written)).unwrap());
        }
    }

    #[test]
    fn a_materialized_copy_loads_to_the_same_scene() {
        let files = SceneFiles::collect(&repo_scene()).unwrap();
        let dir = std::env::temp_dir().join(format!("vf-scene-files-{}", std::process::id()));
        let copy = files.materialize(&dir).unwrap();
        let a = vf_core::scene::Scene::load(repo_scene()).unwrap();
        let b = vf_core::scene::Scene::load(&copy).unwrap();
        assert_eq!(a.t_robot_ct, b.t_robot_ct);
        assert_eq!(a.home_q, b.home_q);
        assert_eq!(a.path.length_m(), b.path.length_m());
        assert_eq!(a.anatomy.len(), b.anatomy.len());
        for (x, y) in a.anatomy.iter().zip(&b.anatomy) {
            assert_eq!(x.triangle_count(), y.triangle_count());
            assert_eq!(x.name(), y.name());
        }
        // From attachments: the same set back.
        let again = SceneFiles::from_attachments(&dir, |name| {
            if name == SCENE_ATTACHMENT {
                return Some(files.scene.clone());
            }
            files
                .files
                .iter()
                .find(|f| f.attachment_name() == name)
                .map(|f| f.data.clone())
        })
        .unwrap();
        assert_eq!(again, files);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_missing_attachment_names_the_key() {
        let files = SceneFiles::collect(&repo_scene()).unwrap();
        let err = SceneFiles::from_attachments(Path::new("x.mcap"), |name| {
            (name == SCENE_ATTACHMENT).then(|| files.scene.clone())
        })
        .unwrap_err();
        assert!(err.to_string().contains("robot.urdf"), "{err}");
    }
}
