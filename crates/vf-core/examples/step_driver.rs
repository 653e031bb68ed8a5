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

use vf_core::controller::ControllerOptions;
use vf_core::scene::Scene;
use vf_testkit::push::PushRun;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let name = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "nasal_phantom".into());
    let path = format!(
        "{}/../../assets/scenes/{name}.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    let scene = Scene::load(&path)?;
    let mut run = PushRun::new(&scene, ControllerOptions::default())?;
    let mut total_s = 0.0;
    for _ in 0..10_000 {
        total_s += run.step(&scene).step_time_s;
    }
    println!(
        "{name}: 10,000 steps, {:.1} µs per step",
        total_s / 10_000.0 * 1e6
    );
    Ok(())
}
