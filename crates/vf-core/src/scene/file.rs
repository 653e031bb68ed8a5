//! The scene file as written on disk (TOML), in the file's own length unit.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Point3, Vector3};
use serde::Deserialize;

use super::{ControllerSettings, SceneLoadError, SettingsFieldError, pose_from_rpy};
use crate::Pose;
use crate::geometry::PairSearchSettings;
use crate::path::PathTrackerSettings;
use crate::robot::{
    JointLimitOverride, JointVector, MAX_DOF, RobotLoadOptions, RobotModel, UrdfLoadError,
};

/// The length unit a scene file declares for every length in it and in the files it
/// names.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
pub enum LengthUnit {
    /// Millimetres.
    #[serde(rename = "mm")]
    Millimetre,
    /// Metres.
    #[serde(rename = "m")]
    Metre,
}

impl LengthUnit {
    /// Metres per unit.
    pub fn to_metres(self) -> f64 {
        match self {
            Self::Millimetre => 1e-3,
            Self::Metre => 1.0,
        }
    }

    /// The unit as written in the file (`"mm"`, `"m"`).
    pub fn symbol(self) -> &'static str {
        match self {
            Self::Millimetre => "mm",
            Self::Metre => "m",
        }
    }
}

/// A whole scene file. See `assets/scenes/*.toml` for documented examples.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    /// Name of the scene.
    pub name: String,
    /// Unit of every length in the file and in the mesh and path files.
    pub unit: LengthUnit,
    /// The robot.
    pub robot: RobotEntry,
    /// The tool geometry.
    pub tool: ToolEntry,
    /// Anatomy meshes.
    #[serde(default)]
    pub anatomy: Vec<AnatomyEntry>,
    /// How the CT frame is placed in the robot frame.
    pub registration: RegistrationEntry,
    /// The reference path.
    pub path: PathEntry,
    /// Pair-search settings.
    #[serde(default)]
    pub pairs: PairsEntry,
    /// Controller settings.
    #[serde(default)]
    pub controller: ControllerEntry,
}

impl SceneFile {
    /// Reads and parses a scene file (not yet validated: [`super::Scene::from_file`]
    /// does that), for callers that edit it before building the scene.
    ///
    /// # Errors
    /// [`SceneLoadError::Io`] when the file cannot be read (keeping the
    /// `std::io::Error`), [`SceneLoadError::Parse`] when it is not a scene file.
    pub fn read(path: &Path) -> Result<Self, SceneLoadError> {
        let text = std::fs::read_to_string(path).map_err(|source| SceneLoadError::Io {
            path: path.to_owned(),
            source,
        })?;
        toml::from_str(&text).map_err(|e| SceneLoadError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })
    }
}

/// `[robot]`: which URDF, which chain, where to start.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotEntry {
    /// URDF file, relative to the scene file.
    pub urdf: PathBuf,
    /// Base link of the chain (the robot frame).
    pub base_link: String,
    /// Tool link (the tool frame): the bent pointer's tip.
    pub tool_link: String,
    /// Start configuration in URDF units (m, rad), exactly one value per independent
    /// joint, within the joint limits. Required: a missing key or `[]` is an error (it
    /// is not read as zeros, which may be far from the task or outside the limits).
    #[serde(default)]
    pub home_q: Vec<f64>,
    /// Joint limits that replace the URDF's, by URDF joint name
    /// (`[robot.joint_limits.<joint>]`), in URDF units whatever the scene's `unit`. Each
    /// must name an independent joint of the base -> tool chain. Use it for URDFs that
    /// write `velocity="0"` (CAD exports): the controller needs a positive velocity
    /// limit for every joint.
    #[serde(default)]
    pub joint_limits: BTreeMap<String, JointLimitsEntry>,
    /// Values (URDF units, m or rad) at which independent joints off the base -> tool
    /// path are held for posing the links behind them (`[robot.off_path_q]`, e.g. a
    /// gripper's jaw). Joints not listed are held at 0 clamped into their limits.
    #[serde(default)]
    pub off_path_q: BTreeMap<String, f64>,
}

/// `[robot.joint_limits.<joint>]`: fields replacing the URDF's `<limit>` of one joint, in
/// URDF units (m or rad; m/s or rad/s; N or N·m). Absent fields keep the URDF's value.
#[derive(Clone, Copy, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointLimitsEntry {
    /// Lower position limit (not for continuous joints).
    pub lower: Option<f64>,
    /// Upper position limit (not for continuous joints).
    pub upper: Option<f64>,
    /// Velocity limit, > 0.
    pub velocity: Option<f64>,
    /// Effort limit, > 0 (informational).
    pub effort: Option<f64>,
}

impl RobotEntry {
    /// The URDF load options this entry asks for.
    pub fn load_options(&self) -> RobotLoadOptions {
        RobotLoadOptions {
            joint_limits: (self.joint_limits.iter())
                .map(|(name, e)| {
                    let o = JointLimitOverride {
                        lower: e.lower,
                        upper: e.upper,
                        velocity: e.velocity,
                        effort: e.effort,
                    };
                    (name.clone(), o)
                })
                .collect(),
            off_path_q: self.off_path_q.clone(),
        }
    }
}

/// A TOML key as a file would write it: bare if it can be, else quoted.
fn toml_key(name: &str) -> String {
    let bare = !name.is_empty()
        && (name.chars()).all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if bare {
        name.to_owned()
    } else {
        format!("{name:?}")
    }
}

/// A URDF load error as a scene error: an unusable `[robot.joint_limits]` or
/// `[robot.off_path_q]` entry names its key in the file; anything else is the URDF's.
pub(super) fn robot_error(error: UrdfLoadError) -> Result<SettingsFieldError, UrdfLoadError> {
    match error {
        UrdfLoadError::BadOption {
            file,
            table,
            joint,
            field,
            value,
            reason,
        } => {
            let mut key = format!("robot.{}.{}", table.scene_key(), toml_key(&joint));
            if let Some(f) = field {
                key = format!("{key}.{f}");
            }
            Ok(SettingsFieldError::new(
                key,
                value,
                format!("{reason} ({file})"),
            ))
        }
        other => Err(other),
    }
}

/// `[tool]`: the tool as capsules in the tool frame.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToolEntry {
    /// The capsules (`[[tool.capsules]]`).
    pub capsules: Vec<CapsuleEntry>,
}

/// One capsule: axis from `a` to `b` (tool frame, file unit) and a radius.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CapsuleEntry {
    /// Name, for reports.
    pub name: String,
    /// Axis start, tool frame.
    pub a: [f64; 3],
    /// Axis end, tool frame.
    pub b: [f64; 3],
    /// Radius.
    pub radius: f64,
}

/// `[[anatomy]]`: one mesh.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnatomyEntry {
    /// Name, for reports.
    pub name: String,
    /// Mesh file (STL, OBJ or PLY), relative to the scene file; its coordinates are in
    /// the CT frame (or in the frame `transform` places in the CT frame).
    pub file: PathBuf,
    /// Safety margin: the clearance the shaft must keep from this structure.
    pub margin: f64,
    /// A critical structure (nerve, artery) rather than the cavity wall.
    #[serde(default)]
    pub critical: bool,
    /// Optional placement of the mesh file's frame in the CT frame.
    #[serde(default)]
    pub transform: Option<TransformEntry>,
}

/// A rigid transform: rotation as roll-pitch-yaw (degrees, URDF convention) or as a
/// row-major 3x3 matrix, and a translation (file unit).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransformEntry {
    /// Roll, pitch, yaw in degrees (`R = Rz(yaw) Ry(pitch) Rx(roll)`).
    #[serde(default)]
    pub rpy_deg: Option<[f64; 3]>,
    /// Row-major rotation matrix (must be orthonormal with determinant +1).
    #[serde(default)]
    pub rotation: Option<[[f64; 3]; 3]>,
    /// Translation, file unit.
    pub translation: [f64; 3],
}

/// Largest accepted `|R^T R - I|` (Frobenius) of a rotation given as a matrix.
pub const ROTATION_ORTHONORMAL_TOLERANCE: f64 = 1e-6;

impl TransformEntry {
    /// The transform in SI (translation scaled by `unit` metres per file unit). `key`
    /// is where the transform sits in the file (`registration.transform`,
    /// `anatomy[2].transform`); errors name `key.translation[i]`, `key.rpy_deg[i]` or
    /// `key.rotation`, and tell a matrix that is not orthonormal from a reflection
    /// (orthonormal with determinant -1).
    pub fn to_pose(&self, unit: f64, key: &str) -> Result<Pose, SettingsFieldError> {
        let finite = |name: &str, v: &[f64; 3]| match v.iter().position(|x| !x.is_finite()) {
            Some(i) => Err(SettingsFieldError::new(
                format!("{key}.{name}[{i}]"),
                v[i],
                "must be finite",
            )),
            None => Ok(()),
        };
        finite("translation", &self.translation)?;
        let t = Vector3::from(self.translation) * unit;
        match (&self.rpy_deg, &self.rotation) {
            (Some(rpy), None) => {
                finite("rpy_deg", rpy)?;
                Ok(pose_from_rpy(
                    [
                        rpy[0].to_radians(),
                        rpy[1].to_radians(),
                        rpy[2].to_radians(),
                    ],
                    t,
                ))
            }
            (None, Some(r)) => {
                let rot = rotation(r, &format!("{key}.rotation"))?;
                Ok(Pose::from_parts(t.into(), rot.into()))
            }
            _ => Err(SettingsFieldError::without_value(
                key,
                "give exactly one of `rpy_deg` or `rotation`",
            )),
        }
    }
}

/// A row-major rotation matrix from the file, checked: finite, orthonormal within
/// [`ROTATION_ORTHONORMAL_TOLERANCE`], determinant +1 (not a reflection).
fn rotation(
    r: &[[f64; 3]; 3],
    field: &str,
) -> Result<nalgebra::Rotation3<f64>, SettingsFieldError> {
    for (i, row) in r.iter().enumerate() {
        if let Some(j) = row.iter().position(|x| !x.is_finite()) {
            return Err(SettingsFieldError::new(
                format!("{field}[{i}][{j}]"),
                row[j],
                "must be finite",
            ));
        }
    }
    let m = nalgebra::Matrix3::from_fn(|i, j| r[i][j]);
    let err = (m.transpose() * m - nalgebra::Matrix3::identity()).norm();
    let det = m.determinant();
    if err >= ROTATION_ORTHONORMAL_TOLERANCE {
        return Err(SettingsFieldError::without_value(
            field,
            format!(
                "not orthonormal: |R^T R - I| = {err:.3e} (must be < {ROTATION_ORTHONORMAL_TOLERANCE:e}; determinant {det:.6}); the rows must be unit length and perpendicular (are they written with enough digits?)"
            ),
        ));
    }
    if det < 0.0 {
        return Err(SettingsFieldError::without_value(
            field,
            format!(
                "a reflection, not a rotation: orthonormal but with determinant {det:.6} (must be +1); one axis is mirrored, as when a frame is converted between left- and right-handed conventions"
            ),
        ));
    }
    Ok(nalgebra::Rotation3::from_matrix(&m))
}

/// `[registration]`: exactly one of a transform or fiducial pairs.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegistrationEntry {
    /// `T_robot_ct` given directly.
    #[serde(default)]
    pub transform: Option<TransformEntry>,
    /// Fiducial pairs; `T_robot_ct` is their least-squares rigid fit.
    #[serde(default)]
    pub fiducials: Option<FiducialsEntry>,
}

/// Fiducial positions measured in both frames.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FiducialsEntry {
    /// Positions in the CT frame (file unit).
    pub ct: Vec<[f64; 3]>,
    /// The same fiducials as the robot measured them (file unit).
    pub robot: Vec<[f64; 3]>,
    /// Fiducial localisation error, RMS (file unit), for the expected TRE.
    #[serde(default)]
    pub fle_rms: Option<f64>,
}

/// `[path]`: sample points (inline or a CSV file with header `x,y,z`-like), CT frame.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PathEntry {
    /// Inline sample points.
    #[serde(default)]
    pub points: Option<Vec<[f64; 3]>>,
    /// A CSV file of sample points (one header line, then `x,y,z` per line).
    #[serde(default)]
    pub file: Option<PathBuf>,
    /// The entry point (the nostril) the shaft passes through, CT frame.
    #[serde(default)]
    pub entry: Option<[f64; 3]>,
    /// Path-tracker settings.
    #[serde(default)]
    pub tracker: TrackerEntry,
}

/// A settings key as the file writes it: the key, the value (if the file gives one;
/// unset keys take their defaults) and the value's unit.
#[derive(Clone, Debug, PartialEq)]
pub struct WrittenValue {
    /// The key as written in the file (`pairs.sub_segment_length`).
    pub key: String,
    /// The value as written, in the file's unit; `None` when the file leaves it unset.
    pub value: Option<f64>,
    /// The unit of `value` (`"mm"`, `"mm/s"`; empty when unitless).
    pub unit: String,
}

impl WrittenValue {
    fn new(key: impl Into<String>, value: Option<f64>, unit: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            value,
            unit: unit.into(),
        }
    }
}

/// `[pairs]`: pair-search settings in the file unit.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PairsEntry {
    /// Length of the sub-segments each capsule axis is cut into. Default 5 mm.
    pub sub_segment_length: Option<f64>,
    /// Pairs are reported when clearance <= margin + this. Default 3 mm.
    pub search_distance: Option<f64>,
    /// At most this many pairs per cycle (the least slack are kept). Default 32.
    pub max_pairs: Option<usize>,
    /// Certified distance tolerance of the pairs (file unit; see
    /// [`PairSearchSettings::tolerance_m`]). Default
    /// [`crate::geometry::DEFAULT_TOLERANCE_M`] (m).
    pub tolerance: Option<f64>,
    /// See [`PairSearchSettings::relative_tolerance`] (unitless). Default
    /// [`crate::geometry::DEFAULT_RELATIVE_TOLERANCE`].
    pub relative_tolerance: Option<f64>,
}

impl PairsEntry {
    /// The key (as written in the file), the value as written and its unit of the
    /// [`PairSearchSettings`] field `rust_field` (as named by
    /// [`PairSearchSettings::validate`]).
    pub fn written(&self, rust_field: &str, unit: LengthUnit) -> WrittenValue {
        let length = |key: &'static str, v: Option<f64>| WrittenValue::new(key, v, unit.symbol());
        match rust_field {
            "sub_segment_length_m" => length("pairs.sub_segment_length", self.sub_segment_length),
            "search_distance_m" => length("pairs.search_distance", self.search_distance),
            "tolerance_m" => length("pairs.tolerance", self.tolerance),
            "max_pairs" => {
                WrittenValue::new("pairs.max_pairs", self.max_pairs.map(|v| v as f64), "")
            }
            "relative_tolerance" => {
                WrittenValue::new("pairs.relative_tolerance", self.relative_tolerance, "")
            }
            other => WrittenValue::new(format!("pairs.{other}"), None, ""),
        }
    }

    /// SI settings; unset fields take [`PairSearchSettings::default`].
    pub fn to_settings(&self, unit: f64) -> PairSearchSettings {
        let mut s = PairSearchSettings::default();
        if let Some(v) = self.sub_segment_length {
            s.sub_segment_length_m = v * unit;
        }
        if let Some(v) = self.search_distance {
            s.search_distance_m = v * unit;
        }
        if let Some(v) = self.max_pairs {
            s.max_pairs = v;
        }
        if let Some(v) = self.tolerance {
            s.tolerance_m = v * unit;
        }
        if let Some(v) = self.relative_tolerance {
            s.relative_tolerance = v;
        }
        s
    }
}

/// `[controller]`: controller settings; lengths in the file unit.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerEntry {
    /// See [`ControllerSettings::rate_hz`].
    pub rate_hz: Option<f64>,
    /// See [`ControllerSettings::admittance_gain`]; file unit per second per newton.
    pub admittance_gain: Option<f64>,
    /// See [`ControllerSettings::teleop_gain`]; file unit per second.
    pub teleop_gain: Option<f64>,
    /// See [`ControllerSettings::k_d`].
    pub k_d: Option<f64>,
    /// See [`ControllerSettings::k_r`].
    pub k_r: Option<f64>,
    /// See [`ControllerSettings::tip_direction_eps`].
    pub tip_direction_eps: Option<f64>,
    /// See [`ControllerSettings::boundary_eps`]; file unit.
    pub boundary_eps: Option<f64>,
    /// See [`ControllerSettings::w_tip`].
    pub w_tip: Option<f64>,
    /// See [`ControllerSettings::w_boundary`].
    pub w_boundary: Option<f64>,
    /// See [`ControllerSettings::w_joints`].
    pub w_joints: Option<f64>,
    /// See [`ControllerSettings::w_tip_angular`]; file unit per radian.
    pub w_tip_angular: Option<f64>,
    /// See [`ControllerSettings::w_slack`]; per file unit.
    pub w_slack: Option<f64>,
    /// See [`ControllerSettings::slack_linear_penalty`].
    pub slack_linear_penalty: Option<f64>,
    /// See [`ControllerSettings::recovery_speed`]; file unit per second.
    pub recovery_speed: Option<f64>,
    /// See [`ControllerSettings::max_force`]; newtons.
    pub max_force: Option<f64>,
    /// See [`ControllerSettings::linearisation_tolerance`]; file unit.
    pub linearisation_tolerance: Option<f64>,
    /// See [`ControllerSettings::fault_limit`].
    pub fault_limit: Option<u32>,
}

impl ControllerEntry {
    /// The value as written and its unit of the key `key` (`controller.k_d`, as named
    /// by [`ControllerSettings::validate`]).
    pub fn written(&self, key: &str, unit: LengthUnit) -> WrittenValue {
        let u = unit.symbol();
        let (v, label) = match key.strip_prefix("controller.").unwrap_or(key) {
            "rate_hz" => (self.rate_hz, "Hz".to_owned()),
            "admittance_gain" => (self.admittance_gain, format!("{u}/s per N")),
            "teleop_gain" => (self.teleop_gain, format!("{u}/s")),
            "k_d" => (self.k_d, String::new()),
            "k_r" => (self.k_r, String::new()),
            "tip_direction_eps" => (self.tip_direction_eps, String::new()),
            "boundary_eps" => (self.boundary_eps, u.to_owned()),
            "w_tip" => (self.w_tip, String::new()),
            "w_boundary" => (self.w_boundary, String::new()),
            "w_joints" => (self.w_joints, String::new()),
            "w_tip_angular" => (self.w_tip_angular, format!("{u}/rad")),
            "w_slack" => (self.w_slack, format!("per {u}")),
            "slack_linear_penalty" => (self.slack_linear_penalty, String::new()),
            "recovery_speed" => (self.recovery_speed, format!("{u}/s")),
            "max_force" => (self.max_force, "N".to_owned()),
            "linearisation_tolerance" => (self.linearisation_tolerance, u.to_owned()),
            "fault_limit" => (self.fault_limit.map(f64::from), String::new()),
            _ => (None, String::new()),
        };
        WrittenValue::new(key.to_owned(), v, label)
    }

    /// SI settings; unset fields take [`ControllerSettings::default`].
    pub fn to_settings(&self, unit: f64) -> ControllerSettings {
        let mut s = ControllerSettings::default();
        let set = |dst: &mut f64, v: Option<f64>, scale: f64| {
            if let Some(v) = v {
                *dst = v * scale;
            }
        };
        set(&mut s.rate_hz, self.rate_hz, 1.0);
        set(&mut s.admittance_gain, self.admittance_gain, unit);
        set(&mut s.teleop_gain, self.teleop_gain, unit);
        set(&mut s.k_d, self.k_d, 1.0);
        set(&mut s.k_r, self.k_r, 1.0);
        set(&mut s.tip_direction_eps, self.tip_direction_eps, 1.0);
        set(&mut s.boundary_eps, self.boundary_eps, unit);
        set(&mut s.w_tip, self.w_tip, 1.0);
        set(&mut s.w_boundary, self.w_boundary, 1.0);
        set(&mut s.w_joints, self.w_joints, 1.0);
        set(&mut s.w_tip_angular, self.w_tip_angular, unit);
        set(&mut s.w_slack, self.w_slack, 1.0 / unit);
        set(&mut s.slack_linear_penalty, self.slack_linear_penalty, 1.0);
        set(&mut s.recovery_speed, self.recovery_speed, unit);
        set(&mut s.max_force, self.max_force, 1.0);
        set(
            &mut s.linearisation_tolerance,
            self.linearisation_tolerance,
            unit,
        );
        if let Some(v) = self.fault_limit {
            s.fault_limit = v;
        }
        s
    }
}

/// A point from the file, scaled to metres; `field` names it in the error.
pub(super) fn point(
    v: &[f64; 3],
    unit: f64,
    field: &str,
) -> Result<Point3<f64>, SettingsFieldError> {
    if let Some(bad) = v.iter().find(|x| !x.is_finite()) {
        return Err(SettingsFieldError::new(field, *bad, "must be finite"));
    }
    Ok(Point3::new(v[0], v[1], v[2]) * unit)
}

/// A list of points, scaled to metres.
pub(super) fn points(
    v: &[[f64; 3]],
    unit: f64,
    field: &str,
) -> Result<Vec<Point3<f64>>, SettingsFieldError> {
    v.iter()
        .enumerate()
        .map(|(i, p)| point(p, unit, &format!("{field}[{i}]")))
        .collect()
}

/// The home configuration as a joint vector, checked against the robot's limits.
pub(super) fn joint_vector(
    v: &[f64],
    robot: &RobotModel,
) -> Result<JointVector, SettingsFieldError> {
    let n = robot.dof();
    let mut q = JointVector::zeros();
    if v.len() != n || n > MAX_DOF {
        let names: Vec<&str> = robot.joints().iter().map(|j| j.name.as_str()).collect();
        let found = if v.is_empty() {
            "is missing or empty".to_owned()
        } else {
            format!("has {} values", v.len())
        };
        return Err(SettingsFieldError::without_value(
            "robot.home_q",
            format!(
                "{found}; the chain has {n} independent joints ({}): give exactly one value per joint, in URDF units (m, rad)",
                names.join(", ")
            ),
        ));
    }
    for (i, &x) in v.iter().enumerate() {
        let (lo, hi) = (robot.lower_limits()[i], robot.upper_limits()[i]);
        if !x.is_finite() || x < lo || x > hi {
            return Err(SettingsFieldError::new(
                format!("robot.home_q[{i}] ({})", robot.joints()[i].name),
                x,
                format!("must be finite and within the joint limits [{lo}, {hi}]"),
            ));
        }
        q[i] = x;
    }
    Ok(q)
}

/// The points of a CSV path file (metres) and the 1-based line of each.
pub(super) type CsvPoints = (Vec<Point3<f64>>, Vec<usize>);

/// Reads a CSV of points (one header line, then three numbers per line, comma
/// separated; blank lines and lines starting with `#` are skipped), scaled to metres,
/// with the line of each point. The error is `(line, reason)` with a 1-based line
/// number.
pub(super) fn read_points_csv(path: &Path, unit: f64) -> Result<CsvPoints, (usize, String)> {
    let text = std::fs::read_to_string(path).map_err(|e| (0, e.to_string()))?;
    let mut out = Vec::new();
    let mut lines = Vec::new();
    let mut header_seen = false;
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        if !header_seen {
            header_seen = true;
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != 3 {
            return Err((
                i + 1,
                format!("expected 3 comma-separated values, found {}", fields.len()),
            ));
        }
        let mut p = [0.0; 3];
        for (k, f) in fields.iter().enumerate() {
            let v: f64 = f
                .parse()
                .map_err(|_| (i + 1, format!("column {}: `{f}` is not a number", k + 1)))?;
            if !v.is_finite() {
                return Err((i + 1, format!("column {}: value {v} is not finite", k + 1)));
            }
            p[k] = v * unit;
        }
        out.push(Point3::from(p));
        lines.push(i + 1);
    }
    if out.is_empty() {
        return Err((0, "no points".to_owned()));
    }
    Ok((out, lines))
}

/// `[path.tracker]`: path-tracker settings; lengths in the file unit.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerEntry {
    /// See [`PathTrackerSettings::window_m`]; file unit.
    pub window: Option<f64>,
    /// See [`PathTrackerSettings::relock_distance_m`]; file unit.
    pub relock_distance: Option<f64>,
    /// See [`PathTrackerSettings::window_samples`].
    pub window_samples: Option<usize>,
    /// See [`PathTrackerSettings::max_window_shifts`].
    pub max_window_shifts: Option<usize>,
}

impl TrackerEntry {
    /// The key (as written in the file), the value as written and its unit of the
    /// [`PathTrackerSettings`] field `rust_field` (as named by
    /// [`PathTrackerSettings::validate`]).
    pub fn written(&self, rust_field: &str, unit: LengthUnit) -> WrittenValue {
        let u = unit.symbol();
        match rust_field {
            "window_m" => WrittenValue::new("path.tracker.window", self.window, u),
            "relock_distance_m" => {
                WrittenValue::new("path.tracker.relock_distance", self.relock_distance, u)
            }
            "window_samples" => WrittenValue::new(
                "path.tracker.window_samples",
                self.window_samples.map(|v| v as f64),
                "",
            ),
            "max_window_shifts" => WrittenValue::new(
                "path.tracker.max_window_shifts",
                self.max_window_shifts.map(|v| v as f64),
                "",
            ),
            other => WrittenValue::new(format!("path.tracker.{other}"), None, ""),
        }
    }

    /// SI settings; unset fields take [`PathTrackerSettings::default`].
    pub fn to_settings(&self, unit: f64) -> PathTrackerSettings {
        let mut s = PathTrackerSettings::default();
        if let Some(v) = self.window {
            s.window_m = v * unit;
        }
        if let Some(v) = self.relock_distance {
            s.relock_distance_m = v * unit;
        }
        if let Some(v) = self.window_samples {
            s.window_samples = v;
        }
        if let Some(v) = self.max_window_shifts {
            s.max_window_shifts = v;
        }
        s
    }
}
