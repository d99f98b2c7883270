//! Conversions between numpy / Python objects and memmo types, and error mapping.

use memmo_dynamics::spatial::{Mat3, Vec3};
use memmo_dynamics::{DynamicsError, Force, SE3};
use nalgebra::{DMatrix, DVector, Matrix4};
use numpy::{PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods, ToPyArray};
use pyo3::exceptions::{PyArithmeticError, PyFileNotFoundError, PyKeyError, PyOSError, PyValueError};
use pyo3::prelude::*;

/// Maps a dynamics error onto the Python exception a user expects.
pub fn dyn_err(e: DynamicsError) -> PyErr {
    let msg = e.to_string();
    match e {
        DynamicsError::UnknownJoint(_) | DynamicsError::UnknownFrame(_) | DynamicsError::UnknownConfiguration(_) | DynamicsError::UnknownPreset(_) => {
            PyKeyError::new_err(msg)
        }
        DynamicsError::MissingRobotData(_) => PyFileNotFoundError::new_err(msg),
        DynamicsError::Io { .. } => PyOSError::new_err(msg),
        DynamicsError::Numerical(_) => PyArithmeticError::new_err(msg),
        _ => PyValueError::new_err(msg),
    }
}

/// `Result<T, DynamicsError>` to `PyResult<T>`.
pub trait OrPy<T> {
    /// Converts the error.
    fn py(self) -> PyResult<T>;
}

impl<T> OrPy<T> for Result<T, DynamicsError> {
    fn py(self) -> PyResult<T> {
        self.map_err(dyn_err)
    }
}

fn as_float_array<'py>(obj: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let np = obj.py().import("numpy")?;
    let kwargs = pyo3::types::PyDict::new(obj.py());
    kwargs.set_item("dtype", np.getattr("float64")?)?;
    np.call_method("asarray", (obj,), Some(&kwargs)).map_err(|e| PyValueError::new_err(format!("expected an array of numbers: {e}")))
}

/// A 1-D float array (any sequence of numbers is accepted), with an expected length.
pub fn vec_arg(obj: &Bound<'_, PyAny>, name: &str, expected: Option<usize>) -> PyResult<Vec<f64>> {
    let v: Vec<f64> = if let Ok(a) = obj.extract::<PyReadonlyArray1<f64>>() {
        a.as_array().to_vec()
    } else {
        let arr = as_float_array(obj)?;
        let nd: usize = arr.getattr("ndim")?.extract()?;
        if nd != 1 {
            return Err(PyValueError::new_err(format!("{name} must be a 1-D array, got {nd} dimensions")));
        }
        let a: PyReadonlyArray1<f64> = arr.extract()?;
        a.as_array().to_vec()
    };
    check_values(|| name.to_string(), &v, expected)?;
    Ok(v)
}

/// The length (when `expected`) and finiteness checks of [`vec_arg`]; `name` is formatted only
/// for an error.
pub fn check_values(name: impl Fn() -> String, v: &[f64], expected: Option<usize>) -> PyResult<()> {
    if let Some(n) = expected {
        if v.len() != n {
            return Err(PyValueError::new_err(format!("{} has length {}, expected {n}", name(), v.len())));
        }
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(PyValueError::new_err(format!("{} has a non-finite entry at index {i}", name())));
    }
    Ok(())
}

/// A 2-D float array of a given shape.
pub fn mat_arg(obj: &Bound<'_, PyAny>, name: &str, rows: Option<usize>, cols: Option<usize>) -> PyResult<DMatrix<f64>> {
    let arr = as_float_array(obj)?;
    let nd: usize = arr.getattr("ndim")?.extract()?;
    if nd != 2 {
        return Err(PyValueError::new_err(format!("{name} must be a 2-D array, got {nd} dimensions")));
    }
    let a: PyReadonlyArray2<f64> = arr.extract()?;
    let shape = a.shape().to_vec();
    if rows.is_some_and(|r| r != shape[0]) || cols.is_some_and(|c| c != shape[1]) {
        return Err(PyValueError::new_err(format!(
            "{name} has shape ({}, {}), expected ({}, {})",
            shape[0],
            shape[1],
            rows.map_or("*".into(), |r| r.to_string()),
            cols.map_or("*".into(), |c| c.to_string())
        )));
    }
    let view = a.as_array();
    let m = DMatrix::from_fn(shape[0], shape[1], |r, c| view[[r, c]]);
    if m.iter().any(|x| !x.is_finite()) {
        return Err(PyValueError::new_err(format!("{name} has non-finite entries")));
    }
    Ok(m)
}

/// A 4x4 homogeneous transform.
pub fn se3_arg(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<SE3> {
    let m = mat_arg(obj, name, Some(4), Some(4))?;
    let m4 = Matrix4::from_fn(|r, c| m[(r, c)]);
    let se3 = SE3::from_homogeneous(&m4);
    let rtr = se3.rotation.transpose() * se3.rotation;
    if (rtr - Mat3::identity()).norm() > 1e-6 || se3.rotation.determinant() < 0.0 {
        return Err(PyValueError::new_err(format!("{name}: the 3x3 block is not a rotation matrix")));
    }
    Ok(se3)
}

/// A trajectory: a sequence (or 2-D array) of vectors, each of `size` entries when given.
pub fn rows_arg(obj: &Bound<'_, PyAny>, name: &str, size: Option<usize>) -> PyResult<Vec<DVector<f64>>> {
    obj.try_iter()?.enumerate().map(|(i, row)| Ok(DVector::from_vec(vec_arg(&row?, &format!("{name}[{i}]"), size)?))).collect()
}

/// A 3-vector.
pub fn vec3_arg(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec3> {
    let v = vec_arg(obj, name, Some(3))?;
    Ok(Vec3::new(v[0], v[1], v[2]))
}

/// External forces: `None`, or an `(njoints, 6)` array / sequence of 6-vectors.
pub fn fext_arg(obj: Option<&Bound<'_, PyAny>>, njoints: usize) -> PyResult<Option<Vec<Force>>> {
    let Some(obj) = obj else { return Ok(None) };
    if obj.is_none() {
        return Ok(None);
    }
    let m = mat_arg(obj, "fext", Some(njoints), Some(6))?;
    Ok(Some((0..njoints).map(|i| Force::new(Vec3::new(m[(i, 0)], m[(i, 1)], m[(i, 2)]), Vec3::new(m[(i, 3)], m[(i, 4)], m[(i, 5)]))).collect()))
}

/// A vector as a new numpy array.
pub fn arr1<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v)
}

/// A dynamic vector as a numpy array.
pub fn dvec<'py>(py: Python<'py>, v: &DVector<f64>) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v.as_slice())
}

/// A matrix as a new (C-contiguous) numpy array.
pub fn arr2<'py, R: nalgebra::Dim, C: nalgebra::Dim, S: nalgebra::Storage<f64, R, C>>(
    py: Python<'py>,
    m: &nalgebra::Matrix<f64, R, C, S>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let a = m.to_pyarray(py);
    // Fortran order from nalgebra; hand users the usual C order.
    let c = a.call_method0("copy")?;
    Ok(c.cast_into::<PyArray2<f64>>()?)
}

/// A transform as a 4x4 numpy array.
pub fn se3_out<'py>(py: Python<'py>, m: &SE3) -> PyResult<Bound<'py, PyArray2<f64>>> {
    arr2(py, &m.to_homogeneous())
}

/// JSON text as the Python object `json.loads` makes of it.
pub fn json_text_to_py<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (text,))
}

/// A JSON value as a Python object (dicts, lists, numbers, strings).
pub fn json_to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    json_text_to_py(py, &v.to_string())
}

/// A Python object (what `json.dumps` accepts) as a JSON value.
pub fn py_to_json(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<serde_json::Value> {
    let text: String = obj
        .py()
        .import("json")?
        .call_method1("dumps", (obj,))
        .and_then(|t| t.extract())
        .map_err(|e| PyValueError::new_err(format!("{name} must be JSON-like (dicts, lists, numbers, strings): {e}")))?;
    serde_json::from_str(&text).map_err(|e| PyValueError::new_err(format!("{name}: {e}")))
}
