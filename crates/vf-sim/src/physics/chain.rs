//! The simulated robot's bodies, read from the same URDF as the controller.
//!
//! vf-core's [`RobotModel`] gives the chain (joint order, kinds, limits) and the link
//! frames (forward kinematics at `q = 0`); the URDF is read once more here (urdf-rs)
//! for what the kinematic model does not keep: the joint axes in their own frames and
//! the links' `<inertial>` elements.
//!
//! # Bodies
//!
//! One rigid body per moving joint (its child link), plus the *tool body*: every posed
//! link whose nearest moving ancestor is the last moving joint, except that joint's
//! own child link (for the bundled robot: `tool_holder`, `pointer_shaft`,
//! `pointer_tip`). Links attached by fixed joints are merged into the body they hang
//! from, their inertias summed in that body's frame.
//!
//! # Inertia policy (a URDF that cannot be simulated)
//!
//! * A link without an `<inertial>` element (urdf-rs reads it as mass 0 and a zero
//!   inertia tensor) contributes nothing. A *body* none of whose links has an inertial
//!   gets the placeholder of [`SimSettings::missing_inertia_mass_kg`] spread as a solid
//!   sphere of radius [`SimSettings::missing_inertia_radius_m`] at the body origin (a
//!   kinematics-only URDF such as the bundled one is simulated this way; the count of
//!   such bodies is reported by [`Simulator::placeholder_bodies`](super::Simulator::placeholder_bodies)).
//! * An `<inertial>` that is written but unusable is a set-up error naming the link:
//!   a non-finite or negative mass, a zero mass with a non-zero tensor, a non-finite
//!   tensor or origin, a tensor that is not positive definite or violates the triangle
//!   inequality of principal moments (`I1 + I2 >= I3`).
//! * Mimic joints on the path are rejected (the simulator drives each independent
//!   joint with its own servo; a mechanical coupling is not modelled).
//!
//! [`SimSettings::missing_inertia_mass_kg`]: super::SimSettings::missing_inertia_mass_kg
//! [`SimSettings::missing_inertia_radius_m`]: super::SimSettings::missing_inertia_radius_m

use nalgebra::{Matrix3, Translation3, UnitQuaternion, Vector3};
use vf_core::Pose;
use vf_core::robot::{JointKind, JointVector, KinematicsWorkspace, RobotModel};

use super::SimSetupError;

/// Mass properties of one body in its own frame (kg, m, kg·m²).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct BodyInertia {
    /// Mass (kg, > 0).
    pub mass_kg: f64,
    /// Centre of mass in the body frame (m).
    pub com_body_m: Vector3<f64>,
    /// Inertia tensor about the centre of mass, body axes (kg·m², symmetric positive
    /// definite).
    pub inertia_com: Matrix3<f64>,
}

/// One moving joint and the body it moves.
#[derive(Clone, Debug)]
pub(crate) struct JointBody {
    /// Kind (revolute, continuous, prismatic).
    pub kind: JointKind,
    /// Pose of this body's frame (the joint's child link) in the parent body's frame at
    /// `q = 0` (the parent is the previous joint's body, or the base).
    pub t_parent_body: Pose,
    /// Unit axis in this body's frame (URDF `<axis>`, normalised).
    pub axis_body: Vector3<f64>,
    /// Mass properties of the body.
    pub inertia: BodyInertia,
}

/// The robot as the simulator builds it.
#[derive(Clone, Debug)]
pub(crate) struct RobotBodies {
    /// One entry per independent joint, in `q` order.
    pub joints: Vec<JointBody>,
    /// Pose of the tool frame (the tool link) in the last joint body's frame.
    pub t_last_tool: Pose,
    /// Mass properties of the tool body in the tool frame.
    pub tool_inertia: BodyInertia,
    /// Whether the tool body got the placeholder inertia.
    pub tool_placeholder: bool,
    /// Number of bodies (joint bodies and the tool body) that got the placeholder
    /// inertia because none of their links has an `<inertial>`.
    pub placeholder_bodies: usize,
}

fn iso(p: &urdf_rs::Pose) -> Pose {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    Pose::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, pi, ya),
    )
}

/// Validates one link's `<inertial>`; `Ok(None)` when the link has none.
fn link_inertia(file: &str, link: &urdf_rs::Link) -> Result<Option<BodyInertia>, SimSetupError> {
    let bad = |reason: &'static str, value: f64| SimSetupError::BadInertia {
        file: file.to_string(),
        link: link.name.clone(),
        reason,
        value,
    };
    let inl = &link.inertial;
    let m = inl.mass.value;
    let i = &inl.inertia;
    let tensor = [i.ixx, i.ixy, i.ixz, i.iyy, i.iyz, i.izz];
    if !m.is_finite() {
        return Err(bad("mass is not finite", m));
    }
    if let Some(&v) = tensor.iter().find(|v| !v.is_finite()) {
        return Err(bad("inertia tensor entry is not finite", v));
    }
    if let Some(&v) = inl
        .origin
        .xyz
        .iter()
        .chain(inl.origin.rpy.iter())
        .find(|v| !v.is_finite())
    {
        return Err(bad("inertial origin is not finite", v));
    }
    if m < 0.0 {
        return Err(bad("mass is negative", m));
    }
    if m == 0.0 {
        if let Some(&v) = tensor.iter().find(|v| **v != 0.0) {
            return Err(bad("zero mass with a non-zero inertia tensor", v));
        }
        return Ok(None);
    }
    let t = Matrix3::new(
        i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
    );
    let eig = t.symmetric_eigen().eigenvalues;
    let scale = eig.abs().max().max(f64::MIN_POSITIVE);
    let min = eig.min();
    if min <= 1e-12 * scale {
        return Err(bad(
            "inertia tensor is not positive definite (smallest eigenvalue)",
            min,
        ));
    }
    let mut e = [eig[0], eig[1], eig[2]];
    e.sort_by(f64::total_cmp);
    if e[0] + e[1] < e[2] * (1.0 - 1e-9) {
        return Err(bad(
            "principal moments violate the triangle inequality (I1 + I2 - I3)",
            e[0] + e[1] - e[2],
        ));
    }
    // The tensor is given about the centre of mass in the inertial frame's axes.
    let o = iso(&inl.origin);
    let r = o.rotation.to_rotation_matrix().into_inner();
    Ok(Some(BodyInertia {
        mass_kg: m,
        com_body_m: o.translation.vector,
        inertia_com: r * t * r.transpose(),
    }))
}

/// `a` moved into a body frame by `t_body_link`, summed into `acc`.
fn accumulate(acc: &mut Option<BodyInertia>, a: &BodyInertia, t_body_link: &Pose) {
    let r = t_body_link.rotation.to_rotation_matrix().into_inner();
    let b = BodyInertia {
        mass_kg: a.mass_kg,
        com_body_m: t_body_link.transform_point(&a.com_body_m.into()).coords,
        inertia_com: r * a.inertia_com * r.transpose(),
    };
    *acc = Some(match acc.take() {
        None => b,
        Some(s) => {
            let m = s.mass_kg + b.mass_kg;
            let c = (s.com_body_m * s.mass_kg + b.com_body_m * b.mass_kg) / m;
            // Parallel-axis theorem: I_c = I + m (|d|² E - d dᵀ).
            let shift = |mass: f64, d: Vector3<f64>| {
                (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * mass
            };
            BodyInertia {
                mass_kg: m,
                com_body_m: c,
                inertia_com: s.inertia_com
                    + shift(s.mass_kg, s.com_body_m - c)
                    + b.inertia_com
                    + shift(b.mass_kg, b.com_body_m - c),
            }
        }
    });
}

impl RobotBodies {
    /// Builds the bodies of `model` from the URDF it was loaded from.
    pub(crate) fn from_model(
        model: &RobotModel,
        placeholder_mass_kg: f64,
        placeholder_radius_m: f64,
    ) -> Result<Self, SimSetupError> {
        let file = model.source_name().to_string();
        let xml = std::fs::read_to_string(&file).map_err(|e| SimSetupError::Urdf {
            file: file.clone(),
            message: e.to_string(),
        })?;
        Self::from_model_and_urdf(model, &xml, placeholder_mass_kg, placeholder_radius_m)
    }

    /// As [`from_model`](Self::from_model) with the URDF text given.
    pub(crate) fn from_model_and_urdf(
        model: &RobotModel,
        xml: &str,
        placeholder_mass_kg: f64,
        placeholder_radius_m: f64,
    ) -> Result<Self, SimSetupError> {
        let file = model.source_name().to_string();
        let robot = urdf_rs::read_from_string(xml).map_err(|e| SimSetupError::Urdf {
            file: file.clone(),
            message: e.to_string(),
        })?;
        let mismatch = |detail: String| SimSetupError::ChainMismatch {
            file: file.clone(),
            detail,
        };
        let joint_by_child = |child: &str| robot.joints.iter().find(|j| j.child.link == child);

        let mut ws = KinematicsWorkspace::new(model);
        model
            .forward_kinematics(&mut ws, &JointVector::zeros())
            .map_err(|e| mismatch(format!("forward kinematics at q = 0: {e}")))?;
        let names = model.link_names();
        let pose_of = |name: &str| model.link_index(name).map(|i| *ws.link_pose(i));

        // Child link of every independent joint, in q order.
        let mut child_links: Vec<String> = Vec::with_capacity(model.dof());
        for info in model.joints() {
            let Some(j) = robot.joints.iter().find(|j| j.name == info.name) else {
                return Err(mismatch(format!(
                    "joint '{}' is not in the URDF",
                    info.name
                )));
            };
            child_links.push(j.child.link.clone());
        }
        // Any mimic joint on the path (links 0..=tool) is rejected.
        for name in &names[..=model.tool_link()] {
            if let Some(j) = joint_by_child(name)
                && let Some(m) = &j.mimic
            {
                return Err(SimSetupError::UnsupportedJoint {
                    file: file.clone(),
                    joint: j.name.clone(),
                    reason: format!(
                        "mimics '{}': the simulator drives each independent joint by its own servo",
                        m.joint
                    ),
                });
            }
        }
        if child_links.is_empty() {
            return Err(mismatch("the chain has no moving joint".into()));
        }

        // Which body each posed link belongs to: walk up to the nearest moving joint.
        // Body index k < dof: joint k's body; dof: the tool body; None: the base.
        let dof = model.dof();
        let body_of = |link: &str| -> Result<Option<usize>, SimSetupError> {
            let mut cur = link.to_string();
            let mut at_start = true; // cur is still `link` itself
            for _ in 0..=robot.joints.len() {
                if let Some(k) = child_links.iter().position(|c| *c == cur) {
                    // Reached from below the last joint's child: the tool body.
                    return Ok(Some(if k == dof - 1 && !at_start { dof } else { k }));
                }
                at_start = false;
                match joint_by_child(&cur) {
                    Some(j) => cur = j.parent.link.clone(),
                    None => return Ok(None),
                }
            }
            Err(mismatch(format!(
                "the parents of link '{link}' form a cycle"
            )))
        };
        let mut acc: Vec<Option<BodyInertia>> = vec![None; dof + 1];
        let mut t_robot_body: Vec<Pose> = Vec::with_capacity(dof + 1);
        for c in &child_links {
            t_robot_body
                .push(pose_of(c).ok_or_else(|| mismatch(format!("link '{c}' is not posed")))?);
        }
        let t_robot_tool = *ws.tool_pose();
        t_robot_body.push(t_robot_tool);
        for name in names {
            let Some(link) = robot.links.iter().find(|l| &l.name == name) else {
                return Err(mismatch(format!("link '{name}' is not in the URDF")));
            };
            let Some(inertia) = link_inertia(&file, link)? else {
                continue;
            };
            let Some(b) = body_of(name)? else {
                continue; // base or fixed to it: does not move
            };
            let t_robot_link =
                pose_of(name).ok_or_else(|| mismatch(format!("link '{name}' is not posed")))?;
            let t_body_link = t_robot_body[b].inverse() * t_robot_link;
            accumulate(&mut acc[b], &inertia, &t_body_link);
        }

        let placeholder = BodyInertia {
            mass_kg: placeholder_mass_kg,
            com_body_m: Vector3::zeros(),
            inertia_com: Matrix3::identity()
                * (0.4 * placeholder_mass_kg * placeholder_radius_m * placeholder_radius_m),
        };
        let mut placeholder_bodies = 0;
        let mut finish = |a: Option<BodyInertia>| {
            a.unwrap_or_else(|| {
                placeholder_bodies += 1;
                placeholder
            })
        };

        let mut joints = Vec::with_capacity(dof);
        for (k, info) in model.joints().iter().enumerate() {
            let j = robot
                .joints
                .iter()
                .find(|j| j.name == info.name)
                .ok_or_else(|| mismatch(format!("joint '{}' is not in the URDF", info.name)))?;
            let a = Vector3::from(j.axis.xyz.0);
            let n = a.norm();
            if !(n.is_finite() && n > 0.0) {
                return Err(mismatch(format!(
                    "joint '{}' has no usable axis",
                    info.name
                )));
            }
            let t_robot_parent = if k == 0 {
                Pose::identity()
            } else {
                t_robot_body[k - 1]
            };
            joints.push(JointBody {
                kind: info.kind,
                t_parent_body: t_robot_parent.inverse() * t_robot_body[k],
                axis_body: a / n,
                inertia: finish(acc[k]),
            });
        }
        let tool_placeholder = acc[dof].is_none();
        let tool_inertia = finish(acc[dof]);
        Ok(Self {
            joints,
            t_last_tool: t_robot_body[dof - 1].inverse() * t_robot_tool,
            tool_inertia,
            tool_placeholder,
            placeholder_bodies,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CHAIN: &str = r#"<robot name="t">
      <link name="base"/>
      <link name="a">INERTIAL_A</link>
      <link name="b"/>
      <link name="tip"><inertial><origin xyz="0 0 0.1"/><mass value="2"/>
        <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
      <joint name="j1" type="prismatic"><parent link="base"/><child link="a"/>
        <axis xyz="0 0 2"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint>
      <joint name="j2" type="revolute"><parent link="a"/><child link="b"/>
        <origin xyz="0 0 0.5"/><axis xyz="1 0 0"/>
        <limit lower="-1" upper="1" velocity="1" effort="1"/></joint>
      <joint name="f" type="fixed"><parent link="b"/><child link="tip"/>
        <origin xyz="0.2 0 0"/></joint>
    </robot>"#;

    fn load(inertial_a: &str) -> Result<RobotBodies, SimSetupError> {
        let xml = CHAIN.replace("INERTIAL_A", inertial_a);
        let model = RobotModel::from_urdf_str(&xml, "chain.urdf", "base", "tip").expect("loads");
        RobotBodies::from_model_and_urdf(&model, &xml, 0.3, 0.1)
    }

    #[test]
    fn bodies_frames_axes_and_placeholders() {
        let b = load("").expect("builds");
        assert_eq!(b.joints.len(), 2);
        assert!((b.joints[0].axis_body - Vector3::z()).norm() < 1e-15);
        assert!(
            (b.joints[1].t_parent_body.translation.vector - Vector3::new(0.0, 0.0, 0.5)).norm()
                < 1e-15
        );
        // Both joint bodies have no inertial: placeholders; the tool body has the tip's.
        assert_eq!(b.placeholder_bodies, 2);
        assert!((b.joints[0].inertia.mass_kg - 0.3).abs() < 1e-15);
        // Solid sphere: 2/5 m r².
        assert!((b.joints[0].inertia.inertia_com[(0, 0)] - 0.4 * 0.3 * 0.01).abs() < 1e-15);
        assert!((b.tool_inertia.mass_kg - 2.0).abs() < 1e-15);
        assert!((b.tool_inertia.com_body_m - Vector3::new(0.0, 0.0, 0.1)).norm() < 1e-15);
        assert!((b.t_last_tool.translation.vector - Vector3::new(0.2, 0.0, 0.0)).norm() < 1e-15);
    }

    #[test]
    fn unusable_inertials_name_the_link() {
        let cases = [
            (
                r#"<inertial><mass value="-1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>"#,
                "negative",
            ),
            (
                r#"<inertial><mass value="0"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>"#,
                "zero mass",
            ),
            (
                r#"<inertial><mass value="1"/><inertia ixx="0" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>"#,
                "positive definite",
            ),
            (
                r#"<inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="3"/></inertial>"#,
                "triangle",
            ),
        ];
        for (inertial, what) in cases {
            match load(inertial) {
                Err(SimSetupError::BadInertia { link, reason, .. }) => {
                    assert_eq!(link, "a");
                    assert!(reason.contains(what), "{reason} vs {what}");
                }
                other => panic!("{what}: expected BadInertia, got {other:?}"),
            }
        }
    }

    #[test]
    fn merged_inertia_uses_the_parallel_axis_theorem() {
        // Two unit point-ish masses 0.2 m apart merge to I = m d² / 2 about the middle.
        let mut acc = None;
        let point = BodyInertia {
            mass_kg: 1.0,
            com_body_m: Vector3::zeros(),
            inertia_com: Matrix3::zeros(),
        };
        accumulate(&mut acc, &point, &Pose::translation(0.1, 0.0, 0.0));
        accumulate(&mut acc, &point, &Pose::translation(-0.1, 0.0, 0.0));
        let a = acc.expect("two masses");
        assert!((a.inertia_com[(1, 1)] - 2.0 * 0.01).abs() < 1e-15);
        assert!(a.inertia_com[(0, 0)].abs() < 1e-15);
    }
}
