//! Errors of the `robot` module: the set-up error of the URDF loader and the hot-path
//! error of the kinematics.

use std::fmt;

/// Hot-path error of [`RobotModel::forward_kinematics`](super::RobotModel::forward_kinematics).
///
/// Small and `Copy`: creating or formatting it never allocates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum KinematicsError {
    /// Joint `index` (position in `q`, `0..dof`) is NaN or infinite. The workspace is
    /// left unchanged (the poses of the previous successful call stay valid).
    NonFiniteJoint {
        /// Index of the offending entry of `q` (0-based, chain order base -> tool).
        index: usize,
    },
}

impl fmt::Display for KinematicsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::NonFiniteJoint { index } => {
                write!(
                    f,
                    "joint position q[{index}] is not finite (NaN or infinite)"
                )
            }
        }
    }
}

impl std::error::Error for KinematicsError {}

/// Set-up error of [`RobotModel::from_urdf_file`](super::RobotModel::from_urdf_file) and
/// [`RobotModel::from_urdf_str`](super::RobotModel::from_urdf_str).
///
/// Every variant carries `file`, the name of the input (the path for files, the `source`
/// argument for strings), and the joint, link or field that failed.
#[derive(Debug, thiserror::Error)]
pub enum UrdfLoadError {
    /// The file could not be read.
    #[error("{file}: cannot read the URDF file: {error}")]
    Io {
        /// The input's name (path).
        file: String,
        /// The operating-system error.
        #[source]
        error: std::io::Error,
    },
    /// The text is not a well-formed URDF (XML syntax, missing required attribute,
    /// unparsable number). `message` is urdf-rs's description.
    #[error("{file}: URDF parse error: {message}")]
    Parse {
        /// The input's name.
        file: String,
        /// The parser's message.
        message: String,
    },
    /// A link name (the requested base or tool link, or a joint's parent/child) is not
    /// declared as a `<link>`.
    #[error("{file}: unknown link '{link}' (named by {referenced_by})")]
    UnknownLink {
        /// The input's name.
        file: String,
        /// The link name that was not found.
        link: String,
        /// Who named it, e.g. `the base_link argument` or `joint 'j3' <child>`.
        referenced_by: String,
    },
    /// The joints do not form a tree: a link is declared twice, is the child of two
    /// joints, or the parent chain loops.
    #[error("{file}: link '{link}': {detail}")]
    NotATree {
        /// The input's name.
        file: String,
        /// The link where the problem was found.
        link: String,
        /// What is wrong.
        detail: String,
    },
    /// The tool link is not a descendant of the base link (walking from the tool towards
    /// the root never meets the base), or tool and base are the same link.
    #[error("{file}: no kinematic path from base link '{base}' to tool link '{tool}'")]
    NoPathToTool {
        /// The input's name.
        file: String,
        /// The requested base link.
        base: String,
        /// The requested tool link.
        tool: String,
    },
    /// A joint on the base -> tool path has a type this module does not support
    /// (`floating`, `planar`, `spherical`).
    #[error("{file}: joint '{joint}' has unsupported type '{kind}' on the base -> tool path")]
    UnsupportedJoint {
        /// The input's name.
        file: String,
        /// The joint's name.
        joint: String,
        /// The joint's URDF type.
        kind: String,
    },
    /// An actuated `revolute` or `prismatic` joint has no position limits: no `<limit>`
    /// element (`field` = `"limit"`), or (URDF 1.2, where omitted attributes mean
    /// "unbounded") no `lower` or `upper` attribute, and no override gives them.
    #[error(
        "{file}: joint '{joint}' is missing its {field} (required for revolute and prismatic joints; a joint-limit override, `robot.joint_limits.{joint}` in a scene, may give it)"
    )]
    MissingLimit {
        /// The input's name.
        file: String,
        /// The joint's name.
        joint: String,
        /// `"limit"` (the whole element) or `"limit lower"`, `"limit upper"`.
        field: &'static str,
    },
    /// More than [`MAX_DOF`](super::MAX_DOF) independent joints on the path.
    #[error(
        "{file}: the path to tool link '{tool}' has {count} independent joints, more than MAX_DOF = {max}"
    )]
    TooManyJoints {
        /// The input's name.
        file: String,
        /// The requested tool link.
        tool: String,
        /// Number of independent (non-fixed, non-mimic) joints on the path.
        count: usize,
        /// The capacity, [`MAX_DOF`](super::MAX_DOF).
        max: usize,
    },
    /// A `<mimic>` element of a posed joint refers to a joint that does not exist, is
    /// fixed or has more than one degree of freedom, or the mimic relations form a
    /// cycle. `joint` is the joint whose `<mimic>` is at fault (for a cycle: the posed
    /// joint whose mimic chain loops).
    #[error("{file}: joint '{joint}' mimics '{master}': {reason}")]
    BadMimic {
        /// The input's name.
        file: String,
        /// The mimicking joint.
        joint: String,
        /// The joint named in `<mimic joint=...>`.
        master: String,
        /// What is wrong.
        reason: &'static str,
    },
    /// A numeric field of a joint in the URDF is unusable: not finite, a zero axis,
    /// `lower > upper`, a negative velocity or effort limit. (A zero or absent velocity
    /// or effort limit is a [`RobotLoadWarning`], not an error.)
    #[error("{file}: joint '{joint}': {field} = {value} {reason}")]
    InvalidValue {
        /// The input's name.
        file: String,
        /// The joint's name.
        joint: String,
        /// The field, e.g. `"origin xyz"`, `"axis xyz"`, `"limit lower"`, `"mimic multiplier"`.
        field: &'static str,
        /// The offending value (for vectors: the first bad component, or the norm for a
        /// zero axis).
        value: f64,
        /// Why it is rejected, e.g. `"is not finite"`.
        reason: &'static str,
    },
    /// A `<collision>` cylinder of a posed link has a non-finite or non-positive
    /// radius or length, or a non-finite origin.
    #[error(
        "{file}: link '{link}': collision cylinder {field} = {value} must be finite and positive"
    )]
    InvalidGeometry {
        /// The input's name.
        file: String,
        /// The link's name.
        link: String,
        /// `"radius"`, `"length"`, `"origin xyz"` or `"origin rpy"`.
        field: &'static str,
        /// The offending value.
        value: f64,
    },
    /// An entry of the [`RobotLoadOptions`](super::RobotLoadOptions) is unusable: it names
    /// no joint, a joint it cannot apply to, or gives a value out of range (including
    /// a joint-limit override that contradicts the URDF's other limit).
    #[error("{file}: {table} entry for joint '{joint}'{}: {reason}", field_suffix(*.field, *.value))]
    BadOption {
        /// The input's name.
        file: String,
        /// Which table of the options.
        table: OptionTable,
        /// The joint name, as given in the options.
        joint: String,
        /// The field of the entry (`"lower"`, `"upper"`, `"velocity"`, `"effort"` for a
        /// joint-limit override); `None` for the entry as a whole (a name that cannot be
        /// used, or an off-path value).
        field: Option<&'static str>,
        /// The offending value (NaN when the name itself is at fault).
        value: f64,
        /// What is wrong.
        reason: String,
    },
}

fn field_suffix(field: Option<&'static str>, value: f64) -> String {
    match field {
        Some(f) => format!(" field `{f}` = {value}"),
        None if value.is_nan() => String::new(),
        None => format!(" = {value}"),
    }
}

/// The table of the [`RobotLoadOptions`](super::RobotLoadOptions) an entry belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OptionTable {
    /// [`RobotLoadOptions::joint_limits`](super::RobotLoadOptions::joint_limits) (a
    /// scene's `[robot.joint_limits.<joint>]`).
    JointLimits,
    /// [`RobotLoadOptions::off_path_q`](super::RobotLoadOptions::off_path_q) (a scene's
    /// `[robot.off_path_q]`).
    OffPathQ,
}

impl OptionTable {
    /// The key of the table in a scene file's `[robot]` section.
    pub fn scene_key(self) -> &'static str {
        match self {
            Self::JointLimits => "joint_limits",
            Self::OffPathQ => "off_path_q",
        }
    }
}

impl fmt::Display for OptionTable {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.scene_key())
    }
}

/// Which limit of a joint a [`RobotLoadWarning::UnusableLimit`] is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LimitField {
    /// The `<limit velocity>` attribute (rad/s or m/s).
    Velocity,
    /// The `<limit effort>` attribute (N·m or N).
    Effort,
}

impl LimitField {
    /// The field's name in a joint-limit override (`"velocity"`, `"effort"`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Velocity => "velocity",
            Self::Effort => "effort",
        }
    }
}

/// Something a URDF loads with but a user should know:
/// [`RobotModel::load_warnings`](super::RobotModel::load_warnings).
///
/// Every variant names the URDF (`file`) and the joint; `Display` says what was found and
/// what it means for the model.
#[derive(Clone, Debug, PartialEq)]
pub enum RobotLoadWarning {
    /// The velocity or effort limit of an independent joint (an entry of `q`) is zero or
    /// not given (CAD exports often write `velocity="0" effort="0"`), after the
    /// overrides. The model stores it as found (0, or `+inf` when not given); a
    /// controller refuses a joint without a positive finite velocity limit. Effort
    /// limits are informational in vf-core.
    UnusableLimit {
        /// The URDF's name.
        file: String,
        /// The joint.
        joint: String,
        /// Which limit.
        field: LimitField,
        /// The value written (`Some(0.0)`), or `None` when the URDF does not give one (no
        /// `<limit>` on a continuous joint, or an attribute omitted in URDF 1.2). In URDF
        /// 1.0 an omitted `effort` reads as 0.
        value: Option<f64>,
    },
    /// A joint on the base -> tool path is a mimic whose (final) master is an independent
    /// joint off the path: its value is `value`, fixed by the master's held value, so
    /// the joint does not move and has no Jacobian column.
    HeldPathJoint {
        /// The URDF's name.
        file: String,
        /// The joint on the path.
        joint: String,
        /// The independent off-path joint it finally depends on.
        master: String,
        /// The joint's resulting value (rad or m).
        value: f64,
    },
    /// A `floating`, `planar` or `spherical` joint below the base link, off the path: the
    /// model has no value for it, so its child is posed at the joint's `<origin>` (the
    /// joint's zero configuration).
    MultiDofJointAtOrigin {
        /// The URDF's name.
        file: String,
        /// The joint.
        joint: String,
        /// Its URDF type.
        kind: String,
    },
}

impl RobotLoadWarning {
    /// The URDF's name (the path for files, the `source` argument for strings).
    pub fn file(&self) -> &str {
        match self {
            Self::UnusableLimit { file, .. }
            | Self::HeldPathJoint { file, .. }
            | Self::MultiDofJointAtOrigin { file, .. } => file,
        }
    }

    /// The joint the warning is about.
    pub fn joint(&self) -> &str {
        match self {
            Self::UnusableLimit { joint, .. }
            | Self::HeldPathJoint { joint, .. }
            | Self::MultiDofJointAtOrigin { joint, .. } => joint,
        }
    }
}

impl fmt::Display for RobotLoadWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::UnusableLimit {
                file,
                joint,
                field,
                value,
            } => {
                let name = field.name();
                match value {
                    Some(v) => write!(f, "{file}: joint '{joint}': limit {name} = {v}")?,
                    None => write!(f, "{file}: joint '{joint}': limit {name} is not given")?,
                }
                match field {
                    LimitField::Velocity => write!(
                        f,
                        "; a controller needs a positive velocity limit for this joint: give one in the URDF or as `robot.joint_limits.{joint}.velocity` in the scene"
                    ),
                    LimitField::Effort => f.write_str(" (effort limits are not used by vf-core)"),
                }
            }
            Self::HeldPathJoint {
                file,
                joint,
                master,
                value,
            } => write!(
                f,
                "{file}: joint '{joint}' on the base -> tool path mimics '{master}', which is off the path: it is held at {value} and does not move"
            ),
            Self::MultiDofJointAtOrigin { file, joint, kind } => write!(
                f,
                "{file}: joint '{joint}' ({kind}) off the base -> tool path has no value: its child is posed at the joint origin"
            ),
        }
    }
}
