//! Kinematics benchmark on the bundled Steady-Hand RCM robot: forward kinematics alone,
//! and one control cycle's worth (FK + tip Jacobian + 33 point Jacobians spread along
//! the bent pointer); and forward kinematics of the PSM-like test robot, whose 19 posed
//! links include 9 on branches off the path (the cost of posing every link).
//!
//! Run: `cargo bench -p vf-core --bench kinematics`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Point3;
use vf_core::robot::{JointVector, KinematicsWorkspace, PointJacobian, RobotModel, TipJacobian};

fn model() -> RobotModel {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/robots/steady_hand_rcm.urdf"
    );
    match RobotModel::from_urdf_file(path, "base", "pointer_tip") {
        Ok(m) => m,
        Err(e) => panic!("bundled robot must load: {e}"),
    }
}

fn bench(c: &mut Criterion) {
    let m = model();
    let mut ws = KinematicsWorkspace::new(&m);
    let mut q = JointVector::zeros();
    for (i, v) in [0.01, -0.02, 0.015, 0.2, -0.3, 0.02, 1.0]
        .into_iter()
        .enumerate()
    {
        q[i] = v;
    }
    let shaft = m.link_index("pointer_shaft").unwrap_or(0);
    let tip = m.tool_link();
    // 30 points along the 150 mm shaft and 3 along the 15 mm tip segment (link frames).
    let points: Vec<(usize, Point3<f64>)> = (0..30)
        .map(|i| (shaft, Point3::new(0.0, 0.0, 0.150 * f64::from(i) / 29.0)))
        .chain((0..3).map(|i| (tip, Point3::new(0.0, 0.0, -0.015 * f64::from(i) / 2.0))))
        .collect();

    c.bench_function("fk", |b| {
        b.iter(|| {
            let r = m.forward_kinematics(&mut ws, black_box(&q));
            black_box((r.is_ok(), ws.tool_pose()));
        })
    });

    let mut jt = TipJacobian::zeros();
    let mut jp = PointJacobian::zeros();
    c.bench_function("fk_tip_jacobian_33_point_jacobians", |b| {
        b.iter(|| {
            let r = m.forward_kinematics(&mut ws, black_box(&q));
            m.tip_jacobian(&ws, &mut jt);
            black_box(&jt);
            for (link, p_link) in &points {
                let p = ws.link_pose(*link) * p_link;
                m.point_jacobian(&ws, *link, &p, &mut jp);
                black_box(&jp);
            }
            black_box(r.is_ok())
        })
    });
}

fn bench_branches(c: &mut Criterion) {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/robot/psm_like.urdf"
    );
    let m = match RobotModel::from_urdf_file(path, "base", "tool_tip") {
        Ok(m) => m,
        Err(e) => panic!("test robot must load: {e}"),
    };
    let mut ws = KinematicsWorkspace::new(&m);
    let mut q = JointVector::zeros();
    for (i, v) in [0.3, -0.2, 0.1, 1.0, 0.4].into_iter().enumerate() {
        q[i] = v;
    }
    c.bench_function("fk_psm_like_19_links", |b| {
        b.iter(|| {
            let r = m.forward_kinematics(&mut ws, black_box(&q));
            black_box((r.is_ok(), ws.tool_pose()));
        })
    });
}

criterion_group!(benches, bench, bench_branches);
criterion_main!(benches);
