//! Writes the synthetic nasal-cavity phantom used by the default demo and the tests.
//!
//! ```text
//! cargo run --release -p vf-core --example make_phantom -- [out_dir]
//! ```
//!
//! `out_dir` defaults to the workspace's `assets/anatomy` (found from this crate's
//! manifest directory, so it does not depend on the current directory). Three files
//! are written there:
//! `nasal_phantom.stl` (binary STL, mm, ct frame, normals into the cavity),
//! `nasal_phantom_path.csv` (the wire, `x_mm,y_mm,z_mm`) and
//! `nasal_phantom_fiducials.csv` (`name,x_mm,y_mm,z_mm`). The output is
//! deterministic byte for byte; see `docs/phantom.md`.

use vf_testkit::phantom as phantom_gen;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

fn write(dir: &Path, name: &str, bytes: &[u8]) -> Result<(), String> {
    let path = dir.join(name);
    std::fs::write(&path, bytes).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    println!("wrote {} ({} bytes)", path.display(), bytes.len());
    Ok(())
}

fn run() -> Result<(), String> {
    let mut args = std::env::args_os().skip(1);
    // Default: the workspace's `assets/anatomy`, wherever cargo is run from.
    let dir = args.next().map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../assets/anatomy"),
        PathBuf::from,
    );
    if args.next().is_some() {
        return Err("usage: make_phantom [out_dir]".to_owned());
    }
    std::fs::create_dir_all(&dir)
        .map_err(|e| format!("cannot create directory {}: {e}", dir.display()))?;
    let files = phantom_gen::generate();
    write(&dir, "nasal_phantom.stl", &files.stl)?;
    write(&dir, "nasal_phantom_path.csv", files.path_csv.as_bytes())?;
    write(
        &dir,
        "nasal_phantom_fiducials.csv",
        files.fiducials_csv.as_bytes(),
    )?;
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(msg) => {
            eprintln!("make_phantom: {msg}");
            ExitCode::FAILURE
        }
    }
}
