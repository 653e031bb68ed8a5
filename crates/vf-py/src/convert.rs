//! Checked conversions between Python values and the core's types (see the crate docs,
//! "Inputs").

use nalgebra::{Point3, Vector3};
use numpy::ndarray::{ArrayD, ArrayViewD, Dimension, IxDyn};
use numpy::{
    IntoPyArray, PyArray1, PyArrayDescrMethods, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn,
    PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use vf_core::Pose;
use vf_core::robot::JointVector;

use crate::errors::{Kind, raise};

/// `obj` as a float64 array (read in place when it is one; see the crate docs).
pub(crate) fn f64_array<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
) -> PyResult<PyReadonlyArrayDyn<'py, f64>> {
    if let Ok(a) = obj.cast::<PyArrayDyn<f64>>() {
        return Ok(a.readonly());
    }
    if let Ok(u) = obj.cast::<PyUntypedArray>() {
        let dtype = u.dtype();
        let kind = dtype.kind();
        if !matches!(kind, b'i' | b'u' | b'f') {
            return Err(raise(
                Kind::Shape,
                format!(
                    "{name}: expected a real number array (float64), got dtype {}",
                    dtype
                        .str()
                        .map(|s| s.to_string())
                        .unwrap_or_else(|_| "?".into())
                ),
            ));
        }
    }
    let py = obj.py();
    let kwargs = PyDict::new(py);
    kwargs.set_item("dtype", "float64")?;
    let converted = py
        .import("numpy")?
        .getattr("asarray")?
        .call((obj,), Some(&kwargs))
        .map_err(|e| {
            raise(
                Kind::Shape,
                format!("{name}: cannot be read as a float64 array ({e})"),
            )
        })?;
    let arr = converted
        .cast::<PyArrayDyn<f64>>()
        .map_err(|_| raise(Kind::Shape, format!("{name}: not convertible to float64")))?;
    Ok(arr.readonly())
}

/// `(3,)`-style text of a shape.
pub(crate) fn shape_text(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// A NonFiniteError naming the first NaN or infinite entry of `view`.
pub(crate) fn check_finite(name: &str, view: &ArrayViewD<'_, f64>) -> PyResult<()> {
    if view.iter().all(|x| x.is_finite()) {
        return Ok(());
    }
    for (index, x) in view.indexed_iter() {
        if !x.is_finite() {
            let idx = index
                .slice()
                .iter()
                .map(|i| i.to_string())
                .collect::<Vec<_>>()
                .join(", ");
            return Err(raise(
                Kind::NonFinite,
                format!("{name}[{idx}] is {x}: every entry must be finite"),
            ));
        }
    }
    Ok(())
}

/// One value per row of a batch, or one value alone (the input had no batch axis).
pub(crate) enum Batch<T> {
    /// Shape `(k,)`: one item.
    One(T),
    /// Shape `(N, k)`: N items.
    Many(Vec<T>),
}

/// Reads `(k,)` or `(N, k)` rows of `k` finite floats with `f`.
fn rows<T>(
    obj: &Bound<'_, PyAny>,
    name: &str,
    k: usize,
    what: &str,
    f: impl Fn(&[f64]) -> T,
) -> PyResult<Batch<T>> {
    // The per-cycle case: one contiguous float64 vector of the right length.
    if let Ok(a) = obj.cast::<PyArray1<f64>>() {
        let r = a.readonly();
        if let Ok(v) = r.as_slice()
            && v.len() == k
        {
            if v.iter().all(|x| x.is_finite()) {
                return Ok(Batch::One(f(v)));
            }
            check_finite(name, &r.as_array().into_dyn())?;
        }
    }
    let arr = f64_array(obj, name)?;
    let view = arr.as_array();
    let shape = view.shape().to_vec();
    let bad = || {
        raise(
            Kind::Shape,
            format!(
                "{name}: expected {what} of shape ({k},) or (N, {k}), got {}",
                shape_text(&shape)
            ),
        )
    };
    check_finite(name, &view)?;
    let mut buf = [0.0; 16];
    match shape.as_slice() {
        [n] if *n == k => {
            for (b, x) in buf.iter_mut().zip(view.iter()) {
                *b = *x;
            }
            Ok(Batch::One(f(&buf[..k])))
        }
        [_, m] if *m == k => {
            let mut out = Vec::with_capacity(shape[0]);
            // A C-contiguous batch: rows straight from the buffer.
            if let Some(flat) = view.as_slice() {
                out.extend(flat.chunks_exact(k).map(&f));
                return Ok(Batch::Many(out));
            }
            for row in view.outer_iter() {
                for (b, x) in buf.iter_mut().zip(row.iter()) {
                    *b = *x;
                }
                out.push(f(&buf[..k]));
            }
            Ok(Batch::Many(out))
        }
        _ => Err(bad()),
    }
}

/// Joint vectors: `(dof,)` or `(N, dof)`, radians or metres per joint.
pub(crate) fn joints(
    obj: &Bound<'_, PyAny>,
    name: &str,
    dof: usize,
) -> PyResult<Batch<JointVector>> {
    rows(obj, name, dof, "joint values", |r| {
        let mut q = JointVector::zeros();
        q.as_mut_slice()[..r.len()].copy_from_slice(r);
        q
    })
}

/// One joint vector of shape `(dof,)`.
pub(crate) fn joint(obj: &Bound<'_, PyAny>, name: &str, dof: usize) -> PyResult<JointVector> {
    match joints(obj, name, dof)? {
        Batch::One(q) => Ok(q),
        Batch::Many(v) => Err(raise(
            Kind::Shape,
            format!(
                "{name}: expected joint values of shape ({dof},), got ({}, {dof}); use the batched call",
                v.len()
            ),
        )),
    }
}

/// Points: `(3,)` or `(N, 3)`, metres.
pub(crate) fn points(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Batch<Point3<f64>>> {
    rows(obj, name, 3, "points", |r| Point3::new(r[0], r[1], r[2]))
}

/// All points as a list (a single point becomes a list of one).
pub(crate) fn point_list(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<Point3<f64>>> {
    Ok(match points(obj, name)? {
        Batch::One(p) => vec![p],
        Batch::Many(v) => v,
    })
}

/// One vector of shape `(3,)`.
pub(crate) fn vec3(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vector3<f64>> {
    match points(obj, name)? {
        Batch::One(p) => Ok(p.coords),
        Batch::Many(v) => Err(raise(
            Kind::Shape,
            format!("{name}: expected shape (3,), got ({}, 3)", v.len()),
        )),
    }
}

/// Scalars: a float or a `(N,)` array of finite floats.
pub(crate) fn scalars(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Batch<f64>> {
    let arr = f64_array(obj, name)?;
    let view = arr.as_array();
    check_finite(name, &view)?;
    match view.ndim() {
        0 => Ok(Batch::One(view.iter().next().copied().unwrap_or(f64::NAN))),
        1 => Ok(Batch::Many(view.iter().copied().collect())),
        _ => Err(raise(
            Kind::Shape,
            format!(
                "{name}: expected a number or shape (N,), got {}",
                shape_text(view.shape())
            ),
        )),
    }
}

/// A 4x4 homogeneous matrix, row major.
pub(crate) fn pose_matrix(pose: &Pose) -> [f64; 16] {
    let m = pose.to_homogeneous();
    let mut out = [0.0; 16];
    for r in 0..4 {
        for c in 0..4 {
            out[4 * r + c] = m[(r, c)];
        }
    }
    out
}

/// A new float64 array of `shape` owning `data` (C order; no copy).
pub(crate) fn array<'py>(
    py: Python<'py>,
    data: Vec<f64>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    if let [n] = shape
        && *n == data.len()
    {
        return Ok(vector(py, &data));
    }
    let a = ArrayD::from_shape_vec(IxDyn(shape), data)
        .map_err(|e| raise(Kind::Shape, format!("internal shape error: {e}")))?;
    Ok(a.into_pyarray(py))
}

/// A new 1-D float64 array with a copy of `data` (cheaper than wrapping a `Vec` for the
/// short vectors of the per-cycle results).
pub(crate) fn vector<'py>(py: Python<'py>, data: &[f64]) -> Bound<'py, PyArrayDyn<f64>> {
    PyArray1::from_slice(py, data).to_dyn().clone()
}

/// A new array of `shape` owning `data`, for any numpy element type.
pub(crate) fn typed_array<'py, T: numpy::Element>(
    py: Python<'py>,
    data: Vec<T>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    let a = ArrayD::from_shape_vec(IxDyn(shape), data)
        .map_err(|e| raise(Kind::Shape, format!("internal shape error: {e}")))?;
    Ok(a.into_pyarray(py))
}

/// A pose as a `(4, 4)` array.
pub(crate) fn pose_array<'py>(
    py: Python<'py>,
    pose: &Pose,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    array(py, pose_matrix(pose).to_vec(), &[4, 4])
}

/// `(n, 3)` array of points.
pub(crate) fn points_array<'py>(
    py: Python<'py>,
    pts: impl ExactSizeIterator<Item = [f64; 3]>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let n = pts.len();
    let mut data = Vec::with_capacity(3 * n);
    for p in pts {
        data.extend_from_slice(&p);
    }
    array(py, data, &[n, 3])
}
