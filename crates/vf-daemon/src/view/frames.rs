//! `/tf`: the robot's link frames from the forward kinematics, the registration and
//! the tool frame, as `foxglove.FrameTransforms`.

use foxglove::messages::{FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3};
use vf_core::Pose;
use vf_core::robot::{KinematicsWorkspace, RobotModel};

/// The root frame: the robot's base link frame (the daemon's "robot frame").
pub const ROBOT_FRAME: &str = "robot";
/// The CT (image) frame of the anatomy and the path; `robot → ct` is `T_robot_ct`.
pub const CT_FRAME: &str = "ct";
/// The tool frame (the tool link: origin at the tip); the tool's capsules are in it.
pub const TOOL_FRAME: &str = "tool";

/// The frame name of each posed link of `robot` (index as in
/// [`RobotModel::link_names`]): the URDF link name, or `link/<name>` when that is one
/// of the view's own frames ([`ROBOT_FRAME`], [`CT_FRAME`], [`TOOL_FRAME`]).
pub fn link_frame_names(robot: &RobotModel) -> Vec<String> {
    robot
        .link_names()
        .iter()
        .map(|n| {
            if [ROBOT_FRAME, CT_FRAME, TOOL_FRAME].contains(&n.as_str()) {
                format!("link/{n}")
            } else {
                n.clone()
            }
        })
        .collect()
}

/// The transforms of one instant, from the poses in `kin` (the forward kinematics
/// already run, `T_robot_link` per link) and the registration `t_robot_ct`, written
/// into `out` (its previous entries replaced):
///
/// * `robot → ct`: `t_robot_ct`;
/// * `robot → <base link>`: identity;
/// * each link `i` of the base → tool chain (`1..=tool_link`) from link `i - 1`:
///   `T_robot_{i-1}⁻¹ T_robot_i`, so that the chain composes to the tool's FK pose;
/// * every other posed link from `robot`: its `T_robot_link`;
/// * `<tool link> → tool`: identity.
///
/// `names` is [`link_frame_names`] of `robot`; every transform is stamped `time`.
pub fn frame_transforms(
    robot: &RobotModel,
    names: &[String],
    kin: &KinematicsWorkspace,
    t_robot_ct: &Pose,
    time: Timestamp,
    out: &mut FrameTransforms,
) {
    let tool = robot.tool_link();
    let t = &mut out.transforms;
    t.clear();
    t.push(transform(time, ROBOT_FRAME, CT_FRAME, t_robot_ct));
    for (i, name) in names.iter().enumerate() {
        let pose = kin.link_pose(i);
        if i >= 1 && i <= tool {
            let parent = kin.link_pose(i - 1);
            t.push(transform(
                time,
                &names[i - 1],
                name,
                &(parent.inverse() * pose),
            ));
        } else {
            t.push(transform(time, ROBOT_FRAME, name, pose));
        }
    }
    t.push(transform(time, &names[tool], TOOL_FRAME, &Pose::identity()));
}

fn transform(time: Timestamp, parent: &str, child: &str, p: &Pose) -> FrameTransform {
    let v = p.translation.vector;
    let q = p.rotation.quaternion();
    FrameTransform {
        timestamp: Some(time),
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: Some(Vector3 {
            x: v.x,
            y: v.y,
            z: v.z,
        }),
        rotation: Some(Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};
    use vf_core::scene::Scene;

    fn iso(t: &FrameTransform) -> Isometry3<f64> {
        let v = t.translation.unwrap();
        let q = t.rotation.unwrap();
        Isometry3::from_parts(
            Translation3::new(v.x, v.y, v.z),
            UnitQuaternion::new_normalize(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z)),
        )
    }

    #[test]
    fn the_chain_from_robot_to_tool_composes_to_the_tool_pose() {
        let scene = Scene::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../assets/scenes/nasal_phantom.toml"
        ))
        .unwrap();
        let robot = &scene.robot;
        let names = link_frame_names(robot);
        let mut kin = KinematicsWorkspace::new(robot);
        robot.forward_kinematics(&mut kin, &scene.home_q).unwrap();
        let mut out = FrameTransforms::default();
        frame_transforms(
            robot,
            &names,
            &kin,
            &scene.t_robot_ct,
            Timestamp::new(1, 2),
            &mut out,
        );
        // Walk from `tool` up to `robot` through the parents, composing.
        let parent_of = |child: &str| {
            out.transforms
                .iter()
                .find(|t| t.child_frame_id == child)
                .unwrap_or_else(|| panic!("no transform to {child}"))
        };
        let mut frame = TOOL_FRAME.to_owned();
        let mut pose = Isometry3::identity();
        while frame != ROBOT_FRAME {
            let t = parent_of(&frame);
            pose = iso(t) * pose;
            frame = t.parent_frame_id.clone();
        }
        let fk = kin.tool_pose();
        assert!((pose.translation.vector - fk.translation.vector).norm() < 1e-12);
        assert!(pose.rotation.angle_to(&fk.rotation) < 1e-12);
        let ct = parent_of(CT_FRAME);
        assert_eq!(ct.parent_frame_id, ROBOT_FRAME);
        assert!((iso(ct).translation.vector - scene.t_robot_ct.translation.vector).norm() < 1e-15);
        // One transform per child frame: a tree.
        let mut children: Vec<_> = out.transforms.iter().map(|t| &t.child_frame_id).collect();
        children.sort();
        children.dedup();
        assert_eq!(children.len(), out.transforms.len());
    }
}
