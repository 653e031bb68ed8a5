//! Forward kinematics and Jacobians (the hot path).

use std::ops::AddAssign;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use super::error::KinematicsError;
use super::model::{Motion, RobotModel};
use super::{JointVector, PointJacobian, TipJacobian};
use crate::Pose;

/// Pre-allocated scratch and output of the kinematics of one [`RobotModel`].
///
/// Create it once with [`KinematicsWorkspace::new`]; [`RobotModel::forward_kinematics`]
/// fills it without allocating, and the Jacobian methods read it.
#[derive(Clone, Debug)]
pub struct KinematicsWorkspace {
    /// Pose of every posed link in the robot (base) frame, metres.
    poses: Vec<Pose>,
    /// For each entry of `RobotModel::moving` (the `q`-driven joints): its axis in the
    /// robot frame scaled by the mimic multiplier, and its origin (the child link's
    /// origin) in the robot frame.
    axes: Vec<(Vector3<f64>, Vector3<f64>)>,
    tool: usize,
}

impl KinematicsWorkspace {
    /// A workspace for `model`, holding the poses at `q = 0` until the first
    /// [`RobotModel::forward_kinematics`] call.
    pub fn new(model: &RobotModel) -> Self {
        let mut ws = Self {
            poses: vec![Pose::identity(); model.links.len()],
            axes: vec![(Vector3::zeros(), Vector3::zeros()); model.moving.len()],
            tool: model.tool_link(),
        };
        model.fk_unchecked(&mut ws, &JointVector::zeros());
        ws
    }

    /// Pose of link `link` (index into [`RobotModel::link_names`]) in the robot frame
    /// (`T_robot_link`), from the last successful forward-kinematics call.
    ///
    /// # Panics
    /// If `link >= model.link_names().len()` (an index not obtained from the model).
    pub fn link_pose(&self, link: usize) -> &Pose {
        &self.poses[link]
    }

    /// Pose of the tool link in the robot frame (`T_robot_tool`, the paper's
    /// `x = Kins(q)`, eq. (2)).
    pub fn tool_pose(&self) -> &Pose {
        &self.poses[self.tool]
    }

    /// Whether this workspace fits `model` (the same numbers of links and of moving
    /// joints, the same tool link), so that [`RobotModel::forward_kinematics`] with it
    /// cannot panic. A control loop handed a scene at run time checks this first.
    pub fn fits(&self, model: &RobotModel) -> bool {
        self.poses.len() == model.links.len()
            && self.axes.len() == model.moving.len()
            && self.tool == model.tool_link()
    }
}

impl RobotModel {
    /// Computes the pose of every posed link (the path, the links fixed to it, the
    /// branches with their held and mimic joints) in the robot (base) frame for joint
    /// positions `q` (rad / m, entries `0..dof()` used) and stores them in `ws`
    /// (the paper's `Kins(q)`, eq. (2)). Joint limits are not enforced here.
    ///
    /// # Errors
    /// [`KinematicsError::NonFiniteJoint`] if an entry `0..dof()` of `q` is NaN or
    /// infinite; `ws` is then left unchanged.
    ///
    /// # Panics
    /// If `ws` was created for a model with a different number of links (a programming
    /// error: use one workspace per model).
    pub fn forward_kinematics(
        &self,
        ws: &mut KinematicsWorkspace,
        q: &JointVector,
    ) -> Result<(), KinematicsError> {
        if let Some(index) = (0..self.dof()).find(|&i| !q[i].is_finite()) {
            return Err(KinematicsError::NonFiniteJoint { index });
        }
        assert!(
            ws.poses.len() == self.links.len() && ws.axes.len() == self.moving.len(),
            "KinematicsWorkspace was created for another RobotModel"
        );
        self.fk_unchecked(ws, q);
        Ok(())
    }

    fn fk_unchecked(&self, ws: &mut KinematicsWorkspace, q: &JointVector) {
        ws.poses[0] = Isometry3::identity();
        for i in 1..self.links.len() {
            let node = &self.links[i];
            let parent = ws.poses[node.parent];
            let joint_frame = if node.origin_identity {
                parent
            } else {
                parent * node.origin
            };
            ws.poses[i] = match node.motion {
                Motion::Fixed => joint_frame,
                Motion::Revolute {
                    axis,
                    col,
                    multiplier,
                    offset,
                } => {
                    let angle = multiplier * q[col] + offset;
                    joint_frame * UnitQuaternion::from_axis_angle(&axis, angle)
                }
                Motion::Prismatic {
                    axis,
                    col,
                    multiplier,
                    offset,
                } => {
                    let d = multiplier * q[col] + offset;
                    joint_frame * Translation3::from(axis.into_inner() * d)
                }
            };
        }
        for (a, m) in ws.axes.iter_mut().zip(&self.moving) {
            let pose = &ws.poses[m.link];
            *a = (
                pose.rotation * (m.axis.into_inner() * m.multiplier),
                pose.translation.vector,
            );
        }
    }

    /// Calls `f(col, linear, angular)` for each `q`-driven joint between the base and link
    /// `link` (those of the path, then those of the link's branch), with the joint's
    /// contribution to the velocity of the point `p` (robot frame) per unit `q[col]` rate.
    #[inline]
    fn for_each_column(
        &self,
        ws: &KinematicsWorkspace,
        link: usize,
        p: &Vector3<f64>,
        mut f: impl FnMut(usize, Vector3<f64>, Vector3<f64>),
    ) {
        let node = &self.links[link];
        let n = node.n_moving;
        for (m, (a, o)) in self.moving[..n].iter().zip(&ws.axes[..n]) {
            if m.prismatic {
                f(m.col, *a, Vector3::zeros());
            } else {
                f(m.col, a.cross(&(p - o)), *a);
            }
        }
        // Only branch links (index >= chain_len) have a segment; the test keeps the
        // path links' Jacobians (the control cycle's) free of the empty loop.
        if link >= self.chain_len {
            for &k in &self.branch_moving[node.branch.0..node.branch.1] {
                let (m, (a, o)) = (&self.moving[k], &ws.axes[k]);
                if m.prismatic {
                    f(m.col, *a, Vector3::zeros());
                } else {
                    f(m.col, a.cross(&(p - o)), *a);
                }
            }
        }
    }

    /// Geometric Jacobian of the tool-link origin in the robot frame (the paper's `J(q)`,
    /// eq. (2)): `[v; ω] = out * q̇`, rows 0-2 the linear velocity of the tool origin
    /// (m/s), rows 3-5 the angular velocity of the tool link (rad/s), both in the robot
    /// frame. Columns `>= dof()` are zero. Uses the poses of the last
    /// [`forward_kinematics`](Self::forward_kinematics) call.
    pub fn tip_jacobian(&self, ws: &KinematicsWorkspace, out: &mut TipJacobian) {
        out.fill(0.0);
        let tool = self.tool_link();
        let p = ws.poses[tool].translation.vector;
        self.for_each_column(ws, tool, &p, |col, lin, ang| {
            let mut c = out.fixed_view_mut::<6, 1>(0, col);
            c.fixed_rows_mut::<3>(0).add_assign(&lin);
            c.fixed_rows_mut::<3>(3).add_assign(&ang);
        });
    }

    /// Jacobian of the velocity of a point rigidly attached to link `link` (any posed
    /// link: on a branch off the path, the columns come from the path joints up to the
    /// branch and the mimics of path joints on it; held joints contribute nothing):
    /// `ṗ = out * q̇` (m/s, robot frame). `p_robot` is the point's current position in the
    /// robot frame (metres), e.g. `ws.link_pose(link) * p_link`. Columns `>= dof()` are
    /// zero. This is the Jacobian of a tool closest point used in the boundary
    /// constraints (paper eq. (1) with `Δx = J Δq`).
    ///
    /// # Panics
    /// If `link >= self.link_names().len()`.
    pub fn point_jacobian(
        &self,
        ws: &KinematicsWorkspace,
        link: usize,
        p_robot: &Point3<f64>,
        out: &mut PointJacobian,
    ) {
        out.fill(0.0);
        self.for_each_column(ws, link, &p_robot.coords, |col, lin, _| {
            out.fixed_view_mut::<3, 1>(0, col).add_assign(&lin);
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::MAX_DOF;

    /// Planar 2R arm in the x-y plane: links of 1 m and 0.5 m, both axes +z.
    const PLANAR_2R: &str = r#"<robot name="p"><link name="a"/><link name="b"/><link name="c"/><link name="t"/>
        <joint name="q1" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
          <limit lower="-3" upper="3" velocity="1"/></joint>
        <joint name="q2" type="revolute"><parent link="b"/><child link="c"/><origin xyz="1 0 0"/>
          <axis xyz="0 0 1"/><limit lower="-3" upper="3" velocity="1"/></joint>
        <joint name="f" type="fixed"><parent link="c"/><child link="t"/><origin xyz="0.5 0 0"/></joint>
        </robot>"#;

    #[test]
    fn planar_two_link_arm_matches_hand_derivation() {
        let m = RobotModel::from_urdf_str(PLANAR_2R, "planar", "a", "t").expect("loads");
        let mut ws = KinematicsWorkspace::new(&m);
        let mut q = JointVector::zeros();
        let (q1, q2) = (0.4_f64, -1.1_f64);
        q[0] = q1;
        q[1] = q2;
        m.forward_kinematics(&mut ws, &q).expect("finite");
        let (s1, c1) = q1.sin_cos();
        let (s12, c12) = (q1 + q2).sin_cos();
        let p = ws.tool_pose().translation.vector;
        assert!((p - Vector3::new(c1 + 0.5 * c12, s1 + 0.5 * s12, 0.0)).norm() < 1e-14);
        let mut j = TipJacobian::zeros();
        m.tip_jacobian(&ws, &mut j);
        let expected = [
            [-s1 - 0.5 * s12, -0.5 * s12],
            [c1 + 0.5 * c12, 0.5 * c12],
            [0.0, 0.0],
            [0.0, 0.0],
            [0.0, 0.0],
            [1.0, 1.0],
        ];
        for (r, row) in expected.iter().enumerate() {
            for (c, e) in row.iter().enumerate() {
                assert!((j[(r, c)] - e).abs() < 1e-14, "({r},{c})");
            }
        }
        assert!(j.columns(2, MAX_DOF - 2).iter().all(|&x| x == 0.0));
        // A point on link b (the first link) only moves with q1.
        let b = m.link_index("b").expect("posed");
        let pb = ws.link_pose(b) * Point3::new(0.3, 0.0, 0.0);
        let mut jp = PointJacobian::zeros();
        m.point_jacobian(&ws, b, &pb, &mut jp);
        assert!((jp[(0, 0)] + 0.3 * s1).abs() < 1e-14 && (jp[(1, 0)] - 0.3 * c1).abs() < 1e-14);
        assert!(jp.column(1).iter().all(|&x| x == 0.0));
        // The base does not move.
        m.point_jacobian(&ws, 0, &Point3::new(1.0, 2.0, 3.0), &mut jp);
        assert!(jp.iter().all(|&x| x == 0.0));
    }

    #[test]
    fn prismatic_axis_is_normalised() {
        let xml = r#"<robot name="p"><link name="a"/><link name="b"/>
            <joint name="s" type="prismatic"><parent link="a"/><child link="b"/><axis xyz="0 3 4"/>
              <limit lower="-1" upper="1" velocity="1"/></joint></robot>"#;
        let m = RobotModel::from_urdf_str(xml, "slide", "a", "b").expect("loads");
        let mut ws = KinematicsWorkspace::new(&m);
        let mut q = JointVector::zeros();
        q[0] = 0.5;
        m.forward_kinematics(&mut ws, &q).expect("finite");
        let p = ws.tool_pose().translation.vector;
        assert!((p - Vector3::new(0.0, 0.3, 0.4)).norm() < 1e-15);
    }
}
