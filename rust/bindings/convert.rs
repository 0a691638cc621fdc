//! Array conversion, the exception family and the panic guard shared by the bindings.

use crate::error::{CoreError, CoreResult};
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use std::panic::{catch_unwind, AssertUnwindSafe};

create_exception!(givnav, GivnavError, PyException, "Base of every givnav error.");
create_exception!(givnav, FormatError, GivnavError, "A file is not in the expected format (file and line named).");
create_exception!(givnav, ConfigError, GivnavError, "A configuration value cannot be right (key named).");
create_exception!(givnav, DataError, GivnavError, "Input arrays are malformed: wrong shape, NaN, times out of order.");
create_exception!(givnav, NumericalError, GivnavError, "A numerical failure: singular system, divergence.");

pub fn to_py(e: CoreError) -> PyErr {
    match e {
        CoreError::Data(m) => DataError::new_err(m),
        CoreError::Config(m) => ConfigError::new_err(m),
        CoreError::Numerical(m) => NumericalError::new_err(m),
    }
}

/// Runs core work with the GIL released, turning its error into the matching exception and a
/// panic into a `NumericalError` that names the call.
pub fn guarded<T: Send>(py: Python<'_>, call: &str, f: impl FnOnce() -> CoreResult<T> + Send) -> PyResult<T> {
    let r = py.allow_threads(|| catch_unwind(AssertUnwindSafe(f)));
    match r {
        Ok(v) => v.map_err(to_py),
        Err(p) => {
            let msg = p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string())).unwrap_or_default();
            Err(NumericalError::new_err(format!("{call}: internal error ({msg}); the input was not processed")))
        }
    }
}

/// Borrows an (N, k) float64 array as contiguous rows (any N, 0 included), or explains what
/// was expected.
pub fn flat<'a>(name: &str, a: &'a PyReadonlyArray2<'a, f64>, k: usize) -> PyResult<&'a [f64]> {
    let shape = a.shape();
    if shape[0] > 0 && shape[1] != k {
        return Err(DataError::new_err(format!("{name}: expected shape (N, {k}), got {shape:?}")));
    }
    a.as_slice().map_err(|_| DataError::new_err(format!("{name}: array must be C-contiguous")))
}

/// Like `flat`, and every value finite.
pub fn rows<'a>(name: &str, a: &'a PyReadonlyArray2<'a, f64>, k: usize) -> PyResult<&'a [f64]> {
    let shape = a.shape();
    if shape[1] != k {
        return Err(DataError::new_err(format!("{name}: expected shape (N, {k}), got {shape:?}")));
    }
    let s = flat(name, a, k)?;
    crate::error::ensure_finite(name, s, k).map_err(to_py)?;
    Ok(s)
}

/// Three (N, k) float arrays (navigation, std, sensors and the like).
pub type Arrays3<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

pub fn to_2d<'py>(py: Python<'py>, v: Vec<f64>, cols: usize) -> Bound<'py, PyArray2<f64>> {
    let n = v.len().checked_div(cols).unwrap_or(0);
    let mut v = v;
    v.truncate(n * cols);
    numpy::ndarray::Array2::from_shape_vec((n, cols), v).expect("rows of equal length").into_pyarray(py)
}

pub fn vec3(name: &str, v: [f64; 3]) -> PyResult<nalgebra::Vector3<f64>> {
    if v.iter().any(|x| !x.is_finite()) {
        return Err(ConfigError::new_err(format!("{name}: expected 3 finite numbers, got {v:?}")));
    }
    Ok(nalgebra::Vector3::new(v[0], v[1], v[2]))
}
