//! # vf-core: the computation of a virtual-fixture controller
//!
//! Pure computation for constrained robot control with anatomy-derived virtual
//! fixtures (Li and Taylor, ICRA 2005: a bent pointer inserted through the nose follows
//! a path while its shaft keeps clear of the anatomy). No threads, no global state, no
//! IO on the per-cycle path; the daemon, the simulator and the Python bindings are
//! built on this crate.
//!
//! ## Data flow of one control cycle
//!
//! ```text
//!  q (joint values) ──► robot::RobotModel::forward_kinematics ──► T_robot_tool
//!                        tip_jacobian (6xn), point_jacobian (3xn)        │
//!                                                                        ▼
//!  anatomy (geometry::AnatomyMesh, robot frame) ──► geometry::find_pairs ──► ContactPair
//!                                                  (P_k, P_b, n_b per sub-segment; eq. 7)
//!  tip position ──► path::PathTracker::project ──► closest point, tangent D, offset u
//!                                                  (eq. 3)
//! ```
//!
//! The constrained least-squares step (paper eq. 5-11) that turns these into `dq` is
//! the next layer. Every per-cycle call takes `(&model, &mut workspace, inputs)`,
//! writes into buffers allocated once, and never touches the heap (the integration
//! test `alloc` proves it with a counting allocator).
//!
//! ## The paper's equations in the code
//!
//! Li and Taylor's equations (1)-(11) are this crate's specification; each is
//! implemented once, here:
//!
//! | eq. | what | file | function |
//! |---|---|---|---|
//! | (1) | the constrained least-squares step for `Δq` | `controller/mod.rs` | [`controller::Controller::step`] (phases 1-7) |
//! | (2) | `x = Kins(q)`, `J = ∂Kins/∂q` | `robot/kinematics.rs` | [`robot::RobotModel::forward_kinematics`], [`robot::RobotModel::tip_jacobian`], [`robot::RobotModel::point_jacobian`] |
//! | (3) | preferred direction `D_c` from the tangent `D` and the offset `u` | `guidance.rs`, `path/tracker.rs` | [`guidance::desired_tip_velocity`], with `D`, `u` from [`path::PathTracker::project`] |
//! | (4) | admittance `v_tip-desired = k([D_c] + k_r⟨D_c⟩)` | `guidance.rs` | [`guidance::desired_tip_velocity`] |
//! | (5), (6) | tip objective and tip-direction row | `controller/problem.rs` | `Controller::assemble` (tip row), `Controller::objective` |
//! | (7) | boundary constraint `n_bᵀ(P_k + ΔP_k − P_b) ≥ ε` | `geometry/pairs.rs`, `controller/problem.rs` | [`geometry::find_pairs`] (`P_k`, `P_b`, `n_b`), `Controller::boundary_row`, `boundary_rhs` |
//! | (8) | boundary-point objective `‖W_k ΔP_k‖` | `controller/problem.rs` | `Controller::objective` |
//! | (9) | joint limits and joint objective | `controller/problem.rs` | `joint_bounds`, `Controller::objective` |
//! | (10), (11) | the stacked QP | `controller/problem.rs`, `qp/` | `Controller::assemble`; solved by [`qp::DenseQpSolver`] or [`qp::ClarabelQpSolver`] ([`qp::QpSolver::solve`]) |
//!
//! The safety order around the solve (relaxation, verification against the true
//! geometry, FAULT) is in `controller/limiter.rs` and `controller/verify.rs`; the loop
//! that runs a step every cycle on a robot is [`control_loop::ControlLoop`].
//!
//! ## Modules
//!
//! | module | what |
//! |---|---|
//! | [`robot`] | URDF chain: FK of every link, tip and point Jacobians, limits |
//! | [`backend`] | the robot interface a control loop drives (simulator or hardware) |
//! | [`guidance`] | the guidance law: preferred direction and admittance (eq. 3, 4) |
//! | [`mesh_io`] | STL (binary, ASCII), OBJ, PLY loaders with typed errors |
//! | [`controller`] | the control cycle: `Controller::step` (eq. 5-11, safety order) |
//! | [`control_loop`] | the one loop on a backend: read, re-sync, step, write; `Kinematic` |
//! | [`geometry`] | anatomy meshes with their own BVH; exact tool-capsule closest pairs |
//! | [`path`] | degree-5 interpolating B-spline; warm-started closest point |
//! | [`qp`] | small dense QPs (eq. 10-11) and the solver interface |
//! | [`registration`] | fiducial rigid registration, FRE, expected TRE |
//! | [`scene`] | one TOML file: robot + tool + anatomy + registration + path + settings |
//!
//! ## Units and frames
//!
//! SI throughout (metres, radians, seconds). The robot frame is the URDF base link;
//! the CT frame is the anatomy's image frame, mapped into the robot frame by
//! `T_robot_ct`; the tool frame is the URDF tool link (the pointer's tip). Names carry
//! the frame where it matters (`p_tool_robot`: a tool point in the robot frame).
//! `docs/core-api.md` has the longer sketch.
//!
//! ## Example
//!
//! ```
//! use vf_core::geometry::find_pairs;
//! use vf_core::scene::{Scene, SweepOptions, sweep_path};
//!
//! let file = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/scenes/nasal_phantom.toml");
//! let scene = Scene::load(file)?;
//! // A tool pose with the tip on the path and the shaft through the nostril.
//! let pose = sweep_path(&scene, &SweepOptions::default())?[40].t_robot_tool;
//! let mut ws = scene.pair_workspace()?;
//! let n = find_pairs(&scene.anatomy, &scene.tool, &scene.pairs, &pose, &mut ws)?;
//! for pair in ws.pairs() {
//!     assert!(pair.slack_m >= 0.0, "the bundled path keeps the margin");
//! }
//! assert!(n > 0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![warn(missing_docs)]

pub mod backend;
pub mod control_loop;
pub mod controller;
mod generation;
pub mod geometry;
pub mod guidance;
pub mod mesh_io;
pub mod path;
pub mod qp;
pub mod registration;
pub mod robot;
pub mod scene;

/// A rigid transform: `Isometry3<f64>` (rotation + translation, metres).
pub type Pose = nalgebra::Isometry3<f64>;
