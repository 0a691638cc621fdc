//! Whole-log GNSS/INS processing: IMU increments and GNSS fixes in as flat arrays, the
//! trajectory, its uncertainty and every update's record out. GNSS epochs that fall inside an
//! IMU interval split it, so each update happens at the fix's own time.

use super::config::GinsConfig;
use super::gins::{GinsFilter, UpdateRecord};
use super::sequencer::{Fix, Sequencer};
use crate::error::{data_err, ensure_finite, ensure_increasing, CoreError, CoreResult};
use crate::ins::state::NavState;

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

/// Appends the output row of the filter's current epoch.
pub fn write_epoch(out: &mut BatchOutput, kf: &GinsFilter) {
    let e = kf.nav.euler();
    out.nav.extend_from_slice(&[
        kf.t, kf.nav.llh.x, kf.nav.llh.y, kf.nav.llh.z, kf.nav.v_ned.x, kf.nav.v_ned.y, kf.nav.v_ned.z, e.x, e.y, e.z,
    ]);
    out.std.extend_from_slice(kf.std().as_slice());
    out.sensors.extend(kf.bg.iter().chain(kf.ba.iter()).chain(kf.sg.iter()).chain(kf.sa.iter()).copied());
}

pub fn run(cfg: &GinsConfig, inp: &Inputs) -> CoreResult<BatchOutput> {
    validate(inp)?;
    let kf = GinsFilter::new(cfg.clone(), inp.init, inp.t0)?;
    let stride = inp.output_stride.max(1);
    let mut dts: Vec<f64> = inp.imu.chunks_exact(IMU_COLS).collect::<Vec<_>>().windows(2).map(|w| w[1][0] - w[0][0]).collect();
    dts.sort_by(|a, b| a.total_cmp(b));
    let mut seq = Sequencer::new(kf, inp.t0, Some(dts[dts.len() / 2]));
    for (i, r) in inp.gnss.chunks_exact(GNSS_COLS).enumerate() {
        seq.push_position(Fix::from_row("gnss", i, r)?)?;
    }
    for (i, r) in inp.gnss_vel.chunks_exact(GNSS_VEL_COLS).enumerate() {
        seq.push_velocity(Fix::from_row("gnss_vel", i, r)?)?;
    }
    // fixes at or before t0 are not errors in a batch run: the filter starts after them
    seq.late = 0;

    let n_imu = inp.imu.len() / IMU_COLS;
    let mut out = BatchOutput::default();
    let n_out = n_imu / stride + 1;
    out.nav.reserve(n_out * NAV_COLS);
    out.std.reserve(n_out * STD_COLS);
    out.sensors.reserve(n_out * 12);
    let mut written = 0usize;
    for (k, r) in inp.imu.chunks_exact(IMU_COLS).enumerate() {
        if !seq.push_imu(r)? {
            continue;
        }
        if seq.imu_used % stride == 1 || stride == 1 || k == n_imu - 1 {
            seq.check(k)?;
            write_epoch(&mut out, &seq.kf);
            written += 1;
        }
    }
    if !seq.kf.healthy_full() {
        return Err(CoreError::Numerical("filter diverged: non-finite covariance at the end of the run".into()));
    }
    if written == 0 {
        return data_err(format!("imu: no samples after the start time t0={}", inp.t0));
    }
    let (fp, fv) = seq.kf.adaptive_fallbacks();
    out.fallbacks_pos = fp;
    out.fallbacks_vel = fv;
    out.gaps = seq.gaps;
    out.imu_used = seq.imu_used;
    out.updates = std::mem::take(&mut seq.updates);
    Ok(out)
}
