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
//! # Validation
//!
//! Loading refuses what cannot be right ([`SceneLoadError`]) and reports what is merely
//! unusual ([`Scene::warnings`], [`SceneWarning`]). Every error and warning names the
//! key as written in the file (`pairs.sub_segment_length`, `anatomy[1].name`,
//! `path.file line 5`) and the value as written, in the file's unit
//! ([`SettingsFieldError`]: `field`, `value`, `unit`); settings whose ranges are checked
//! in SI are mapped back to their keys, with the SI value added where the check is in
//! metres.
//!
//! * **Lengths against the declared unit** ([`checks`]): tool radii, margins, the
//!   path's length and the distance from the robot base to the anatomy each have an
//!   accepted range (outside: an error, such as a 1 m tool radius) and a usual one
//!   (outside: a warning). The ranges and their reasons are in [`checks`].
//! * **`robot.home_q`** must have exactly one value per independent joint, within the
//!   limits; missing or `[]` is an error.
//! * **Names** of anatomy entries and of tool capsules are unique.
//! * **Path points**: no two closer than [`PATH_POINT_MIN_SPACING_FRACTION`] of the
//!   mean spacing of consecutive points, adjacent or not
//!   ([`SceneLoadError::PathPointsTooClose`], naming both points and the distance).
//! * **The spline** is warned about where it strays from the straight segment between
//!   two consecutive points by more than [`PATH_DEVIATION_FRACTION`] of its length, and
//!   where it passes closer to an anatomy mesh than the mesh's margin plus the radius
//!   of the tool at its tip. Both are sampled by arc length at most
//!   [`PATH_CHECK_STEP_M`] apart and err on the side of warning by half a step, so no
//!   crossing is missed (details in the path checks' documentation on
//!   [`PATH_CHECK_STEP_M`]). On TRIDENT (200k triangles) they take a few
//!   milliseconds (2.5 to 8 ms in single runs on a shared machine) of a load of 1 to
//!   2 s, which the BVH build dominates; [`Scene::path_check_time`] reports it.
//! * **Transforms**: finite; a rotation matrix must be orthonormal, and a matrix that
//!   is orthonormal with determinant -1 is reported as a reflection.
//! * **Meshes**: a NaN or infinite vertex is named by its index among the file's
//!   vertex records and its line or byte ([`crate::mesh_io`]).
//!
//! Checks run in the order of the file's parts, the path's points before the meshes are
//! read (a mistake there is reported at once), the spline's checks after.
//!
//! # Decisions
//!
//! * **`home_q` is required.** A start configuration of zeros is one nobody chose: it
//!   may be far from the task or outside the limits. The key stays `#[serde(default)]`
//!   only so that a missing key and `[]` get the same clear message.
//! * **Bounds for surgical robots in general**, not for one phantom: the usual ranges
//!   go from microsurgery to abdominal surgery, the accepted ones are what no surgical
//!   set-up can have. A unit mix-up always fails at the tool radius.
//! * **Near-duplicate points are errors, the spline's checks warnings.** Two points a
//!   tenth of the spacing apart are never a design; a spline that bulges or passes
//!   near the anatomy may be what the user accepts (a deliberately tight approach), so
//!   the load goes on and says so; `scene_report` prints the warnings.
//! * **The anatomy criterion is necessary, not sufficient:** the tip on the path must
//!   keep the margin plus its own radius from each mesh (the distance is unsigned, to
//!   the surface). The rest of the tool depends on the entry point and the roll;
//!   [`sweep_path`] checks the whole tool along the path.
//! * **The checks live in the scene, not in [`BSplinePath::interpolate`]**: the spline
//!   is a mathematical object used with any points; what counts as a mistake depends
//!   on a scene's scale.
//! * **[`SceneWarning`] has a kind, the key, the value and a message**, so that the
//!   robot model's load warnings can be carried in the same list
//!   ([`SceneWarningKind::Robot`]).
//!
//! # Example
//!
//! ```
//! let scene_file = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/scenes/nasal_phantom.toml");
//! let scene = vf_core::scene::Scene::load(scene_file).expect("bundled scene loads");
//! assert_eq!(scene.robot.dof(), 7);
//! assert!(scene.path.length_m() > 0.03);
//! assert!(scene.warnings.is_empty(), "{:?}", scene.warnings);
//! ```

pub mod checks;
mod file;
mod load;
mod path_checks;
mod poses;
pub mod report;
pub mod reregister;
mod sweep;
mod warning;

use std::path::{Path, PathBuf};
use std::time::Duration;

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};

use crate::Pose;
use crate::geometry::{
    AnatomyMesh, MeshBuildError, PairSearchSettings, PairSearchSetupError, PairSearchWorkspace,
    ToolCapsule,
};
use crate::mesh_io::MeshLoadError;
use crate::path::{BSplinePath, PathBuildError, PathTrackerSettings};
use crate::registration::{RegistrationError, RigidRegistration};
use crate::robot::{JointVector, RobotModel, UrdfLoadError};

pub use file::{
    AnatomyEntry, CapsuleEntry, ControllerEntry, FiducialsEntry, JointLimitsEntry, LengthUnit,
    PairsEntry, PathEntry, ROTATION_ORTHONORMAL_TOLERANCE, RegistrationEntry, RobotEntry,
    SceneFile, ToolEntry, TrackerEntry, TransformEntry, WrittenValue,
};
pub use path_checks::{
    ClosePathPoints, PATH_CHECK_STEP_M, PATH_DEVIATION_FRACTION, PATH_POINT_MIN_SPACING_FRACTION,
};
pub use poses::{EntryPose, EntryPoseOptions, entry_pose};
pub use report::{JointUse, MeshClearance, ReportError, SceneReport};
pub use sweep::{MAX_SWEEP_MESHES, SweepError, SweepOptions, SweepStep, sweep_path};
pub use warning::{SceneWarning, SceneWarningKind};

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
                f64::from(self.fault_limit),
                "must be >= 1",
            ));
        }
        Ok(())
    }
}

/// A settings field whose value is out of range.
///
/// `Display`: `` field `key` = value unit: reason `` (without `= value` when the
/// problem is not one number, such as a list of the wrong length).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("field `{field}`{}: {reason}", written(.value, .unit))]
pub struct SettingsFieldError {
    /// Dotted name of the field as written in the scene file (`pairs.tolerance`).
    pub field: String,
    /// The value that was rejected, as written: in the scene file's unit for a scene
    /// (SI for settings checked outside a scene, such as
    /// [`ControllerSettings::validate`]); `None` when there is no single value.
    pub value: Option<f64>,
    /// Unit of `value` (`"mm"`, `"mm/s"`; empty when unitless or unknown).
    pub unit: String,
    /// What the field must satisfy.
    pub reason: String,
}

/// ` = value unit` for the `Display` of [`SettingsFieldError`], empty without a value.
fn written(value: &Option<f64>, unit: &str) -> String {
    match value {
        Some(v) => format!(" = {}", warning::with_unit(*v, unit)),
        None => String::new(),
    }
}

impl SettingsFieldError {
    /// A new error for `field` with the rejected value (unitless; see
    /// [`Self::with_unit`]).
    pub fn new(field: impl Into<String>, value: f64, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            value: Some(value),
            unit: String::new(),
            reason: reason.into(),
        }
    }

    /// A new error for `field` when no single value is at fault.
    pub fn without_value(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            value: None,
            unit: String::new(),
            reason: reason.into(),
        }
    }

    /// The same error with the value's unit.
    pub fn with_unit(mut self, unit: impl Into<String>) -> Self {
        self.unit = unit.into();
        self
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
    /// Two path points coincide or nearly do (closer than
    /// [`PATH_POINT_MIN_SPACING_FRACTION`] of the mean spacing), adjacent or not.
    #[error("{scene}: {points}")]
    PathPointsTooClose {
        /// The scene file.
        scene: PathBuf,
        /// Which points, how far apart, and the limit.
        points: Box<ClosePathPoints>,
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
    /// What the load found unusual but not impossible, in the order found (see the
    /// module docs, "Validation").
    pub warnings: Vec<SceneWarning>,
    /// Time the load spent checking the spline against its points and the anatomy.
    pub path_check_time: Duration,
}

impl Scene {
    /// Reads and validates a scene file and everything it names.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, SceneLoadError> {
        let path = path.as_ref();
        Self::from_file(SceneFile::read(path)?, path)
    }

    /// Builds a scene from an already parsed file; `source` is the file's path (relative
    /// data paths are resolved against its folder).
    pub fn from_file(file: SceneFile, source: &Path) -> Result<Self, SceneLoadError> {
        let loader = load::Loader::new(source, file.unit);
        let scene_path = loader.scene.clone();
        let field_err = |error: SettingsFieldError| loader.field_err(error);
        let resolve = |field: &str, rel: &Path| loader.resolve(field, rel);
        let mut warnings = Vec::new();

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
        // The URDF's own warnings (unusable rate limits, held joints), as the scene's.
        warnings.extend(robot.load_warnings().iter().map(|w| {
            SceneWarning::new(
                SceneWarningKind::Robot,
                format!("robot.urdf ({})", w.joint()),
                None,
                "",
                w.to_string(),
            )
        }));

        let (tool, tool_names) = loader.tool(&file.tool, &mut warnings)?;
        let placement = loader.registration(&file.registration)?;
        let points = loader.path_points(&file.path, &mut warnings)?;
        let (anatomy, anatomy_info) =
            loader.anatomy(&file.anatomy, &placement.t_robot_ct, &mut warnings)?;
        loader.base_to_anatomy(&anatomy, &mut warnings)?;
        let path = loader.path(
            &file.path,
            points,
            &placement.t_robot_ct,
            &tool,
            &anatomy,
            &mut warnings,
        )?;
        let (pairs, tracker, controller) = loader.settings(&file, &tool, &anatomy)?;

        Ok(Self {
            name: file.name,
            source: scene_path,
            robot,
            home_q,
            tool,
            tool_names,
            anatomy,
            anatomy_info,
            t_robot_ct: placement.t_robot_ct,
            registration: placement.registration,
            fiducials_ct: placement.fiducials_ct,
            fle_rms_m: placement.fle_rms_m,
            path: path.path,
            path_points_ct: path.points_ct,
            entry_robot: path.entry_robot,
            pairs,
            tracker,
            controller,
            warnings,
            path_check_time: path.check_time,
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
