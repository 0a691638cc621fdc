//! Bindings of `geodesy` and `rotation`: whole arrays of points and rotations.

use super::convert::{rows, to_2d, DataError};
use crate::geodesy::{earth, frames};
use crate::rotation;
use nalgebra::{Matrix3, Vector3};
use numpy::{IntoPyArray, PyArray2, PyArray3, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;

fn map_rows3<'py>(py: Python<'py>, name: &str, a: PyReadonlyArray2<'py, f64>, f: impl Fn(&Vector3<f64>) -> Vector3<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let s = rows(name, &a, 3)?;
    let mut out = Vec::with_capacity(s.len());
    for r in s.chunks_exact(3) {
        out.extend_from_slice(f(&Vector3::new(r[0], r[1], r[2])).as_slice());
    }
    Ok(to_2d(py, out, 3))
}

/// (N,3) [lat rad, lon rad, h m] -> (N,3) ECEF m.
#[pyfunction]
fn llh_to_ecef<'py>(py: Python<'py>, llh: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    map_rows3(py, "llh", llh, frames::llh_to_ecef)
}

/// (N,3) ECEF m -> (N,3) [lat rad, lon rad, h m].
#[pyfunction]
fn ecef_to_llh<'py>(py: Python<'py>, ecef: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    map_rows3(py, "ecef", ecef, frames::ecef_to_llh)
}

fn mats_from_rows<'py>(py: Python<'py>, name: &str, a: PyReadonlyArray2<'py, f64>, f: impl Fn(&Vector3<f64>) -> Matrix3<f64>) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let s = rows(name, &a, 3)?;
    let n = s.len() / 3;
    let mut out = Vec::with_capacity(n * 9);
    for r in s.chunks_exact(3) {
        let m = f(&Vector3::new(r[0], r[1], r[2]));
        for i in 0..3 {
            for j in 0..3 {
                out.push(m[(i, j)]);
            }
        }
    }
    Ok(numpy::ndarray::Array3::from_shape_vec((n, 3, 3), out).expect("n x 3 x 3").into_pyarray(py))
}

fn rows_from_mats<'py>(py: Python<'py>, name: &str, a: PyReadonlyArray3<'py, f64>, f: impl Fn(&Matrix3<f64>) -> Vector3<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let shape = a.shape();
    if shape[1] != 3 || shape[2] != 3 {
        return Err(DataError::new_err(format!("{name}: expected shape (N, 3, 3), got {shape:?}")));
    }
    let s = a.as_slice().map_err(|_| DataError::new_err(format!("{name}: array must be C-contiguous")))?;
    crate::error::ensure_finite(name, s, 9).map_err(super::convert::to_py)?;
    let mut out = Vec::with_capacity(s.len() / 3);
    for c in s.chunks_exact(9) {
        out.extend_from_slice(f(&Matrix3::from_row_slice(c)).as_slice());
    }
    Ok(to_2d(py, out, 3))
}

/// (N,3) rotation vectors -> (N,3,3) DCMs.
#[pyfunction]
fn so3_exp<'py>(py: Python<'py>, phi: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray3<f64>>> {
    mats_from_rows(py, "phi", phi, rotation::so3_exp)
}

/// (N,3) [roll, pitch, yaw] rad -> (N,3,3) C_nb.
#[pyfunction]
fn euler_to_dcm<'py>(py: Python<'py>, rpy: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray3<f64>>> {
    mats_from_rows(py, "rpy", rpy, rotation::euler_to_dcm)
}

/// (N,3,3) DCMs -> (N,3) rotation vectors.
#[pyfunction]
fn so3_log<'py>(py: Python<'py>, r: PyReadonlyArray3<'py, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    rows_from_mats(py, "r", r, rotation::so3_log)
}

/// (N,3,3) C_nb -> (N,3) [roll, pitch, yaw] rad.
#[pyfunction]
fn dcm_to_euler<'py>(py: Python<'py>, c: PyReadonlyArray3<'py, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    rows_from_mats(py, "c", c, rotation::dcm_to_euler)
}

/// Normal gravity [m/s^2] at latitude [rad] and ellipsoidal height [m].
#[pyfunction]
fn normal_gravity(lat_rad: f64, h_m: f64) -> f64 {
    earth::normal_gravity(lat_rad, h_m)
}

/// (meridian M, prime vertical N) radii of curvature [m] at latitude [rad].
#[pyfunction]
fn radii(lat_rad: f64) -> (f64, f64) {
    (earth::meridian_radius(lat_rad), earth::prime_vertical_radius(lat_rad))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(llh_to_ecef, m)?)?;
    m.add_function(wrap_pyfunction!(ecef_to_llh, m)?)?;
    m.add_function(wrap_pyfunction!(so3_exp, m)?)?;
    m.add_function(wrap_pyfunction!(so3_log, m)?)?;
    m.add_function(wrap_pyfunction!(euler_to_dcm, m)?)?;
    m.add_function(wrap_pyfunction!(dcm_to_euler, m)?)?;
    m.add_function(wrap_pyfunction!(normal_gravity, m)?)?;
    m.add_function(wrap_pyfunction!(radii, m)?)?;
    m.add("OMEGA_E", earth::OMEGA_E)?;
    m.add("WGS84_A", earth::WGS84_A)?;
    m.add("WGS84_F", earth::WGS84_F)?;
    Ok(())
}
