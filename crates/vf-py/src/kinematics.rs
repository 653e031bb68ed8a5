//! Forward kinematics and Jacobians of a scene's robot, for one configuration `(dof,)`
//! or a batch `(N, dof)` computed in one call without the GIL (paper eq. 2).

use std::sync::Arc;

use nalgebra::Point3;
use numpy::PyArrayDyn;
use pyo3::prelude::*;
use vf_core::robot::{JointVector, KinematicsWorkspace, PointJacobian, RobotModel, TipJacobian};

use crate::convert::{Batch, array, joints, pose_matrix, vec3};
use crate::errors::{Kind, raise};

/// What one configuration produces.
enum Query {
    /// The pose of a link, 16 entries (row-major 4x4).
    Pose { link: usize },
    /// The tip Jacobian, `6 x dof` entries (row major).
    Tip,
    /// The Jacobian of a point of a link (given in the link frame), `3 x dof`.
    Point {
        link: usize,
        point_link: Point3<f64>,
    },
}

impl Query {
    fn per_item(&self, dof: usize) -> Vec<usize> {
        match self {
            Query::Pose { .. } => vec![4, 4],
            Query::Tip => vec![6, dof],
            Query::Point { .. } => vec![3, dof],
        }
    }

    /// Appends this query's answer for `q` to `out`.
    fn eval(
        &self,
        robot: &RobotModel,
        ws: &mut KinematicsWorkspace,
        q: &JointVector,
        tip: &mut TipJacobian,
        point: &mut PointJacobian,
        out: &mut Vec<f64>,
    ) -> Result<(), vf_core::robot::KinematicsError> {
        robot.forward_kinematics(ws, q)?;
        let dof = robot.dof();
        match self {
            Query::Pose { link } => out.extend_from_slice(&pose_matrix(ws.link_pose(*link))),
            Query::Tip => {
                robot.tip_jacobian(ws, tip);
                for r in 0..6 {
                    out.extend((0..dof).map(|c| tip[(r, c)]));
                }
            }
            Query::Point { link, point_link } => {
                let p_robot = ws.link_pose(*link) * point_link;
                robot.point_jacobian(ws, *link, &p_robot, point);
                for r in 0..3 {
                    out.extend((0..dof).map(|c| point[(r, c)]));
                }
            }
        }
        Ok(())
    }
}

/// Runs `query` for `q` (one or a batch) and returns the array.
fn run<'py>(
    py: Python<'py>,
    scene: &Arc<vf_core::scene::Scene>,
    q: &Bound<'py, PyAny>,
    query: Query,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let robot = &scene.robot;
    let dof = robot.dof();
    let item = query.per_item(dof);
    let fail = |e: vf_core::robot::KinematicsError| raise(Kind::NonFinite, format!("q: {e}"));
    let mut tip = TipJacobian::zeros();
    let mut point = PointJacobian::zeros();
    match joints(q, "q", dof)? {
        Batch::One(q) => {
            let mut ws = KinematicsWorkspace::new(robot);
            let mut out = Vec::with_capacity(item.iter().product());
            query
                .eval(robot, &mut ws, &q, &mut tip, &mut point, &mut out)
                .map_err(fail)?;
            array(py, out, &item)
        }
        Batch::Many(qs) => {
            let n = qs.len();
            let s = scene.clone();
            let per: usize = item.iter().product();
            let data = py.detach(move || {
                let mut ws = KinematicsWorkspace::new(&s.robot);
                let mut out = Vec::with_capacity(per * n);
                for q in &qs {
                    query.eval(&s.robot, &mut ws, q, &mut tip, &mut point, &mut out)?;
                }
                Ok::<_, vf_core::robot::KinematicsError>(out)
            });
            let mut shape = vec![n];
            shape.extend_from_slice(&item);
            array(py, data.map_err(fail)?, &shape)
        }
    }
}

/// The pose of `link` (robot frame), `(4, 4)` or `(N, 4, 4)`.
pub(crate) fn fk<'py>(
    py: Python<'py>,
    scene: &Arc<vf_core::scene::Scene>,
    q: &Bound<'py, PyAny>,
    link: usize,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    run(py, scene, q, Query::Pose { link })
}

/// The tip Jacobian, `(6, dof)` or `(N, 6, dof)`.
pub(crate) fn tip_jacobian<'py>(
    py: Python<'py>,
    scene: &Arc<vf_core::scene::Scene>,
    q: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    run(py, scene, q, Query::Tip)
}

/// The Jacobian of a point fixed to `link` (`point` in the link frame, m), `(3, dof)`
/// or `(N, 3, dof)`.
pub(crate) fn point_jacobian<'py>(
    py: Python<'py>,
    scene: &Arc<vf_core::scene::Scene>,
    q: &Bound<'py, PyAny>,
    point: &Bound<'py, PyAny>,
    link: usize,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let point_link = Point3::from(vec3(point, "point")?);
    run(py, scene, q, Query::Point { link, point_link })
}

/// Every posed link's pose at one `q`, `(n_links, 4, 4)` in `link_names` order.
pub(crate) fn link_poses<'py>(
    py: Python<'py>,
    scene: &Arc<vf_core::scene::Scene>,
    q: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let robot = &scene.robot;
    let q = crate::convert::joint(q, "q", robot.dof())?;
    let mut ws = KinematicsWorkspace::new(robot);
    robot
        .forward_kinematics(&mut ws, &q)
        .map_err(|e| raise(Kind::NonFinite, format!("q: {e}")))?;
    let n = robot.link_names().len();
    let mut out = Vec::with_capacity(16 * n);
    for i in 0..n {
        out.extend_from_slice(&pose_matrix(ws.link_pose(i)));
    }
    array(py, out, &[n, 4, 4])
}

/// Benchmark reference: the pure Rust loop of a batched FK (one workspace, FK of each
/// row of `q` (`(N, dof)`) and its tool pose written into a preallocated buffer),
/// timed `repeats` times; the seconds of each repeat. `scripts/bench_python.py`
/// compares `Scene.fk` on the same batch with it.
#[pyfunction]
#[pyo3(name = "_bench_fk_loop_s")]
pub(crate) fn bench_fk_loop_s(
    py: Python<'_>,
    scene: &crate::scene::Scene,
    q: &Bound<'_, PyAny>,
    repeats: usize,
) -> PyResult<Vec<f64>> {
    let s = scene.inner.clone();
    let qs = match joints(q, "q", s.robot.dof())? {
        Batch::One(q) => vec![q],
        Batch::Many(v) => v,
    };
    Ok(py.detach(move || {
        let mut ws = KinematicsWorkspace::new(&s.robot);
        let mut out = vec![0.0; 16 * qs.len()];
        let tool = s.robot.tool_link();
        (0..repeats)
            .map(|_| {
                let t0 = std::time::Instant::now();
                for (q, o) in qs.iter().zip(out.chunks_exact_mut(16)) {
                    if s.robot.forward_kinematics(&mut ws, q).is_ok() {
                        o.copy_from_slice(&pose_matrix(ws.link_pose(tool)));
                    }
                }
                std::hint::black_box(&out);
                t0.elapsed().as_secs_f64()
            })
            .collect()
    }))
}
