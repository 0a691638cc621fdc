//! Whole-log GNSS/INS processing: IMU increments and GNSS fixes in as flat arrays, the
//! trajectory, its uncertainty and every update's record out; optionally the RTS-smoothed
//! trajectory at the same epochs. GNSS epochs that fall inside an IMU interval split it, so
//! each update happens at the fix's own time.

use super::config::GinsConfig;
use super::gins::{Events, GinsFilter, UpdateRecord};
use super::sequencer::{ConstraintCounts, Fix, Sequencer};
use super::smoother::{self, NodeStore, SmoothedEpoch};
use crate::error::{data_err, ensure_finite, ensure_increasing, CoreError, CoreResult};
use crate::ins::state::NavState;
use std::path::PathBuf;

pub const IMU_COLS: usize = 7; // t, dtheta xyz [rad], dvel xyz [m/s] (body FRD)
pub const GNSS_COLS: usize = 7; // t, lat rad, lon rad, h m, std N E D [m]
pub const GNSS_VEL_COLS: usize = 7; // t, vN vE vD [m/s], std N E D [m/s]
pub const NAV_COLS: usize = 10; // t, lat, lon, h, vN, vE, vD, roll, pitch, yaw
pub const STD_COLS: usize = 21;
pub const SENSOR_COLS: usize = 12; // bg xyz rad/s, ba xyz m/s^2, sg xyz, sa xyz
pub const UPDATE_COLS: usize = 10; // t, kind, status, nis, innovation xyz, R diagonal xyz

/// Rows of navigation, error-state std and sensor estimates at the output epochs.
#[derive(Clone, Debug, Default)]
pub struct Track {
    pub nav: Vec<f64>,
    pub std: Vec<f64>,
    pub sensors: Vec<f64>,
}

impl Track {
    fn reserve(&mut self, n: usize) {
        self.nav.reserve(n * NAV_COLS);
        self.std.reserve(n * STD_COLS);
        self.sensors.reserve(n * SENSOR_COLS);
    }

    fn push(&mut self, t: f64, nav: &NavState, std: &[f64], sensors: &[f64; 12]) {
        let e = nav.euler();
        self.nav.extend_from_slice(&[t, nav.llh.x, nav.llh.y, nav.llh.z, nav.v_ned.x, nav.v_ned.y, nav.v_ned.z, e.x, e.y, e.z]);
        self.std.extend_from_slice(std);
        self.sensors.extend_from_slice(sensors);
    }

    fn push_smoothed(&mut self, s: &SmoothedEpoch) {
        self.push(s.t, &s.nav, s.std.as_slice(), &s.sensors);
    }

    pub fn len(&self) -> usize {
        self.nav.len() / NAV_COLS
    }

    pub fn is_empty(&self) -> bool {
        self.nav.is_empty()
    }
}

#[derive(Clone, Debug, Default)]
pub struct BatchOutput {
    pub forward: Track,
    /// the RTS-smoothed solution at the same epochs (when asked for)
    pub smoothed: Option<Track>,
    /// the smoothed solution at every update epoch (when smoothing)
    pub smoothed_nodes: Option<Track>,
    pub updates: Vec<UpdateRecord>,
    /// what the adaptive R did, position and velocity
    pub adaptive: [super::adaptive::AdaptiveCounts; 2],
    /// IMU intervals longer than 5x the median (propagated through, counted)
    pub gaps: usize,
    pub imu_used: usize,
    pub events: Events,
    pub constraints: ConstraintCounts,
    pub nodes_spilled: usize,
}

/// How a whole-log run smooths.
#[derive(Clone, Debug)]
pub struct SmoothOptions {
    /// nodes kept in memory before the older ones are spilled to a file
    pub max_nodes_in_memory: usize,
    /// folder of the spill file (default: the system's temporary folder)
    pub spill_dir: Option<PathBuf>,
}

pub struct Inputs<'a> {
    pub imu: &'a [f64],
    pub gnss: &'a [f64],
    pub gnss_vel: &'a [f64],
    /// (K,7) [t, vN vE vD, std N E D] m/s from an aiding sensor other than GNSS (VO)
    pub aided_vel: &'a [f64],
    pub t0: f64,
    pub init: NavState,
    pub output_stride: usize,
    /// (t, yaw rad, std rad): set the heading at t (GNSS course once moving)
    pub heading_reset: Option<(f64, f64, f64)>,
    pub smooth: Option<SmoothOptions>,
}

fn column(a: &[f64], cols: usize, c: usize) -> Vec<f64> {
    a.chunks_exact(cols).map(|r| r[c]).collect()
}

pub fn validate(inp: &Inputs) -> CoreResult<()> {
    if inp.imu.len() % IMU_COLS != 0 {
        return data_err(format!("imu: expected {IMU_COLS} columns"));
    }
    if inp.gnss.len() % GNSS_COLS != 0 || inp.gnss_vel.len() % GNSS_VEL_COLS != 0 || inp.aided_vel.len() % GNSS_VEL_COLS != 0 {
        return data_err("gnss: expected 7 columns (t, lat, lon, h, std N/E/D)");
    }
    if inp.imu.len() < 2 * IMU_COLS {
        return data_err("imu: need at least two samples");
    }
    if !inp.t0.is_finite() {
        return data_err(format!("t0 must be finite, got {}", inp.t0));
    }
    ensure_finite("imu", inp.imu, IMU_COLS)?;
    ensure_finite("gnss", inp.gnss, GNSS_COLS)?;
    ensure_finite("gnss_vel", inp.gnss_vel, GNSS_VEL_COLS)?;
    ensure_increasing("imu", &column(inp.imu, IMU_COLS, 0))?;
    ensure_increasing("gnss", &column(inp.gnss, GNSS_COLS, 0))?;
    ensure_increasing("gnss_vel", &column(inp.gnss_vel, GNSS_VEL_COLS, 0))?;
    ensure_finite("aided_vel", inp.aided_vel, GNSS_VEL_COLS)?;
    ensure_increasing("aided_vel", &column(inp.aided_vel, GNSS_VEL_COLS, 0))?;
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
    if let Some((t, yaw, std)) = inp.heading_reset {
        if !(t.is_finite() && yaw.is_finite() && std.is_finite() && std > 0.0) {
            return data_err("heading_reset: expected a finite time, yaw and std > 0");
        }
    }
    Ok(())
}

/// Appends the output row of the filter's current epoch.
pub fn write_epoch(out: &mut Track, kf: &GinsFilter) {
    out.push(kf.t, &kf.nav, kf.std().as_slice(), &kf.sensors());
}

/// The median IMU interval of a whole log [s].
pub fn median_dt(imu: &[f64]) -> f64 {
    let mut dts: Vec<f64> = imu.chunks_exact(IMU_COLS).collect::<Vec<_>>().windows(2).map(|w| w[1][0] - w[0][0]).collect();
    dts.sort_by(|a, b| a.total_cmp(b));
    dts[dts.len() / 2]
}

pub fn run(cfg: &GinsConfig, inp: &Inputs) -> CoreResult<BatchOutput> {
    validate(inp)?;
    let kf = GinsFilter::new(cfg.clone(), inp.init, inp.t0)?;
    let template = kf.clone();
    let stride = inp.output_stride.max(1);
    let mut seq = Sequencer::new(kf, inp.t0, Some(median_dt(inp.imu)));
    for (i, r) in inp.gnss.chunks_exact(GNSS_COLS).enumerate() {
        seq.push_position(Fix::from_row("gnss", i, r)?)?;
    }
    for (i, r) in inp.gnss_vel.chunks_exact(GNSS_VEL_COLS).enumerate() {
        seq.push_velocity(Fix::from_row("gnss_vel", i, r)?)?;
    }
    for (i, r) in inp.aided_vel.chunks_exact(GNSS_VEL_COLS).enumerate() {
        seq.push_aided_velocity(Fix::from_row("aided_vel", i, r)?)?;
    }
    // fixes at or before t0 are not errors in a batch run: the filter starts after them
    seq.late = 0;
    if let Some((t, yaw, std)) = inp.heading_reset {
        seq.schedule_heading_reset(t, yaw, std);
    }
    if let Some(o) = &inp.smooth {
        seq.record_nodes(NodeStore::new(o.max_nodes_in_memory, o.spill_dir.clone()))?;
    }

    let n_imu = inp.imu.len() / IMU_COLS;
    let mut out = BatchOutput::default();
    out.forward.reserve(n_imu / stride + 1);
    for (k, r) in inp.imu.chunks_exact(IMU_COLS).enumerate() {
        if !seq.push_imu(r)? {
            continue;
        }
        if seq.imu_used % stride == 1 || stride == 1 || k == n_imu - 1 {
            seq.check(k)?;
            write_epoch(&mut out.forward, &seq.kf);
        }
    }
    if !seq.kf.healthy_full() {
        return Err(CoreError::Numerical("filter diverged: non-finite covariance at the end of the run".into()));
    }
    if out.forward.is_empty() {
        return data_err(format!("imu: no samples after the start time t0={}", inp.t0));
    }
    out.adaptive = seq.kf.adaptive_counts();
    out.gaps = seq.gaps;
    out.imu_used = seq.imu_used;
    out.events = seq.kf.events;
    out.constraints = seq.constraints;
    out.updates = std::mem::take(&mut seq.updates);
    if let Some(mut store) = seq.nodes.take() {
        out.nodes_spilled = store.spilled();
        let times: Vec<f64> = out.forward.nav.chunks_exact(NAV_COLS).map(|r| r[0]).collect();
        let (smoothed, at_nodes) = smooth_track(&template, inp.imu, &mut store, &times)?;
        out.smoothed = Some(smoothed);
        out.smoothed_nodes = Some(at_nodes);
    }
    Ok(out)
}

/// Many independent runs (one per log, or one log under a grid of configurations) across
/// `threads` cores (None: all). Each result is that run's own; a failing run does not stop
/// the others.
pub fn run_many(cfgs: &[GinsConfig], inputs: &[Inputs], threads: Option<usize>) -> CoreResult<Vec<CoreResult<BatchOutput>>> {
    if cfgs.len() != inputs.len() {
        return data_err(format!("run_many: {} configurations for {} runs", cfgs.len(), inputs.len()));
    }
    use rayon::prelude::*;
    crate::parallel::on_local_pool(threads, || (0..cfgs.len()).into_par_iter().map(|i| run(&cfgs[i], &inputs[i])).collect())
}

/// The backward pass over recorded nodes: the smoothed solution at every node (a streamed run,
/// whose IMU is no longer at hand).
pub fn smooth_nodes(store: &mut NodeStore) -> CoreResult<Track> {
    let mut rev: Vec<SmoothedEpoch> = Vec::with_capacity(store.len());
    smoother::backward(store, |step| {
        rev.push(smoother::at_node(&step));
        Ok(())
    })?;
    let mut track = Track::default();
    track.reserve(rev.len());
    for e in rev.iter().rev() {
        track.push_smoothed(e);
    }
    Ok(track)
}

/// The backward pass: the smoothed solution at the epochs `times` (the forward output epochs)
/// and at every node.
fn smooth_track(template: &GinsFilter, imu: &[f64], store: &mut NodeStore, times: &[f64]) -> CoreResult<(Track, Track)> {
    let mut rev_epochs: Vec<SmoothedEpoch> = Vec::with_capacity(times.len());
    let mut rev_nodes: Vec<SmoothedEpoch> = Vec::with_capacity(store.len());
    let mut t_next = f64::INFINITY;
    let mut hi = times.len(); // times[hi..] are done
    smoother::backward(store, |step| {
        let t_node = step.node.t;
        let at = smoother::at_node(&step);
        // epochs in [t_node, t_next): at the node itself, then between it and the next node
        let lo = times[..hi].partition_point(|&t| t < t_node);
        let mut between: Vec<f64> = Vec::new();
        let mut exact = false;
        for &t in &times[lo..hi] {
            if t <= t_node + 1e-9 {
                exact = true;
            } else {
                between.push(t);
            }
        }
        if !between.is_empty() {
            let mut eps = smoother::between(template, imu, &step, t_next, &between)?;
            eps.reverse();
            rev_epochs.extend(eps);
        }
        if exact {
            rev_epochs.push(at.clone());
        }
        rev_nodes.push(at);
        hi = lo;
        t_next = t_node;
        Ok(())
    })?;
    // epochs before the first node (none: the first node is the start) are left out
    let mut track = Track::default();
    track.reserve(rev_epochs.len());
    for e in rev_epochs.iter().rev() {
        track.push_smoothed(e);
    }
    let mut nodes = Track::default();
    nodes.reserve(rev_nodes.len());
    for e in rev_nodes.iter().rev() {
        nodes.push_smoothed(e);
    }
    Ok((track, nodes))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::config::{AdaptiveMode, ImuNoise};
    use crate::geodesy::earth::normal_gravity;
    use nalgebra::Vector3;

    /// A level IMU moving north at a constant 10 m/s with a gyro bias, 1 Hz fixes that stop
    /// for 20 s: the batch run, the sequencer's splitting, and the smoother.
    fn drive(smooth: bool) -> (Vec<f64>, Vec<f64>, BatchOutput) {
        drive_with(smooth, 0.0)
    }

    fn drive_with(smooth: bool, cov_interval_s: f64) -> (Vec<f64>, Vec<f64>, BatchOutput) {
        let (lat, h) = (0.6, 50.0);
        let g = normal_gravity(lat, h);
        let dt = 0.01;
        let n = 6000;
        let mut imu = Vec::with_capacity(n * 7);
        let we = crate::geodesy::earth::OMEGA_E;
        let rm = crate::geodesy::earth::meridian_radius(lat) + h;
        for k in 1..=n {
            let t = k as f64 * dt;
            // Earth + transport rate for level northward motion (v/R about -east), a 0.01 deg/s bias
            let w = Vector3::new(we * lat.cos(), -10.0 / rm, -we * lat.sin()) + Vector3::new(0.0, 0.0, 1.7e-4);
            // specific force of constant velocity: (2 w_ie + w_en) x v - g
            let f = Vector3::new(0.0, -2.0 * we * lat.sin() * 10.0, -g + 100.0 / rm);
            imu.extend_from_slice(&[t, w.x * dt, w.y * dt, w.z * dt, f.x * dt, f.y * dt, f.z * dt]);
        }
        let mut gnss = Vec::new();
        for s in 1..60 {
            let t = s as f64 + 0.005; // inside an IMU interval: the sequencer splits it
            if (30.0..50.0).contains(&t) {
                continue;
            }
            gnss.extend_from_slice(&[t, lat + 10.0 * t / rm, 1.0, h, 0.05, 0.05, 0.1]);
        }
        let noise = ImuNoise { arw: 2e-4, vrw: 2e-3, gyro_bias_std: 1e-3, accel_bias_std: 1e-2, gyro_scale_std: 1e-4, accel_scale_std: 1e-4, corr_time: 3600.0 };
        let mut cfg = GinsConfig::with_noise(noise);
        cfg.adaptive = AdaptiveMode::Off;
        cfg.cov_interval_s = cov_interval_s;
        cfg.init_pos_std = Vector3::new(0.1, 0.1, 0.1);
        cfg.init_vel_std = Vector3::new(0.05, 0.05, 0.05);
        cfg.init_att_std = Vector3::new(0.01, 0.01, 0.02);
        let init = NavState::new(Vector3::new(lat, 1.0, h), Vector3::new(10.0, 0.0, 0.0), Vector3::zeros());
        let inp = Inputs {
            imu: &imu,
            gnss: &gnss,
            gnss_vel: &[],
            aided_vel: &[],
            t0: 0.0,
            init,
            output_stride: 1,
            heading_reset: None,
            smooth: if smooth { Some(SmoothOptions { max_nodes_in_memory: 20, spill_dir: None }) } else { None },
        };
        let out = run(&cfg, &inp).unwrap();
        (imu, gnss, out)
    }

    fn north_error(track: &Track, t_lo: f64, t_hi: f64) -> f64 {
        let rm = crate::geodesy::earth::meridian_radius(0.6) + 50.0;
        track.nav.chunks_exact(NAV_COLS).filter(|r| r[0] > t_lo && r[0] < t_hi)
            .map(|r| ((r[1] - (0.6 + 10.0 * r[0] / rm)) * rm).abs()).fold(0.0, f64::max)
    }

    #[test]
    fn every_fix_is_applied_at_its_time_and_outputs_cover_the_log() {
        let (imu, gnss, out) = drive(false);
        assert_eq!(out.forward.len(), imu.len() / 7);
        let pos: Vec<_> = out.updates.iter().filter(|u| u.kind == 0).collect();
        assert_eq!(pos.len(), gnss.len() / 7);
        assert!(pos.iter().zip(gnss.chunks_exact(7)).all(|(u, g)| (u.t - g[0]).abs() < 1e-12));
        assert!(pos.iter().all(|u| u.accepted()));
    }

    #[test]
    fn smoother_bridges_the_outage_better_than_the_forward_filter_and_spills() {
        let (_, _, fwd) = drive(false);
        let (_, _, sm) = drive(true);
        let s = sm.smoothed.as_ref().unwrap();
        assert_eq!(s.len(), fwd.forward.len());
        assert!(sm.nodes_spilled > 0, "20 nodes in memory: the rest spill to a file");
        let e_fwd = north_error(&fwd.forward, 30.0, 50.0);
        let e_s = north_error(s, 30.0, 50.0);
        assert!(e_s < 0.5 * e_fwd, "outage: smoothed {e_s} m vs forward {e_fwd} m");
        // the smoothed std is below the forward std inside the outage
        let k = 4000; // t = 40 s
        assert!(s.std[k * STD_COLS] < fwd.forward.std[k * STD_COLS]);
        // the forward part of a smoothing run is the forward run
        assert_eq!(sm.forward.nav, fwd.forward.nav);
    }

    /// Largest change of the north error from one output epoch to the next within (t_lo, t_hi).
    fn north_step(track: &Track, t_lo: f64, t_hi: f64) -> f64 {
        let rm = crate::geodesy::earth::meridian_radius(0.6) + 50.0;
        let e: Vec<(f64, f64)> = track.nav.chunks_exact(NAV_COLS).map(|r| (r[0], (r[1] - (0.6 + 10.0 * r[0] / rm)) * rm)).collect();
        e.windows(2).filter(|w| w[0].0 > t_lo && w[1].0 < t_hi).map(|w| (w[1].1 - w[0].1).abs()).fold(0.0, f64::max)
    }

    #[test]
    fn the_smoothed_track_is_continuous_into_the_fix_after_an_outage() {
        // the fixes fall 5 ms after an IMU epoch: the epoch before each one is smoothed through
        // the transition up to the fix (before, with the next node's adjoint as if it were at
        // the fix: a step 15x the others there); inside a covariance block of `cov_interval_s`
        // with P at the block's two ends (before, the block start's: a bridge 17 % worse)
        let (_, _, sm) = drive_with(true, 0.0);
        let s = sm.smoothed.as_ref().unwrap();
        let (inside, at_fix) = (north_step(s, 35.0, 49.9), north_step(s, 49.95, 50.05));
        assert!(at_fix < 1.5 * inside, "step at the fix {at_fix:.2e} m, inside the outage {inside:.2e} m");
        let bridge = north_error(s, 30.0, 50.0);
        let (_, _, blocks) = drive_with(true, 0.05);
        let b = blocks.smoothed.as_ref().unwrap();
        let (inside_b, at_fix_b) = (north_step(b, 35.0, 49.9), north_step(b, 49.95, 50.05));
        assert!(at_fix_b < 1.5 * inside_b, "blocks: step at the fix {at_fix_b:.2e} m, inside {inside_b:.2e} m");
        let bridge_b = north_error(b, 30.0, 50.0);
        assert!((bridge_b - bridge).abs() < 0.05 * bridge, "blocks of 50 ms: bridge {bridge_b:.3e} m, every sample {bridge:.3e} m");
    }
}
