//! `Scene`: a loaded scene (robot, tool, anatomy, path, registration, settings) and
//! its geometric queries: the tool's contact pairs and its distance to every mesh.

use std::path::PathBuf;
use std::sync::Arc;

use numpy::PyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use vf_core::geometry::{ContactPair, find_pairs};
use vf_core::robot::KinematicsWorkspace;

use crate::convert::{array, joint, points_array, pose_array, typed_array};
use crate::errors::{Kind, load_error, raise};
use crate::path::Path;
use crate::registration::Registration;

/// A mesh's vertices `(V, 3)` and triangles `(T, 3)`.
type MeshArrays<'py> = (Bound<'py, PyArrayDyn<f64>>, Bound<'py, PyArrayDyn<u32>>);

/// A scene loaded from its TOML file (see `docs/scenes.md`): the robot (URDF), the
/// tool's capsules, the anatomy meshes in the robot frame, the reference path, the
/// registration and the settings. Immutable; share it freely.
#[pyclass(module = "vfixtures._native", frozen)]
pub struct Scene {
    pub(crate) inner: Arc<vf_core::scene::Scene>,
}

impl Scene {
    /// Link index of `link` (None: the tool link).
    pub(crate) fn link_index(&self, link: Option<&str>) -> PyResult<usize> {
        let robot = &self.inner.robot;
        match link {
            None => Ok(robot.tool_link()),
            Some(name) => robot.link_index(name).ok_or_else(|| {
                raise(
                    Kind::Range,
                    format!(
                        "link: `{name}` is not a posed link of robot `{}` (links: {})",
                        robot.source_name(),
                        robot.link_names().join(", ")
                    ),
                )
            }),
        }
    }

    fn mesh_index(&self, index: i64) -> PyResult<usize> {
        let n = self.inner.anatomy.len();
        usize::try_from(index)
            .ok()
            .filter(|&i| i < n)
            .ok_or_else(|| {
                raise(
                    Kind::Range,
                    format!("mesh: index {index} out of range (the scene has {n} meshes)"),
                )
            })
    }
}

#[pymethods]
impl Scene {
    /// Reads and validates a scene file and every file it names (URDF, meshes, path).
    /// The GIL is released while loading.
    ///
    /// Raises MissingFileError for a file that does not exist, SceneError for one
    /// that does not parse or validate (the message names the file and the field).
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let loaded = py.detach(|| vf_core::scene::Scene::load(&path));
        match loaded {
            Ok(s) => Ok(Self { inner: Arc::new(s) }),
            Err(e) => Err(load_error(Kind::Scene, &e, &path)),
        }
    }

    /// The scene's name.
    #[getter]
    fn name(&self) -> &str {
        &self.inner.name
    }

    /// The scene file it was loaded from.
    #[getter]
    fn source(&self) -> String {
        self.inner.source.display().to_string()
    }

    /// Number of independent joints (the length of `q`).
    #[getter]
    fn dof(&self) -> usize {
        self.inner.robot.dof()
    }

    /// Joint names, in `q` order.
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.inner
            .robot
            .joints()
            .iter()
            .map(|j| j.name.clone())
            .collect()
    }

    /// Joint kinds (`revolute`, `continuous`, `prismatic`), in `q` order.
    #[getter]
    fn joint_kinds(&self) -> Vec<&'static str> {
        use vf_core::robot::JointKind;
        self.inner
            .robot
            .joints()
            .iter()
            .map(|j| match j.kind {
                JointKind::Revolute => "revolute",
                JointKind::Continuous => "continuous",
                JointKind::Prismatic => "prismatic",
            })
            .collect()
    }

    /// Lower joint limits, `(dof,)`, rad or m.
    #[getter]
    fn lower_limits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let d = self.dof();
        array(
            py,
            self.inner.robot.lower_limits().as_slice()[..d].to_vec(),
            &[d],
        )
    }

    /// Upper joint limits, `(dof,)`, rad or m.
    #[getter]
    fn upper_limits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let d = self.dof();
        array(
            py,
            self.inner.robot.upper_limits().as_slice()[..d].to_vec(),
            &[d],
        )
    }

    /// Joint velocity limits, `(dof,)`, rad/s or m/s.
    #[getter]
    fn velocity_limits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let d = self.dof();
        array(
            py,
            self.inner.robot.velocity_limits().as_slice()[..d].to_vec(),
            &[d],
        )
    }

    /// The start configuration, `(dof,)`, rad or m.
    #[getter]
    fn home_q<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let d = self.dof();
        array(py, self.inner.home_q.as_slice()[..d].to_vec(), &[d])
    }

    /// Names of the posed links (the order of `link_poses`).
    #[getter]
    fn link_names(&self) -> Vec<String> {
        self.inner.robot.link_names().to_vec()
    }

    /// The base link's name (the robot frame).
    #[getter]
    fn base_link(&self) -> &str {
        self.inner.robot.base_link_name()
    }

    /// The tool link's name (the tool frame).
    #[getter]
    fn tool_link(&self) -> String {
        self.inner.robot.link_names()[self.inner.robot.tool_link()].clone()
    }

    /// The tool's capsules, `(n, 7)`: axis end `a` (3), axis end `b` (3), radius; tool
    /// frame, metres.
    #[getter]
    fn tool_capsules<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let mut data = Vec::new();
        for c in &self.inner.tool {
            data.extend_from_slice(&[
                c.a_tool.x, c.a_tool.y, c.a_tool.z, c.b_tool.x, c.b_tool.y, c.b_tool.z, c.radius_m,
            ]);
        }
        array(py, data, &[self.inner.tool.len(), 7])
    }

    /// The capsules' names, as in the scene file.
    #[getter]
    fn tool_names(&self) -> Vec<String> {
        self.inner.tool_names.clone()
    }

    /// The anatomy meshes' names.
    #[getter]
    fn mesh_names(&self) -> Vec<String> {
        self.inner
            .anatomy
            .iter()
            .map(|m| m.name().to_owned())
            .collect()
    }

    /// The meshes' safety margins, `(n_meshes,)`, metres.
    #[getter]
    fn mesh_margins_m<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let m: Vec<f64> = self.inner.anatomy.iter().map(|m| m.margin_m()).collect();
        let n = m.len();
        array(py, m, &[n])
    }

    /// Whether each mesh is a critical structure.
    #[getter]
    fn mesh_critical(&self) -> Vec<bool> {
        self.inner.anatomy_info.iter().map(|i| i.critical).collect()
    }

    /// The mesh files that were read.
    #[getter]
    fn mesh_files(&self) -> Vec<String> {
        self.inner
            .anatomy_info
            .iter()
            .map(|i| i.file.display().to_string())
            .collect()
    }

    /// Total triangle count over the meshes.
    #[getter]
    fn triangle_count(&self) -> usize {
        self.inner.triangle_count()
    }

    /// Mesh `index` in the robot frame: `(vertices (V, 3) m, triangles (T, 3) uint32)`
    /// (degenerate triangles of the file dropped).
    fn mesh<'py>(&self, py: Python<'py>, index: i64) -> PyResult<MeshArrays<'py>> {
        let m = &self.inner.anatomy[self.mesh_index(index)?];
        let v = points_array(py, m.vertices().iter().map(|p| [p.x, p.y, p.z]))?;
        let mut t = Vec::with_capacity(3 * m.triangle_count());
        for tri in m.triangles() {
            t.extend_from_slice(tri);
        }
        let n = m.triangles().len();
        Ok((v, typed_array(py, t, &[n, 3])?))
    }

    /// `T_robot_ct`, `(4, 4)`: maps CT-frame points (m) into the robot frame.
    #[getter]
    fn t_robot_ct<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        pose_array(py, &self.inner.t_robot_ct)
    }

    /// Fiducial positions in the CT frame, `(n, 3)` m (empty when the scene gives a
    /// transform).
    #[getter]
    fn fiducials_ct<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        points_array(py, self.inner.fiducials_ct.iter().map(|p| [p.x, p.y, p.z]))
    }

    /// The fiducial localisation error the scene declares (RMS, m), or None.
    #[getter]
    fn fle_rms_m(&self) -> Option<f64> {
        self.inner.fle_rms_m
    }

    /// The fiducial registration of the scene, or None when it gives a transform.
    #[getter]
    fn registration(&self) -> Option<Registration> {
        self.inner
            .registration
            .clone()
            .map(|inner| Registration { inner })
    }

    /// The reference path (robot frame).
    #[getter]
    fn path(&self) -> Path {
        Path::of_scene(self.inner.clone())
    }

    /// The entry point (the nostril) in the robot frame, `(3,)` m, or None.
    #[getter]
    fn entry_point<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArrayDyn<f64>>>> {
        self.inner
            .entry_robot
            .map(|p| array(py, vec![p.x, p.y, p.z], &[3]))
            .transpose()
    }

    /// The controller settings (SI units), as a dict.
    #[getter]
    fn controller_settings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let value = serde_json::to_value(self.inner.controller)
            .map_err(|e| raise(Kind::Setting, e.to_string()))?;
        json_dict(py, &value)
    }

    /// What the load found unusual but not impossible.
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.inner.warnings.iter().map(|w| w.to_string()).collect()
    }

    /// Forward kinematics (paper eq. 2): the pose of `link` (default: the tool link)
    /// in the robot frame, `(4, 4)` for `q` of shape `(dof,)`, `(N, 4, 4)` for
    /// `(N, dof)` (computed without the GIL).
    #[pyo3(signature = (q, link=None))]
    fn fk<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        link: Option<&str>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let link = self.link_index(link)?;
        crate::kinematics::fk(py, &self.inner, q, link)
    }

    /// Every posed link's pose at `q` (`(dof,)`), `(n_links, 4, 4)` in `link_names`
    /// order.
    fn link_poses<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        crate::kinematics::link_poses(py, &self.inner, q)
    }

    /// The tool link's geometric Jacobian (paper eq. 2), robot frame: rows 0-2 the
    /// linear velocity of the tool origin (m/s), rows 3-5 the angular velocity
    /// (rad/s), per unit joint rate. `(6, dof)` or `(N, 6, dof)`.
    fn tip_jacobian<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        crate::kinematics::tip_jacobian(py, &self.inner, q)
    }

    /// The Jacobian of the velocity of a point fixed to `link` (default: the tool
    /// link), `point` given in that link's frame (m); robot frame, `(3, dof)` or
    /// `(N, 3, dof)`. The boundary constraints use it at the tool's closest points.
    #[pyo3(signature = (q, point, link=None))]
    fn point_jacobian<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        point: &Bound<'py, PyAny>,
        link: Option<&str>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let link = self.link_index(link)?;
        crate::kinematics::point_jacobian(py, &self.inner, q, point, link)
    }

    /// The contact pairs of the tool at `q` (paper eq. 7): for every tool sub-segment
    /// and mesh, the closest pair when its clearance is within the mesh margin plus the
    /// scene's search distance, at most `pairs.max_pairs` (smallest slack first). The
    /// same search the controller runs.
    fn closest_pairs(&self, q: &Bound<'_, PyAny>) -> PyResult<Contacts> {
        let s = &self.inner;
        let q = joint(q, "q", s.robot.dof())?;
        let mut kin = KinematicsWorkspace::new(&s.robot);
        s.robot
            .forward_kinematics(&mut kin, &q)
            .map_err(|e| raise(Kind::NonFinite, format!("q: {e}")))?;
        let mut ws = s
            .pair_workspace()
            .map_err(|e| raise(Kind::Setting, format!("pair search: {e}")))?;
        find_pairs(&s.anatomy, &s.tool, &s.pairs, kin.tool_pose(), &mut ws)
            .map_err(|e| raise(Kind::NonFinite, format!("pair search: {e}")))?;
        Ok(Contacts {
            pairs: ws.pairs().to_vec(),
            active: None,
            dropped: ws.dropped(),
        })
    }

    /// The exact distance of every tool capsule to every mesh at `q`, without a
    /// search limit (a BVH query per pair).
    fn tool_distances(&self, py: Python<'_>, q: &Bound<'_, PyAny>) -> PyResult<Distances> {
        let s = self.inner.clone();
        let q = joint(q, "q", s.robot.dof())?;
        let result = py.detach(move || {
            let mut kin = KinematicsWorkspace::new(&s.robot);
            s.robot.forward_kinematics(&mut kin, &q)?;
            let t = *kin.tool_pose();
            let (nc, nm) = (s.tool.len(), s.anatomy.len());
            let mut d = Distances {
                capsules: nc,
                meshes: nm,
                axis_distance_m: Vec::with_capacity(nc * nm),
                clearance_m: Vec::with_capacity(nc * nm),
                p_tool: Vec::with_capacity(3 * nc * nm),
                p_surface: Vec::with_capacity(3 * nc * nm),
                triangle: Vec::with_capacity(nc * nm),
            };
            for c in &s.tool {
                let (a, b) = (t * c.a_tool, t * c.b_tool);
                for m in &s.anatomy {
                    match m.closest_to_segment(&a, &b, f64::INFINITY) {
                        Some(hit) => {
                            d.axis_distance_m.push(hit.distance_m);
                            d.clearance_m.push(hit.distance_m - c.radius_m);
                            d.p_tool.extend_from_slice(hit.p_segment.coords.as_slice());
                            d.p_surface.extend_from_slice(hit.p_mesh.coords.as_slice());
                            d.triangle.push(i64::from(hit.triangle));
                        }
                        None => {
                            d.axis_distance_m.push(f64::INFINITY);
                            d.clearance_m.push(f64::INFINITY);
                            d.p_tool.extend_from_slice(&[f64::NAN; 3]);
                            d.p_surface.extend_from_slice(&[f64::NAN; 3]);
                            d.triangle.push(-1);
                        }
                    }
                }
            }
            Ok::<_, vf_core::robot::KinematicsError>(d)
        });
        result.map_err(|e| raise(Kind::NonFinite, format!("q: {e}")))
    }

    fn __repr__(&self) -> String {
        let s = &self.inner;
        format!(
            "Scene(name={:?}, robot={:?}, dof={}, meshes={}, triangles={}, path_length_m={:.4})",
            s.name,
            s.robot.source_name(),
            s.robot.dof(),
            s.anatomy.len(),
            s.triangle_count(),
            s.path.length_m()
        )
    }
}

/// A JSON object as a dict of floats, ints, strings, bools and nested dicts.
pub(crate) fn json_dict<'py>(
    py: Python<'py>,
    value: &serde_json::Value,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    if let serde_json::Value::Object(map) = value {
        for (k, v) in map {
            match v {
                serde_json::Value::Number(n) if n.is_u64() || n.is_i64() => {
                    d.set_item(k, n.as_i64().unwrap_or(i64::MAX))?
                }
                serde_json::Value::Number(n) => d.set_item(k, n.as_f64().unwrap_or(f64::NAN))?,
                serde_json::Value::Bool(b) => d.set_item(k, *b)?,
                serde_json::Value::String(s) => d.set_item(k, s)?,
                serde_json::Value::Object(_) => d.set_item(k, json_dict(py, v)?)?,
                serde_json::Value::Array(a) => {
                    let items: Vec<f64> =
                        a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect();
                    d.set_item(k, items)?
                }
                serde_json::Value::Null => d.set_item(k, py.None())?,
            }
        }
    }
    Ok(d)
}

/// Contact pairs between the tool and the anatomy (robot frame, metres): one entry per
/// pair, every field an array over the pairs.
#[pyclass(module = "vfixtures._native", frozen)]
pub struct Contacts {
    pub(crate) pairs: Vec<ContactPair>,
    pub(crate) active: Option<Vec<bool>>,
    pub(crate) dropped: usize,
}

impl Contacts {
    fn ints<'py>(
        &self,
        py: Python<'py>,
        f: impl Fn(&ContactPair) -> i64,
    ) -> PyResult<Bound<'py, PyArrayDyn<i64>>> {
        let n = self.pairs.len();
        typed_array(py, self.pairs.iter().map(f).collect(), &[n])
    }

    fn reals<'py>(
        &self,
        py: Python<'py>,
        f: impl Fn(&ContactPair) -> f64,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let n = self.pairs.len();
        array(py, self.pairs.iter().map(f).collect(), &[n])
    }

    fn vectors<'py>(
        &self,
        py: Python<'py>,
        f: impl Fn(&ContactPair) -> [f64; 3],
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        points_array(py, self.pairs.iter().map(f))
    }
}

#[pymethods]
impl Contacts {
    fn __len__(&self) -> usize {
        self.pairs.len()
    }

    /// Pairs the search found but could not keep (beyond its capacity).
    #[getter]
    fn dropped(&self) -> usize {
        self.dropped
    }

    /// Capsule index of each pair.
    #[getter]
    fn capsule<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<i64>>> {
        self.ints(py, |p| i64::from(p.capsule))
    }

    /// Sub-segment index along the capsule axis (0 at its end `a`).
    #[getter]
    fn sub_segment<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<i64>>> {
        self.ints(py, |p| i64::from(p.sub_segment))
    }

    /// Mesh index of each pair.
    #[getter]
    fn mesh<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<i64>>> {
        self.ints(py, |p| i64::from(p.mesh))
    }

    /// Triangle index in its mesh.
    #[getter]
    fn triangle<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<i64>>> {
        self.ints(py, |p| i64::from(p.triangle))
    }

    /// Closest point on the capsule axis, `(n, 3)`, robot frame, m (`P_k` of eq. 7).
    #[getter]
    fn p_tool<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        self.vectors(py, |p| p.p_tool_robot.coords.into())
    }

    /// The same point in the tool frame, `(n, 3)`, m.
    #[getter]
    fn p_tool_tool<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        self.vectors(py, |p| p.p_tool_tool.coords.into())
    }

    /// Closest point on the surface, `(n, 3)`, robot frame, m (`P_b` of eq. 7).
    #[getter]
    fn p_surface<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        self.vectors(py, |p| p.p_surface_robot.coords.into())
    }

    /// Unit normal `n_b` from the surface toward the axis, `(n, 3)`, robot frame.
    #[getter]
    fn normal<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        self.vectors(py, |p| p.normal_robot.into())
    }

    /// Distance from the capsule axis to the surface, m.
    #[getter]
    fn axis_distance_m<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        self.reals(py, |p| p.axis_distance_m)
    }

    /// Axis distance minus the capsule radius, m (negative: penetration).
    #[getter]
    fn clearance_m<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        self.reals(py, |p| p.clearance_m)
    }

    /// Clearance minus the mesh margin, m (negative: inside the margin).
    #[getter]
    fn slack_m<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        self.reals(py, |p| p.slack_m)
    }

    /// Whether each pair's constraint is active at the step's solution (step results
    /// only; None for a plain pair search).
    #[getter]
    fn active<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArrayDyn<bool>>>> {
        self.active
            .as_ref()
            .map(|a| typed_array(py, a.clone(), &[a.len()]))
            .transpose()
    }

    fn __repr__(&self) -> String {
        let min = self
            .pairs
            .iter()
            .map(|p| p.slack_m)
            .fold(f64::INFINITY, f64::min);
        format!("Contacts(n={}, min_slack_m={min:.6})", self.pairs.len())
    }
}

/// The exact distance of every tool capsule to every mesh (robot frame, metres);
/// arrays of shape `(n_capsules, n_meshes)` (points: `(n_capsules, n_meshes, 3)`).
#[pyclass(module = "vfixtures._native", frozen)]
pub struct Distances {
    capsules: usize,
    meshes: usize,
    axis_distance_m: Vec<f64>,
    clearance_m: Vec<f64>,
    p_tool: Vec<f64>,
    p_surface: Vec<f64>,
    triangle: Vec<i64>,
}

#[pymethods]
impl Distances {
    /// Distance from each capsule's axis segment to each mesh, m.
    #[getter]
    fn axis_distance_m<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        array(
            py,
            self.axis_distance_m.clone(),
            &[self.capsules, self.meshes],
        )
    }

    /// Axis distance minus the capsule's radius, m (negative: penetration).
    #[getter]
    fn clearance_m<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        array(py, self.clearance_m.clone(), &[self.capsules, self.meshes])
    }

    /// Closest point on each capsule axis, robot frame, m.
    #[getter]
    fn p_tool<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        array(py, self.p_tool.clone(), &[self.capsules, self.meshes, 3])
    }

    /// Closest point on each mesh, robot frame, m.
    #[getter]
    fn p_surface<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        array(py, self.p_surface.clone(), &[self.capsules, self.meshes, 3])
    }

    /// The closest triangle of each mesh.
    #[getter]
    fn triangle<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<i64>>> {
        typed_array(py, self.triangle.clone(), &[self.capsules, self.meshes])
    }

    fn __repr__(&self) -> String {
        let min = self
            .clearance_m
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        format!(
            "Distances(capsules={}, meshes={}, min_clearance_m={min:.6})",
            self.capsules, self.meshes
        )
    }
}
