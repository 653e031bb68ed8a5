//! Run-time re-registration: [`Scene::reregister`] moves the anatomy, the path and the
//! entry point from the scene's `T_robot_ct` to a new one.
//!
//! # Decisions
//!
//! * **Everything robot-frame moves by one rigid `delta = T_new * T_old⁻¹`**: each
//!   mesh ([`AnatomyMesh::transformed`]: moved vertices, a fresh BVH), the path
//!   ([`BSplinePath::transformed`]) and the entry point. The CT-frame data
//!   (`path_points_ct`, `fiducials_ct`) do not change: the CT did not move. Moving the
//!   robot-frame geometry rather than rebuilding it from the files keeps the call free
//!   of I/O and of everything the load checks that a rigid motion cannot change (the
//!   path's spacing, its bulges, its distances to the anatomy: the path and the
//!   anatomy move together). The result equals a fresh load with the new transform up
//!   to rounding (about 1e-16 of the coordinates per call; the tests compare with a
//!   fresh load).
//! * **New generations, no notification.** Every rebuilt mesh and the moved path get
//!   new generation stamps; the controller, the simulator, the scene report and the
//!   benches keep passing `&Scene` each cycle, and each of their pair workspaces and
//!   path trackers sees the new stamps on its next call and searches afresh. Nothing
//!   registers with the scene, so the daemon can own it and re-register between
//!   cycles.
//! * **All or nothing.** The new meshes are built first and swapped in only when all
//!   succeeded: on an error the scene is unchanged.
//! * **`registration` is cleared**: its fit (residuals, FRE) described the old
//!   `T_robot_ct`, and a pose given directly carries no fit. `fiducials_ct` and
//!   `fle_rms_m` stay: they describe the fiducials in the CT and the localisation,
//!   not a registration.
//! * **The pose is checked as the scene file's transform is**: finite, rotation
//!   orthonormal within [`ROTATION_ORTHONORMAL_TOLERANCE`] (then renormalised, so the
//!   motion is exactly rigid), and the anatomy must stay within the accepted distance
//!   of the robot base ([`BASE_TO_ANATOMY`], as at load: farther is no surgical
//!   set-up, a unit or frame mistake). The load's warnings are not recomputed; the
//!   base-to-anatomy warning, the only one a rigid motion can change, may be stale.
//! * **Off the control thread**: it allocates and builds BVHs (about the load's build
//!   time, 1-2 s on TRIDENT); run it between cycles, never inside one.

use nalgebra::Point3;

use super::checks::BASE_TO_ANATOMY;
use super::{ROTATION_ORTHONORMAL_TOLERANCE, Scene};
use crate::Pose;
use crate::geometry::{AnatomyMesh, MeshBuildError, RigidPoseError, checked_rigid};
#[cfg(doc)]
use crate::path::BSplinePath;

/// Why [`Scene::reregister`] refused a pose (the scene is then unchanged).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ReregisterError {
    /// A component of the new `T_robot_ct` is NaN or infinite.
    #[error("re-registration: t_robot_ct.{component} = {value} is not finite")]
    NonFinitePose {
        /// Which component: `translation[i]` (m) or `rotation.i|j|k|w` (quaternion).
        component: &'static str,
        /// Its value.
        value: f64,
    },
    /// The rotation of the new `T_robot_ct` is not orthonormal (a quaternion off unit
    /// length: it would scale the anatomy as well as rotate it).
    #[error(
        "re-registration: the rotation of t_robot_ct is not orthonormal: |R^T R - I| = {error:.3e} (must be < {ROTATION_ORTHONORMAL_TOLERANCE:e})"
    )]
    NotOrthonormal {
        /// `|R^T R - I|` (Frobenius) of its rotation matrix.
        error: f64,
    },
    /// The new placement puts the anatomy farther from the robot base (the robot-frame
    /// origin) than any surgical set-up ([`BASE_TO_ANATOMY`]'s accepted range).
    #[error(
        "re-registration: the new t_robot_ct puts the anatomy {distance_m} m from the robot base (nearest: `{mesh}`), beyond the accepted {limit_m} m: a unit or frame mistake?"
    )]
    AnatomyTooFar {
        /// The nearest mesh's name.
        mesh: String,
        /// Its distance from the robot-frame origin after the move, m.
        distance_m: f64,
        /// The accepted maximum, m.
        limit_m: f64,
    },
    /// A mesh could not be rebuilt at its new place.
    #[error("re-registration: anatomy `{name}`: {source}")]
    Mesh {
        /// The anatomy entry's name.
        name: String,
        /// What went wrong (names the mesh and the vertex).
        source: Box<MeshBuildError>,
    },
}

impl Scene {
    /// Re-registers the scene at run time: moves every anatomy mesh, the path and the
    /// entry point from the current [`Scene::t_robot_ct`] to `t_robot_ct` (maps CT-frame
    /// points, metres, into the robot frame), sets it and clears
    /// [`Scene::registration`] (the fiducial fit no longer describes the placement). The
    /// moved meshes and path have new generation stamps, so every pair workspace and
    /// path tracker that uses this scene (the controller's included) searches afresh on
    /// its next call. The decisions are in the `reregister` module's docs.
    ///
    /// Set-up time, off the control thread: allocates and rebuilds each mesh's BVH.
    ///
    /// # Errors
    /// [`ReregisterError`]: a non-finite pose, a rotation that is not orthonormal, an
    /// anatomy placed beyond the accepted distance from the robot base, or a mesh that
    /// cannot be rebuilt; the scene is then unchanged.
    pub fn reregister(&mut self, t_robot_ct: Pose) -> Result<(), ReregisterError> {
        let t_new = checked_rigid(&t_robot_ct).map_err(|e| match e {
            RigidPoseError::NonFinite { component, value } => {
                ReregisterError::NonFinitePose { component, value }
            }
            RigidPoseError::NotOrthonormal { error } => ReregisterError::NotOrthonormal { error },
        })?;
        let delta = t_new * self.t_robot_ct.inverse();
        let anatomy = moved_anatomy(&self.anatomy, &delta)?;
        check_base_distance(&anatomy)?;
        self.anatomy = anatomy;
        self.path = self.path.transformed(&delta);
        self.entry_robot = self.entry_robot.map(|p| delta * p);
        self.t_robot_ct = t_new;
        self.registration = None;
        Ok(())
    }
}

/// Every mesh moved by `delta` (robot frame to robot frame), or the first failure.
fn moved_anatomy(
    anatomy: &[AnatomyMesh],
    delta: &Pose,
) -> Result<Vec<AnatomyMesh>, ReregisterError> {
    anatomy
        .iter()
        .map(|m| {
            m.transformed(delta)
                .map_err(|source| ReregisterError::Mesh {
                    name: m.name().to_owned(),
                    source: Box::new(source),
                })
        })
        .collect()
}

/// The nearest mesh must be within [`BASE_TO_ANATOMY`]'s accepted distance of the
/// robot-frame origin, as at load.
fn check_base_distance(anatomy: &[AnatomyMesh]) -> Result<(), ReregisterError> {
    let nearest = anatomy
        .iter()
        .filter_map(|m| {
            m.closest_to_point(&Point3::origin(), f64::INFINITY)
                .map(|c| (c.distance_m, m.name()))
        })
        .min_by(|a, b| a.0.total_cmp(&b.0));
    match nearest {
        Some((d, name)) if d > BASE_TO_ANATOMY.error_above_m => {
            Err(ReregisterError::AnatomyTooFar {
                mesh: name.to_owned(),
                distance_m: d,
                limit_m: BASE_TO_ANATOMY.error_above_m,
            })
        }
        _ => Ok(()),
    }
}
