//! Integration tests of vf-core (one binary; one module per area).

mod alloc;
mod controller;
mod geometry;
mod mesh_io;
mod path;
mod phantom;
mod qp_cross;
mod qp_dense;
mod qp_oracle;
mod qp_verdicts;
mod registration;
mod robot;
mod scene;
mod soak;
mod stale_cache;

/// The closed-loop push protocol of the benchmarks (shared with `alloc` and
/// `stale_cache`).
#[path = "../../benches/common/push_protocol.rs"]
mod push_protocol;

use std::path::PathBuf;

/// The repository root.
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The bundled phantom scene.
pub fn bundled_scene() -> PathBuf {
    repo_root().join("assets/scenes/nasal_phantom.toml")
}

/// The TRIDENT data folder (outside the project), if present.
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
pub fn trident_scene() -> Option<vf_core::scene::Scene> {
    trident_dir()?;
    Some(
        vf_core::scene::Scene::load(repo_root().join("assets/scenes/trident.toml"))
            .expect("TRIDENT scene loads"),
    )
}
