//! givnav core. The numerics live in their own modules; this file only binds them to Python
//! (feature `python`, turned on by maturin), mapping `CoreError` onto `givnav.GivnavError`.

pub mod error;
pub mod geodesy;
pub mod filter;
pub mod ins;
pub mod rotation;

#[cfg(feature = "python")]
mod py {
    use crate::error::CoreError;
    use crate::filter::config::{GinsConfig, ImuNoise};
    use crate::filter::gins_batch;
    use crate::geodesy::{earth, frames};
    use crate::ins::state::NavState;
    use pyo3::types::PyDict;
    use crate::rotation;
    use nalgebra::{Matrix3, Vector3};
    use numpy::{IntoPyArray, PyArray2, PyArray3, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
    use pyo3::create_exception;
    use pyo3::exceptions::PyException;
    use pyo3::prelude::*;

    create_exception!(givnav, GivnavError, PyException, "Base of every givnav error.");
    create_exception!(givnav, FormatError, GivnavError, "A file is not in the expected format (file and line named).");
    create_exception!(givnav, ConfigError, GivnavError, "A configuration value cannot be right (key named).");
    create_exception!(givnav, DataError, GivnavError, "Input arrays are malformed: wrong shape, NaN, times out of order.");
    create_exception!(givnav, NumericalError, GivnavError, "A numerical failure: singular system, divergence.");

    fn to_py(e: CoreError) -> PyErr {
        match e {
            CoreError::Data(m) => DataError::new_err(m),
            CoreError::Config(m) => ConfigError::new_err(m),
            CoreError::Numerical(m) => NumericalError::new_err(m),
        }
    }

    /// Borrows an (N, k) float64 array as contiguous rows, or explains what was expected.
    fn rows<'a>(name: &str, a: &'a PyReadonlyArray2<'a, f64>, k: usize) -> PyResult<&'a [f64]> {
        let shape = a.shape();
        if shape[1] != k {
            return Err(DataError::new_err(format!("{name}: expected shape (N, {k}), got {shape:?}")));
        }
        let s = a.as_slice().map_err(|_| DataError::new_err(format!("{name}: array must be C-contiguous")))?;
        crate::error::ensure_finite(name, s, k).map_err(to_py)?;
        Ok(s)
    }

    fn map_rows3<'py>(
        py: Python<'py>,
        name: &str,
        a: PyReadonlyArray2<'py, f64>,
        f: impl Fn(&Vector3<f64>) -> Vector3<f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let s = rows(name, &a, 3)?;
        let mut out = Vec::with_capacity(s.len());
        for r in s.chunks_exact(3) {
            let v = f(&Vector3::new(r[0], r[1], r[2]));
            out.extend_from_slice(v.as_slice());
        }
        let n = s.len() / 3;
        Ok(numpy::ndarray::Array2::from_shape_vec((n, 3), out).unwrap().into_pyarray(py))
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

    fn mats_from_rows<'py>(
        py: Python<'py>,
        name: &str,
        a: PyReadonlyArray2<'py, f64>,
        f: impl Fn(&Vector3<f64>) -> Matrix3<f64>,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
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
        Ok(numpy::ndarray::Array3::from_shape_vec((n, 3, 3), out).unwrap().into_pyarray(py))
    }

    fn mats<'a>(name: &str, a: &'a PyReadonlyArray3<'a, f64>) -> PyResult<Vec<Matrix3<f64>>> {
        let shape = a.shape();
        if shape[1] != 3 || shape[2] != 3 {
            return Err(DataError::new_err(format!("{name}: expected shape (N, 3, 3), got {shape:?}")));
        }
        let s = a.as_slice().map_err(|_| DataError::new_err(format!("{name}: array must be C-contiguous")))?;
        crate::error::ensure_finite(name, s, 9).map_err(to_py)?;
        Ok(s.chunks_exact(9).map(|c| Matrix3::from_row_slice(c)).collect())
    }

    fn rows_from_mats<'py>(
        py: Python<'py>,
        name: &str,
        a: PyReadonlyArray3<'py, f64>,
        f: impl Fn(&Matrix3<f64>) -> Vector3<f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let ms = mats(name, &a)?;
        let mut out = Vec::with_capacity(ms.len() * 3);
        for m in &ms {
            out.extend_from_slice(f(m).as_slice());
        }
        Ok(numpy::ndarray::Array2::from_shape_vec((ms.len(), 3), out).unwrap().into_pyarray(py))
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

    fn cfg_f64(d: &Bound<'_, PyDict>, key: &str) -> PyResult<f64> {
        match d.get_item(key)? {
            Some(v) => v.extract::<f64>().map_err(|_| ConfigError::new_err(format!("config key {key:?}: expected a number"))),
            None => Err(ConfigError::new_err(format!("config key {key:?} is missing"))),
        }
    }

    fn cfg_vec3(d: &Bound<'_, PyDict>, key: &str) -> PyResult<Vector3<f64>> {
        match d.get_item(key)? {
            Some(v) => {
                let a: Vec<f64> = v.extract().map_err(|_| ConfigError::new_err(format!("config key {key:?}: expected 3 numbers")))?;
                if a.len() != 3 {
                    return Err(ConfigError::new_err(format!("config key {key:?}: expected 3 numbers, got {}", a.len())));
                }
                Ok(Vector3::new(a[0], a[1], a[2]))
            }
            None => Err(ConfigError::new_err(format!("config key {key:?} is missing"))),
        }
    }

    fn gins_config(d: &Bound<'_, PyDict>) -> PyResult<GinsConfig> {
        let noise = ImuNoise {
            arw: cfg_f64(d, "arw_rad_per_sqrt_s")?,
            vrw: cfg_f64(d, "vrw_mps_per_sqrt_s")?,
            gyro_bias_std: cfg_f64(d, "gyro_bias_std_rad_s")?,
            accel_bias_std: cfg_f64(d, "accel_bias_std_mps2")?,
            gyro_scale_std: cfg_f64(d, "gyro_scale_std")?,
            accel_scale_std: cfg_f64(d, "accel_scale_std")?,
            corr_time: cfg_f64(d, "corr_time_s")?,
        };
        Ok(GinsConfig {
            noise,
            init_pos_std: cfg_vec3(d, "init_pos_std_m")?,
            init_vel_std: cfg_vec3(d, "init_vel_std_mps")?,
            init_att_std: cfg_vec3(d, "init_att_std_rad")?,
            init_bg: cfg_vec3(d, "init_gyro_bias_rad_s")?,
            init_ba: cfg_vec3(d, "init_accel_bias_mps2")?,
            lever_arm: cfg_vec3(d, "lever_arm_m")?,
            adaptive: cfg_f64(d, "adaptive")? != 0.0,
            fading_b: cfg_f64(d, "fading_b")?,
            r_floor_pos: cfg_f64(d, "r_floor_pos_m2")?,
            r_floor_vel: cfg_f64(d, "r_floor_vel_m2s2")?,
            gate_chi2: cfg_f64(d, "gate_chi2")?,
            use_velocity: cfg_f64(d, "use_velocity")? != 0.0,
        })
    }

    fn flat<'a>(name: &str, a: &'a PyReadonlyArray2<'a, f64>, k: usize) -> PyResult<&'a [f64]> {
        let shape = a.shape();
        if shape[0] > 0 && shape[1] != k {
            return Err(DataError::new_err(format!("{name}: expected shape (N, {k}), got {shape:?}")));
        }
        a.as_slice().map_err(|_| DataError::new_err(format!("{name}: array must be C-contiguous")))
    }

    fn to_2d<'py>(py: Python<'py>, v: Vec<f64>, cols: usize) -> Bound<'py, PyArray2<f64>> {
        let n = v.len() / cols;
        numpy::ndarray::Array2::from_shape_vec((n, cols), v).expect("rows of equal length").into_pyarray(py)
    }

    /// Runs the 21-state GNSS/INS filter over a whole log (GIL released).
    /// imu (N,7) [t, dtheta xyz rad, dvel xyz m/s] body FRD; gnss (M,7) [t, lat, lon rad, h m,
    /// std N E D m]; gnss_vel (K,7) [t, vN vE vD, std]; init [lat, lon, h, vN, vE, vD, roll, pitch, yaw].
    #[pyfunction]
    #[pyo3(signature = (imu, gnss, gnss_vel, t0, init, config, output_stride=1))]
    fn gins_run<'py>(
        py: Python<'py>,
        imu: PyReadonlyArray2<'py, f64>,
        gnss: PyReadonlyArray2<'py, f64>,
        gnss_vel: PyReadonlyArray2<'py, f64>,
        t0: f64,
        init: Vec<f64>,
        config: &Bound<'py, PyDict>,
        output_stride: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let cfg = gins_config(config)?;
        if init.len() != 9 || init.iter().any(|v| !v.is_finite()) {
            return Err(DataError::new_err("init: expected 9 finite numbers [lat, lon, h, vN, vE, vD, roll, pitch, yaw]"));
        }
        let nav0 = NavState::new(
            Vector3::new(init[0], init[1], init[2]),
            Vector3::new(init[3], init[4], init[5]),
            Vector3::new(init[6], init[7], init[8]),
        );
        let (imu_s, gnss_s, vel_s) = (flat("imu", &imu, 7)?, flat("gnss", &gnss, 7)?, flat("gnss_vel", &gnss_vel, 7)?);
        let inputs = gins_batch::Inputs { imu: imu_s, gnss: gnss_s, gnss_vel: vel_s, t0, init: nav0, output_stride };
        let out = py.allow_threads(|| gins_batch::run(&cfg, &inputs)).map_err(to_py)?;
        let d = PyDict::new(py);
        d.set_item("nav", to_2d(py, out.nav, gins_batch::NAV_COLS))?;
        d.set_item("std", to_2d(py, out.std, gins_batch::STD_COLS))?;
        d.set_item("sensors", to_2d(py, out.sensors, 12))?;
        let mut upd = Vec::with_capacity(out.updates.len() * 10);
        for u in &out.updates {
            upd.extend_from_slice(&[
                u.t, u.kind as f64, u.accepted as u8 as f64, u.nis, u.innovation.x, u.innovation.y, u.innovation.z,
                u.r_diag.x, u.r_diag.y, u.r_diag.z,
            ]);
        }
        d.set_item("updates", to_2d(py, upd, 10))?;
        d.set_item("fallbacks_pos", out.fallbacks_pos)?;
        d.set_item("fallbacks_vel", out.fallbacks_vel)?;
        d.set_item("gaps", out.gaps)?;
        d.set_item("imu_used", out.imu_used)?;
        Ok(d)
    }

    #[pymodule]
    fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
        let py = m.py();
        m.add("GivnavError", py.get_type::<GivnavError>())?;
        m.add("FormatError", py.get_type::<FormatError>())?;
        m.add("ConfigError", py.get_type::<ConfigError>())?;
        m.add("DataError", py.get_type::<DataError>())?;
        m.add("NumericalError", py.get_type::<NumericalError>())?;
        m.add_function(wrap_pyfunction!(llh_to_ecef, m)?)?;
        m.add_function(wrap_pyfunction!(ecef_to_llh, m)?)?;
        m.add_function(wrap_pyfunction!(so3_exp, m)?)?;
        m.add_function(wrap_pyfunction!(so3_log, m)?)?;
        m.add_function(wrap_pyfunction!(euler_to_dcm, m)?)?;
        m.add_function(wrap_pyfunction!(dcm_to_euler, m)?)?;
        m.add_function(wrap_pyfunction!(normal_gravity, m)?)?;
        m.add_function(wrap_pyfunction!(radii, m)?)?;
        m.add_function(wrap_pyfunction!(gins_run, m)?)?;
        m.add("__version__", env!("CARGO_PKG_VERSION"))?;
        Ok(())
    }
}
