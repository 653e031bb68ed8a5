//! Building a [`RobotModel`] from a parsed URDF, in phases: the link tree, the
//! base -> tool path, the joints of `q` and their limits, the options, the posed links,
//! how each posed link moves (mimic chains resolved, off-path joints held), and the
//! collision cylinders.

use std::collections::{BTreeMap, HashMap};

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

use super::error::{OptionTable, RobotLoadWarning, UrdfLoadError};
use super::limits::{joint_info, off_path_position_limits};
use super::model::{
    CollisionCylinder, HeldJoint, JointInfo, JointKind, LinkNode, Motion, MovingJoint, RobotModel,
};
use super::{JointVector, MAX_DOF};

/// Replacements for fields of a joint's URDF `<limit>`, in URDF units; `None` keeps the
/// URDF's value. A scene's `[robot.joint_limits.<joint>]`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JointLimitOverride {
    /// Lower position limit (rad or m), finite. Not for continuous joints.
    pub lower: Option<f64>,
    /// Upper position limit (rad or m), finite. Not for continuous joints.
    pub upper: Option<f64>,
    /// Velocity limit (rad/s or m/s), finite and > 0.
    pub velocity: Option<f64>,
    /// Effort limit (N·m or N), finite and > 0 (informational).
    pub effort: Option<f64>,
}

/// What [`RobotModel::from_urdf_file_with`] takes besides the URDF and the two links.
/// The default changes nothing.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RobotLoadOptions {
    /// Joint-limit overrides by URDF joint name. Each must name an independent joint of
    /// the base -> tool path (an entry of `q`); the merged limits are validated as the
    /// URDF's would be (so an override can supply a missing `<limit>`).
    pub joint_limits: BTreeMap<String, JointLimitOverride>,
    /// Values (rad or m) at which independent joints off the path are held, by URDF
    /// joint name. Each must name an independent (no `<mimic>`) revolute, continuous or
    /// prismatic joint that is not on the path, and lie within its position limits.
    /// Joints not listed are held at 0 clamped into their position limits.
    pub off_path_q: BTreeMap<String, f64>,
}

/// The URDF's link/joint tree, with indices.
struct Tree<'a> {
    robot: &'a urdf_rs::Robot,
    file: &'a str,
    link_index: HashMap<&'a str, usize>,
    joint_index: HashMap<&'a str, usize>,
    /// Per link: the joint whose child it is.
    parent_joint: Vec<Option<usize>>,
    /// Per joint: its parent and child link.
    joint_parent: Vec<usize>,
    joint_child: Vec<usize>,
    /// Per link: the joints whose parent it is, in URDF order.
    children: Vec<Vec<usize>>,
}

impl<'a> Tree<'a> {
    /// Indexes the URDF; rejects duplicate names, unknown links and links with two parents.
    fn new(robot: &'a urdf_rs::Robot, file: &'a str) -> Result<Self, UrdfLoadError> {
        let not_a_tree = |link: &str, detail: String| UrdfLoadError::NotATree {
            file: file.to_string(),
            link: link.to_string(),
            detail,
        };
        let mut link_index = HashMap::with_capacity(robot.links.len());
        for (i, l) in robot.links.iter().enumerate() {
            if link_index.insert(l.name.as_str(), i).is_some() {
                return Err(not_a_tree(&l.name, "is declared more than once".into()));
            }
        }
        let n_links = robot.links.len();
        let mut tree = Self {
            robot,
            file,
            link_index,
            joint_index: HashMap::with_capacity(robot.joints.len()),
            parent_joint: vec![None; n_links],
            joint_parent: Vec::with_capacity(robot.joints.len()),
            joint_child: Vec::with_capacity(robot.joints.len()),
            children: vec![Vec::new(); n_links],
        };
        for (ji, j) in robot.joints.iter().enumerate() {
            if tree.joint_index.insert(j.name.as_str(), ji).is_some() {
                return Err(not_a_tree(
                    &j.child.link,
                    format!("joint name '{}' is used more than once", j.name),
                ));
            }
            let p = tree.link(&j.parent.link, || format!("joint '{}' <parent>", j.name))?;
            let c = tree.link(&j.child.link, || format!("joint '{}' <child>", j.name))?;
            if let Some(other) = tree.parent_joint[c] {
                return Err(not_a_tree(
                    &j.child.link,
                    format!(
                        "is the child of two joints, '{}' and '{}'",
                        robot.joints[other].name, j.name
                    ),
                ));
            }
            tree.parent_joint[c] = Some(ji);
            tree.joint_parent.push(p);
            tree.joint_child.push(c);
            tree.children[p].push(ji);
        }
        Ok(tree)
    }

    /// The index of link `name`; `referenced_by` says who named it, for the error.
    fn link(
        &self,
        name: &str,
        referenced_by: impl FnOnce() -> String,
    ) -> Result<usize, UrdfLoadError> {
        self.link_index
            .get(name)
            .copied()
            .ok_or_else(|| UrdfLoadError::UnknownLink {
                file: self.file.to_string(),
                link: name.to_string(),
                referenced_by: referenced_by(),
            })
    }

    fn joint(&self, ji: usize) -> &'a urdf_rs::Joint {
        &self.robot.joints[ji]
    }

    /// The URDF joints from `base` to `tool`, in chain order.
    fn path(&self, base: usize, tool: usize, tool_link: &str) -> Result<Vec<usize>, UrdfLoadError> {
        let no_path = || UrdfLoadError::NoPathToTool {
            file: self.file.to_string(),
            base: self.robot.links[base].name.clone(),
            tool: tool_link.to_string(),
        };
        if base == tool {
            return Err(no_path());
        }
        let mut rev = Vec::new();
        let mut cur = tool;
        while cur != base {
            let Some(ji) = self.parent_joint[cur] else {
                return Err(no_path());
            };
            if rev.len() > self.robot.joints.len() {
                return Err(UrdfLoadError::NotATree {
                    file: self.file.to_string(),
                    link: self.robot.links[cur].name.clone(),
                    detail: "its chain of parent joints forms a cycle".into(),
                });
            }
            rev.push(ji);
            cur = self.joint_parent[ji];
        }
        rev.reverse();
        Ok(rev)
    }
}

/// The motion type of a 1-DOF joint, `None` for fixed and multi-DOF joints.
fn kind_of(j: &urdf_rs::Joint) -> Option<JointKind> {
    match j.joint_type {
        urdf_rs::JointType::Revolute => Some(JointKind::Revolute),
        urdf_rs::JointType::Continuous => Some(JointKind::Continuous),
        urdf_rs::JointType::Prismatic => Some(JointKind::Prismatic),
        _ => None,
    }
}

fn type_name(j: &urdf_rs::Joint) -> String {
    format!("{:?}", j.joint_type).to_lowercase()
}

pub(super) fn build(
    robot: &urdf_rs::Robot,
    file: String,
    base_link: &str,
    tool_link: &str,
    options: &RobotLoadOptions,
) -> Result<RobotModel, UrdfLoadError> {
    let tree = Tree::new(robot, &file)?;
    let base = tree.link(base_link, || "the base_link argument".into())?;
    let tool = tree.link(tool_link, || "the tool_link argument".into())?;
    let path = tree.path(base, tool, tool_link)?;
    check_path_joint_types(&tree, &path)?;
    let mut warnings = Vec::new();
    let (joints, col_of) = independent_joints(&tree, &path, tool_link, options, &mut warnings)?;
    let mut held = HeldValues::new(&tree, &col_of, &path, options)?;
    let posed = select_links(&tree, base, &path);
    let mut nodes = Nodes::default();
    for p in &posed.links {
        nodes.add(&tree, p, &col_of, &mut held, &mut warnings)?;
    }
    let cylinders = collision_cylinders(&tree, &posed.links)?;
    let held = held.into_list(&tree);
    let link_names = (posed.links.iter())
        .map(|p| robot.links[p.link].name.clone())
        .collect();
    let mut lower = JointVector::zeros();
    let mut upper = JointVector::zeros();
    let mut velocity = JointVector::zeros();
    for (i, j) in joints.iter().enumerate() {
        lower[i] = j.lower;
        upper[i] = j.upper;
        velocity[i] = j.velocity_limit;
    }
    Ok(RobotModel {
        file,
        joints,
        lower,
        upper,
        velocity,
        link_names,
        links: nodes.links,
        path_len: path.len() + 1,
        chain_len: posed.chain_len,
        moving: nodes.moving,
        branch_moving: nodes.branch_moving,
        cylinders,
        held,
        warnings,
    })
}

/// Moving joints on the path must be revolute, continuous or prismatic.
fn check_path_joint_types(tree: &Tree<'_>, path: &[usize]) -> Result<(), UrdfLoadError> {
    for &ji in path {
        let j = tree.joint(ji);
        if j.joint_type != urdf_rs::JointType::Fixed && kind_of(j).is_none() {
            return Err(UrdfLoadError::UnsupportedJoint {
                file: tree.file.to_string(),
                joint: j.name.clone(),
                kind: type_name(j),
            });
        }
    }
    Ok(())
}

/// The joints of `q` (moving path joints without `<mimic>`, chain order) with their
/// limits, and each URDF joint's column of `q` (`None` if not in `q`).
fn independent_joints(
    tree: &Tree<'_>,
    path: &[usize],
    tool_link: &str,
    options: &RobotLoadOptions,
    warnings: &mut Vec<RobotLoadWarning>,
) -> Result<(Vec<JointInfo>, Vec<Option<usize>>), UrdfLoadError> {
    let independent: Vec<(usize, JointKind)> = path
        .iter()
        .filter_map(|&ji| {
            let j = tree.joint(ji);
            kind_of(j).filter(|_| j.mimic.is_none()).map(|k| (ji, k))
        })
        .collect();
    if independent.len() > MAX_DOF {
        return Err(UrdfLoadError::TooManyJoints {
            file: tree.file.to_string(),
            tool: tool_link.to_string(),
            count: independent.len(),
            max: MAX_DOF,
        });
    }
    let mut col_of = vec![None; tree.robot.joints.len()];
    for (col, &(ji, _)) in independent.iter().enumerate() {
        col_of[ji] = Some(col);
    }
    for name in options.joint_limits.keys() {
        let reason = match tree.joint_index.get(name.as_str()) {
            None => Some("the URDF has no joint of that name".to_string()),
            Some(&ji) if col_of[ji].is_some() => None,
            Some(&ji) => Some(format!(
                "is not an independent joint of the base -> tool path ({}); only the limits of the joints of q are used",
                not_in_q_reason(tree, ji, path)
            )),
        };
        if let Some(reason) = reason {
            return Err(bad_option(tree, OptionTable::JointLimits, name, reason));
        }
    }
    let joints = independent
        .iter()
        .map(|&(ji, kind)| {
            let j = tree.joint(ji);
            joint_info(
                tree.file,
                j,
                kind,
                options.joint_limits.get(&j.name),
                warnings,
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok((joints, col_of))
}

/// Why joint `ji` is not an entry of `q`.
fn not_in_q_reason(tree: &Tree<'_>, ji: usize, path: &[usize]) -> String {
    let j = tree.joint(ji);
    if j.joint_type == urdf_rs::JointType::Fixed {
        "it is fixed".into()
    } else if let Some(m) = &j.mimic {
        format!("it mimics '{}'", m.joint)
    } else if kind_of(j).is_none() {
        format!("it is {}", type_name(j))
    } else if !path.contains(&ji) {
        "it is off the path".into()
    } else {
        "it is not a joint of q".into()
    }
}

fn bad_option(tree: &Tree<'_>, table: OptionTable, joint: &str, reason: String) -> UrdfLoadError {
    UrdfLoadError::BadOption {
        file: tree.file.to_string(),
        table,
        joint: joint.to_string(),
        field: None,
        value: f64::NAN,
        reason,
    }
}

/// The values of the independent joints off the path, computed on first use.
struct HeldValues {
    /// Per URDF joint: its value once validated.
    value: Vec<Option<f64>>,
    /// Per URDF joint: whether a posed link depends on it.
    used: Vec<bool>,
    options: BTreeMap<String, f64>,
}

impl HeldValues {
    /// Checks every `off_path_q` entry (name and value).
    fn new(
        tree: &Tree<'_>,
        col_of: &[Option<usize>],
        path: &[usize],
        options: &RobotLoadOptions,
    ) -> Result<Self, UrdfLoadError> {
        let n = tree.robot.joints.len();
        let mut held = Self {
            value: vec![None; n],
            used: vec![false; n],
            options: options.off_path_q.clone(),
        };
        for name in options.off_path_q.keys() {
            let Some(&ji) = tree.joint_index.get(name.as_str()) else {
                return Err(bad_option(
                    tree,
                    OptionTable::OffPathQ,
                    name,
                    "the URDF has no joint of that name".into(),
                ));
            };
            let j = tree.joint(ji);
            let why = match col_of[ji] {
                Some(col) => Some(format!(
                    "it is on the base -> tool path: its value is q[{col}]"
                )),
                None if kind_of(j).is_none() || j.mimic.is_some() => {
                    Some(not_in_q_reason(tree, ji, path))
                }
                None => None,
            };
            if let Some(why) = why {
                return Err(bad_option(
                    tree,
                    OptionTable::OffPathQ,
                    name,
                    format!("is not an independent joint off the path ({why})"),
                ));
            }
            held.compute(tree, ji)?;
        }
        Ok(held)
    }

    /// The held value of independent off-path joint `ji` (validated, cached).
    fn compute(&mut self, tree: &Tree<'_>, ji: usize) -> Result<f64, UrdfLoadError> {
        if let Some(v) = self.value[ji] {
            return Ok(v);
        }
        let j = tree.joint(ji);
        let kind = kind_of(j).unwrap_or(JointKind::Revolute);
        let (lo, hi) = off_path_position_limits(tree.file, j, kind)?;
        let v = match self.options.get(&j.name) {
            Some(&v) if v.is_finite() && v >= lo && v <= hi => v,
            Some(&v) => {
                return Err(UrdfLoadError::BadOption {
                    file: tree.file.to_string(),
                    table: OptionTable::OffPathQ,
                    joint: j.name.clone(),
                    field: None,
                    value: v,
                    reason: format!("must be finite and within the joint's limits [{lo}, {hi}]"),
                });
            }
            None => 0f64.max(lo).min(hi),
        };
        self.value[ji] = Some(v);
        Ok(v)
    }

    /// As [`compute`](Self::compute), marking the joint as one a posed link depends on.
    fn use_value(&mut self, tree: &Tree<'_>, ji: usize) -> Result<f64, UrdfLoadError> {
        let v = self.compute(tree, ji)?;
        self.used[ji] = true;
        Ok(v)
    }

    /// The used joints, in URDF order.
    fn into_list(self, tree: &Tree<'_>) -> Vec<HeldJoint> {
        (0..self.used.len())
            .filter(|&ji| self.used[ji])
            .filter_map(|ji| {
                let j = tree.joint(ji);
                Some(HeldJoint {
                    name: j.name.clone(),
                    kind: kind_of(j)?,
                    value: self.value[ji]?,
                })
            })
            .collect()
    }
}

/// How a posed link is reached from its parent in the posed tree.
#[derive(Clone, Copy)]
enum Via {
    /// The base link itself.
    Base,
    /// Down through URDF joint `j` (the link is its child).
    Down(usize),
    /// Up through fixed URDF joint `j` (the link is its parent).
    Up(usize),
}

/// One posed link, before its node is built.
struct Posed {
    /// URDF link index.
    link: usize,
    /// Index of its parent among the posed links.
    parent: usize,
    via: Via,
    /// Whether it is on the path (index `< path_len`).
    on_path: bool,
    /// Whether it is below the base (its moving child joints are posed too), as opposed
    /// to an ancestor of the base or fixed to one.
    below_base: bool,
}

struct PosedLinks {
    links: Vec<Posed>,
    chain_len: usize,
}

/// The posed links in index order: the base, the path, then (breadth first) the links
/// rigidly attached to them by fixed joints (downwards, and upwards from the base
/// through its fixed parent joints), then (breadth first) every other link below the
/// base.
fn select_links(tree: &Tree<'_>, base: usize, path: &[usize]) -> PosedLinks {
    let mut links = vec![Posed {
        link: base,
        parent: 0,
        via: Via::Base,
        on_path: true,
        below_base: true,
    }];
    let mut posed = vec![false; tree.robot.links.len()];
    posed[base] = true;
    for (k, &ji) in path.iter().enumerate() {
        let child = tree.joint_child[ji];
        posed[child] = true;
        links.push(Posed {
            link: child,
            parent: k,
            via: Via::Down(ji),
            on_path: true,
            below_base: true,
        });
    }
    let is_fixed = |ji: usize| tree.joint(ji).joint_type == urdf_rs::JointType::Fixed;
    let mut i = 0;
    while i < links.len() {
        let (link, below_base) = (links[i].link, links[i].below_base);
        if matches!(links[i].via, Via::Base | Via::Up(_))
            && let Some(pj) = tree.parent_joint[link]
            && is_fixed(pj)
            && !posed[tree.joint_parent[pj]]
        {
            posed[tree.joint_parent[pj]] = true;
            links.push(Posed {
                link: tree.joint_parent[pj],
                parent: i,
                via: Via::Up(pj),
                on_path: false,
                below_base: false,
            });
        }
        for &cj in &tree.children[link] {
            let child = tree.joint_child[cj];
            if is_fixed(cj) && !posed[child] {
                posed[child] = true;
                links.push(Posed {
                    link: child,
                    parent: i,
                    via: Via::Down(cj),
                    on_path: false,
                    below_base,
                });
            }
        }
        i += 1;
    }
    let chain_len = links.len();
    let mut i = 0;
    while i < links.len() {
        if links[i].below_base {
            for &cj in &tree.children[links[i].link] {
                let child = tree.joint_child[cj];
                if !posed[child] {
                    posed[child] = true;
                    links.push(Posed {
                        link: child,
                        parent: i,
                        via: Via::Down(cj),
                        on_path: false,
                        below_base: true,
                    });
                }
            }
        }
        i += 1;
    }
    PosedLinks { links, chain_len }
}

/// What drives a 1-DOF joint: `value = multiplier * q[col] + offset`, or a fixed value.
enum Drive {
    Q {
        col: usize,
        multiplier: f64,
        offset: f64,
    },
    Held {
        value: f64,
        /// The independent off-path joint the value comes from.
        master: usize,
    },
}

/// Follows the `<mimic>` chain of joint `ji` (composing multipliers and offsets) to an
/// independent joint: a column of `q`, or a held off-path joint.
fn resolve_drive(
    tree: &Tree<'_>,
    ji: usize,
    col_of: &[Option<usize>],
    held: &mut HeldValues,
) -> Result<Drive, UrdfLoadError> {
    let (mut multiplier, mut offset, mut cur) = (1.0, 0.0, ji);
    for _ in 0..=tree.robot.joints.len() {
        let j = tree.joint(cur);
        let Some(mimic) = &j.mimic else {
            return Ok(match col_of[cur] {
                Some(col) => Drive::Q {
                    col,
                    multiplier,
                    offset,
                },
                None => Drive::Held {
                    value: multiplier * held.use_value(tree, cur)? + offset,
                    master: cur,
                },
            });
        };
        let bad = |reason| UrdfLoadError::BadMimic {
            file: tree.file.to_string(),
            joint: j.name.clone(),
            master: mimic.joint.clone(),
            reason,
        };
        let a = mimic.multiplier.unwrap_or(1.0);
        let b = mimic.offset.unwrap_or(0.0);
        for (field, v) in [("mimic multiplier", a), ("mimic offset", b)] {
            if !v.is_finite() {
                return Err(UrdfLoadError::InvalidValue {
                    file: tree.file.to_string(),
                    joint: j.name.clone(),
                    field,
                    value: v,
                    reason: "is not finite",
                });
            }
        }
        // value(cur) = a * value(master) + b, and value(ji) = multiplier * value(cur) + offset.
        offset += multiplier * b;
        multiplier *= a;
        let Some(&master) = tree.joint_index.get(mimic.joint.as_str()) else {
            return Err(bad("no joint of that name exists"));
        };
        let m = tree.joint(master);
        if m.joint_type == urdf_rs::JointType::Fixed {
            return Err(bad("the master is a fixed joint"));
        }
        if kind_of(m).is_none() {
            return Err(bad(
                "the master is not a revolute, continuous or prismatic joint",
            ));
        }
        cur = master;
    }
    let j = tree.joint(ji);
    Err(UrdfLoadError::BadMimic {
        file: tree.file.to_string(),
        joint: j.name.clone(),
        master: j
            .mimic
            .as_ref()
            .map(|m| m.joint.clone())
            .unwrap_or_default(),
        reason: "the mimic relations form a cycle",
    })
}

/// The link nodes and the `q`-driven joints, built link by link in index order.
#[derive(Default)]
struct Nodes {
    links: Vec<LinkNode>,
    moving: Vec<MovingJoint>,
    branch_moving: Vec<usize>,
}

impl Nodes {
    fn add(
        &mut self,
        tree: &Tree<'_>,
        p: &Posed,
        col_of: &[Option<usize>],
        held: &mut HeldValues,
        warnings: &mut Vec<RobotLoadWarning>,
    ) -> Result<(), UrdfLoadError> {
        let index = self.links.len();
        let (n_moving, branch) = match self.links.get(p.parent) {
            Some(parent) if index > 0 => (parent.n_moving, parent.branch),
            _ => (0, (0, 0)),
        };
        let (origin, motion) = match p.via {
            Via::Base => (Isometry3::identity(), Motion::Fixed),
            Via::Up(ji) => (joint_origin(tree, ji)?.inverse(), Motion::Fixed),
            Via::Down(ji) => self.joint_motion(tree, ji, p, col_of, held, warnings)?,
        };
        let (n_moving, branch) = match motion {
            Motion::Fixed => (n_moving, branch),
            _ if p.on_path => (self.moving.len(), (0, 0)),
            _ => {
                // A new branch segment: the parent's, then this joint.
                let start = self.branch_moving.len();
                self.branch_moving.extend_from_within(branch.0..branch.1);
                self.branch_moving.push(self.moving.len() - 1);
                (n_moving, (start, self.branch_moving.len()))
            }
        };
        self.links.push(LinkNode {
            parent: p.parent,
            origin_identity: origin == Isometry3::identity(),
            origin,
            motion,
            n_moving,
            branch,
        });
        Ok(())
    }

    /// The constant origin and the motion of the link reached down through joint `ji`;
    /// pushes the joint to `moving` if `q` drives it.
    fn joint_motion(
        &mut self,
        tree: &Tree<'_>,
        ji: usize,
        p: &Posed,
        col_of: &[Option<usize>],
        held: &mut HeldValues,
        warnings: &mut Vec<RobotLoadWarning>,
    ) -> Result<(Isometry3<f64>, Motion), UrdfLoadError> {
        let j = tree.joint(ji);
        let origin = joint_origin(tree, ji)?;
        if j.joint_type == urdf_rs::JointType::Fixed {
            return Ok((origin, Motion::Fixed));
        }
        let Some(kind) = kind_of(j) else {
            // Off the path (the path was checked): no value, posed at the origin.
            warnings.push(RobotLoadWarning::MultiDofJointAtOrigin {
                file: tree.file.to_string(),
                joint: j.name.clone(),
                kind: type_name(j),
            });
            return Ok((origin, Motion::Fixed));
        };
        let axis = joint_axis(tree, ji)?;
        let prismatic = kind == JointKind::Prismatic;
        match resolve_drive(tree, ji, col_of, held)? {
            Drive::Held { value, master } => {
                if p.on_path {
                    warnings.push(RobotLoadWarning::HeldPathJoint {
                        file: tree.file.to_string(),
                        joint: j.name.clone(),
                        master: tree.joint(master).name.clone(),
                        value,
                    });
                }
                let m = if prismatic {
                    Isometry3::from_parts(
                        Translation3::from(axis.into_inner() * value),
                        UnitQuaternion::identity(),
                    )
                } else {
                    Isometry3::from_parts(
                        Translation3::identity(),
                        UnitQuaternion::from_axis_angle(&axis, value),
                    )
                };
                Ok((origin * m, Motion::Fixed))
            }
            Drive::Q {
                col,
                multiplier,
                offset,
            } => {
                self.moving.push(MovingJoint {
                    link: self.links.len(),
                    col,
                    multiplier,
                    prismatic,
                    axis,
                });
                let motion = if prismatic {
                    Motion::Prismatic {
                        axis,
                        col,
                        multiplier,
                        offset,
                    }
                } else {
                    Motion::Revolute {
                        axis,
                        col,
                        multiplier,
                        offset,
                    }
                };
                Ok((origin, motion))
            }
        }
    }
}

fn check_finite3(
    tree: &Tree<'_>,
    joint: &str,
    field: &'static str,
    v: &[f64; 3],
) -> Result<(), UrdfLoadError> {
    match v.iter().find(|x| !x.is_finite()) {
        Some(&value) => Err(UrdfLoadError::InvalidValue {
            file: tree.file.to_string(),
            joint: joint.to_string(),
            field,
            value,
            reason: "is not finite",
        }),
        None => Ok(()),
    }
}

/// The joint's `<origin>` as an isometry (URDF: translate by `xyz`, then rotate by
/// `rpy` = fixed-axis roll about x, pitch about y, yaw about z: `R = Rz(y) Ry(p) Rx(r)`).
fn joint_origin(tree: &Tree<'_>, ji: usize) -> Result<Isometry3<f64>, UrdfLoadError> {
    let j = tree.joint(ji);
    check_finite3(tree, &j.name, "origin xyz", &j.origin.xyz)?;
    check_finite3(tree, &j.name, "origin rpy", &j.origin.rpy)?;
    Ok(urdf_pose(&j.origin))
}

fn urdf_pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = *p.xyz;
    let [r, pi, ya] = *p.rpy;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, pi, ya),
    )
}

/// The joint's unit `<axis>` (normalised; a zero or non-finite axis is an error).
fn joint_axis(tree: &Tree<'_>, ji: usize) -> Result<Unit<Vector3<f64>>, UrdfLoadError> {
    let j = tree.joint(ji);
    check_finite3(tree, &j.name, "axis xyz", &j.axis.xyz)?;
    let v = Vector3::from(*j.axis.xyz);
    let n = v.norm();
    if n < 1e-9 {
        return Err(UrdfLoadError::InvalidValue {
            file: tree.file.to_string(),
            joint: j.name.clone(),
            field: "axis xyz",
            value: n,
            reason: "has (near) zero length",
        });
    }
    Ok(Unit::new_unchecked(v / n))
}

/// The `<collision>` cylinders of the posed links, in link order.
fn collision_cylinders(
    tree: &Tree<'_>,
    posed: &[Posed],
) -> Result<Vec<CollisionCylinder>, UrdfLoadError> {
    let mut cylinders = Vec::new();
    for (li, p) in posed.iter().enumerate() {
        let link = &tree.robot.links[p.link];
        for c in &link.collision {
            let urdf_rs::Geometry::Cylinder { radius, length } = c.geometry else {
                continue;
            };
            let bad = |field, value| UrdfLoadError::InvalidGeometry {
                file: tree.file.to_string(),
                link: link.name.clone(),
                field,
                value,
            };
            for (field, value) in [("radius", radius), ("length", length)] {
                if !(value.is_finite() && value > 0.0) {
                    return Err(bad(field, value));
                }
            }
            for (field, v) in [("origin xyz", &c.origin.xyz), ("origin rpy", &c.origin.rpy)] {
                if let Some(&value) = v.iter().find(|x| !x.is_finite()) {
                    return Err(bad(field, value));
                }
            }
            cylinders.push(CollisionCylinder {
                link: li,
                origin: urdf_pose(&c.origin),
                radius,
                length,
            });
        }
    }
    Ok(cylinders)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// URDF `rpy` is fixed-axis X-Y-Z: roll about x first, then pitch about y, then yaw
    /// about z (`R = Rz Ry Rx`).
    #[test]
    fn rpy_convention() {
        let p = urdf_rs::Pose {
            xyz: urdf_rs::Vec3([0.0; 3]),
            rpy: urdf_rs::Vec3([
                std::f64::consts::FRAC_PI_2,
                0.0,
                std::f64::consts::FRAC_PI_2,
            ]),
        };
        let r = urdf_pose(&p).rotation;
        // Rx(90°) maps y to z; Rz(90°) leaves z. Rx maps z to -y; Rz maps -y to +x.
        assert!((r * Vector3::y() - Vector3::z()).norm() < 1e-15);
        assert!((r * Vector3::z() - Vector3::x()).norm() < 1e-15);
    }
}
