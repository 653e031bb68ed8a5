//! The phases of [`super::Scene::from_file`] after the robot: tool, registration, path
//! points, anatomy, placement, the path's spline and settings. Each converts its part of the file to SI in
//! the robot frame, checks it (see [`super::checks`] and the path checks) and appends
//! its warnings.

use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Point3;

use super::checks::{self, BASE_TO_ANATOMY, MARGIN, PATH_LENGTH, TOOL_RADIUS};
use super::file::{
    self, AnatomyEntry, LengthUnit, PathEntry, RegistrationEntry, SceneFile, ToolEntry,
};
use super::path_checks::{self, ClosePathPoints, PATH_DEVIATION_FRACTION};
use super::warning::{SceneWarning, SceneWarningKind, num, with_unit};
use super::{AnatomyLoadInfo, ControllerSettings, SceneLoadError, SettingsFieldError};
use crate::Pose;
use crate::geometry::{
    AnatomyMesh, PairSearchSettings, PairSearchSetupError, PairSearchWorkspace, ToolCapsule,
};
use crate::mesh_io;
use crate::path::{BSplinePath, PathTrackerSettings};
use crate::registration::{self, RigidRegistration};

/// What every phase needs: the scene file (for errors), its folder (for relative
/// paths) and its unit.
pub(super) struct Loader {
    pub scene: PathBuf,
    pub dir: PathBuf,
    pub unit: LengthUnit,
}

/// The registration phase's result.
pub(super) struct Placement {
    pub t_robot_ct: Pose,
    pub registration: Option<RigidRegistration>,
    pub fiducials_ct: Vec<Point3<f64>>,
    pub fle_rms_m: Option<f64>,
}

/// The path phase's result.
pub(super) struct LoadedPath {
    pub path: BSplinePath,
    pub points_ct: Vec<Point3<f64>>,
    pub entry_robot: Option<Point3<f64>>,
    pub check_time: std::time::Duration,
}

/// The path's points as read and checked, before the spline (which needs the anatomy
/// for its checks).
pub(super) struct PathPoints {
    points_ct: Vec<Point3<f64>>,
    keys: PointKeys,
}

/// How the file names path point `i`: `path.points[i]` or `path.file line L`.
enum PointKeys {
    Inline,
    File(Vec<usize>),
}

impl PointKeys {
    fn key(&self, i: usize) -> String {
        match self {
            Self::Inline => format!("path.points[{i}]"),
            Self::File(lines) => format!("path.file line {}", lines[i]),
        }
    }
    fn list(&self) -> &'static str {
        match self {
            Self::Inline => "path.points",
            Self::File(_) => "path.file",
        }
    }
}

impl Loader {
    pub fn new(source: &Path, unit: LengthUnit) -> Self {
        Self {
            scene: source.to_owned(),
            dir: source.parent().unwrap_or(Path::new(".")).to_owned(),
            unit,
        }
    }

    /// Metres per file unit.
    fn m(&self) -> f64 {
        self.unit.to_metres()
    }

    pub fn field_err(&self, error: SettingsFieldError) -> SceneLoadError {
        SceneLoadError::Field {
            path: self.scene.clone(),
            error,
        }
    }

    /// `rel` resolved against the scene's folder; `MissingData` naming `field` if absent.
    pub fn resolve(&self, field: &str, rel: &Path) -> Result<PathBuf, SceneLoadError> {
        let p = self.dir.join(rel);
        if p.exists() {
            Ok(p)
        } else {
            Err(SceneLoadError::MissingData {
                scene: self.scene.clone(),
                field: field.to_owned(),
                path: p,
            })
        }
    }

    /// `[tool]`: the capsules (tool frame, m) and their names.
    pub fn tool(
        &self,
        entry: &ToolEntry,
        warnings: &mut Vec<SceneWarning>,
    ) -> Result<(Vec<ToolCapsule>, Vec<String>), SceneLoadError> {
        if entry.capsules.is_empty() {
            return Err(self.field_err(SettingsFieldError::without_value(
                "tool.capsules",
                "at least one capsule is required",
            )));
        }
        checks::unique_names(
            "tool.capsules",
            entry.capsules.iter().map(|c| c.name.as_str()),
        )
        .map_err(|e| self.field_err(e))?;
        let mut tool = Vec::with_capacity(entry.capsules.len());
        for (i, c) in entry.capsules.iter().enumerate() {
            let key = |k: &str| format!("tool.capsules[{i}].{k}");
            let a = file::point(&c.a, self.m(), &key("a")).map_err(|e| self.field_err(e))?;
            let b = file::point(&c.b, self.m(), &key("b")).map_err(|e| self.field_err(e))?;
            if !(c.radius.is_finite() && c.radius > 0.0) {
                return Err(self.field_err(
                    SettingsFieldError::new(key("radius"), c.radius, "must be finite and > 0")
                        .with_unit(self.unit.symbol()),
                ));
            }
            warnings.extend(
                TOOL_RADIUS
                    .check(&key("radius"), c.radius, self.unit)
                    .map_err(|e| self.field_err(e))?,
            );
            if (b - a).norm() <= 0.0 {
                return Err(self.field_err(SettingsFieldError::without_value(
                    key("b"),
                    "equals `a`: the capsule axis has zero length",
                )));
            }
            tool.push(ToolCapsule {
                a_tool: a,
                b_tool: b,
                radius_m: c.radius * self.m(),
            });
        }
        Ok((
            tool,
            entry.capsules.iter().map(|c| c.name.clone()).collect(),
        ))
    }

    /// `[registration]`: `T_robot_ct` from a transform or from fiducial pairs.
    pub fn registration(&self, entry: &RegistrationEntry) -> Result<Placement, SceneLoadError> {
        let fe = |e| self.field_err(e);
        match (&entry.transform, &entry.fiducials) {
            (Some(t), None) => Ok(Placement {
                t_robot_ct: t.to_pose(self.m(), "registration.transform").map_err(fe)?,
                registration: None,
                fiducials_ct: Vec::new(),
                fle_rms_m: None,
            }),
            (None, Some(f)) => {
                let ct = file::points(&f.ct, self.m(), "registration.fiducials.ct").map_err(fe)?;
                let rob =
                    file::points(&f.robot, self.m(), "registration.fiducials.robot").map_err(fe)?;
                let reg = registration::register_rigid(&ct, &rob).map_err(|source| {
                    SceneLoadError::Registration {
                        scene: self.scene.clone(),
                        source: Box::new(source),
                    }
                })?;
                let fle_rms_m = match f.fle_rms {
                    Some(fle) if !(fle.is_finite() && fle >= 0.0) => {
                        return Err(fe(SettingsFieldError::new(
                            "registration.fiducials.fle_rms",
                            fle,
                            "must be finite and >= 0",
                        )
                        .with_unit(self.unit.symbol())));
                    }
                    Some(fle) => Some(fle * self.m()),
                    None => None,
                };
                Ok(Placement {
                    t_robot_ct: reg.t_to_from,
                    registration: Some(reg),
                    fiducials_ct: ct,
                    fle_rms_m,
                })
            }
            _ => Err(fe(SettingsFieldError::without_value(
                "registration",
                "give exactly one of `transform` or `fiducials`",
            ))),
        }
    }

    /// `[[anatomy]]`: each mesh read, placed in the robot frame and given its BVH.
    pub fn anatomy(
        &self,
        entries: &[AnatomyEntry],
        t_robot_ct: &Pose,
        warnings: &mut Vec<SceneWarning>,
    ) -> Result<(Vec<AnatomyMesh>, Vec<AnatomyLoadInfo>), SceneLoadError> {
        if entries.is_empty() {
            return Err(self.field_err(SettingsFieldError::without_value(
                "anatomy",
                "at least one anatomy mesh is required",
            )));
        }
        checks::unique_names("anatomy", entries.iter().map(|a| a.name.as_str()))
            .map_err(|e| self.field_err(e))?;
        let mut anatomy = Vec::with_capacity(entries.len());
        let mut info = Vec::with_capacity(entries.len());
        for (i, a) in entries.iter().enumerate() {
            let (mesh, load_info) = self.one_mesh(i, a, t_robot_ct, warnings)?;
            anatomy.push(mesh);
            info.push(load_info);
        }
        Ok((anatomy, info))
    }

    fn one_mesh(
        &self,
        i: usize,
        a: &AnatomyEntry,
        t_robot_ct: &Pose,
        warnings: &mut Vec<SceneWarning>,
    ) -> Result<(AnatomyMesh, AnatomyLoadInfo), SceneLoadError> {
        let mesh_path = self.resolve(&format!("anatomy[{i}].file"), &a.file)?;
        let margin_key = format!("anatomy[{i}].margin");
        if !(a.margin.is_finite() && a.margin >= 0.0) {
            return Err(self.field_err(
                SettingsFieldError::new(margin_key, a.margin, "must be finite and >= 0")
                    .with_unit(self.unit.symbol()),
            ));
        }
        warnings.extend(
            MARGIN
                .check(&margin_key, a.margin, self.unit)
                .map_err(|e| self.field_err(e))?,
        );
        let t0 = Instant::now();
        let raw = mesh_io::load_mesh(&mesh_path).map_err(|source| SceneLoadError::MeshLoad {
            scene: self.scene.clone(),
            name: a.name.clone(),
            source: Box::new(source),
        })?;
        let read_time = t0.elapsed();
        // The mesh file may carry its own placement in the CT frame (for example
        // TRIDENT meshes moved into another frame); compose it with the registration.
        let t_ct_file = match &a.transform {
            Some(t) => t
                .to_pose(self.m(), &format!("anatomy[{i}].transform"))
                .map_err(|e| self.field_err(e))?,
            None => Pose::identity(),
        };
        let t1 = Instant::now();
        let mesh = AnatomyMesh::from_raw(
            &a.name,
            &mesh_path.display().to_string(),
            &raw,
            self.m(),
            &(t_robot_ct * t_ct_file),
            a.margin * self.m(),
        )
        .map_err(|source| SceneLoadError::MeshBuild {
            scene: self.scene.clone(),
            name: a.name.clone(),
            source: Box::new(source),
        })?;
        let info = AnatomyLoadInfo {
            file: mesh_path,
            critical: a.critical,
            read_time,
            build_time: t1.elapsed(),
        };
        Ok((mesh, info))
    }

    /// The robot base (robot-frame origin) against the anatomy: [`BASE_TO_ANATOMY`].
    pub fn base_to_anatomy(
        &self,
        anatomy: &[AnatomyMesh],
        warnings: &mut Vec<SceneWarning>,
    ) -> Result<(), SceneLoadError> {
        let nearest = anatomy
            .iter()
            .filter_map(|m| {
                m.closest_to_point(&Point3::origin(), f64::INFINITY)
                    .map(|c| (c.distance_m, m.name()))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0));
        let Some((d, name)) = nearest else {
            return Ok(());
        };
        let found = BASE_TO_ANATOMY
            .check("registration", d / self.m(), self.unit)
            .map_err(|mut e| {
                e.reason = format!(
                    "the robot base (robot-frame origin) is this far from the nearest anatomy (`{name}`) as placed by the registration: {}",
                    e.reason
                );
                self.field_err(e)
            })?;
        warnings.extend(found.map(|mut w| {
            w.message = format!(
                "the robot base (robot-frame origin) is this far from the nearest anatomy (`{name}`): {}",
                w.message
            );
            w
        }));
        Ok(())
    }

    /// `[path]` points (CT frame): read, the polyline's length checked against
    /// [`PATH_LENGTH`], no two too close. Runs before the meshes are read, so that
    /// these mistakes are reported at once.
    pub fn path_points(
        &self,
        entry: &PathEntry,
        warnings: &mut Vec<SceneWarning>,
    ) -> Result<PathPoints, SceneLoadError> {
        let (points_ct, keys) = self.read_path_points(entry)?;
        let polyline_m: f64 = points_ct.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
        warnings.extend(
            PATH_LENGTH
                .check(keys.list(), polyline_m / self.m(), self.unit)
                .map_err(|mut e| {
                    e.reason = format!("the polyline of the points: {}", e.reason);
                    self.field_err(e)
                })?,
        );
        if let Some(t) = path_checks::closest_pair_too_close(&points_ct) {
            return Err(self.too_close(&keys, t));
        }
        Ok(PathPoints { points_ct, keys })
    }

    /// `[path]`: the spline (robot frame) through the checked points and its checks
    /// against the polyline and the anatomy; the entry point.
    pub fn path(
        &self,
        entry: &PathEntry,
        points: PathPoints,
        t_robot_ct: &Pose,
        tool: &[ToolCapsule],
        anatomy: &[AnatomyMesh],
        warnings: &mut Vec<SceneWarning>,
    ) -> Result<LoadedPath, SceneLoadError> {
        let PathPoints { points_ct, keys } = points;
        let robot: Vec<Point3<f64>> = points_ct.iter().map(|p| t_robot_ct * p).collect();
        let path = BSplinePath::interpolate(&robot).map_err(|source| SceneLoadError::Path {
            scene: self.scene.clone(),
            source: Box::new(source),
        })?;
        let t0 = Instant::now();
        if let Some(d) = path_checks::polyline_deviation(&path, &robot) {
            warnings.push(self.deviation_warning(&keys, d));
        }
        let tip = path_checks::tip_radius_m(tool);
        for near in path_checks::near_anatomy(&path, anatomy, tip) {
            warnings.push(self.near_anatomy_warning(&keys, &anatomy[near.mesh], tip, near));
        }
        let check_time = t0.elapsed();
        let entry_robot = match &entry.entry {
            Some(e) => Some(
                t_robot_ct
                    * file::point(e, self.m(), "path.entry").map_err(|e| self.field_err(e))?,
            ),
            None => None,
        };
        Ok(LoadedPath {
            path,
            points_ct,
            entry_robot,
            check_time,
        })
    }

    fn read_path_points(
        &self,
        entry: &PathEntry,
    ) -> Result<(Vec<Point3<f64>>, PointKeys), SceneLoadError> {
        match (&entry.points, &entry.file) {
            (Some(points), None) => Ok((
                file::points(points, self.m(), "path.points").map_err(|e| self.field_err(e))?,
                PointKeys::Inline,
            )),
            (None, Some(rel)) => {
                let p = self.resolve("path.file", rel)?;
                let (points, lines) =
                    file::read_points_csv(&p, self.m()).map_err(|(line, reason)| {
                        SceneLoadError::PathFile {
                            scene: self.scene.clone(),
                            path: p.clone(),
                            line,
                            reason,
                        }
                    })?;
                Ok((points, PointKeys::File(lines)))
            }
            _ => Err(self.field_err(SettingsFieldError::without_value(
                "path",
                "give exactly one of `points` or `file`",
            ))),
        }
    }

    fn too_close(&self, keys: &PointKeys, t: path_checks::TooClose) -> SceneLoadError {
        let f = |v: f64| v / self.m();
        SceneLoadError::PathPointsTooClose {
            scene: self.scene.clone(),
            points: Box::new(ClosePathPoints {
                first: t.first,
                second: t.second,
                first_key: keys.key(t.first),
                second_key: keys.key(t.second),
                distance: f(t.distance_m),
                limit: f(t.limit_m),
                mean_spacing: f(t.mean_spacing_m),
                others: t.others,
                unit: self.unit.symbol(),
            }),
        }
    }

    fn deviation_warning(&self, keys: &PointKeys, d: path_checks::Deviation) -> SceneWarning {
        let u = self.unit.symbol();
        let f = |v: f64| with_unit(v / self.m(), u);
        let others = if d.others > 0 {
            format!(" ({} other segments too)", d.others)
        } else {
            String::new()
        };
        SceneWarning::new(
            SceneWarningKind::PathOffPolyline,
            keys.key(d.segment),
            Some(d.deviation_m / self.m()),
            u,
            format!(
                "the spline strays {} from the straight segment to `{}` ({} long), more than {} of its length{others}: the path the tool follows is not the one the points draw; space the points more evenly (sampled every {})",
                f(d.deviation_m),
                keys.key(d.segment + 1),
                f(d.chord_m),
                num(PATH_DEVIATION_FRACTION),
                f(d.step_m),
            ),
        )
    }

    fn near_anatomy_warning(
        &self,
        keys: &PointKeys,
        mesh: &AnatomyMesh,
        tip_radius_m: f64,
        n: path_checks::NearAnatomy,
    ) -> SceneWarning {
        let u = self.unit.symbol();
        let f = |v: f64| with_unit(v / self.m(), u);
        SceneWarning::new(
            SceneWarningKind::PathNearAnatomy,
            keys.key(n.segment),
            Some(n.distance_m / self.m()),
            u,
            format!(
                "the spline from here to `{}` passes {} from `{}` ({} along the path; about {} of the path within {}), less than its margin {} plus the tip radius {}: the tip cannot follow the path there without entering the margin (sampled every {})",
                keys.key(n.segment + 1),
                f(n.distance_m),
                mesh.name(),
                f(n.arc_length_m),
                f(n.length_below_m),
                f(n.required_m + 0.5 * n.step_m),
                f(mesh.margin_m()),
                f(tip_radius_m),
                f(n.step_m),
            ),
        )
    }

    /// `[pairs]`, `[path.tracker]`, `[controller]`: SI settings, each error naming the
    /// key and the value as written.
    pub fn settings(
        &self,
        file: &SceneFile,
        tool: &[ToolCapsule],
        anatomy: &[AnatomyMesh],
    ) -> Result<(PairSearchSettings, PathTrackerSettings, ControllerSettings), SceneLoadError> {
        let pairs = file.pairs.to_settings(self.m());
        if let Err(PairSearchSetupError::InvalidSetting { field, reason }) = pairs.validate() {
            let w = file.pairs.written(field, self.unit);
            return Err(self.written_err(w, reason, is_length(field)));
        }
        // Building a workspace validates the settings and the capsules together.
        if let Err(e) = PairSearchWorkspace::new(&pairs, tool, anatomy) {
            let field = match &e {
                PairSearchSetupError::InvalidCapsule { capsule, .. } => {
                    format!("tool.capsules[{capsule}]")
                }
                _ => "pairs".to_owned(),
            };
            return Err(self.field_err(SettingsFieldError::without_value(field, e.to_string())));
        }
        let tracker = file.path.tracker.to_settings(self.m());
        if let Err(e) = tracker.validate() {
            let w = file.path.tracker.written(e.field, self.unit);
            // The requirement's own "(metres)" is replaced by the value in metres.
            let requirement = e.requirement.trim_end_matches(" (metres)");
            return Err(self.written_err(w, requirement, is_length(e.field)));
        }
        let controller = file.controller.to_settings(self.m());
        if let Err(e) = controller.validate() {
            let w = file.controller.written(&e.field, self.unit);
            return Err(self.written_err(w, &e.reason, false));
        }
        Ok((pairs, tracker, controller))
    }

    /// An error for a settings key: the value as written, and for a length whose check
    /// is in metres, the value in metres.
    fn written_err(&self, w: file::WrittenValue, reason: &str, length: bool) -> SceneLoadError {
        let reason = match (w.value, length && self.unit != LengthUnit::Metre) {
            (Some(v), true) => format!("{reason} (checked in metres: {} m)", num(v * self.m())),
            _ => reason.to_owned(),
        };
        let error = match w.value {
            Some(v) => SettingsFieldError::new(w.key, v, reason).with_unit(w.unit),
            None => SettingsFieldError::without_value(w.key, reason),
        };
        self.field_err(error)
    }
}

/// Whether a settings field (Rust name) is a length in metres.
fn is_length(rust_field: &str) -> bool {
    rust_field.ends_with("_m")
}
