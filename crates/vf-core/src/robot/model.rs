//! The immutable kinematic model and its accessors.

use std::path::Path;

use nalgebra::{Isometry3, Unit, Vector3};

use super::JointVector;
use super::error::{RobotLoadWarning, UrdfLoadError};
use super::load::{self, RobotLoadOptions};
use crate::Pose;

/// The motion type of an actuated joint (the URDF `type` attribute).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the joint axis with position limits; `q` in radians.
    Revolute,
    /// Rotation about the joint axis without position limits; `q` in radians.
    Continuous,
    /// Translation along the joint axis with position limits; `q` in metres.
    Prismatic,
}

/// Description of one independent (actuated) joint, entry `i` of `q`.
#[derive(Clone, Debug, PartialEq)]
pub struct JointInfo {
    /// The URDF joint name.
    pub name: String,
    /// Motion type.
    pub kind: JointKind,
    /// Lower position limit (rad or m); `-inf` for continuous joints.
    pub lower: f64,
    /// Upper position limit (rad or m); `+inf` for continuous joints.
    pub upper: f64,
    /// Velocity limit (rad/s or m/s) after the overrides: positive, or 0 when the URDF
    /// writes 0, or `+inf` when it gives none (no `<limit>` on a continuous joint, an
    /// omitted attribute in URDF 1.2). 0 and `+inf` come with a
    /// [`RobotLoadWarning::UnusableLimit`]; a controller refuses them.
    pub velocity_limit: f64,
    /// Effort limit (N·m or N) after the overrides, 0 or `+inf` when not usable (as for
    /// the velocity); informational, not used by vf-core.
    pub effort_limit: f64,
}

/// An independent joint off the base -> tool path whose value the model fixes (it is
/// not in `q`): it, or a mimic of it, moves a posed link. See
/// [`RobotModel::held_joints`].
#[derive(Clone, Debug, PartialEq)]
pub struct HeldJoint {
    /// The URDF joint name.
    pub name: String,
    /// Motion type.
    pub kind: JointKind,
    /// The value it is held at (rad or m): the
    /// [`off_path_q`](super::RobotLoadOptions::off_path_q) entry if given, else 0
    /// clamped into its position limits.
    pub value: f64,
}

/// A `<collision>` cylinder of a posed link, as written in the URDF.
///
/// The cylinder's axis is the local z axis of `origin`, centred on `origin`'s position
/// (URDF convention): it spans `z ∈ [-length/2, +length/2]`.
#[derive(Clone, Debug, PartialEq)]
pub struct CollisionCylinder {
    /// Index of the link (see [`RobotModel::link_names`]) the cylinder is attached to.
    pub link: usize,
    /// Pose of the cylinder frame in the link frame (metres).
    pub origin: Pose,
    /// Radius (m).
    pub radius: f64,
    /// Length along the local z axis (m).
    pub length: f64,
}

/// How a link moves relative to its parent link.
#[derive(Clone, Copy, Debug)]
pub(super) enum Motion {
    /// Rigidly attached (URDF `fixed`, or a joint whose value does not depend on `q`,
    /// folded into `origin`).
    Fixed,
    /// Rotation by `multiplier * q[col] + offset` about `axis` (unit, joint frame).
    Revolute {
        /// Unit axis in the joint (= child link) frame.
        axis: Unit<Vector3<f64>>,
        /// Column of `q` that drives the joint.
        col: usize,
        /// Mimic multiplier (1 for an independent joint).
        multiplier: f64,
        /// Mimic offset (0 for an independent joint).
        offset: f64,
    },
    /// Translation by `multiplier * q[col] + offset` along `axis`.
    Prismatic {
        /// Unit axis in the joint (= child link) frame.
        axis: Unit<Vector3<f64>>,
        /// Column of `q` that drives the joint.
        col: usize,
        /// Mimic multiplier (1 for an independent joint).
        multiplier: f64,
        /// Mimic offset (0 for an independent joint).
        offset: f64,
    },
}

/// One posed link: `pose = pose[parent] * origin * motion(q)`.
#[derive(Clone, Debug)]
pub(super) struct LinkNode {
    /// Index of the parent link in the posed tree (unused for the base, index 0). For an
    /// ancestor of the base (reached upwards through a fixed joint) it is the URDF
    /// child, and `origin` the inverse of that joint's `<origin>`.
    pub parent: usize,
    /// Constant transform from the parent link frame to the joint frame at q = 0
    /// (the URDF joint `<origin>`, times the joint's motion when its value is fixed),
    /// precomputed at load time.
    pub origin: Isometry3<f64>,
    /// Whether `origin` is exactly the identity (its product is then skipped).
    pub origin_identity: bool,
    /// The joint's motion.
    pub motion: Motion,
    /// The number of leading entries of `RobotModel::moving` (the `q`-driven joints of
    /// the path, in chain order) that move this link: those between the base and the
    /// link, or the path link its branch leaves from.
    pub n_moving: usize,
    /// `RobotModel::branch_moving[branch.0..branch.1]`: the `q`-driven joints off the
    /// path between that path link and this link (empty for path links and links fixed
    /// to them).
    pub branch: (usize, usize),
}

/// A joint that moves with `q` (an independent path joint, or a mimic of one anywhere
/// in the posed tree), for the Jacobians.
#[derive(Clone, Copy, Debug)]
pub(super) struct MovingJoint {
    /// Index of the joint's child link.
    pub link: usize,
    /// Column of the Jacobian (entry of `q`) it contributes to.
    pub col: usize,
    /// `d(joint value) / d q[col]` (the mimic multiplier, 1 if independent).
    pub multiplier: f64,
    /// Whether the joint translates (else it rotates).
    pub prismatic: bool,
    /// Unit axis in the child link frame.
    pub axis: Unit<Vector3<f64>>,
}

/// A robot loaded from a URDF for a chosen base link and tool link: the base -> tool
/// path is the controlled serial chain (`q`), every other link of the tree below the
/// base is posed too.
///
/// Immutable after construction; the hot-path methods write into a
/// [`KinematicsWorkspace`](super::KinematicsWorkspace). See the [module docs](super)
/// for frames, conventions and which links are posed.
#[derive(Clone, Debug)]
pub struct RobotModel {
    pub(super) file: String,
    pub(super) joints: Vec<JointInfo>,
    pub(super) lower: JointVector,
    pub(super) upper: JointVector,
    pub(super) velocity: JointVector,
    pub(super) link_names: Vec<String>,
    /// `links[0]` is the base; `links[1..path_len]` the path; then the links fixed to
    /// them (`..chain_len`); then the branches (parents before children).
    pub(super) links: Vec<LinkNode>,
    pub(super) path_len: usize,
    pub(super) chain_len: usize,
    /// The `q`-driven joints: those of the path first (chain order), then those of the
    /// branches.
    pub(super) moving: Vec<MovingJoint>,
    /// Indices into `moving`, the segments `LinkNode::branch` points to.
    pub(super) branch_moving: Vec<usize>,
    pub(super) cylinders: Vec<CollisionCylinder>,
    pub(super) held: Vec<HeldJoint>,
    pub(super) warnings: Vec<RobotLoadWarning>,
}

impl RobotModel {
    /// Loads the robot `base_link -> tool_link` from the URDF file at `path`, with the
    /// default [`RobotLoadOptions`] (the URDF's limits, off-path joints at their
    /// built-in values).
    ///
    /// # Errors
    /// As [`from_urdf_file_with`](Self::from_urdf_file_with).
    pub fn from_urdf_file(
        path: impl AsRef<Path>,
        base_link: &str,
        tool_link: &str,
    ) -> Result<Self, UrdfLoadError> {
        Self::from_urdf_file_with(path, base_link, tool_link, &RobotLoadOptions::default())
    }

    /// Loads the robot `base_link -> tool_link` from the URDF file at `path`, with
    /// joint-limit overrides and off-path joint values from `options`.
    ///
    /// # Errors
    /// [`UrdfLoadError::Io`] if the file cannot be read, otherwise as
    /// [`from_urdf_str_with`](Self::from_urdf_str_with) with the path as the source name.
    pub fn from_urdf_file_with(
        path: impl AsRef<Path>,
        base_link: &str,
        tool_link: &str,
        options: &RobotLoadOptions,
    ) -> Result<Self, UrdfLoadError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let xml = std::fs::read_to_string(path).map_err(|error| UrdfLoadError::Io {
            file: file.clone(),
            error,
        })?;
        Self::from_urdf_str_with(&xml, &file, base_link, tool_link, options)
    }

    /// Loads the robot `base_link -> tool_link` from URDF text with the default
    /// [`RobotLoadOptions`]. `source` names the input in error messages (e.g. a file
    /// name).
    ///
    /// # Errors
    /// As [`from_urdf_str_with`](Self::from_urdf_str_with).
    pub fn from_urdf_str(
        xml: &str,
        source: &str,
        base_link: &str,
        tool_link: &str,
    ) -> Result<Self, UrdfLoadError> {
        Self::from_urdf_str_with(
            xml,
            source,
            base_link,
            tool_link,
            &RobotLoadOptions::default(),
        )
    }

    /// Loads the robot `base_link -> tool_link` from URDF text. `source` names the input
    /// in error messages and warnings (e.g. a file name).
    ///
    /// The independent joints of the base -> tool path make `q`; every link below the
    /// base, and the base's ancestors through fixed joints with what is fixed to them,
    /// is posed (see the [module docs](super)). A zero or absent velocity or effort
    /// limit is not an error: see [`load_warnings`](Self::load_warnings).
    ///
    /// # Errors
    /// Any [`UrdfLoadError`] variant except `Io`; see each variant.
    pub fn from_urdf_str_with(
        xml: &str,
        source: &str,
        base_link: &str,
        tool_link: &str,
        options: &RobotLoadOptions,
    ) -> Result<Self, UrdfLoadError> {
        let file = source.to_string();
        let robot = urdf_rs::read_from_string(xml).map_err(|e| UrdfLoadError::Parse {
            file: file.clone(),
            message: e.to_string(),
        })?;
        load::build(&robot, file, base_link, tool_link, options)
    }

    /// What the URDF loaded with but a user should know: zero or absent velocity and
    /// effort limits of the joints of `q` (after the overrides), path joints held by an
    /// off-path master, multi-DOF joints off the path posed at their origin. The limit
    /// warnings come first (in `q` order), then the others (in link order); empty for a
    /// clean URDF.
    pub fn load_warnings(&self) -> &[RobotLoadWarning] {
        &self.warnings
    }

    /// The independent joints off the base -> tool path whose values the model fixes
    /// (they, or mimics of them, move posed links), with those values; in URDF order.
    pub fn held_joints(&self) -> &[HeldJoint] {
        &self.held
    }

    /// Number of independent (actuated) joints, the length of the used part of `q`.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// The independent joints in `q` order (chain order, base -> tool).
    pub fn joints(&self) -> &[JointInfo] {
        &self.joints
    }

    /// Lower position limits (rad or m); `-inf` for continuous joints, 0 for entries `>= dof()`.
    pub fn lower_limits(&self) -> &JointVector {
        &self.lower
    }

    /// Upper position limits (rad or m); `+inf` for continuous joints, 0 for entries `>= dof()`.
    pub fn upper_limits(&self) -> &JointVector {
        &self.upper
    }

    /// Velocity limits (rad/s or m/s), 0 for entries `>= dof()`. An entry may be 0 or
    /// `+inf` when the URDF gives no usable limit (see [`JointInfo::velocity_limit`]).
    pub fn velocity_limits(&self) -> &JointVector {
        &self.velocity
    }

    /// Names of the posed links; the index in this slice is the link index used by
    /// [`KinematicsWorkspace::link_pose`](super::KinematicsWorkspace::link_pose) and
    /// [`point_jacobian`](Self::point_jacobian). Index 0 is the base link, then the path
    /// links in order up to the tool link, then (up to
    /// [`chain_link_count`](Self::chain_link_count)) the links rigidly attached to them
    /// or to the base by fixed joints (including the base's ancestors), then the links
    /// of the branches behind the moving joints off the path, each after its parent.
    pub fn link_names(&self) -> &[String] {
        &self.link_names
    }

    /// The number of leading [`link_names`](Self::link_names) that are path links or
    /// rigidly attached to one (or to the base) by fixed joints; the links from this
    /// index on hang off the path behind a moving joint that is not on it (a mimic of a
    /// path joint, or a joint held at a fixed value).
    pub fn chain_link_count(&self) -> usize {
        self.chain_len
    }

    /// Index of the posed link called `name`, if it is posed.
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.link_names.iter().position(|n| n == name)
    }

    /// Index of the tool link.
    pub fn tool_link(&self) -> usize {
        self.path_len - 1
    }

    /// Name of the base link (the robot frame).
    pub fn base_link_name(&self) -> &str {
        &self.link_names[0]
    }

    /// The name of the input the model was loaded from (file path or `source`).
    pub fn source_name(&self) -> &str {
        &self.file
    }

    /// The `<collision>` cylinders of all posed links, in link order.
    pub fn collision_cylinders(&self) -> &[CollisionCylinder] {
        &self.cylinders
    }

    /// Index in `q` of the independent joint called `name`.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// `q` with every entry `0..dof()` clamped into `[lower, upper]`; NaN entries stay NaN,
    /// entries `>= dof()` are set to 0.
    pub fn clamp_to_limits(&self, q: &JointVector) -> JointVector {
        let mut out = JointVector::zeros();
        for i in 0..self.dof() {
            out[i] = q[i].max(self.lower[i]).min(self.upper[i]);
        }
        out
    }

    /// Whether every entry `0..dof()` of `q` is finite and within
    /// `[lower - tolerance, upper + tolerance]` (`tolerance` in rad or m, `>= 0`).
    pub fn is_within_limits(&self, q: &JointVector, tolerance: f64) -> bool {
        (0..self.dof()).all(|i| {
            q[i].is_finite()
                && q[i] >= self.lower[i] - tolerance
                && q[i] <= self.upper[i] + tolerance
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn posed_links_order_and_limits_vectors() {
        let xml = r#"<robot name="p"><link name="a"/><link name="b"/><link name="m"/><link name="t"/>
            <joint name="q" type="prismatic"><parent link="a"/><child link="b"/>
              <limit lower="-0.1" upper="0.2" velocity="0.3" effort="4"/></joint>
            <joint name="mount" type="fixed"><parent link="a"/><child link="m"/></joint>
            <joint name="f" type="fixed"><parent link="b"/><child link="t"/></joint></robot>"#;
        let m = RobotModel::from_urdf_str(xml, "order", "a", "t").expect("loads");
        assert_eq!(m.link_names(), ["a", "b", "t", "m"]);
        assert_eq!(m.tool_link(), 2);
        assert_eq!(m.joints()[0].effort_limit, 4.0);
        assert_eq!(
            (
                m.lower_limits()[0],
                m.upper_limits()[0],
                m.velocity_limits()[0]
            ),
            (-0.1, 0.2, 0.3)
        );
        assert_eq!(m.source_name(), "order");
        assert_eq!(m.chain_link_count(), 4);
        assert!(m.load_warnings().is_empty() && m.held_joints().is_empty());
    }
}
