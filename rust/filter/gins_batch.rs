//! Whole-log GNSS/INS processing: IMU increments and GNSS fixes in as flat arrays, the
//! trajectory, its uncertainty and every update's record out. GNSS epochs that fall inside an
//! IMU interval split it, so each update happens at the fix's own time.

use super::config::GinsConfig;
use super::gins::{GinsFilter, UpdateRecord};
use crate::error::{data_err, ensure_finite, ensure_increasing, CoreError, CoreResult};
use crate::ins::imu::ImuSample;
use crate::ins::state::NavState;
use nalgebra::{Matrix3, Vector3};

pub const IMU_COLS: usize = 7; // t, dtheta xyz [rad], dvel xyz [m/s] (body FRD)
pub const GNSS_COLS: usize = 7; // t, lat rad, lon rad, h m, std N E D [m]
pub const GNSS_VEL_COLS: usize = 7; // t, vN vE vD [m/s], std N E D [m/s]
pub const NAV_COLS: usize = 10; // t, lat, lon, h, vN, vE, vD, roll, pitch, yaw
pub const STD_COLS: usize = 21;

#[derive(Clone, Debug, Default)]
pub struct BatchOutput {
    pub nav: Vec<f64>,
    pub std: Vec<f64>,
    /// [bg xyz rad/s, ba xyz m/s^2, sg xyz, sa xyz] per output epoch
    pub sensors: Vec<f64>,
    pub updates: Vec<UpdateRecord>,
    pub fallbacks_pos: usize,
    pub fallbacks_vel: usize,
    /// IMU intervals longer than 5x the median (propagated through, counted)
    pub gaps: usize,
    pub imu_used: usize,
}

pub struct Inputs<'a> {
    pub imu: &'a [f64],
    pub gnss: &'a [f64],
    pub gnss_vel: &'a [f64],
    pub t0: f64,
    pub init: NavState,
    pub output_stride: usize,
}

fn column(a: &[f64], cols: usize, c: usize) -> Vec<f64> {
    a.chunks_exact(cols).map(|r| r[c]).collect()
}

pub fn validate(inp: &Inputs) -> CoreResult<()> {
    if inp.imu.len() % IMU_COLS != 0 {
        return data_err(format!("imu: expected {IMU_COLS} columns"));
    }
    if inp.gnss.len() % GNSS_COLS != 0 || inp.gnss_vel.len() % GNSS_VEL_COLS != 0 {
        return data_err("gnss: expected 7 columns (t, lat, lon, h, std N/E/D)");
    }
    if inp.imu.len() < 2 * IMU_COLS {
        return data_err("imu: need at least two samples");
    }
    ensure_finite("imu", inp.imu, IMU_COLS)?;
    ensure_finite("gnss", inp.gnss, GNSS_COLS)?;
    ensure_finite("gnss_vel", inp.gnss_vel, GNSS_VEL_COLS)?;
    ensure_increasing("imu", &column(inp.imu, IMU_COLS, 0))?;
    ensure_increasing("gnss", &column(inp.gnss, GNSS_COLS, 0))?;
    ensure_increasing("gnss_vel", &column(inp.gnss_vel, GNSS_VEL_COLS, 0))?;
    for (i, r) in inp.gnss.chunks_exact(GNSS_COLS).enumerate() {
        if r[4] <= 0.0 || r[5] <= 0.0 || r[6] <= 0.0 {
            return data_err(format!("gnss: standard deviations must be > 0 (row {i})"));
        }
    }
    for (i, r) in inp.gnss_vel.chunks_exact(GNSS_VEL_COLS).enumerate() {
        if r[4] <= 0.0 || r[5] <= 0.0 || r[6] <= 0.0 {
            return data_err(format!("gnss_vel: standard deviations must be > 0 (row {i})"));
        }
    }
    Ok(())
}

pub fn run(cfg: &GinsConfig, inp: &Inputs) -> CoreResult<BatchOutput> {
    validate(inp)?;
    let mut kf = GinsFilter::new(cfg.clone(), inp.init, inp.t0)?;
    let stride = inp.output_stride.max(1);
    let imu: Vec<&[f64]> = inp.imu.chunks_exact(IMU_COLS).collect();
    let gnss: Vec<&[f64]> = inp.gnss.chunks_exact(GNSS_COLS).collect();
    let gvel: Vec<&[f64]> = inp.gnss_vel.chunks_exact(GNSS_VEL_COLS).collect();
    let mut dts: Vec<f64> = imu.windows(2).map(|w| w[1][0] - w[0][0]).collect();
    dts.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let median_dt = dts[dts.len() / 2];

    let mut out = BatchOutput::default();
    let n_out = imu.len() / stride + 1;
    out.nav.reserve(n_out * NAV_COLS);
    out.std.reserve(n_out * STD_COLS);
    out.sensors.reserve(n_out * 12);
    let (mut gi, mut vi) = (0usize, 0usize);
    while gi < gnss.len() && gnss[gi][0] <= inp.t0 {
        gi += 1;
    }
    while vi < gvel.len() && gvel[vi][0] <= inp.t0 {
        vi += 1;
    }
    let mut written = 0usize;
    for k in 0..imu.len() {
        // row k is the interval ending at its time; the first one has the median length
        let t_cur = imu[k][0];
        let t_prev = if k == 0 { t_cur - median_dt } else { imu[k - 1][0] };
        if t_cur <= inp.t0 {
            continue;
        }
        let dt_full = t_cur - t_prev;
        if dt_full > 5.0 * median_dt {
            out.gaps += 1;
        }
        let r = imu[k];
        let mut sample = ImuSample {
            t: t_cur,
            dt: dt_full,
            dtheta: Vector3::new(r[1], r[2], r[3]),
            dvel: Vector3::new(r[4], r[5], r[6]),
        };
        if t_prev < inp.t0 {
            sample = sample.split(inp.t0).1;
        }
        // updates inside this interval, in time order (position before velocity at a tie)
        loop {
            let tg = if gi < gnss.len() { gnss[gi][0] } else { f64::INFINITY };
            let tv = if cfg.use_velocity && vi < gvel.len() { gvel[vi][0] } else { f64::INFINITY };
            let tu = tg.min(tv);
            if tu > sample.t {
                break;
            }
            if tu < sample.t {
                let (first, second) = sample.split(tu);
                kf.propagate(&first);
                sample = second;
            }
            if tg <= tv {
                let g = gnss[gi];
                let rn = Matrix3::from_diagonal(&Vector3::new(g[4] * g[4], g[5] * g[5], g[6] * g[6]));
                out.updates.push(kf.update_position(&Vector3::new(g[1], g[2], g[3]), &rn));
                gi += 1;
            } else {
                let g = gvel[vi];
                let rn = Matrix3::from_diagonal(&Vector3::new(g[4] * g[4], g[5] * g[5], g[6] * g[6]));
                out.updates.push(kf.update_velocity(&Vector3::new(g[1], g[2], g[3]), &rn));
                vi += 1;
            }
            if !cfg.use_velocity {
                while vi < gvel.len() && gvel[vi][0] <= sample.t {
                    vi += 1;
                }
            }
        }
        if sample.dt > 0.0 {
            kf.propagate(&sample);
        }
        out.imu_used += 1;
        if out.imu_used % stride == 1 || stride == 1 || k == imu.len() - 1 {
            if !kf.healthy() {
                return Err(CoreError::Numerical(format!(
                    "filter diverged at t={t_cur:.3} (IMU row {k}): non-finite state or covariance"
                )));
            }
            let e = kf.nav.euler();
            out.nav.extend_from_slice(&[
                kf.t, kf.nav.llh.x, kf.nav.llh.y, kf.nav.llh.z, kf.nav.v_ned.x, kf.nav.v_ned.y, kf.nav.v_ned.z, e.x, e.y, e.z,
            ]);
            out.std.extend_from_slice(kf.std().as_slice());
            out.sensors.extend(kf.bg.iter().chain(kf.ba.iter()).chain(kf.sg.iter()).chain(kf.sa.iter()).copied());
            written += 1;
        }
    }
    if !kf.healthy_full() {
        return Err(CoreError::Numerical("filter diverged: non-finite covariance at the end of the run".into()));
    }
    if written == 0 {
        return data_err(format!("imu: no samples after the start time t0={}", inp.t0));
    }
    let (fp, fv) = kf.adaptive_fallbacks();
    out.fallbacks_pos = fp;
    out.fallbacks_vel = fv;
    Ok(out)
}
