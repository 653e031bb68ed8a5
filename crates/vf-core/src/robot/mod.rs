//! Robot kinematics from a URDF: forward kinematics of every link, the tool-tip
//! Jacobian and point Jacobians of the controlled serial chain, with joint limits.
//!
//! This is the paper's "Cartesian robot" relation (Li & Taylor, eq. (2)):
//!
//! ```text
//! x(t) = Kins(q(t)),   v(t) = J(q(t)) q̇(t),   J_ij = ∂Kins(q)_i / ∂q_j
//! ```
//!
//! [`RobotModel::forward_kinematics`] evaluates `Kins` (the pose of every posed link);
//! [`RobotModel::tip_jacobian`] is `J` for the tool tip (linear and angular velocity);
//! [`RobotModel::point_jacobian`] is `J` for any point rigidly attached to a link, which
//! the tool-shaft boundary constraints need at each closest point (eq. (1): `Δx = J Δq`).
//!
//! # Model
//!
//! A [`RobotModel`] is built once from a URDF ([`RobotModel::from_urdf_file`], or
//! [`RobotModel::from_urdf_file_with`] and [`RobotLoadOptions`]) for a chosen base link
//! and tool link. The tool link must be a descendant of the base link.
//!
//! * **`q`** is the independent joints of the path base -> tool: the controlled serial
//!   chain. The tip and point Jacobians are with respect to `q`.
//! * **Every link of the robot is posed** ([`RobotModel::link_names`],
//!   [`KinematicsWorkspace::link_pose`]): every link below the base link (the path, what
//!   is fixed to it, and the branches behind moving joints off the path: a
//!   parallelogram's other links, a gripper's fingers), plus the base's ancestors reached
//!   through fixed joints (a `world` root, a mounting plate) and the links fixed to them.
//!   Links behind a moving joint that is not below the base (another arm on the same
//!   `world`) are not posed: this model has no value for that joint.
//! * **Mimic joints** (`value = multiplier * value(master) + offset`) are resolved for
//!   every posed joint, with the master anywhere in the URDF tree; a mimic of a mimic is
//!   composed. The final master is an independent joint: if it is on the path the joint
//!   moves with that entry of `q` (and has Jacobian columns, wherever the joint is);
//!   otherwise the joint is held at a fixed value.
//! * **Off-path independent joints are held**: at the value
//!   [`RobotLoadOptions::off_path_q`] gives, else at 0 clamped into their position
//!   limits ([`RobotModel::held_joints`]). A path joint that mimics a held joint is held
//!   too: fixed for the kinematics and the Jacobians, with a
//!   [`RobotLoadWarning::HeldPathJoint`].
//!
//! Supported joints on the path: `revolute`, `continuous`, `prismatic`, `fixed`, and
//! `<mimic>` versions of the moving ones; `floating`, `planar` and `spherical` joints on
//! the path are rejected. Off the path they are posed at their `<origin>` (their zero
//! configuration), with a [`RobotLoadWarning::MultiDofJointAtOrigin`].
//!
//! # Conventions
//!
//! * Units: metres, radians, seconds (SI).
//! * **Robot frame** = the base link frame. All poses, points and Jacobians are in it.
//! * `q` ([`JointVector`], capacity [`MAX_DOF`]): one entry per *independent* joint
//!   of the path (not fixed, not mimic), in chain order base -> tool; entries `>= dof()`
//!   are ignored by the kinematics and are 0 in every vector this module returns.
//!   Revolute and continuous joints in radians, prismatic joints in metres.
//! * URDF frames: a joint's frame is its child link's frame; at joint value `θ` the
//!   child pose is `T_parent * T_origin * M(θ)` where `T_origin` is the joint's
//!   `<origin>` (translation `xyz`, then fixed-axis `rpy`, `R = Rz(yaw) Ry(pitch) Rx(roll)`)
//!   and `M(θ)` is a rotation by `θ` about, or a translation by `θ` along, the unit
//!   `<axis>` (normalised at load time). An ancestor of the base is posed as
//!   `T_child * T_origin⁻¹`.
//! * Jacobian rows ([`TipJacobian`]): linear velocity of the point (3), then angular
//!   velocity (3), both in the robot frame (Pinocchio's `LOCAL_WORLD_ALIGNED`).
//!   Columns: entries of `q`. A mimic joint adds `multiplier` times its own column
//!   to its master's column.
//!
//! # Algorithm
//!
//! At load time each posed link gets its parent, its constant joint transform
//! (`Isometry3`; for a held joint the held motion is folded in) and its motion; the
//! URDF is not consulted afterwards. Forward kinematics composes
//! `T_link = T_parent * T_origin * M(q)` over all posed links (parents first) and
//! stores the axis `a_j` of each `q`-driven joint in the robot frame. The geometric
//! Jacobian of a point `p` on link `L` has, for each `q`-driven joint `j` between the
//! base and `L` (those of the path up to where `L`'s branch leaves it, then those of
//! the branch) with origin `o_j` (the joint's child-link origin) and mimic multiplier
//! `m_j`, the column contribution `m_j [a_j × (p - o_j); a_j]` (revolute) or
//! `m_j [a_j; 0]` (prismatic). Nothing allocates after [`KinematicsWorkspace::new`].
//!
//! # Limits
//!
//! The URDF's `<limit>` of each joint of `q`, with the fields of its
//! [`JointLimitOverride`] (a scene's `[robot.joint_limits.<joint>]`) replacing the
//! URDF's, must give finite `lower <= upper` for `revolute` and `prismatic` joints
//! (`continuous` joints have infinite position limits). A velocity or effort limit that
//! is 0 or not given (CAD exports write `velocity="0"`; a continuous joint may omit
//! `<limit>`) loads as found (0, or `+inf` when not given) with a
//! [`RobotLoadWarning::UnusableLimit`] ([`RobotModel::load_warnings`]); a negative or
//! NaN one is an error. The controller refuses a joint without a positive finite
//! velocity limit. The limits of mimic joints are not used; those of held joints only
//! clamp their held value. Forward kinematics does not enforce limits; see
//! [`RobotModel::is_within_limits`] and [`RobotModel::clamp_to_limits`].
//!
//! # Decisions
//!
//! * *Zero or absent rate limits warn, they do not fail the load.* Real URDFs (CAD
//!   exports such as the dVRK's) write `velocity="0"`; refusing them made the robot
//!   unusable even for kinematics. The value is kept as found so that nothing silently
//!   invents a limit; the check moves to the consumer that needs it (the controller,
//!   whose QP rows `|dq| <= v dt` are meaningless for 0 or `+inf`), and the fix is a
//!   scene override. A negative or NaN limit is still an error: it is not "unknown",
//!   it is wrong.
//! * *Overrides are merged before validation*, so they can also supply a missing
//!   `<limit>`; an error caused by an override's value names the override
//!   ([`UrdfLoadError::BadOption`]), one caused by the URDF names the URDF field. An
//!   override for a joint that is not in `q` is an error: its limits would not be used,
//!   so it is most likely a typo.
//! * *Held values of off-path joints are load options, not `q` entries*: the controller
//!   cannot move those joints, and keeping them out of `q` keeps `q` (and the QP) the
//!   size of the controlled chain. The built-in value, 0 clamped into the limits, is the
//!   URDF's zero configuration where it is allowed. They are a separate table from the
//!   limit overrides because they are a configuration, like `home_q`, not a limit.
//! * *"Every link" stops at moving joints above the base*: the base's rigid mount
//!   belongs to the robot; an arm beside it does not, and drawing it at an invented
//!   value would mislead.
//! * *One forward kinematics poses everything.* The branch links cost what any link
//!   costs (one isometry product, about 200 instructions each); a robot without
//!   branches (the bundled one) pays nothing: its FK is instruction-for-instruction the
//!   same as before branches were posed. A separate "path only" call was not added: it
//!   would leave stale poses in the workspace for the other links. The Jacobians of path
//!   links skip the branch segment with one comparison.
//! * *Off-path joints are now validated* (origin, axis, mimic, position limits of held
//!   joints, collision cylinders), since they are posed.
//!
//! # Example
//!
//! ```
//! use vf_core::robot::{JointVector, KinematicsWorkspace, RobotModel, TipJacobian};
//! let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/robots/steady_hand_rcm.urdf");
//! let model = RobotModel::from_urdf_file(urdf, "base", "pointer_tip")?;
//! assert_eq!(model.dof(), 7);
//! let mut ws = KinematicsWorkspace::new(&model);
//! let mut q = JointVector::zeros();
//! q[0] = 0.01; // x stage, metres
//! model.forward_kinematics(&mut ws, &q)?;
//! let mut j = TipJacobian::zeros();
//! model.tip_jacobian(&ws, &mut j);
//! // The x stage moves the tip along the robot x axis at 1 m/s per m/s.
//! assert!((j[(0, 0)] - 1.0).abs() < 1e-12);
//! println!("tip at {}", ws.tool_pose().translation.vector);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod error;
mod ik;
mod kinematics;
mod limits;
mod load;
mod model;

pub use error::{KinematicsError, LimitField, OptionTable, RobotLoadWarning, UrdfLoadError};
pub use ik::{IkError, IkOptions, IkSolution};
pub use kinematics::KinematicsWorkspace;
pub use load::{JointLimitOverride, RobotLoadOptions};
pub use model::{CollisionCylinder, HeldJoint, JointInfo, JointKind, RobotModel};

/// Capacity of the joint vector: the largest number of independent joints a
/// [`RobotModel`] may have.
pub const MAX_DOF: usize = 12;

/// Joint positions, rates or limits (rad, m; rad/s, m/s), in `q` order; entries
/// `>= dof()` are 0.
pub type JointVector = nalgebra::SVector<f64, MAX_DOF>;

/// Geometric Jacobian of the tool origin in the robot frame: rows = linear velocity (3,
/// m/s) then angular velocity (3, rad/s); columns = entries of `q` (zero for `>= dof()`).
pub type TipJacobian = nalgebra::SMatrix<f64, 6, MAX_DOF>;

/// Jacobian of the velocity of a point attached to a link, robot frame (m/s per unit
/// joint rate); columns = entries of `q` (zero for `>= dof()`).
pub type PointJacobian = nalgebra::SMatrix<f64, 3, MAX_DOF>;
