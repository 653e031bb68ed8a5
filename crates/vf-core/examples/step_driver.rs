//! 10,000 control steps of the benchmarks' push protocol on a bundled scene, for
//! instruction counts of `Controller::step` under callgrind (stable on a shared
//! machine, unlike times; `BENCHMARKS.md`, "After the core's hardening"):
//!
//! ```text
//! cargo build --release -p vf-core --example step_driver
//! valgrind --tool=callgrind --toggle-collect='vf_core::controller::Controller::step' \
//!     target/release/examples/step_driver [nasal_phantom|trident]
//! ```
//!
//! The total divided by 10,000 is the cost of one step.

#[path = "../benches/common/push_protocol.rs"]
mod push_protocol;

use vf_core::controller::{Controller, ControllerOptions};
use vf_core::robot::KinematicsWorkspace;
use vf_core::scene::Scene;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let name = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "nasal_phantom".into());
    let path = format!(
        "{}/../../assets/scenes/{name}.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    let scene = Scene::load(&path)?;
    let mut ctl = Controller::new(&scene, ControllerOptions::default())?;
    let mut kin = KinematicsWorkspace::new(&scene.robot);
    let mut q = scene.home_q;
    let mut total_s = 0.0;
    for k in 0..10_000 {
        total_s += push_protocol::push_step(&scene, &mut ctl, &mut kin, &mut q, k);
    }
    println!(
        "{name}: 10,000 steps, {:.1} µs per step",
        total_s / 10_000.0 * 1e6
    );
    Ok(())
}
