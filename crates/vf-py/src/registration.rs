//! Fiducial registration (rigid point-set fit) with its FRE and TRE.

use numpy::PyArrayDyn;
use pyo3::prelude::*;
use vf_core::registration::{RigidRegistration, register_rigid};

use crate::convert::{Batch, array, point_list, points_array, pose_array};
use crate::errors::{Kind, raise};

/// A rigid registration `to = T from` (least squares over the fiducial pairs, with
/// the reflection guard): its transform and fiducial registration error.
#[pyclass(module = "vfixtures._native", frozen)]
pub struct Registration {
    pub(crate) inner: RigidRegistration,
}

#[pymethods]
impl Registration {
    /// The transform `T`, `(4, 4)`: maps `from` points onto `to` points.
    #[getter]
    fn transform<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        pose_array(py, &self.inner.t_to_from)
    }

    /// Fiducial registration error of each fiducial, `|T from_i - to_i|`, m.
    #[getter]
    fn fre_m<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let n = self.inner.fre_m.len();
        array(py, self.inner.fre_m.clone(), &[n])
    }

    /// RMS of `fre_m`, m.
    #[getter]
    fn fre_rms_m(&self) -> f64 {
        self.inner.fre_rms_m
    }

    /// `T p` for points `(3,)` or `(N, 3)` in the `from` frame.
    fn apply<'py>(
        &self,
        py: Python<'py>,
        points: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let t = &self.inner.t_to_from;
        match crate::convert::points(points, "points")? {
            Batch::One(p) => array(py, (t * p).coords.as_slice().to_vec(), &[3]),
            Batch::Many(v) => points_array(py, v.iter().map(|p| (t * p).coords.into())),
        }
    }

    /// Target registration error: `|T target_from_i - target_to_i|` for corresponding
    /// targets (`(N, 3)` each, m), the error of the registration at points that were
    /// not used to compute it.
    fn tre<'py>(
        &self,
        py: Python<'py>,
        targets_from: &Bound<'py, PyAny>,
        targets_to: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let a = point_list(targets_from, "targets_from")?;
        let b = point_list(targets_to, "targets_to")?;
        if a.len() != b.len() {
            return Err(raise(
                Kind::Shape,
                format!(
                    "targets_from and targets_to differ in length: {} and {}",
                    a.len(),
                    b.len()
                ),
            ));
        }
        let t = &self.inner.t_to_from;
        let e: Vec<f64> = a.iter().zip(&b).map(|(p, q)| (t * p - q).norm()).collect();
        let n = e.len();
        array(py, e, &[n])
    }

    fn __repr__(&self) -> String {
        format!(
            "Registration(fiducials={}, fre_rms_m={:.6e})",
            self.inner.fre_m.len(),
            self.inner.fre_rms_m
        )
    }
}

/// Registers `points_from` onto `points_to` (`(N, 3)` each, N >= 3, metres):
/// the rigid `T` minimising `sum |T from_i - to_i|^2` (Arun / Umeyama SVD).
///
/// Raises RegistrationError for fewer than 3 pairs, different counts, or collinear
/// points; ShapeError / NonFiniteError for bad arrays.
#[pyfunction]
pub(crate) fn register(
    points_from: &Bound<'_, PyAny>,
    points_to: &Bound<'_, PyAny>,
) -> PyResult<Registration> {
    let a = point_list(points_from, "points_from")?;
    let b = point_list(points_to, "points_to")?;
    register_rigid(&a, &b)
        .map(|inner| Registration { inner })
        .map_err(|e| raise(Kind::Registration, e.to_string()))
}

/// The expected RMS target registration error at a target (`(3,)`: a number) or at
/// each of `(N, 3)` targets (an `(N,)` array), in the fiducials' frame, m, for
/// fiducials `(N, 3)` localised with an isotropic error of RMS length `fle_rms_m`
/// (Fitzpatrick, West and Maurer 1998, first order).
#[pyfunction]
pub(crate) fn expected_tre_rms<'py>(
    py: Python<'py>,
    fiducials: &Bound<'py, PyAny>,
    fle_rms_m: f64,
    targets: &Bound<'py, PyAny>,
) -> PyResult<Py<PyAny>> {
    let f = point_list(fiducials, "fiducials")?;
    let tre = |p: &nalgebra::Point3<f64>| {
        vf_core::registration::expected_tre_rms(&f, fle_rms_m, p)
            .map_err(|e| raise(Kind::Registration, e.to_string()))
    };
    Ok(match crate::convert::points(targets, "targets")? {
        Batch::One(p) => tre(&p)?.into_pyobject(py)?.into_any().unbind(),
        Batch::Many(v) => {
            let out = v.iter().map(tre).collect::<PyResult<Vec<f64>>>()?;
            let n = out.len();
            array(py, out, &[n])?.into_any().unbind()
        }
    })
}

/// The expected RMS fiducial registration error of `n` fiducials localised with an
/// isotropic error of RMS length `fle_rms_m`: `sqrt(1 - 2/n) FLE`.
#[pyfunction]
pub(crate) fn expected_fre_rms(n: usize, fle_rms_m: f64) -> PyResult<f64> {
    if !(fle_rms_m.is_finite() && fle_rms_m >= 0.0) {
        return Err(raise(
            Kind::Range,
            format!("fle_rms_m = {fle_rms_m}: must be finite and >= 0 (metres)"),
        ));
    }
    Ok(vf_core::registration::expected_fre_rms(n, fle_rms_m))
}
