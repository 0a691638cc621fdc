//! Bindings of the GNSS/INS filter (`filter::gins_batch`, `filter::sequencer`): a typed
//! configuration, whole-log runs (one, or many across cores), and the streaming filter.

use super::convert::{flat, guarded, to_2d, to_py, vec3, Arrays3, ConfigError, DataError};
use crate::error::CoreResult;
use crate::filter::adaptive::AdaptiveCounts;
use crate::filter::config::{AdaptiveMode, GateConfig, GinsConfig, ImuNoise, NhcConfig, ZuptConfig};
use crate::filter::gins::{kind, status, GinsFilter, UpdateRecord};
use crate::filter::gins_batch::{self, BatchOutput, Inputs, SmoothOptions, Track};
use crate::filter::sequencer::{Fix, Sequencer};
use crate::ins::state::NavState;
use crate::rotation;
use nalgebra::Vector3;
use numpy::{PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

const ADAPTIVE_MODES: [&str; 3] = ["off", "innovation", "residual"];

/// The GNSS/INS filter's configuration in SI units, checked on construction
/// (`givnav.gins.GinsConfig.to_core()` makes it from datasheet units).
#[pyclass(module = "givnav._core", name = "GinsCoreConfig", frozen)]
#[derive(Clone)]
pub struct PyGinsConfig {
    pub inner: GinsConfig,
}

#[pymethods]
impl PyGinsConfig {
    #[new]
    #[pyo3(signature = (*, arw_rad_per_sqrt_s, vrw_mps_per_sqrt_s, gyro_bias_std_rad_s, accel_bias_std_mps2, gyro_scale_std, accel_scale_std,
        corr_time_s=3600.0, init_pos_std_m=[5.0, 5.0, 10.0], init_vel_std_mps=[0.5, 0.5, 0.5], init_att_std_rad=[0.0349, 0.0349, 0.1745],
        init_gyro_bias_rad_s=[0.0, 0.0, 0.0], init_accel_bias_mps2=[0.0, 0.0, 0.0], init_gyro_bias_std_rad_s=0.0, init_accel_bias_std_mps2=0.0,
        lever_arm_m=[0.0, 0.0, 0.0], adaptive="residual", fading_b=0.97, r_floor_pos_m2=1e-4, r_floor_vel_m2s2=1e-4, r_floor_rel=0.1, r_floor_rel_vel=0.1, r_floor_innov_vel=0.0, r_cap_rel=25.0,
        adaptive_warmup=30, gate_chi2=16.27, gate_reject_chi2=162.7, gate_recover_after=5, nis_reset=0.0, nis_window=20, use_velocity=true, heading_check=true, heading_check_min_rad=std::f64::consts::FRAC_PI_4, vel_std_assumed=false,
        zupt=false, zupt_window_s=0.5, zupt_accel_std_mps2=0.3, zupt_gyro_rate_rad_s=0.02, zupt_accel_horizontal_mps2=0.2, zupt_speed_max_mps=0.3, zupt_min_duration_s=1.0, zupt_vel_std_mps=0.02, zaru_rate_std_rad_s=0.002,
        zupt_interval_s=0.1, zaru=true, nhc=false, nhc_mounting_rpy_rad=[0.0, 0.0, 0.0], nhc_std_mps=0.1, nhc_min_speed_mps=2.0,
        nhc_max_yaw_rate_rad_s=0.5, nhc_interval_s=0.1, cov_interval_s=0.0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        arw_rad_per_sqrt_s: f64, vrw_mps_per_sqrt_s: f64, gyro_bias_std_rad_s: f64, accel_bias_std_mps2: f64, gyro_scale_std: f64, accel_scale_std: f64,
        corr_time_s: f64, init_pos_std_m: [f64; 3], init_vel_std_mps: [f64; 3], init_att_std_rad: [f64; 3],
        init_gyro_bias_rad_s: [f64; 3], init_accel_bias_mps2: [f64; 3], init_gyro_bias_std_rad_s: f64, init_accel_bias_std_mps2: f64,
        lever_arm_m: [f64; 3], adaptive: &str, fading_b: f64, r_floor_pos_m2: f64, r_floor_vel_m2s2: f64, r_floor_rel: f64, r_floor_rel_vel: f64, r_floor_innov_vel: f64, r_cap_rel: f64,
        adaptive_warmup: usize, gate_chi2: f64, gate_reject_chi2: f64, gate_recover_after: usize, nis_reset: f64, nis_window: usize, use_velocity: bool, heading_check: bool, heading_check_min_rad: f64, vel_std_assumed: bool,
        zupt: bool, zupt_window_s: f64, zupt_accel_std_mps2: f64, zupt_gyro_rate_rad_s: f64, zupt_accel_horizontal_mps2: f64, zupt_speed_max_mps: f64, zupt_min_duration_s: f64, zupt_vel_std_mps: f64, zaru_rate_std_rad_s: f64,
        zupt_interval_s: f64, zaru: bool, nhc: bool, nhc_mounting_rpy_rad: [f64; 3], nhc_std_mps: f64, nhc_min_speed_mps: f64,
        nhc_max_yaw_rate_rad_s: f64, nhc_interval_s: f64, cov_interval_s: f64,
    ) -> PyResult<Self> {
        let mode = match ADAPTIVE_MODES.iter().position(|m| *m == adaptive) {
            Some(i) => AdaptiveMode::from_code(i as u8).map_err(to_py)?,
            None => return Err(ConfigError::new_err(format!("adaptive: expected one of {ADAPTIVE_MODES:?}, got {adaptive:?}"))),
        };
        let noise = ImuNoise {
            arw: arw_rad_per_sqrt_s,
            vrw: vrw_mps_per_sqrt_s,
            gyro_bias_std: gyro_bias_std_rad_s,
            accel_bias_std: accel_bias_std_mps2,
            gyro_scale_std,
            accel_scale_std,
            corr_time: corr_time_s,
        };
        let inner = GinsConfig {
            noise,
            init_pos_std: vec3("init_pos_std_m", init_pos_std_m)?,
            init_vel_std: vec3("init_vel_std_mps", init_vel_std_mps)?,
            init_att_std: vec3("init_att_std_rad", init_att_std_rad)?,
            init_bg: vec3("init_gyro_bias_rad_s", init_gyro_bias_rad_s)?,
            init_ba: vec3("init_accel_bias_mps2", init_accel_bias_mps2)?,
            init_bg_std: init_gyro_bias_std_rad_s,
            init_ba_std: init_accel_bias_std_mps2,
            lever_arm: vec3("lever_arm_m", lever_arm_m)?,
            adaptive: mode,
            fading_b,
            r_floor_pos: r_floor_pos_m2,
            r_floor_vel: r_floor_vel_m2s2,
            r_floor_rel,
            r_floor_rel_vel,
            r_floor_innov_vel,
            r_cap_rel,
            adaptive_warmup,
            gate: GateConfig { chi2: gate_chi2, reject_chi2: gate_reject_chi2, recover_after: gate_recover_after, nis_reset, nis_window },
            use_velocity,
            heading_check,
            heading_check_min_rad,
            vel_std_assumed,
            zupt: ZuptConfig {
                enabled: zupt,
                window_s: zupt_window_s,
                accel_std_max: zupt_accel_std_mps2,
                gyro_rate_max: zupt_gyro_rate_rad_s,
                accel_horizontal_max: zupt_accel_horizontal_mps2,
                speed_max: zupt_speed_max_mps,
                min_duration_s: zupt_min_duration_s,
                vel_std: zupt_vel_std_mps,
                rate_std: zaru_rate_std_rad_s,
                interval_s: zupt_interval_s,
                zaru,
            },
            nhc: NhcConfig {
                enabled: nhc,
                c_vb: rotation::euler_to_dcm(&vec3("nhc_mounting_rpy_rad", nhc_mounting_rpy_rad)?).transpose(),
                std: nhc_std_mps,
                min_speed: nhc_min_speed_mps,
                max_yaw_rate: nhc_max_yaw_rate_rad_s,
                interval_s: nhc_interval_s,
            },
            cov_interval_s,
        };
        inner.validate().map_err(to_py)?;
        Ok(PyGinsConfig { inner })
    }

    /// The adaptive-R mode: "off", "innovation" (eq. 10 as printed) or "residual".
    #[getter]
    fn adaptive(&self) -> &'static str {
        ADAPTIVE_MODES[self.inner.adaptive as usize]
    }

    #[getter]
    fn gate_chi2(&self) -> f64 {
        self.inner.gate.chi2
    }

    #[getter]
    fn zupt(&self) -> bool {
        self.inner.zupt.enabled
    }

    #[getter]
    fn nhc(&self) -> bool {
        self.inner.nhc.enabled
    }

    /// The SI values, named as the constructor's keywords.
    fn as_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = &self.inner;
        let d = PyDict::new(py);
        let v3 = |v: &Vector3<f64>| [v.x, v.y, v.z];
        d.set_item("arw_rad_per_sqrt_s", c.noise.arw)?;
        d.set_item("vrw_mps_per_sqrt_s", c.noise.vrw)?;
        d.set_item("gyro_bias_std_rad_s", c.noise.gyro_bias_std)?;
        d.set_item("accel_bias_std_mps2", c.noise.accel_bias_std)?;
        d.set_item("gyro_scale_std", c.noise.gyro_scale_std)?;
        d.set_item("accel_scale_std", c.noise.accel_scale_std)?;
        d.set_item("corr_time_s", c.noise.corr_time)?;
        d.set_item("init_pos_std_m", v3(&c.init_pos_std))?;
        d.set_item("init_vel_std_mps", v3(&c.init_vel_std))?;
        d.set_item("init_att_std_rad", v3(&c.init_att_std))?;
        d.set_item("init_gyro_bias_rad_s", v3(&c.init_bg))?;
        d.set_item("init_accel_bias_mps2", v3(&c.init_ba))?;
        d.set_item("lever_arm_m", v3(&c.lever_arm))?;
        d.set_item("adaptive", ADAPTIVE_MODES[c.adaptive as usize])?;
        d.set_item("fading_b", c.fading_b)?;
        d.set_item("r_floor_pos_m2", c.r_floor_pos)?;
        d.set_item("r_floor_vel_m2s2", c.r_floor_vel)?;
        d.set_item("r_floor_rel", c.r_floor_rel)?;
        d.set_item("r_floor_rel_vel", c.r_floor_rel_vel)?;
        d.set_item("r_floor_innov_vel", c.r_floor_innov_vel)?;
        d.set_item("r_cap_rel", c.r_cap_rel)?;
        d.set_item("adaptive_warmup", c.adaptive_warmup)?;
        d.set_item("gate_chi2", c.gate.chi2)?;
        d.set_item("gate_reject_chi2", c.gate.reject_chi2)?;
        d.set_item("gate_recover_after", c.gate.recover_after)?;
        d.set_item("nis_reset", c.gate.nis_reset)?;
        d.set_item("nis_window", c.gate.nis_window)?;
        d.set_item("use_velocity", c.use_velocity)?;
        d.set_item("heading_check", c.heading_check)?;
        d.set_item("heading_check_min_rad", c.heading_check_min_rad)?;
        d.set_item("vel_std_assumed", c.vel_std_assumed)?;
        d.set_item("zupt", c.zupt.enabled)?;
        d.set_item("zupt_window_s", c.zupt.window_s)?;
        d.set_item("zupt_accel_std_mps2", c.zupt.accel_std_max)?;
        d.set_item("zupt_gyro_rate_rad_s", c.zupt.gyro_rate_max)?;
        d.set_item("zupt_accel_horizontal_mps2", c.zupt.accel_horizontal_max)?;
        d.set_item("zupt_speed_max_mps", c.zupt.speed_max)?;
        d.set_item("zupt_min_duration_s", c.zupt.min_duration_s)?;
        d.set_item("zupt_vel_std_mps", c.zupt.vel_std)?;
        d.set_item("zaru_rate_std_rad_s", c.zupt.rate_std)?;
        d.set_item("zupt_interval_s", c.zupt.interval_s)?;
        d.set_item("zaru", c.zupt.zaru)?;
        d.set_item("nhc", c.nhc.enabled)?;
        d.set_item("nhc_mounting_rpy_rad", v3(&rotation::dcm_to_euler(&c.nhc.c_vb.transpose())))?;
        d.set_item("nhc_std_mps", c.nhc.std)?;
        d.set_item("nhc_min_speed_mps", c.nhc.min_speed)?;
        d.set_item("nhc_max_yaw_rate_rad_s", c.nhc.max_yaw_rate)?;
        d.set_item("nhc_interval_s", c.nhc.interval_s)?;
        d.set_item("cov_interval_s", c.cov_interval_s)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!("GinsCoreConfig({:?})", self.inner)
    }
}

/// A whole-log run's results: forward (and smoothed) tracks as arrays, the update records
/// and named counters. Column layouts are `NAV_COLUMNS`, `STD_COLUMNS`, `SENSOR_COLUMNS`,
/// `UPDATE_COLUMNS`; update kinds and status codes index `UPDATE_KINDS` and `UPDATE_STATUS`.
#[pyclass(module = "givnav._core", frozen, get_all)]
pub struct GinsOutput {
    nav: Py<PyArray2<f64>>,
    std: Py<PyArray2<f64>>,
    sensors: Py<PyArray2<f64>>,
    updates: Py<PyArray2<f64>>,
    smoothed_nav: Option<Py<PyArray2<f64>>>,
    smoothed_std: Option<Py<PyArray2<f64>>>,
    smoothed_sensors: Option<Py<PyArray2<f64>>>,
    node_nav: Option<Py<PyArray2<f64>>>,
    node_std: Option<Py<PyArray2<f64>>>,
    counters: Py<PyDict>,
}

type PyArrays3 = (Py<PyArray2<f64>>, Py<PyArray2<f64>>, Py<PyArray2<f64>>);

fn track_arrays(py: Python<'_>, t: Track) -> PyArrays3 {
    (
        to_2d(py, t.nav, gins_batch::NAV_COLS).unbind(),
        to_2d(py, t.std, gins_batch::STD_COLS).unbind(),
        to_2d(py, t.sensors, gins_batch::SENSOR_COLS).unbind(),
    )
}

fn updates_array<'py>(py: Python<'py>, ups: &[UpdateRecord]) -> Bound<'py, PyArray2<f64>> {
    let mut v = Vec::with_capacity(ups.len() * gins_batch::UPDATE_COLS);
    for u in ups {
        v.extend_from_slice(&[
            u.t, u.kind as f64, u.status as f64, u.nis, u.innovation.x, u.innovation.y, u.innovation.z, u.r_diag.x, u.r_diag.y, u.r_diag.z,
        ]);
    }
    to_2d(py, v, gins_batch::UPDATE_COLS)
}

fn counters_dict<'py>(py: Python<'py>, seq_like: &Counters) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in seq_like.items() {
        d.set_item(k, v)?;
    }
    Ok(d)
}

/// Named counts of what a run did.
struct Counters(Vec<(&'static str, usize)>);

impl Counters {
    fn items(&self) -> impl Iterator<Item = &(&'static str, usize)> {
        self.0.iter()
    }

    fn of(o: &BatchOutput) -> Counters {
        let mut items = vec![
            ("imu_used", o.imu_used), ("gaps", o.gaps), ("recoveries", o.events.recoveries), ("nis_resets", o.events.nis_resets),
            ("heading_resets", o.events.heading_resets), ("heading_realigned", o.events.heading_realigned), ("static_epochs", o.constraints.static_epochs), ("zupt", o.constraints.zupt),
            ("zaru", o.constraints.zaru), ("nhc", o.constraints.nhc), ("nodes_spilled", o.nodes_spilled),
        ];
        items.extend(adaptive_items(&o.adaptive));
        Counters(items)
    }
}

fn adaptive_items(a: &[AdaptiveCounts; 2]) -> Vec<(&'static str, usize)> {
    let mut v = Vec::with_capacity(10);
    for (c, [adapted, fallbacks, floored, capped, not_id]) in a.iter().zip([
        ["adapted_pos", "fallbacks_pos", "floored_pos", "capped_pos", "not_identifiable_pos"],
        ["adapted_vel", "fallbacks_vel", "floored_vel", "capped_vel", "not_identifiable_vel"],
    ]) {
        v.extend([(adapted, c.adapted), (fallbacks, c.fallbacks), (floored, c.floored), (capped, c.capped), (not_id, c.not_identifiable)]);
    }
    v
}

fn output(py: Python<'_>, o: BatchOutput) -> PyResult<GinsOutput> {
    let counters = counters_dict(py, &Counters::of(&o))?.unbind();
    let updates = updates_array(py, &o.updates).unbind();
    let (nav, std, sensors) = track_arrays(py, o.forward);
    let (smoothed_nav, smoothed_std, smoothed_sensors) = match o.smoothed {
        Some(t) => {
            let (a, b, c) = track_arrays(py, t);
            (Some(a), Some(b), Some(c))
        }
        None => (None, None, None),
    };
    let (node_nav, node_std) = match o.smoothed_nodes {
        Some(t) => {
            let (a, b, _) = track_arrays(py, t);
            (Some(a), Some(b))
        }
        None => (None, None),
    };
    Ok(GinsOutput { nav, std, sensors, updates, smoothed_nav, smoothed_std, smoothed_sensors, node_nav, node_std, counters })
}

fn nav_init(init: &[f64]) -> PyResult<NavState> {
    if init.len() != 9 || init.iter().any(|v| !v.is_finite()) {
        return Err(DataError::new_err("init: expected 9 finite numbers [lat, lon, h, vN, vE, vD, roll, pitch, yaw]"));
    }
    Ok(NavState::new(Vector3::new(init[0], init[1], init[2]), Vector3::new(init[3], init[4], init[5]), Vector3::new(init[6], init[7], init[8])))
}

fn smooth_options(smooth: bool, spill_dir: Option<PathBuf>, max_nodes_in_memory: usize) -> Option<SmoothOptions> {
    smooth.then_some(SmoothOptions { max_nodes_in_memory, spill_dir })
}

/// Runs the 21-state GNSS/INS filter over a whole log (GIL released).
/// imu (N,7) [t, dtheta xyz rad, dvel xyz m/s] body FRD; gnss (M,7) [t, lat, lon rad, h m,
/// std N E D m]; gnss_vel (K,7) [t, vN vE vD, std]; init [lat, lon, h, vN, vE, vD, roll, pitch,
/// yaw]; heading_reset (t, yaw rad, std rad) sets the heading at t; smooth adds the RTS pass;
/// aided_vel (K,7) like gnss_vel from another sensor (VO): its own R, never adapted.
#[pyfunction]
#[pyo3(signature = (imu, gnss, gnss_vel, t0, init, config, output_stride=1, heading_reset=None, smooth=false, spill_dir=None, max_nodes_in_memory=4096, aided_vel=None))]
#[allow(clippy::too_many_arguments)]
fn gins_run<'py>(
    py: Python<'py>,
    imu: PyReadonlyArray2<'py, f64>,
    gnss: PyReadonlyArray2<'py, f64>,
    gnss_vel: PyReadonlyArray2<'py, f64>,
    t0: f64,
    init: Vec<f64>,
    config: &PyGinsConfig,
    output_stride: usize,
    heading_reset: Option<(f64, f64, f64)>,
    smooth: bool,
    spill_dir: Option<PathBuf>,
    max_nodes_in_memory: usize,
    aided_vel: Option<PyReadonlyArray2<'py, f64>>,
) -> PyResult<GinsOutput> {
    let nav0 = nav_init(&init)?;
    let aided = match &aided_vel {
        Some(a) => flat("aided_vel", a, 7)?,
        None => &[],
    };
    let inputs = Inputs {
        imu: flat("imu", &imu, 7)?,
        gnss: flat("gnss", &gnss, 7)?,
        gnss_vel: flat("gnss_vel", &gnss_vel, 7)?,
        aided_vel: aided,
        t0,
        init: nav0,
        output_stride,
        heading_reset,
        smooth: smooth_options(smooth, spill_dir, max_nodes_in_memory),
    };
    let cfg = &config.inner;
    let out = guarded(py, "gins_run", || gins_batch::run(cfg, &inputs))?;
    output(py, out)
}

/// Many independent filters in one call (one per log or per parameter set), spread over
/// `threads` cores (default: all) with the GIL released; a list of `GinsOutput` in order. A
/// run that fails raises for the whole call, naming the run.
#[pyfunction]
#[pyo3(signature = (imus, gnss, gnss_vel, t0s, inits, configs, output_stride=1, threads=None, heading_resets=None))]
#[allow(clippy::too_many_arguments)]
fn gins_run_many<'py>(
    py: Python<'py>,
    imus: Vec<PyReadonlyArray2<'py, f64>>,
    gnss: Vec<PyReadonlyArray2<'py, f64>>,
    gnss_vel: Vec<PyReadonlyArray2<'py, f64>>,
    t0s: Vec<f64>,
    inits: Vec<Vec<f64>>,
    configs: Vec<PyGinsConfig>,
    output_stride: usize,
    threads: Option<usize>,
    heading_resets: Option<Vec<Option<(f64, f64, f64)>>>,
) -> PyResult<Vec<GinsOutput>> {
    let n = imus.len();
    let resets = heading_resets.unwrap_or_else(|| vec![None; n]);
    if [gnss.len(), gnss_vel.len(), t0s.len(), inits.len(), configs.len(), resets.len()].iter().any(|&k| k != n) {
        return Err(DataError::new_err(format!("gins_run_many: every list needs {n} entries (one per run)")));
    }
    let mut inputs = Vec::with_capacity(n);
    for i in 0..n {
        let tag = |e: PyErr| DataError::new_err(format!("run {i}: {e}"));
        inputs.push(Inputs {
            imu: flat("imu", &imus[i], 7).map_err(tag)?,
            gnss: flat("gnss", &gnss[i], 7).map_err(tag)?,
            gnss_vel: flat("gnss_vel", &gnss_vel[i], 7).map_err(tag)?,
            aided_vel: &[],
            t0: t0s[i],
            init: nav_init(&inits[i]).map_err(tag)?,
            output_stride,
            heading_reset: resets[i],
            smooth: None,
        });
    }
    let cfgs: Vec<GinsConfig> = configs.iter().map(|c| c.inner.clone()).collect();
    let outs = guarded(py, "gins_run_many", || gins_batch::run_many(&cfgs, &inputs, threads))?;
    outs.into_iter()
        .enumerate()
        .map(|(i, o)| match o {
            Ok(o) => output(py, o),
            Err(e) => Err(to_py(e.prefixed(&format!("run {i}: ")))),
        })
        .collect()
}

/// The GNSS/INS filter fed as data arrives (real time, or logs too large to hold): push IMU
/// rows and GNSS fixes in any chunk sizes, pull the state. Fixes must be pushed before the
/// IMU data that passes their time; a fix for a time already passed is counted in `late`
/// and not applied. Same arithmetic as `gins_run`.
#[pyclass(module = "givnav._core")]
struct GinsStream {
    seq: Sequencer,
}

#[pymethods]
impl GinsStream {
    #[new]
    #[pyo3(signature = (t0, init, config, nominal_dt=None, heading_reset=None))]
    fn new(t0: f64, init: Vec<f64>, config: &PyGinsConfig, nominal_dt: Option<f64>, heading_reset: Option<(f64, f64, f64)>) -> PyResult<Self> {
        let kf = GinsFilter::new(config.inner.clone(), nav_init(&init)?, t0).map_err(to_py)?;
        if let Some(d) = nominal_dt {
            if !(d.is_finite() && d > 0.0) {
                return Err(DataError::new_err(format!("nominal_dt must be > 0 s, got {d}")));
            }
        }
        let mut seq = Sequencer::new(kf, t0, nominal_dt);
        if let Some((t, yaw, std)) = heading_reset {
            seq.schedule_heading_reset(t, yaw, std);
        }
        Ok(GinsStream { seq })
    }

    /// IMU rows (N,7) [t, dtheta xyz rad, dvel xyz m/s] in body FRD; returns the navigation
    /// rows (K, len(NAV_COLUMNS)) of the samples processed.
    fn push_imu<'py>(&mut self, py: Python<'py>, rows: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let data = flat("imu", &rows, gins_batch::IMU_COLS)?;
        let seq = &mut self.seq;
        let out = guarded(py, "GinsStream.push_imu", || -> CoreResult<Track> {
            let mut t = Track::default();
            seq.push_rows(data, &mut t)?;
            Ok(t)
        })?;
        Ok(to_2d(py, out.nav, gins_batch::NAV_COLS))
    }

    /// Records every update epoch from now on for an RTS pass at the end (`smoothed_updates`);
    /// nodes beyond `max_nodes_in_memory` spill to a file in `spill_dir`.
    #[pyo3(signature = (spill_dir=None, max_nodes_in_memory=4096))]
    fn record_for_smoothing(&mut self, spill_dir: Option<PathBuf>, max_nodes_in_memory: usize) -> PyResult<()> {
        self.seq.record_nodes(crate::filter::smoother::NodeStore::new(max_nodes_in_memory, spill_dir)).map_err(to_py)
    }

    /// The RTS-smoothed solution at every update epoch recorded since `record_for_smoothing`:
    /// (nav (K, len(NAV_COLUMNS)), std (K, 21), sensors (K, 12)); the recording ends.
    fn smoothed_updates<'py>(&mut self, py: Python<'py>) -> PyResult<Arrays3<'py>> {
        let Some(mut store) = self.seq.nodes.take() else {
            return Err(DataError::new_err("smoothed_updates: call record_for_smoothing before pushing data"));
        };
        self.seq.kf.phi_acc = None;
        let track = guarded(py, "GinsStream.smoothed_updates", || gins_batch::smooth_nodes(&mut store))?;
        Ok((to_2d(py, track.nav, gins_batch::NAV_COLS), to_2d(py, track.std, gins_batch::STD_COLS), to_2d(py, track.sensors, gins_batch::SENSOR_COLS)))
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

    /// Velocities (M,7) [t, vN, vE, vD m/s, std N E D m/s] from an aiding sensor other than
    /// GNSS (VO): taken with their own R, never adapted.
    fn push_aided_vel(&mut self, rows: PyReadonlyArray2<'_, f64>) -> PyResult<()> {
        for (i, r) in flat("aided_vel", &rows, 7)?.chunks_exact(7).enumerate() {
            self.seq.push_aided_velocity(Fix::from_row("aided_vel", i, r).map_err(to_py)?).map_err(to_py)?;
        }
        Ok(())
    }

    /// The current state: t, llh, v_ned, rpy, std (21), sensors (12), covariance (21,21).
    fn state<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.seq.kf.flush_cov();
        let kf = &self.seq.kf;
        let d = PyDict::new(py);
        d.set_item("t", kf.t)?;
        d.set_item("llh", kf.nav.llh.as_slice().to_vec())?;
        d.set_item("v_ned", kf.nav.v_ned.as_slice().to_vec())?;
        d.set_item("rpy", kf.nav.euler().as_slice().to_vec())?;
        d.set_item("std", kf.std().as_slice().to_vec())?;
        d.set_item("sensors", kf.sensors().to_vec())?;
        // P is symmetric, so its column-major storage reads as row-major
        d.set_item("cov", to_2d(py, kf.p.as_slice().to_vec(), 21))?;
        Ok(d)
    }

    /// The update records (K, len(UPDATE_COLUMNS)) since the last call.
    fn take_updates<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let ups = std::mem::take(&mut self.seq.updates);
        updates_array(py, &ups)
    }

    /// Counters: imu_used, gaps, late, pending_gnss, pending_vel, and the run counters.
    fn counters<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let (pp, pv) = self.seq.pending();
        let kf = &self.seq.kf;
        let c = self.seq.constraints;
        for (k, v) in [
            ("imu_used", self.seq.imu_used), ("gaps", self.seq.gaps), ("late", self.seq.late), ("pending_gnss", pp), ("pending_vel", pv),
            ("recoveries", kf.events.recoveries), ("nis_resets", kf.events.nis_resets), ("heading_resets", kf.events.heading_resets), ("heading_realigned", kf.events.heading_realigned),
            ("static_epochs", c.static_epochs), ("zupt", c.zupt), ("zaru", c.zaru), ("nhc", c.nhc),
        ].into_iter().chain(adaptive_items(&kf.adaptive_counts())) {
            d.set_item(k, v)?;
        }
        Ok(d)
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyGinsConfig>()?;
    m.add_class::<GinsOutput>()?;
    m.add_class::<GinsStream>()?;
    m.add_function(wrap_pyfunction!(gins_run, m)?)?;
    m.add_function(wrap_pyfunction!(gins_run_many, m)?)?;
    let names = |k: &str, v: &[&str]| -> PyResult<()> { m.add(k, pyo3::types::PyTuple::new(m.py(), v)?) };
    names("NAV_COLUMNS", &["t", "lat_rad", "lon_rad", "h_m", "vn_mps", "ve_mps", "vd_mps", "roll_rad", "pitch_rad", "yaw_rad"])?;
    const SENSORS: [&str; 12] = [
        "bg_x_rad_s", "bg_y_rad_s", "bg_z_rad_s", "ba_x_mps2", "ba_y_mps2", "ba_z_mps2", "sg_x", "sg_y", "sg_z", "sa_x", "sa_y", "sa_z",
    ];
    let mut std_cols = vec!["dr_n_m", "dr_e_m", "dr_d_m", "dv_n_mps", "dv_e_mps", "dv_d_mps", "phi_n_rad", "phi_e_rad", "phi_d_rad"];
    std_cols.extend_from_slice(&SENSORS);
    names("STD_COLUMNS", &std_cols)?;
    names("SENSOR_COLUMNS", &SENSORS)?;
    names("UPDATE_COLUMNS", &["t", "kind", "status", "nis", "innovation_x", "innovation_y", "innovation_z", "r_x", "r_y", "r_z"])?;
    names("UPDATE_KINDS", &kind::NAMES)?;
    names("UPDATE_STATUS", &status::NAMES)?;
    names("ADAPTIVE_MODES", &ADAPTIVE_MODES)?;
    Ok(())
}
