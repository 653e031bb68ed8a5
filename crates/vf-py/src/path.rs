//! `Path`: the reference curve (paper section II.B, a degree-5 interpolating B-spline)
//! with vectorised evaluation, closest points and arc length.

use std::sync::Arc;

use nalgebra::Point3;
use numpy::PyArrayDyn;
use pyo3::prelude::*;
use vf_core::path::{BSplinePath, PathTracker, PathTrackerSettings};

use crate::convert::{Batch, array, point_list, points, points_array, scalars, typed_array};
use crate::errors::{Kind, raise};

/// A reference path: a degree-5 B-spline through sample points, parameter `u` in
/// `[0, 1]` (normalised chord length of the samples), robot frame, metres.
#[pyclass(module = "vfixtures._native", frozen)]
pub struct Path {
    inner: Arc<BSplinePath>,
    /// The sample points in the CT frame, for a scene's path.
    points_ct: Vec<Point3<f64>>,
}

impl Path {
    /// The path of a scene.
    pub(crate) fn of_scene(scene: Arc<vf_core::scene::Scene>) -> Self {
        Self {
            inner: Arc::new(scene.path.clone()),
            points_ct: scene.path_points_ct.clone(),
        }
    }
}

/// `u` checked to be in `[0, 1]`.
fn unit_parameters(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Batch<f64>> {
    let b = scalars(obj, name)?;
    let check = |u: f64| {
        if (0.0..=1.0).contains(&u) {
            Ok(())
        } else {
            Err(raise(
                Kind::Range,
                format!("{name} = {u}: path parameters are in [0, 1]"),
            ))
        }
    };
    match &b {
        Batch::One(u) => check(*u)?,
        Batch::Many(v) => v.iter().try_for_each(|u| check(*u))?,
    }
    Ok(b)
}

#[pymethods]
impl Path {
    /// The degree-5 B-spline interpolating `points` (`(n, 3)`, n >= 6, metres) at
    /// their normalised chord-length parameters, with not-a-knot knots (as
    /// `scipy.interpolate.make_interp_spline(u, points, k=5)`).
    #[staticmethod]
    fn interpolate(points: &Bound<'_, PyAny>) -> PyResult<Self> {
        let pts = point_list(points, "points")?;
        let inner = BSplinePath::interpolate(&pts)
            .map_err(|e| raise(Kind::Range, format!("points: {e}")))?;
        Ok(Self {
            inner: Arc::new(inner),
            points_ct: Vec::new(),
        })
    }

    /// Total arc length, m.
    #[getter]
    fn length_m(&self) -> f64 {
        self.inner.length_m()
    }

    /// The spline degree (5).
    #[getter]
    fn degree(&self) -> usize {
        self.inner.degree()
    }

    /// The knot vector.
    #[getter]
    fn knots<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let k = self.inner.knots().to_vec();
        let n = k.len();
        array(py, k, &[n])
    }

    /// The B-spline control points, `(n, 3)`, m.
    #[getter]
    fn control_points<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        points_array(
            py,
            self.inner.control_points().iter().map(|p| [p.x, p.y, p.z]),
        )
    }

    /// The parameters of the sample points.
    #[getter]
    fn sample_parameters<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let u = self.inner.sample_parameters().to_vec();
        let n = u.len();
        array(py, u, &[n])
    }

    /// The sample points in the CT frame, `(n, 3)` m (a scene's path; empty for
    /// `Path.interpolate`).
    #[getter]
    fn points_ct<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        points_array(py, self.points_ct.iter().map(|p| [p.x, p.y, p.z]))
    }

    /// The curve point (`derivative=0`, m) or its derivative of that order with
    /// respect to `u` (m per unit parameter^order) at `u` in `[0, 1]`: `(3,)` for a
    /// number, `(N, 3)` for an `(N,)` array.
    #[pyo3(signature = (u, derivative=0))]
    fn eval<'py>(
        &self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
        derivative: usize,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let f = |u: f64| -> [f64; 3] {
            if derivative == 0 {
                self.inner.point(u).coords.into()
            } else {
                self.inner.derivative(u, derivative).into()
            }
        };
        match unit_parameters(u, "u")? {
            Batch::One(u) => array(py, f(u).to_vec(), &[3]),
            Batch::Many(v) => points_array(py, v.iter().map(|&u| f(u))),
        }
    }

    /// Arc length from the start to `u`, m (a number or an `(N,)` array).
    fn arc_length<'py>(&self, py: Python<'py>, u: &Bound<'py, PyAny>) -> PyResult<Py<PyAny>> {
        Ok(match unit_parameters(u, "u")? {
            Batch::One(u) => self
                .inner
                .arc_length_at(u)
                .into_pyobject(py)?
                .into_any()
                .unbind(),
            Batch::Many(v) => {
                let n = v.len();
                let s = v.iter().map(|&u| self.inner.arc_length_at(u)).collect();
                array(py, s, &[n])?.into_any().unbind()
            }
        })
    }

    /// The parameter at arc length `s_m` from the start (`0 <= s_m <= length_m`), a
    /// number or an `(N,)` array.
    fn parameter_at<'py>(&self, py: Python<'py>, s_m: &Bound<'py, PyAny>) -> PyResult<Py<PyAny>> {
        let total = self.inner.length_m();
        let check = |s: f64| {
            if (0.0..=total * (1.0 + 1e-12)).contains(&s) {
                Ok(())
            } else {
                Err(raise(
                    Kind::Range,
                    format!("s_m = {s}: arc lengths are in [0, {total}] m"),
                ))
            }
        };
        Ok(match scalars(s_m, "s_m")? {
            Batch::One(s) => {
                check(s)?;
                self.inner
                    .parameter_at_arc_length(s)
                    .into_pyobject(py)?
                    .into_any()
                    .unbind()
            }
            Batch::Many(v) => {
                v.iter().try_for_each(|s| check(*s))?;
                let n = v.len();
                let u = v
                    .iter()
                    .map(|&s| self.inner.parameter_at_arc_length(s))
                    .collect();
                array(py, u, &[n])?.into_any().unbind()
            }
        })
    }

    /// The closest curve point to each of `points` (`(3,)` or `(N, 3)`, m): a global
    /// search per point (a fresh tracker each, so no point depends on the one
    /// before).
    fn closest(&self, points_arg: &Bound<'_, PyAny>) -> PyResult<Projection> {
        let (pts, single) = match points(points_arg, "points")? {
            Batch::One(p) => (vec![p], true),
            Batch::Many(v) => (v, false),
        };
        let mut out = Projection {
            single,
            u: Vec::with_capacity(pts.len()),
            point: Vec::with_capacity(pts.len()),
            tangent: Vec::with_capacity(pts.len()),
            distance_m: Vec::with_capacity(pts.len()),
            arc_length_m: Vec::with_capacity(pts.len()),
            progress: Vec::with_capacity(pts.len()),
            at_end: Vec::with_capacity(pts.len()),
        };
        let mut tracker = PathTracker::new(&self.inner, PathTrackerSettings::default());
        for p in &pts {
            tracker.reset();
            let proj = tracker
                .project(&self.inner, p)
                .map_err(|e| raise(Kind::NonFinite, format!("points: {e}")))?;
            out.u.push(proj.u);
            out.point.push(proj.point.coords.into());
            out.tangent.push(proj.tangent.into());
            out.distance_m.push(proj.distance_m);
            out.arc_length_m.push(proj.arc_length_m);
            out.progress.push(proj.progress);
            out.at_end.push(proj.at_end);
        }
        Ok(out)
    }

    fn __repr__(&self) -> String {
        format!(
            "Path(degree={}, samples={}, length_m={:.6})",
            self.inner.degree(),
            self.inner.sample_parameters().len(),
            self.inner.length_m()
        )
    }
}

/// Closest points on a path: for a single query point the fields are numbers and
/// `(3,)` arrays; for `(N, 3)` query points, `(N,)` and `(N, 3)` arrays.
#[pyclass(module = "vfixtures._native", frozen)]
pub struct Projection {
    single: bool,
    u: Vec<f64>,
    point: Vec<[f64; 3]>,
    tangent: Vec<[f64; 3]>,
    distance_m: Vec<f64>,
    arc_length_m: Vec<f64>,
    progress: Vec<f64>,
    at_end: Vec<bool>,
}

impl Projection {
    fn scalar<'py>(&self, py: Python<'py>, v: &[f64]) -> PyResult<Py<PyAny>> {
        Ok(if self.single {
            v[0].into_pyobject(py)?.into_any().unbind()
        } else {
            array(py, v.to_vec(), &[v.len()])?.into_any().unbind()
        })
    }

    fn vector<'py>(
        &self,
        py: Python<'py>,
        v: &[[f64; 3]],
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        if self.single {
            array(py, v[0].to_vec(), &[3])
        } else {
            points_array(py, v.iter().copied())
        }
    }
}

#[pymethods]
impl Projection {
    /// Curve parameter of the closest point.
    #[getter]
    fn u(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        self.scalar(py, &self.u)
    }

    /// The closest point, robot frame, m.
    #[getter]
    fn point<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        self.vector(py, &self.point)
    }

    /// Unit tangent at the closest point (increasing `u`).
    #[getter]
    fn tangent<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        self.vector(py, &self.tangent)
    }

    /// Distance from the query point to the curve, m.
    #[getter]
    fn distance_m(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        self.scalar(py, &self.distance_m)
    }

    /// Arc length from the start to the closest point, m.
    #[getter]
    fn arc_length_m(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        self.scalar(py, &self.arc_length_m)
    }

    /// Arc length over the total length, `0..1`.
    #[getter]
    fn progress(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        self.scalar(py, &self.progress)
    }

    /// Whether the closest point is the end of the curve.
    #[getter]
    fn at_end(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        Ok(if self.single {
            pyo3::types::PyBool::new(py, self.at_end[0])
                .to_owned()
                .into_any()
                .unbind()
        } else {
            typed_array(py, self.at_end.clone(), &[self.at_end.len()])?
                .into_any()
                .unbind()
        })
    }

    fn __repr__(&self) -> String {
        format!("Projection(n={}, single={})", self.u.len(), self.single)
    }
}
