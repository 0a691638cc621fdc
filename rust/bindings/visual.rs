//! Bindings of `filter::visual`: the second adaptive filter (paper eq. 12-13) and the
//! likelihood fit of its navigation-error model.

use super::convert::{flat, guarded, to_2d, to_py};
use crate::filter::visual::{self, VisualConfig};
use numpy::{PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;

/// The visual filter's configuration (SI), checked on construction.
#[pyclass(module = "givnav._core", name = "VisualCoreConfig", frozen)]
#[derive(Clone)]
pub struct PyVisualConfig {
    pub inner: VisualConfig,
}

#[pymethods]
impl PyVisualConfig {
    #[new]
    #[pyo3(signature = (*, q_vel_psd_m2_s3=0.0, init_vel_std_mps=1e-3, nav_sigma_h_m=3.0, nav_sigma_v_m=9.0, nav_tau_s=30.0,
        white_std_m=0.3, adaptive=true, fading_b=0.97, r_floor_m2=1e-4, gate_chi2=0.0, smooth=false, vo_var_scale=1.0,
        yaw_walk_rad_per_sqrt_m=0.0, scale_std=0.0, heading_rate_std_rad_s=0.0, heading_rate_rw_rad_s_sqrt_s=0.0,
        heading_white_rad=0.0, heading_offset_std_rad=0.0))]
    #[allow(clippy::too_many_arguments)]
    fn new(q_vel_psd_m2_s3: f64, init_vel_std_mps: f64, nav_sigma_h_m: f64, nav_sigma_v_m: f64, nav_tau_s: f64, white_std_m: f64,
           adaptive: bool, fading_b: f64, r_floor_m2: f64, gate_chi2: f64, smooth: bool, vo_var_scale: f64,
           yaw_walk_rad_per_sqrt_m: f64, scale_std: f64, heading_rate_std_rad_s: f64, heading_rate_rw_rad_s_sqrt_s: f64,
           heading_white_rad: f64, heading_offset_std_rad: f64) -> PyResult<Self> {
        let inner = VisualConfig {
            q_vel_psd: q_vel_psd_m2_s3,
            init_vel_std: init_vel_std_mps,
            nav_sigma_h: nav_sigma_h_m,
            nav_sigma_v: nav_sigma_v_m,
            nav_tau: nav_tau_s,
            white_std: white_std_m,
            adaptive,
            fading_b,
            r_floor: r_floor_m2,
            gate_chi2,
            smooth,
            vo_var_scale,
            yaw_walk: yaw_walk_rad_per_sqrt_m,
            scale_std,
            heading_rate_std: heading_rate_std_rad_s,
            heading_rate_rw: heading_rate_rw_rad_s_sqrt_s,
            heading_white: heading_white_rad,
            heading_offset_std: heading_offset_std_rad,
        };
        inner.validate().map_err(to_py)?;
        Ok(PyVisualConfig { inner })
    }

    fn __repr__(&self) -> String {
        format!("VisualCoreConfig({:?})", self.inner)
    }
}

/// The visual filter's results per row: fused ENU position, state (`VISUAL_STATE`: dr_vis, dv_vis,
/// dr_nav, b_nav, dpsi_vis, ds_vis, dr_pin, dw_vis, c_head, dr_head, dpsi_nav) and its std, flag (index into `VISUAL_FLAGS`), NIS,
/// R diagonal; adaptive-R fallbacks, adapted updates and updates whose R was not identifiable,
/// segment resets and the -2 log-likelihood of the horizontal innovations.
#[pyclass(module = "givnav._core", frozen, get_all)]
pub struct VisualOutput {
    fused: Py<PyArray2<f64>>,
    state: Py<PyArray2<f64>>,
    std: Py<PyArray2<f64>>,
    flag: Py<PyArray1<u8>>,
    nis: Py<PyArray1<f64>>,
    r_diag: Py<PyArray2<f64>>,
    fallbacks: usize,
    adapted: usize,
    not_identifiable: usize,
    resets: usize,
    neg2_log_likelihood: f64,
}

/// The second adaptive filter (paper eq. 12-13) over whole aligned streams (GIL released).
/// rows (K, VISUAL_IN_COLS): t, segment, has_vis, r_vis ENU, r_nav ENU, nav std ENU [m], VO
/// variance increment ENU [m^2], initial VO error variance at a segment start ENU [m^2], prior
/// variance of the navigation's constant error over the segment ENU [m^2], the VO heading
/// error's variance at a segment start [rad^2], the start's offset from the alignment's pin E, N [m],
/// the VO walk's variance still to come before the epoch the alignment pins ENU [m^2], the heading
/// measurement [rad] and its variance [rad^2] (0: none), the time from the segment start to the
/// epoch whose heading the alignment pins [s] and the start's position error per unit heading
/// rate E, N [m s/rad].
#[pyfunction]
fn visual_run<'py>(py: Python<'py>, rows: PyReadonlyArray2<'py, f64>, config: &PyVisualConfig) -> PyResult<VisualOutput> {
    let r = flat("rows", &rows, visual::IN_COLS)?;
    let cfg = &config.inner;
    let out = guarded(py, "visual_run", || visual::run(cfg, r))?;
    Ok(VisualOutput {
        fused: to_2d(py, out.fused, 3).unbind(),
        state: to_2d(py, out.state, visual::NX).unbind(),
        std: to_2d(py, out.std, visual::NX).unbind(),
        flag: PyArray1::from_vec(py, out.flag).unbind(),
        nis: PyArray1::from_vec(py, out.nis).unbind(),
        r_diag: to_2d(py, out.r_diag, 3).unbind(),
        fallbacks: out.fallbacks,
        adapted: out.adapted,
        not_identifiable: out.not_identifiable,
        resets: out.resets,
        neg2_log_likelihood: out.neg2_log_likelihood,
    })
}

/// Maximum-likelihood navigation-error model (sigma_h [m], tau [s], white std [m]), scale of
/// the VO's variance and VO heading walk [rad/sqrt(m)] over the grids, the filter run for each
/// candidate across cores; returns (sigma_h, tau, white, VO variance scale, heading walk,
/// -2 log L, table (C,6) of every candidate).
type FitTuple<'py> = (f64, f64, f64, f64, f64, f64, Bound<'py, PyArray2<f64>>);

#[pyfunction]
#[pyo3(signature = (rows, config, sigmas_m, taus_s, whites_m, vo_var_scales=vec![1.0], yaw_walks_rad_per_sqrt_m=vec![0.0]))]
#[allow(clippy::too_many_arguments)]
fn visual_fit<'py>(py: Python<'py>, rows: PyReadonlyArray2<'py, f64>, config: &PyVisualConfig, sigmas_m: Vec<f64>, taus_s: Vec<f64>,
                   whites_m: Vec<f64>, vo_var_scales: Vec<f64>, yaw_walks_rad_per_sqrt_m: Vec<f64>) -> PyResult<FitTuple<'py>> {
    let r = flat("rows", &rows, visual::IN_COLS)?;
    let cfg = &config.inner;
    let grid = visual::FitGrid { sigmas: &sigmas_m, taus: &taus_s, whites: &whites_m, vo_scales: &vo_var_scales,
                                 yaw_walks: &yaw_walks_rad_per_sqrt_m };
    let f = guarded(py, "visual_fit", || visual::fit(cfg, r, &grid))?;
    let table: Vec<f64> = f.table.iter().flatten().copied().collect();
    Ok((f.nav_sigma_h, f.nav_tau, f.white_std, f.vo_var_scale, f.yaw_walk, f.neg2_log_likelihood, to_2d(py, table, 6)))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyVisualConfig>()?;
    m.add_class::<VisualOutput>()?;
    m.add_function(wrap_pyfunction!(visual_run, m)?)?;
    m.add_function(wrap_pyfunction!(visual_fit, m)?)?;
    m.add("VISUAL_IN_COLS", visual::IN_COLS)?;
    // the state's names in column order (`VisualOutput.state` / `std`)
    let names = ["dr_vis_e", "dr_vis_n", "dr_vis_u", "dv_vis_e", "dv_vis_n", "dv_vis_u", "dr_nav_e", "dr_nav_n", "dr_nav_u",
                 "b_nav_e", "b_nav_n", "b_nav_u", "dpsi_vis", "ds_vis", "dr_pin_e", "dr_pin_n", "dr_pin_u", "dw_vis", "c_head", "dr_head_e", "dr_head_n", "dr_head_u", "dpsi_nav"];
    debug_assert!(names.len() == visual::NX && names[visual::YAW] == "dpsi_vis" && names[visual::SCALE] == "ds_vis"
                   && names[visual::RATE] == "dw_vis" && names[visual::HOFF] == "c_head" && names[visual::HEAD] == "dr_head_e"
                   && names[visual::NAVH] == "dpsi_nav");
    m.add("VISUAL_STATE", pyo3::types::PyTuple::new(m.py(), names)?)?;
    m.add("VISUAL_FLAGS", pyo3::types::PyTuple::new(m.py(), ["no_vis", "accepted", "rejected"])?)?;
    Ok(())
}
