//! Scenes: everything a controller needs about one set-up, read from one TOML file.
//!
//! A scene is a robot (URDF) + the tool geometry (capsules in the tool frame) + the
//! anatomy meshes (each with its own safety margin) + the registration that places the
//! anatomy in the robot frame (`T_robot_ct`, from fiducial pairs or given directly) +
//! the reference path's sample points + the settings of the pair search, the path
//! tracker and the controller.
//!
//! # Units and frames
//!
//! The file declares its length unit once (`unit = "mm"` or `unit = "m"`); every length
//! in the file *and in the mesh and path files it names* is in that unit. Angles are in
//! degrees where the key ends in `_deg`. Joint values and limits (`robot.home_q`,
//! `robot.off_path_q`, `robot.joint_limits`) are in the URDF's own units (metres for
//! prismatic joints, radians for revolute ones, per second for velocities). After loading,
//! everything is SI and in the robot frame, except `Scene::path_points_ct` and the
//! fiducials, which keep the CT frame (converted to metres).
//!
//! Relative file paths are resolved against the scene file's folder. Data that is not
//! part of the project (the TRIDENT phantom in `../shared/data/`) is referred to by such
//! a relative path; when it is absent, loading fails with
//! [`SceneLoadError::MissingData`], which tests turn into a printed skip.
//!
//! # Example
//!
//! ```
//! let scene_file = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/scenes/nasal_phantom.toml");
//! let scene = vf_core::scene::Scene::load(scene_file).expect("bundled scene loads");
//! assert_eq!(scene.robot.dof(), 7);
//! assert!(scene.path.length_m() > 0.03);
//! ```

mod file;
mod poses;
mod sweep;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};

use crate::Pose;
use crate::geometry::{
    AnatomyMesh, MeshBuildError, PairSearchSettings, PairSearchSetupError, PairSearchWorkspace,
    ToolCapsule,
};
use crate::mesh_io::{self, MeshLoadError};
use crate::path::{BSplinePath, PathBuildError, PathTrackerSettings};
use crate::registration::{self, RegistrationError, RigidRegistration};
use crate::robot::{JointVector, RobotModel, UrdfLoadError};

pub use file::{
    AnatomyEntry, CapsuleEntry, ControllerEntry, FiducialsEntry, JointLimitsEntry, LengthUnit,
    PairsEntry, PathEntry, RegistrationEntry, RobotEntry, SceneFile, ToolEntry, TrackerEntry,
    TransformEntry,
};
pub use poses::{EntryPose, EntryPoseOptions, entry_pose};
pub use sweep::{MAX_SWEEP_MESHES, SweepError, SweepOptions, SweepStep, sweep_path};

/// Settings of the constrained controller (paper eq. 3-11), validated at load time.
///
/// The controller itself is built on top of this crate's geometry; these are the
/// numbers a scene fixes for it. Lengths are SI (metres) after loading.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerSettings {
    /// Control rate in Hz (paper: 100 Hz; this project aims for 1000 Hz). Default 1000.
    pub rate_hz: f64,
    /// Admittance gain `k` of eq. (4), in m/s per N of handle force (hands-on mode).
    /// Default 0.002 (2 mm/s per newton).
    pub admittance_gain: f64,
    /// Teleoperation gain, in m/s per unit of joystick deflection (full deflection = 1).
    /// Default 0.005.
    pub teleop_gain: f64,
    /// Blending coefficient `k_d` of eq. (3), in `[0, 1]`. Paper: 0.2. Default 0.2.
    pub k_d: f64,
    /// Admittance ratio `k_r` of eq. (4), in `[0, 1]`. Paper: 0. Default 0.
    pub k_r: f64,
    /// `epsilon` of the tip-direction constraint, eq. (5). Paper: 0.01. Default 0.01.
    pub tip_direction_eps: f64,
    /// `epsilon` of the boundary constraints, eq. (7), as a length (the paper's 0.001
    /// in its unit, mm). Default 1e-6 m.
    pub boundary_eps: f64,
    /// Weight `w_tip` of the tip objective, eq. (6). Paper: 1. Default 1.
    pub w_tip: f64,
    /// Weight `w_k` of the boundary-point motion objective, eq. (8). Paper: 0.01.
    pub w_boundary: f64,
    /// Weight `w_joints` of the joint motion objective, eq. (9). Paper: 0.01. It keeps
    /// the Hessian positive definite; must be > 0.
    pub w_joints: f64,
    /// Weight of the tip's rotation in the tip objective, m/rad: a rotation of 1 rad
    /// costs like a tip displacement of this length. The paper asks for zero rotation
    /// (`ΔP_tip-des = (v Δt, 0)`) with per-component weights; a small weight lets the
    /// RCM robot pivot the shaft, which moving the tip needs. Default 0.005.
    pub w_tip_angular: f64,
    /// Quadratic weight of the tip-direction slack (per m) when the direction
    /// constraint must be relaxed (safety order 2). Default 100.
    pub w_slack: f64,
    /// Linear (exact) penalty of the slack, dimensionless per m of slack, added to the
    /// quadratic one so that the slack stays zero whenever the constraint can be met.
    /// Default 1.
    pub slack_linear_penalty: f64,
    /// Speed at which a tool that is already inside a margin must move out, m/s (a
    /// penetrating tool may only move out). Default 0.001.
    pub recovery_speed: f64,
    /// Largest accepted hands-on force, N; larger inputs are rejected (hold). Default 50.
    pub max_force: f64,
    /// Tolerance of the check of the true (nonlinear) boundary constraints after each
    /// step, m: the linearisation error allowed at a 1 kHz step. Default 2e-6.
    pub linearisation_tolerance: f64,
    /// Consecutive faulty cycles after which the controller enters FAULT (motion
    /// disabled until a client re-enables). Default 10.
    pub fault_limit: u32,
}

impl Default for ControllerSettings {
    fn default() -> Self {
        Self {
            rate_hz: 1000.0,
            admittance_gain: 0.002,
            teleop_gain: 0.005,
            k_d: 0.2,
            k_r: 0.0,
            tip_direction_eps: 0.01,
            boundary_eps: 1e-6,
            w_tip: 1.0,
            w_boundary: 0.01,
            w_joints: 0.01,
            w_tip_angular: 0.005,
            w_slack: 100.0,
            slack_linear_penalty: 1.0,
            recovery_speed: 0.001,
            max_force: 50.0,
            linearisation_tolerance: 2e-6,
            fault_limit: 10,
        }
    }
}

impl ControllerSettings {
    /// Checks every field; the error names the first field that is out of range.
    pub fn validate(&self) -> Result<(), SettingsFieldError> {
        let positive = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(SettingsFieldError::new(field, v, "must be finite and > 0"))
            }
        };
        let unit_interval = |field: &'static str, v: f64| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(SettingsFieldError::new(field, v, "must be in [0, 1]"))
            }
        };
        positive("controller.rate_hz", self.rate_hz)?;
        positive("controller.admittance_gain", self.admittance_gain)?;
        positive("controller.teleop_gain", self.teleop_gain)?;
        unit_interval("controller.k_d", self.k_d)?;
        unit_interval("controller.k_r", self.k_r)?;
        if !(self.tip_direction_eps > 0.0 && self.tip_direction_eps < 1.0) {
            return Err(SettingsFieldError::new(
                "controller.tip_direction_eps",
                self.tip_direction_eps,
                "must be in (0, 1)",
            ));
        }
        if !(self.boundary_eps.is_finite() && self.boundary_eps >= 0.0) {
            return Err(SettingsFieldError::new(
                "controller.boundary_eps",
                self.boundary_eps,
                "must be finite and >= 0",
            ));
        }
        positive("controller.w_tip", self.w_tip)?;
        if !(self.w_boundary.is_finite() && self.w_boundary >= 0.0) {
            return Err(SettingsFieldError::new(
                "controller.w_boundary",
                self.w_boundary,
                "must be finite and >= 0",
            ));
        }
        positive("controller.w_joints", self.w_joints)?;
        let non_negative = |field: &'static str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(SettingsFieldError::new(field, v, "must be finite and >= 0"))
            }
        };
        non_negative("controller.w_tip_angular", self.w_tip_angular)?;
        positive("controller.w_slack", self.w_slack)?;
        non_negative("controller.slack_linear_penalty", self.slack_linear_penalty)?;
        positive("controller.recovery_speed", self.recovery_speed)?;
        positive("controller.max_force", self.max_force)?;
        positive(
            "controller.linearisation_tolerance",
            self.linearisation_tolerance,
        )?;
        if self.fault_limit == 0 {
            return Err(SettingsFieldError::new(
                "controller.fault_limit",
                0.0,
                "must be >= 1",
            ));
        }
        Ok(())
    }
}

/// A settings field whose value is out of range.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("field `{field}` = {value}: {reason}")]
pub struct SettingsFieldError {
    /// Dotted name of the field as written in the scene file.
    pub field: String,
    /// The value that was rejected (SI units).
    pub value: f64,
    /// What the field must satisfy.
    pub reason: String,
}

impl SettingsFieldError {
    /// A new error for `field`.
    pub fn new(field: impl Into<String>, value: f64, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            value,
            reason: reason.into(),
        }
    }
}

/// What went wrong while loading a scene. Every variant names the scene file.
#[derive(Debug, thiserror::Error)]
pub enum SceneLoadError {
    /// The scene file could not be read.
    #[error("{path}: cannot read scene file: {source}")]
    Io {
        /// The scene file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The TOML is malformed or a field has the wrong type or an unknown name.
    #[error("{path}: {message}")]
    Parse {
        /// The scene file.
        path: PathBuf,
        /// The TOML parser's message (with line and column).
        message: String,
    },
    /// A field has a value out of range.
    #[error("{path}: {error}")]
    Field {
        /// The scene file.
        path: PathBuf,
        /// The field and the reason.
        error: SettingsFieldError,
    },
    /// A data file the scene names does not exist (for example the TRIDENT data
    /// outside the project).
    #[error("{scene}: field `{field}`: data file {path} does not exist")]
    MissingData {
        /// The scene file.
        scene: PathBuf,
        /// The field naming the file.
        field: String,
        /// The resolved path that is missing.
        path: PathBuf,
    },
    /// The robot's URDF could not be loaded.
    #[error("{scene}: robot: {source}")]
    Robot {
        /// The scene file.
        scene: PathBuf,
        /// The URDF error (names the URDF file and the joint).
        source: Box<UrdfLoadError>,
    },
    /// An anatomy mesh could not be read.
    #[error("{scene}: anatomy `{name}`: {source}")]
    MeshLoad {
        /// The scene file.
        scene: PathBuf,
        /// The anatomy entry's name.
        name: String,
        /// The loader's error (names the mesh file and the line or record).
        source: Box<MeshLoadError>,
    },
    /// An anatomy mesh was read but is unusable.
    #[error("{scene}: anatomy `{name}`: {source}")]
    MeshBuild {
        /// The scene file.
        scene: PathBuf,
        /// The anatomy entry's name.
        name: String,
        /// What was wrong with the mesh.
        source: Box<MeshBuildError>,
    },
    /// The path file could not be read or parsed.
    #[error("{scene}: path file {path}: line {line}: {reason}")]
    PathFile {
        /// The scene file.
        scene: PathBuf,
        /// The path file.
        path: PathBuf,
        /// 1-based line number (0 when the whole file is at fault).
        line: usize,
        /// What was wrong.
        reason: String,
    },
    /// The path's sample points do not make a spline.
    #[error("{scene}: path: {source}")]
    Path {
        /// The scene file.
        scene: PathBuf,
        /// The spline error (names the sample point).
        source: Box<PathBuildError>,
    },
    /// The fiducial registration failed.
    #[error("{scene}: registration: {source}")]
    Registration {
        /// The scene file.
        scene: PathBuf,
        /// The registration error.
        source: Box<RegistrationError>,
    },
}

/// One anatomy entry after loading, with what it cost to build.
#[derive(Clone, Debug)]
pub struct AnatomyLoadInfo {
    /// The mesh file that was read.
    pub file: PathBuf,
    /// Whether the scene marks this structure as critical (a larger margin, reported
    /// separately).
    pub critical: bool,
    /// Time to read and parse the file.
    pub read_time: Duration,
    /// Time to transform the vertices and build the BVH.
    pub build_time: Duration,
}

/// A loaded scene: models in the robot frame, SI units.
#[derive(Debug)]
pub struct Scene {
    /// The scene's name (from the file).
    pub name: String,
    /// The scene file it was loaded from.
    pub source: PathBuf,
    /// The robot.
    pub robot: RobotModel,
    /// The start configuration (URDF units), within the joint limits.
    pub home_q: JointVector,
    /// The tool's capsules, tool frame, metres.
    pub tool: Vec<ToolCapsule>,
    /// Names of the capsules, as in the file.
    pub tool_names: Vec<String>,
    /// Anatomy meshes in the robot frame (metres), each with its margin.
    pub anatomy: Vec<AnatomyMesh>,
    /// Per anatomy entry: file, criticality, load and build times.
    pub anatomy_info: Vec<AnatomyLoadInfo>,
    /// Maps CT-frame points (metres) into the robot frame.
    pub t_robot_ct: Pose,
    /// The fiducial registration, when the scene gives fiducials rather than a transform.
    pub registration: Option<RigidRegistration>,
    /// Fiducial positions in the CT frame (metres), when given.
    pub fiducials_ct: Vec<Point3<f64>>,
    /// Fiducial localisation error (RMS, metres) declared by the scene, when given.
    pub fle_rms_m: Option<f64>,
    /// The reference path in the robot frame.
    pub path: BSplinePath,
    /// The path's sample points in the CT frame (metres).
    pub path_points_ct: Vec<Point3<f64>>,
    /// The entry point (the nostril, where the shaft passes) in the robot frame, if the
    /// scene names one.
    pub entry_robot: Option<Point3<f64>>,
    /// Pair-search settings, SI.
    pub pairs: PairSearchSettings,
    /// Path-tracker settings, SI.
    pub tracker: PathTrackerSettings,
    /// Controller settings, SI.
    pub controller: ControllerSettings,
}

impl Scene {
    /// Reads and validates a scene file and everything it names.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, SceneLoadError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| SceneLoadError::Io {
            path: path.to_owned(),
            source,
        })?;
        let file: SceneFile = toml::from_str(&text).map_err(|e| SceneLoadError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        Self::from_file(file, path)
    }

    /// Builds a scene from an already parsed file; `source` is the file's path (relative
    /// data paths are resolved against its folder).
    pub fn from_file(file: SceneFile, source: &Path) -> Result<Self, SceneLoadError> {
        let scene_path = source.to_owned();
        let dir = source.parent().unwrap_or(Path::new(".")).to_owned();
        let field_err = |error: SettingsFieldError| SceneLoadError::Field {
            path: scene_path.clone(),
            error,
        };
        let unit = file.unit.to_metres();
        let resolve = |field: &str, rel: &Path| -> Result<PathBuf, SceneLoadError> {
            let p = dir.join(rel);
            if p.exists() {
                Ok(p)
            } else {
                Err(SceneLoadError::MissingData {
                    scene: scene_path.clone(),
                    field: field.to_owned(),
                    path: p,
                })
            }
        };

        // Robot.
        let urdf = resolve("robot.urdf", &file.robot.urdf)?;
        let robot = RobotModel::from_urdf_file_with(
            &urdf,
            &file.robot.base_link,
            &file.robot.tool_link,
            &file.robot.load_options(),
        )
        .map_err(|e| match file::robot_error(e) {
            Ok(error) => field_err(error),
            Err(source) => SceneLoadError::Robot {
                scene: scene_path.clone(),
                source: Box::new(source),
            },
        })?;
        let home_q = file::joint_vector(&file.robot.home_q, &robot).map_err(field_err)?;

        // Tool.
        if file.tool.capsules.is_empty() {
            return Err(field_err(SettingsFieldError::new(
                "tool.capsules",
                0.0,
                "at least one capsule is required",
            )));
        }
        let mut tool = Vec::with_capacity(file.tool.capsules.len());
        let mut tool_names = Vec::with_capacity(file.tool.capsules.len());
        for (i, c) in file.tool.capsules.iter().enumerate() {
            let a = file::point(&c.a, unit, &format!("tool.capsules[{i}].a")).map_err(field_err)?;
            let b = file::point(&c.b, unit, &format!("tool.capsules[{i}].b")).map_err(field_err)?;
            let radius = c.radius * unit;
            if !(radius.is_finite() && radius > 0.0) {
                return Err(field_err(SettingsFieldError::new(
                    format!("tool.capsules[{i}].radius"),
                    c.radius,
                    "must be finite and > 0",
                )));
            }
            if (b - a).norm() <= 0.0 {
                return Err(field_err(SettingsFieldError::new(
                    format!("tool.capsules[{i}].b"),
                    0.0,
                    "capsule axis has zero length",
                )));
            }
            tool.push(ToolCapsule {
                a_tool: a,
                b_tool: b,
                radius_m: radius,
            });
            tool_names.push(c.name.clone());
        }

        // Registration: T_robot_ct.
        let mut fiducials_ct = Vec::new();
        let mut registration = None;
        let mut fle_rms_m = None;
        let t_robot_ct = match (&file.registration.transform, &file.registration.fiducials) {
            (Some(t), None) => t.to_pose(unit).map_err(field_err)?,
            (None, Some(f)) => {
                let ct =
                    file::points(&f.ct, unit, "registration.fiducials.ct").map_err(field_err)?;
                let rob = file::points(&f.robot, unit, "registration.fiducials.robot")
                    .map_err(field_err)?;
                let reg = registration::register_rigid(&ct, &rob).map_err(|source| {
                    SceneLoadError::Registration {
                        scene: scene_path.clone(),
                        source: Box::new(source),
                    }
                })?;
                if let Some(fle) = f.fle_rms {
                    if !(fle.is_finite() && fle >= 0.0) {
                        return Err(field_err(SettingsFieldError::new(
                            "registration.fiducials.fle_rms",
                            fle,
                            "must be finite and >= 0",
                        )));
                    }
                    fle_rms_m = Some(fle * unit);
                }
                let t = reg.t_to_from;
                fiducials_ct = ct;
                registration = Some(reg);
                t
            }
            _ => {
                return Err(field_err(SettingsFieldError::new(
                    "registration",
                    0.0,
                    "give exactly one of `transform` or `fiducials`",
                )));
            }
        };

        // Anatomy.
        if file.anatomy.is_empty() {
            return Err(field_err(SettingsFieldError::new(
                "anatomy",
                0.0,
                "at least one anatomy mesh is required",
            )));
        }
        let mut anatomy = Vec::with_capacity(file.anatomy.len());
        let mut anatomy_info = Vec::with_capacity(file.anatomy.len());
        for (i, a) in file.anatomy.iter().enumerate() {
            let field = format!("anatomy[{i}].file");
            let mesh_path = resolve(&field, &a.file)?;
            let margin = a.margin * unit;
            if !(margin.is_finite() && margin >= 0.0) {
                return Err(field_err(SettingsFieldError::new(
                    format!("anatomy[{i}].margin"),
                    a.margin,
                    "must be finite and >= 0",
                )));
            }
            let t0 = Instant::now();
            let raw =
                mesh_io::load_mesh(&mesh_path).map_err(|source| SceneLoadError::MeshLoad {
                    scene: scene_path.clone(),
                    name: a.name.clone(),
                    source: Box::new(source),
                })?;
            let read_time = t0.elapsed();
            // The mesh file may carry its own placement in the CT frame (for example
            // TRIDENT meshes moved into another frame); compose it with the registration.
            let t_ct_file = match &a.transform {
                Some(t) => t.to_pose(unit).map_err(field_err)?,
                None => Pose::identity(),
            };
            let t_robot_file = t_robot_ct * t_ct_file;
            let t1 = Instant::now();
            let mesh = AnatomyMesh::from_raw(
                &a.name,
                &mesh_path.display().to_string(),
                &raw,
                unit,
                &t_robot_file,
                margin,
            )
            .map_err(|source| SceneLoadError::MeshBuild {
                scene: scene_path.clone(),
                name: a.name.clone(),
                source: Box::new(source),
            })?;
            anatomy_info.push(AnatomyLoadInfo {
                file: mesh_path,
                critical: a.critical,
                read_time,
                build_time: t1.elapsed(),
            });
            anatomy.push(mesh);
        }

        // Path.
        let path_points_ct = match (&file.path.points, &file.path.file) {
            (Some(points), None) => file::points(points, unit, "path.points").map_err(field_err)?,
            (None, Some(rel)) => {
                let p = resolve("path.file", rel)?;
                file::read_points_csv(&p, unit).map_err(|(line, reason)| {
                    SceneLoadError::PathFile {
                        scene: scene_path.clone(),
                        path: p.clone(),
                        line,
                        reason,
                    }
                })?
            }
            _ => {
                return Err(field_err(SettingsFieldError::new(
                    "path",
                    0.0,
                    "give exactly one of `points` or `file`",
                )));
            }
        };
        let path_robot: Vec<Point3<f64>> = path_points_ct.iter().map(|p| t_robot_ct * p).collect();
        let path =
            BSplinePath::interpolate(&path_robot).map_err(|source| SceneLoadError::Path {
                scene: scene_path.clone(),
                source: Box::new(source),
            })?;
        let entry_robot = match &file.path.entry {
            Some(e) => Some(t_robot_ct * file::point(e, unit, "path.entry").map_err(field_err)?),
            None => None,
        };

        // Settings (file units -> SI).
        let pairs = file.pairs.to_settings(unit);
        // Building a workspace validates the settings and the capsules together.
        if let Err(e) = PairSearchWorkspace::new(&pairs, &tool, &anatomy) {
            let field = match &e {
                PairSearchSetupError::InvalidSetting { field, .. } => format!("pairs.{field}"),
                PairSearchSetupError::InvalidCapsule { capsule, .. } => {
                    format!("tool.capsules[{capsule}]")
                }
                _ => "pairs".to_owned(),
            };
            return Err(field_err(SettingsFieldError::new(
                field,
                f64::NAN,
                e.to_string(),
            )));
        }
        let tracker = file.path.tracker.to_settings(unit);
        tracker.validate().map_err(|reason| {
            field_err(SettingsFieldError::new("path.tracker", f64::NAN, reason))
        })?;
        let controller = file.controller.to_settings(unit);
        controller.validate().map_err(field_err)?;

        Ok(Self {
            name: file.name,
            source: scene_path,
            robot,
            home_q,
            tool,
            tool_names,
            anatomy,
            anatomy_info,
            t_robot_ct,
            registration,
            fiducials_ct,
            fle_rms_m,
            path,
            path_points_ct,
            entry_robot,
            pairs,
            tracker,
            controller,
        })
    }

    /// A pair-search workspace for this scene's tool, meshes and settings.
    pub fn pair_workspace(&self) -> Result<PairSearchWorkspace, PairSearchSetupError> {
        PairSearchWorkspace::new(&self.pairs, &self.tool, &self.anatomy)
    }

    /// Total triangle count over all anatomy meshes.
    pub fn triangle_count(&self) -> usize {
        self.anatomy.iter().map(AnatomyMesh::triangle_count).sum()
    }
}

/// Builds a pose from roll-pitch-yaw angles (radians, URDF convention: `R = Rz(yaw) *
/// Ry(pitch) * Rx(roll)`) and a translation (metres).
pub fn pose_from_rpy(rpy: [f64; 3], xyz: Vector3<f64>) -> Pose {
    Pose::from_parts(
        Translation3::from(xyz),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}
