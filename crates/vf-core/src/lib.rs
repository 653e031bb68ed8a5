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
//! ## Modules
//!
//! | module | what |
//! |---|---|
//! | [`robot`] | URDF chain: FK of every link, tip and point Jacobians, limits |
//! | [`backend`] | the robot interface a control loop drives (simulator or hardware) |
//! | [`guidance`] | the guidance law: preferred direction and admittance (eq. 3, 4) |
//! | [`mesh_io`] | STL (binary, ASCII), OBJ, PLY loaders with typed errors |
//! | [`controller`] | the control cycle: `Controller::step` (eq. 5-11, safety order) |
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
