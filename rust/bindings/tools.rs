//! Bindings of `io::table` (fast text output) and `ins::synthesis` (IMU from a trajectory).

use super::convert::{flat, guarded, to_2d};
use numpy::{PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;

/// Formats a (N, C) array as text lines with `decimals[c]` decimals per column (negative:
/// integer), GIL released; returns the bytes to write.
#[pyfunction]
fn format_table<'py>(py: Python<'py>, rows: PyReadonlyArray2<'py, f64>, decimals: Vec<i32>) -> PyResult<Bound<'py, pyo3::types::PyBytes>> {
    let data = flat("rows", &rows, decimals.len())?;
    let text = guarded(py, "format_table", || crate::io::table::format_table(data, &decimals))?;
    Ok(pyo3::types::PyBytes::new(py, text.as_bytes()))
}

/// IMU increments (N-1, 7) [t, dtheta xyz, dvel xyz] exactly consistent with the
/// mechanization, from truth rows (N, 10) [t, lat, lon, h, vN, vE, vD, roll, pitch, yaw].
#[pyfunction]
fn imu_from_truth<'py>(py: Python<'py>, truth: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let data = flat("truth", &truth, crate::ins::synthesis::TRUTH_COLS)?;
    let out = guarded(py, "imu_from_truth", || crate::ins::synthesis::synthesize(data))?;
    Ok(to_2d(py, out, 7))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(format_table, m)?)?;
    m.add_function(wrap_pyfunction!(imu_from_truth, m)?)?;
    Ok(())
}
