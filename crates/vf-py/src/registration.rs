//! Fiducial registration (rigid point-set fit) with its FRE and TRE.

use numpy::PyArrayDyn;
use pyo3::prelude::*;
use vf_core::registration::{RigidRegistration, register_rigid};

use crate::convert::{array, point_list, points_array, pose_array};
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
        let single = point_list(points, "points")?;
        let t = &self.inner.t_to_from;
        let mapped: Vec<[f64; 3]> = single.iter().map(|p| (t * p).coords.into()).collect();
        let shape_one = crate::convert::f64_array(points, "points")?
            .as_array()
            .ndim()
            == 1;
        if shape_one {
            array(py, mapped[0].to_vec(), &[3])
        } else {
            points_array(py, mapped.into_iter())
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

/// The expected RMS target registration error at each target (`(3,)` or `(N, 3)`, the
/// fiducials' frame, m) for fiducials `(N, 3)` localised with an isotropic error of
/// RMS length `fle_rms_m` (Fitzpatrick, West and Maurer 1998, first order).
#[pyfunction]
pub(crate) fn expected_tre_rms<'py>(
    py: Python<'py>,
    fiducials: &Bound<'py, PyAny>,
    fle_rms_m: f64,
    targets: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let f = point_list(fiducials, "fiducials")?;
    let t = point_list(targets, "targets")?;
    let mut out = Vec::with_capacity(t.len());
    for p in &t {
        out.push(
            vf_core::registration::expected_tre_rms(&f, fle_rms_m, p)
                .map_err(|e| raise(Kind::Registration, e.to_string()))?,
        );
    }
    let n = out.len();
    array(py, out, &[n])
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
