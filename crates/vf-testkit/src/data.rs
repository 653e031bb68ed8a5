//! Where the repository's scenes and the shared TRIDENT data are.
//!
//! The TRIDENT phantom lives outside the project (`../shared/data/trident` beside the
//! repository) and is never copied into it; a test that needs it calls
//! [`trident_dir`] or [`trident_scene`] and returns early when they give `None`,
//! after the printed reason.

use std::path::PathBuf;

use vf_core::scene::Scene;

/// The repository root.
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A bundled scene file: `assets/scenes/<name>.toml`.
pub fn scene_file(name: &str) -> PathBuf {
    repo_root().join(format!("assets/scenes/{name}.toml"))
}

/// The bundled phantom scene file.
pub fn bundled_scene() -> PathBuf {
    scene_file("nasal_phantom")
}

/// The bundled phantom scene, loaded.
pub fn phantom_scene() -> Scene {
    let path = bundled_scene();
    Scene::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The TRIDENT data folder, if present (prints why not otherwise).
pub fn trident_dir() -> Option<PathBuf> {
    let dir = repo_root().join("../shared/data/trident");
    if dir.join("bone_200k.stl").exists() {
        Some(dir)
    } else {
        println!(
            "SKIPPED: TRIDENT data not found at {} (it lives outside the project)",
            dir.display()
        );
        None
    }
}

/// The TRIDENT scene, loaded, if its data is present.
pub fn trident_scene() -> Option<Scene> {
    trident_dir()?;
    let path = scene_file("trident");
    Some(Scene::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())))
}
