//! givnav core. The numerics live in their own modules; this file only binds them to Python
//! (feature `python`, turned on by maturin), mapping `CoreError` onto `givnav.GivnavError`.

pub mod error;
pub mod geodesy;
pub mod filter;
pub mod ins;
pub mod io;
pub mod rotation;
pub mod vision;

#[cfg(feature = "python")]
mod py {
    use crate::error::CoreError;
    use crate::filter::config::{GinsConfig, ImuNoise};
    use crate::filter::gins::GinsFilter;
    use crate::filter::gins_batch;
    use crate::filter::sequencer::{Fix, Sequencer};
    use crate::filter::visual::{self, VisualConfig};
    use crate::geodesy::{earth, frames};
    use crate::ins::state::NavState;
    use pyo3::types::PyDict;
    use crate::rotation;
    use crate::error::CoreResult;
    use crate::vision::pnp::{self, Intrinsics, PnpConfig};
    use crate::vision::se3::Pose;
    use nalgebra::{Matrix3, Vector3};
    use numpy::{IntoPyArray, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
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
            r_floor_rel: cfg_f64(d, "r_floor_rel")?,
            adaptive_warmup: cfg_f64(d, "adaptive_warmup").map(|v| v.max(0.0) as usize)?,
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
        let nav0 = nav_init(&init)?;
        let (imu_s, gnss_s, vel_s) = (flat("imu", &imu, 7)?, flat("gnss", &gnss, 7)?, flat("gnss_vel", &gnss_vel, 7)?);
        let inputs = gins_batch::Inputs { imu: imu_s, gnss: gnss_s, gnss_vel: vel_s, t0, init: nav0, output_stride };
        let out = py.allow_threads(|| gins_batch::run(&cfg, &inputs)).map_err(to_py)?;
        gins_output(py, out)
    }

    fn pose_from_4x4(name: &str, m: &[f64]) -> PyResult<Pose> {
        if m.len() != 16 || !m.iter().all(|v| v.is_finite()) {
            return Err(DataError::new_err(format!("{name}: expected a finite 4x4 matrix")));
        }
        Ok(Pose { r: Matrix3::from_row_slice(&[m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]]), t: Vector3::new(m[3], m[7], m[11]) })
    }

    fn pose_to_4x4(p: &Pose, out: &mut Vec<f64>) {
        for i in 0..3 {
            out.extend_from_slice(&[p.r[(i, 0)], p.r[(i, 1)], p.r[(i, 2)], p.t[i]]);
        }
        out.extend_from_slice(&[0.0, 0.0, 0.0, 1.0]);
    }

    fn pnp_inputs<'a>(
        points: &'a PyReadonlyArray2<'a, f64>,
        pixels: &'a PyReadonlyArray2<'a, f64>,
        weights: &'a Option<PyReadonlyArray1<'a, f64>>,
        k: &[f64],
    ) -> PyResult<(&'a [f64], &'a [f64], &'a [f64], Intrinsics)> {
        let pts = rows("points", points, 3)?;
        let uv = rows("pixels", pixels, 2)?;
        if pts.len() / 3 != uv.len() / 2 {
            return Err(DataError::new_err(format!("points has {} rows but pixels has {}", pts.len() / 3, uv.len() / 2)));
        }
        let w: &[f64] = match weights {
            Some(w) => w.as_slice().map_err(|_| DataError::new_err("weights: array must be contiguous"))?,
            None => &[],
        };
        if !w.is_empty() && (w.len() != pts.len() / 3 || w.iter().any(|v| !(v.is_finite() && *v > 0.0))) {
            return Err(DataError::new_err("weights: expected one positive finite weight per point"));
        }
        if k.len() != 4 || k.iter().any(|v| !v.is_finite()) || k[0] <= 0.0 || k[1] <= 0.0 {
            return Err(DataError::new_err("k: expected [fx, fy, cx, cy] with fx, fy > 0"));
        }
        Ok((pts, uv, w, Intrinsics { fx: k[0], fy: k[1], cx: k[2], cy: k[3] }))
    }

    fn pnp_config(max_iterations: usize, rounds: usize, chi2_outlier: f64, huber_delta: Option<f64>, min_inliers: usize, step_tolerance: f64) -> PyResult<PnpConfig> {
        if !(chi2_outlier > 0.0) || max_iterations == 0 || rounds == 0 {
            return Err(ConfigError::new_err("pnp: max_iterations and rounds must be >= 1 and chi2_outlier > 0"));
        }
        let huber_delta = huber_delta.unwrap_or(5.991f64.sqrt());
        if !(huber_delta > 0.0) || !(step_tolerance >= 0.0) {
            return Err(ConfigError::new_err("pnp: huber_delta must be > 0 and step_tolerance >= 0"));
        }
        Ok(PnpConfig { max_iterations, rounds, huber_delta, chi2_outlier, step_tolerance, min_inliers })
    }

    /// Gauss-Newton PnP on SE(3) (paper eq. 1-6) for one frame. points (N,3) world [m],
    /// pixels (N,2) undistorted [px], k [fx, fy, cx, cy], pose (4,4) initial T_cw.
    #[pyfunction]
    #[pyo3(signature = (points, pixels, k, pose, weights=None, max_iterations=10, rounds=3, chi2_outlier=9.21, huber_delta=None, min_inliers=6, step_tolerance=1e-5))]
    #[allow(clippy::too_many_arguments)]
    fn pnp_refine<'py>(
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        pixels: PyReadonlyArray2<'py, f64>,
        k: Vec<f64>,
        pose: PyReadonlyArray2<'py, f64>,
        weights: Option<PyReadonlyArray1<'py, f64>>,
        max_iterations: usize,
        rounds: usize,
        chi2_outlier: f64,
        huber_delta: Option<f64>,
        min_inliers: usize,
        step_tolerance: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (pts, uv, w, kk) = pnp_inputs(&points, &pixels, &weights, &k)?;
        let cfg = pnp_config(max_iterations, rounds, chi2_outlier, huber_delta, min_inliers, step_tolerance)?;
        let init = pose_from_4x4("pose", pose.as_slice().map_err(|_| DataError::new_err("pose: array must be C-contiguous"))?)?;
        let r = pnp::refine(&kk, pts, uv, w, &init, &cfg).map_err(to_py)?;
        let d = PyDict::new(py);
        let mut m = Vec::with_capacity(16);
        pose_to_4x4(&r.pose, &mut m);
        d.set_item("pose", to_2d(py, m, 4))?;
        d.set_item("inliers", numpy::PyArray1::from_vec(py, r.inliers))?;
        d.set_item("n_inliers", r.n_inliers)?;
        d.set_item("iterations", r.iterations)?;
        d.set_item("rms_px", r.rms_px)?;
        d.set_item("status", r.status as u8)?;
        d.set_item("information", to_2d(py, r.information.transpose().as_slice().to_vec(), 6))?;
        Ok(d)
    }

    /// Refines many frames in one call across cores (GIL released). Frame f owns rows
    /// offsets[f]..offsets[f+1] of points/pixels/weights; poses (F,4,4) are the seeds.
    #[pyfunction]
    #[pyo3(signature = (points, pixels, offsets, k, poses, weights=None, max_iterations=10, rounds=3, chi2_outlier=9.21, huber_delta=None, min_inliers=6, step_tolerance=1e-5))]
    #[allow(clippy::too_many_arguments)]
    fn pnp_refine_batch<'py>(
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        pixels: PyReadonlyArray2<'py, f64>,
        offsets: Vec<usize>,
        k: Vec<f64>,
        poses: PyReadonlyArray3<'py, f64>,
        weights: Option<PyReadonlyArray1<'py, f64>>,
        max_iterations: usize,
        rounds: usize,
        chi2_outlier: f64,
        huber_delta: Option<f64>,
        min_inliers: usize,
        step_tolerance: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (pts, uv, w, kk) = pnp_inputs(&points, &pixels, &weights, &k)?;
        let cfg = pnp_config(max_iterations, rounds, chi2_outlier, huber_delta, min_inliers, step_tolerance)?;
        let n = pts.len() / 3;
        let shape = poses.shape();
        if shape.len() != 3 || shape[1] != 4 || shape[2] != 4 {
            return Err(DataError::new_err(format!("poses: expected shape (F, 4, 4), got {shape:?}")));
        }
        let f = shape[0];
        if offsets.len() != f + 1 || offsets[0] != 0 || offsets[f] != n || offsets.windows(2).any(|p| p[1] < p[0]) {
            return Err(DataError::new_err(format!("offsets: expected F+1 = {} non-decreasing values from 0 to {n}", f + 1)));
        }
        let ps = poses.as_slice().map_err(|_| DataError::new_err("poses: array must be C-contiguous"))?;
        let seeds: Vec<Pose> = (0..f).map(|i| pose_from_4x4(&format!("poses[{i}]"), &ps[16 * i..16 * i + 16])).collect::<PyResult<_>>()?;
        let results: Vec<CoreResult<pnp::PnpResult>> = py.allow_threads(|| {
            use rayon::prelude::*;
            (0..f)
                .into_par_iter()
                .map(|i| {
                    let (a, b) = (offsets[i], offsets[i + 1]);
                    let wi = if w.is_empty() { &[][..] } else { &w[a..b] };
                    pnp::refine(&kk, &pts[3 * a..3 * b], &uv[2 * a..2 * b], wi, &seeds[i], &cfg)
                })
                .collect()
        });
        let (mut out_pose, mut inl, mut n_in, mut status, mut rms, mut iters) =
            (Vec::with_capacity(16 * f), Vec::with_capacity(n), Vec::with_capacity(f), Vec::with_capacity(f), Vec::with_capacity(f), Vec::with_capacity(f));
        for r in results {
            let r = r.map_err(to_py)?;
            pose_to_4x4(&r.pose, &mut out_pose);
            inl.extend_from_slice(&r.inliers);
            n_in.push(r.n_inliers as i64);
            status.push(r.status as u8);
            rms.push(r.rms_px);
            iters.push(r.iterations as i64);
        }
        let d = PyDict::new(py);
        d.set_item("poses", numpy::ndarray::Array3::from_shape_vec((f, 4, 4), out_pose).unwrap().into_pyarray(py))?;
        d.set_item("inliers", numpy::PyArray1::from_vec(py, inl))?;
        d.set_item("n_inliers", numpy::PyArray1::from_vec(py, n_in))?;
        d.set_item("status", numpy::PyArray1::from_vec(py, status))?;
        d.set_item("rms_px", numpy::PyArray1::from_vec(py, rms))?;
        d.set_item("iterations", numpy::PyArray1::from_vec(py, iters))?;
        Ok(d)
    }

    /// The second adaptive filter (paper eq. 12-13) over whole aligned streams (GIL released).
    /// rows (K,12): t, segment, has_vis, r_vis ENU, r_nav ENU, nav std ENU [m].
    #[pyfunction]
    fn visual_run<'py>(py: Python<'py>, rows: PyReadonlyArray2<'py, f64>, config: &Bound<'py, PyDict>) -> PyResult<Bound<'py, PyDict>> {
        let cfg = VisualConfig {
            q_vel_psd: cfg_f64(config, "q_vel_psd_m2_s3")?,
            init_pos_std: cfg_f64(config, "init_pos_std_m")?,
            init_vel_std: cfg_f64(config, "init_vel_std_mps")?,
            vis_std: cfg_f64(config, "vis_std_m")?,
            adaptive: cfg_f64(config, "adaptive")? != 0.0,
            fading_b: cfg_f64(config, "fading_b")?,
            r_floor: cfg_f64(config, "r_floor_m2")?,
            gate_chi2: cfg_f64(config, "gate_chi2")?,
            smooth: cfg_f64(config, "smooth")? != 0.0,
        };
        let r = flat("rows", &rows, visual::IN_COLS)?;
        let out = py.allow_threads(|| visual::run(&cfg, r)).map_err(to_py)?;
        let d = PyDict::new(py);
        d.set_item("fused", to_2d(py, out.fused, 3))?;
        d.set_item("state", to_2d(py, out.state, 6))?;
        d.set_item("std", to_2d(py, out.std, 6))?;
        d.set_item("flag", numpy::PyArray1::from_vec(py, out.flag))?;
        d.set_item("nis", numpy::PyArray1::from_vec(py, out.nis))?;
        d.set_item("r_diag", to_2d(py, out.r_diag, 3))?;
        d.set_item("fallbacks", out.fallbacks)?;
        d.set_item("resets", out.resets)?;
        Ok(d)
    }

    fn nav_init(init: &[f64]) -> PyResult<NavState> {
        if init.len() != 9 || init.iter().any(|v| !v.is_finite()) {
            return Err(DataError::new_err("init: expected 9 finite numbers [lat, lon, h, vN, vE, vD, roll, pitch, yaw]"));
        }
        Ok(NavState::new(
            Vector3::new(init[0], init[1], init[2]),
            Vector3::new(init[3], init[4], init[5]),
            Vector3::new(init[6], init[7], init[8]),
        ))
    }

    fn gins_output<'py>(py: Python<'py>, out: gins_batch::BatchOutput) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("nav", to_2d(py, out.nav, gins_batch::NAV_COLS))?;
        d.set_item("std", to_2d(py, out.std, gins_batch::STD_COLS))?;
        d.set_item("sensors", to_2d(py, out.sensors, 12))?;
        d.set_item("updates", updates_array(py, &out.updates))?;
        d.set_item("fallbacks_pos", out.fallbacks_pos)?;
        d.set_item("fallbacks_vel", out.fallbacks_vel)?;
        d.set_item("gaps", out.gaps)?;
        d.set_item("imu_used", out.imu_used)?;
        Ok(d)
    }

    /// Many independent GNSS/INS filters in one call (one per log or per parameter set), spread
    /// over `threads` cores (default: all) with the GIL released. Each list holds one entry per
    /// run; the result is a list of the dicts `gins_run` returns, in order. A run that fails
    /// raises for the whole call, naming the run.
    #[pyfunction]
    #[pyo3(signature = (imus, gnss, gnss_vel, t0s, inits, configs, output_stride=1, threads=None))]
    #[allow(clippy::too_many_arguments)]
    fn gins_run_many<'py>(
        py: Python<'py>,
        imus: Vec<PyReadonlyArray2<'py, f64>>,
        gnss: Vec<PyReadonlyArray2<'py, f64>>,
        gnss_vel: Vec<PyReadonlyArray2<'py, f64>>,
        t0s: Vec<f64>,
        inits: Vec<Vec<f64>>,
        configs: Vec<Bound<'py, PyDict>>,
        output_stride: usize,
        threads: Option<usize>,
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let n = imus.len();
        if [gnss.len(), gnss_vel.len(), t0s.len(), inits.len(), configs.len()].iter().any(|&k| k != n) {
            return Err(DataError::new_err(format!("gins_run_many: every list needs {n} entries (one per run)")));
        }
        let mut inputs = Vec::with_capacity(n);
        let mut cfgs = Vec::with_capacity(n);
        for i in 0..n {
            let tag = |e: PyErr| DataError::new_err(format!("run {i}: {e}"));
            cfgs.push(gins_config(&configs[i]).map_err(tag)?);
            inputs.push(gins_batch::Inputs {
                imu: flat("imu", &imus[i], 7).map_err(tag)?,
                gnss: flat("gnss", &gnss[i], 7).map_err(tag)?,
                gnss_vel: flat("gnss_vel", &gnss_vel[i], 7).map_err(tag)?,
                t0: t0s[i],
                init: nav_init(&inits[i]).map_err(tag)?,
                output_stride,
            });
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.unwrap_or(0))
            .build()
            .map_err(|e| ConfigError::new_err(format!("threads: {e}")))?;
        let outs: Vec<CoreResult<gins_batch::BatchOutput>> = py.allow_threads(|| {
            use rayon::prelude::*;
            pool.install(|| (0..n).into_par_iter().map(|i| gins_batch::run(&cfgs[i], &inputs[i])).collect())
        });
        outs.into_iter()
            .enumerate()
            .map(|(i, o)| gins_output(py, o.map_err(|e| to_py(match e {
                CoreError::Data(m) => CoreError::Data(format!("run {i}: {m}")),
                CoreError::Config(m) => CoreError::Config(format!("run {i}: {m}")),
                CoreError::Numerical(m) => CoreError::Numerical(format!("run {i}: {m}")),
            }))?))
            .collect()
    }

    fn updates_array<'py>(py: Python<'py>, ups: &[crate::filter::gins::UpdateRecord]) -> Bound<'py, PyArray2<f64>> {
        let mut upd = Vec::with_capacity(ups.len() * 10);
        for u in ups {
            upd.extend_from_slice(&[
                u.t, u.kind as f64, u.accepted as u8 as f64, u.nis, u.innovation.x, u.innovation.y, u.innovation.z,
                u.r_diag.x, u.r_diag.y, u.r_diag.z,
            ]);
        }
        to_2d(py, upd, 10)
    }

    /// The GNSS/INS filter fed sample by sample (real time, or logs too large to hold):
    /// push IMU rows and GNSS fixes in any chunk sizes, pull the state. Fixes must be pushed
    /// before the IMU data that passes their time; a fix for a time already passed is counted
    /// in `late` and not applied. Same arithmetic as `gins_run`.
    #[pyclass(module = "givnav._core")]
    struct GinsStream {
        seq: Sequencer,
    }

    #[pymethods]
    impl GinsStream {
        #[new]
        #[pyo3(signature = (t0, init, config, nominal_dt=None))]
        fn new(t0: f64, init: Vec<f64>, config: &Bound<'_, PyDict>, nominal_dt: Option<f64>) -> PyResult<Self> {
            let cfg = gins_config(config)?;
            let kf = GinsFilter::new(cfg, nav_init(&init)?, t0).map_err(to_py)?;
            if let Some(d) = nominal_dt {
                if !(d.is_finite() && d > 0.0) {
                    return Err(DataError::new_err(format!("nominal_dt must be > 0 s, got {d}")));
                }
            }
            Ok(GinsStream { seq: Sequencer::new(kf, t0, nominal_dt) })
        }

        /// IMU rows (N,7) [t, dtheta xyz rad, dvel xyz m/s] in body FRD; returns the navigation
        /// rows (K,10) [t, lat, lon, h, vN, vE, vD, roll, pitch, yaw] of the samples processed.
        fn push_imu<'py>(&mut self, py: Python<'py>, rows: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
            let data = flat("imu", &rows, gins_batch::IMU_COLS)?;
            let seq = &mut self.seq;
            let out = py.allow_threads(|| -> CoreResult<Vec<f64>> {
                let mut out = gins_batch::BatchOutput::default();
                for (k, r) in data.chunks_exact(gins_batch::IMU_COLS).enumerate() {
                    if seq.push_imu(r)? {
                        seq.check(k)?;
                        gins_batch::write_epoch(&mut out, &seq.kf);
                    }
                }
                Ok(out.nav)
            }).map_err(to_py)?;
            Ok(to_2d(py, out, gins_batch::NAV_COLS))
        }

        /// Position fixes (M,7) [t, lat, lon rad, h m, std N E D m].
        fn push_gnss(&mut self, rows: PyReadonlyArray2<'_, f64>) -> PyResult<()> {
            for (i, r) in flat("gnss", &rows, 7)?.chunks_exact(7).enumerate() {
                self.seq.push_position(Fix::from_row("gnss", i, r).map_err(to_py)?).map_err(to_py)?;
            }
            Ok(())
        }

        /// Velocity fixes (M,7) [t, vN, vE, vD m/s, std N E D m/s].
        fn push_gnss_vel(&mut self, rows: PyReadonlyArray2<'_, f64>) -> PyResult<()> {
            for (i, r) in flat("gnss_vel", &rows, 7)?.chunks_exact(7).enumerate() {
                self.seq.push_velocity(Fix::from_row("gnss_vel", i, r).map_err(to_py)?).map_err(to_py)?;
            }
            Ok(())
        }

        /// The current state: t, llh, v_ned, rpy, std (21), sensors (12), covariance (21,21).
        fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
            let kf = &self.seq.kf;
            let d = PyDict::new(py);
            d.set_item("t", kf.t)?;
            d.set_item("llh", kf.nav.llh.as_slice().to_vec())?;
            d.set_item("v_ned", kf.nav.v_ned.as_slice().to_vec())?;
            d.set_item("rpy", kf.nav.euler().as_slice().to_vec())?;
            d.set_item("std", kf.std().as_slice().to_vec())?;
            let sensors: Vec<f64> = kf.bg.iter().chain(kf.ba.iter()).chain(kf.sg.iter()).chain(kf.sa.iter()).copied().collect();
            d.set_item("sensors", sensors)?;
            // P is symmetric, so its column-major storage reads as row-major
            d.set_item("cov", to_2d(py, kf.p.as_slice().to_vec(), 21))?;
            Ok(d)
        }

        /// The update records (K,10) since the last call, as in `gins_run`'s "updates".
        fn take_updates<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
            let ups = std::mem::take(&mut self.seq.updates);
            updates_array(py, &ups)
        }

        /// Counters: imu_used, gaps, late, pending_gnss, pending_vel, fallbacks_pos, fallbacks_vel.
        fn counters<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
            let d = PyDict::new(py);
            let (pp, pv) = self.seq.pending();
            let (fp, fv) = self.seq.kf.adaptive_fallbacks();
            d.set_item("imu_used", self.seq.imu_used)?;
            d.set_item("gaps", self.seq.gaps)?;
            d.set_item("late", self.seq.late)?;
            d.set_item("pending_gnss", pp)?;
            d.set_item("pending_vel", pv)?;
            d.set_item("fallbacks_pos", fp)?;
            d.set_item("fallbacks_vel", fv)?;
            Ok(d)
        }
    }

    /// Formats a (N, C) array as text lines with `decimals[c]` decimals per column (negative:
    /// integer), GIL released; returns the bytes to write.
    #[pyfunction]
    fn format_table<'py>(py: Python<'py>, rows: PyReadonlyArray2<'py, f64>, decimals: Vec<i32>) -> PyResult<Bound<'py, pyo3::types::PyBytes>> {
        let data = flat("rows", &rows, decimals.len())?;
        let text = py.allow_threads(|| crate::io::table::format_table(data, &decimals)).map_err(to_py)?;
        Ok(pyo3::types::PyBytes::new(py, text.as_bytes()))
    }

    /// IMU increments (N-1, 7) [t, dtheta xyz, dvel xyz] exactly consistent with the
    /// mechanization, from truth rows (N, 10) [t, lat, lon, h, vN, vE, vD, roll, pitch, yaw].
    #[pyfunction]
    fn imu_from_truth<'py>(py: Python<'py>, truth: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let data = flat("truth", &truth, crate::ins::synthesis::TRUTH_COLS)?;
        let out = py.allow_threads(|| crate::ins::synthesis::synthesize(data)).map_err(to_py)?;
        Ok(to_2d(py, out, 7))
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
        m.add_function(wrap_pyfunction!(gins_run_many, m)?)?;
        m.add_class::<GinsStream>()?;
        m.add_function(wrap_pyfunction!(format_table, m)?)?;
        m.add_function(wrap_pyfunction!(imu_from_truth, m)?)?;
        m.add_function(wrap_pyfunction!(pnp_refine, m)?)?;
        m.add_function(wrap_pyfunction!(visual_run, m)?)?;
        m.add_function(wrap_pyfunction!(pnp_refine_batch, m)?)?;
        m.add("__version__", env!("CARGO_PKG_VERSION"))?;
        Ok(())
    }
}
