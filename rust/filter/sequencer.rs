//! Time ordering for the GNSS/INS filter: IMU intervals arrive in time order, GNSS position and
//! velocity fixes are queued, and every fix is applied at its own time by splitting the IMU
//! interval that contains it. Standstill (ZUPT/ZARU) and the vehicle constraint (NHC) are
//! applied between samples when the IMU says they hold, and a heading reset at its time. The
//! batch run and the streaming API both drive this one type, so a log pushed in chunks gives
//! the same result as the whole log at once. With smoothing on, every update epoch is recorded
//! as a node for the backward pass.

use super::detector::StaticDetector;
use super::gins::{GinsFilter, Mat21, UpdateRecord, N};
use super::smoother::{Node, NodeStore};
use crate::error::{data_err, CoreError, CoreResult};
use crate::ins::imu::ImuSample;
use nalgebra::{Matrix3, Vector3};
use std::collections::VecDeque;

/// A queued GNSS observation: t [s], value (lat, lon rad, h m | vN, vE, vD m/s), std N, E, D.
#[derive(Clone, Copy, Debug)]
pub struct Fix {
    pub t: f64,
    pub value: Vector3<f64>,
    pub std: Vector3<f64>,
}

impl Fix {
    /// From a 7-value row [t, x, y, z, std N, std E, std D], checked.
    pub fn from_row(name: &str, i: usize, r: &[f64]) -> CoreResult<Fix> {
        if r.len() != 7 {
            return data_err(format!("{name}: expected 7 values per row, got {} (row {i})", r.len()));
        }
        if r.iter().any(|v| !v.is_finite()) {
            return data_err(format!("{name}: non-finite value in row {i}"));
        }
        if r[4] <= 0.0 || r[5] <= 0.0 || r[6] <= 0.0 {
            return data_err(format!("{name}: standard deviations must be > 0 (row {i})"));
        }
        Ok(Fix { t: r[0], value: Vector3::new(r[1], r[2], r[3]), std: Vector3::new(r[4], r[5], r[6]) })
    }

    fn r(&self) -> Matrix3<f64> {
        Matrix3::from_diagonal(&self.std.component_mul(&self.std))
    }
}

/// Counts of the constraint updates applied.
#[derive(Clone, Copy, Debug, Default)]
pub struct ConstraintCounts {
    pub static_epochs: usize,
    pub zupt: usize,
    pub zaru: usize,
    pub nhc: usize,
}

pub struct Sequencer {
    pub kf: GinsFilter,
    t0: f64,
    /// nominal IMU interval [s]: the first sample's length, and 5x it flags a gap
    nominal_dt: Option<f64>,
    prev_t: Option<f64>,
    pos: VecDeque<Fix>,
    vel: VecDeque<Fix>,
    /// velocities from another aiding sensor (VO), NED m/s
    aided: VecDeque<Fix>,
    pub updates: Vec<UpdateRecord>,
    pub gaps: usize,
    pub imu_used: usize,
    /// IMU rows pushed (the row index of the next one in a whole-log run)
    pub rows_seen: usize,
    /// fixes pushed for a time the filter had already passed (not applied)
    pub late: usize,
    detector: Option<StaticDetector>,
    next_zupt: f64,
    next_nhc: f64,
    pub constraints: ConstraintCounts,
    /// (time, yaw rad, std rad) of a pending heading reset
    heading_reset: Option<(f64, f64, f64)>,
    /// smoother nodes, when recording
    pub nodes: Option<NodeStore>,
    node_p_prior: Mat21,
    /// the filter is at rest now (detector)
    pub at_rest: bool,
    /// since when the detector has said "at rest" without a break
    rest_since: f64,
}

impl Sequencer {
    pub fn new(kf: GinsFilter, t0: f64, nominal_dt: Option<f64>) -> Self {
        let z = kf.cfg.zupt;
        let detector = if z.enabled { Some(StaticDetector::new(z.window_s, z.accel_std_max, z.gyro_rate_max)) } else { None };
        Sequencer {
            kf,
            t0,
            nominal_dt,
            prev_t: None,
            pos: VecDeque::new(),
            vel: VecDeque::new(),
            aided: VecDeque::new(),
            updates: Vec::new(),
            gaps: 0,
            imu_used: 0,
            rows_seen: 0,
            late: 0,
            detector,
            next_zupt: f64::NEG_INFINITY,
            next_nhc: f64::NEG_INFINITY,
            constraints: ConstraintCounts::default(),
            heading_reset: None,
            nodes: None,
            node_p_prior: Mat21::zeros(),
            at_rest: false,
            rest_since: f64::INFINITY,
        }
    }

    /// Records smoother nodes from now on (a whole-log run); the first node is the start.
    pub fn record_nodes(&mut self, store: NodeStore) -> CoreResult<()> {
        self.nodes = Some(store);
        let mut phi = Box::new([[0.0; N]; N]);
        for (i, row) in phi.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        self.kf.phi_acc = Some(phi);
        self.begin_node();
        self.end_node(false)
    }

    /// Sets the heading to `yaw` [rad] with uncertainty `std` [rad] when the filter reaches `t`.
    pub fn schedule_heading_reset(&mut self, t: f64, yaw: f64, std: f64) {
        self.heading_reset = Some((t, yaw, std));
    }

    fn queue(q: &mut VecDeque<Fix>, fix: Fix, now: f64, late: &mut usize, name: &str) -> CoreResult<()> {
        if let Some(last) = q.back() {
            if !(fix.t > last.t) {
                return data_err(format!("{name}: times must increase strictly; t={} after t={}", fix.t, last.t));
            }
        }
        if fix.t <= now {
            *late += 1;
            return Ok(());
        }
        q.push_back(fix);
        Ok(())
    }

    /// Queues a position fix (lat, lon rad, h m; std N E D m). A fix at or before the
    /// filter's current time is counted in `late` and not applied.
    pub fn push_position(&mut self, fix: Fix) -> CoreResult<()> {
        let now = self.kf.t.max(self.t0);
        Self::queue(&mut self.pos, fix, now, &mut self.late, "gnss")
    }

    /// Queues a NED velocity fix [m/s]; ignored when the configuration disables velocity.
    pub fn push_velocity(&mut self, fix: Fix) -> CoreResult<()> {
        if !self.kf.cfg.use_velocity {
            return Ok(());
        }
        let now = self.kf.t.max(self.t0);
        Self::queue(&mut self.vel, fix, now, &mut self.late, "gnss_vel")
    }

    /// Queues a NED velocity [m/s] from an aiding sensor other than GNSS (see
    /// `GinsFilter::update_aided_velocity`); applied whether or not GNSS velocity is used.
    pub fn push_aided_velocity(&mut self, fix: Fix) -> CoreResult<()> {
        let now = self.kf.t.max(self.t0);
        Self::queue(&mut self.aided, fix, now, &mut self.late, "aided_vel")
    }

    fn begin_node(&mut self) {
        if self.nodes.is_some() {
            self.kf.flush_cov();
            self.node_p_prior = self.kf.p;
            self.kf.dx_acc.fill(0.0);
            self.kf.p_added.fill(0.0);
        }
    }

    fn end_node(&mut self, barrier: bool) -> CoreResult<()> {
        let Some(store) = self.nodes.as_mut() else { return Ok(()) };
        let kf = &mut self.kf;
        let mut ident = Box::new([[0.0; N]; N]);
        for (i, row) in ident.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        let phi = kf.phi_acc.replace(ident).expect("tracked while recording");
        store.push(Node {
            t: kf.t,
            phi,
            p_prior: self.node_p_prior + kf.p_added,
            p_post: kf.p,
            dx: kf.dx_acc,
            nav: kf.nav,
            sensors: kf.sensors(),
            prev: kf.prev,
            imu_row: self.rows_seen.saturating_sub(1),
            barrier,
        })
    }

    /// Processes one IMU row [t, dtheta xyz rad, dvel xyz m/s] (the interval ending at t).
    /// Returns false when the row ends at or before t0 and was skipped.
    pub fn push_imu(&mut self, r: &[f64]) -> CoreResult<bool> {
        let t_cur = r[0];
        if r.iter().any(|v| !v.is_finite()) {
            return data_err(format!("imu: non-finite value in the sample at t={t_cur}"));
        }
        let t_prev = match self.prev_t {
            Some(p) => {
                if !(t_cur > p) {
                    return data_err(format!("imu: times must increase strictly; t={t_cur} after t={p}"));
                }
                p
            }
            None => t_cur - self.nominal_dt.unwrap_or(0.0),
        };
        self.prev_t = Some(t_cur);
        self.rows_seen += 1;
        let dt_full = t_cur - t_prev;
        if self.nominal_dt.is_none() && dt_full > 0.0 {
            self.nominal_dt = Some(dt_full);
        }
        if t_cur <= self.t0 || dt_full <= 0.0 {
            return Ok(false);
        }
        if let Some(nd) = self.nominal_dt {
            if dt_full > 5.0 * nd {
                self.gaps += 1;
            }
        }
        let mut sample = ImuSample {
            t: t_cur,
            dt: dt_full,
            dtheta: Vector3::new(r[1], r[2], r[3]),
            dvel: Vector3::new(r[4], r[5], r[6]),
        };
        if let Some(d) = self.detector.as_mut() {
            d.push(sample.dt, &sample.dtheta, &sample.dvel);
        }
        if t_prev < self.t0 {
            sample = sample.split(self.t0).1;
        }
        // events inside this interval, in time order (heading, then position, then velocity,
        // then aiding velocity)
        loop {
            let tg = self.pos.front().map_or(f64::INFINITY, |f| f.t);
            let tv = self.vel.front().map_or(f64::INFINITY, |f| f.t);
            let ta = self.aided.front().map_or(f64::INFINITY, |f| f.t);
            let th = self.heading_reset.map_or(f64::INFINITY, |h| h.0);
            let tu = tg.min(tv).min(ta).min(th);
            if tu > sample.t {
                break;
            }
            if tu < sample.t {
                let (first, second) = sample.split(tu);
                self.kf.propagate(&first);
                sample = second;
            } else if sample.dt > 0.0 {
                // an event at the end of the interval: the whole interval first
                self.kf.propagate(&sample);
                sample.dt = 0.0;
            }
            if th <= tu {
                let (_, yaw, std) = self.heading_reset.take().expect("front checked");
                self.begin_node();
                self.kf.reset_heading(yaw, std);
                self.end_node(true)?;
                continue;
            }
            // every fix at this instant is one update epoch (one smoother node)
            self.begin_node();
            let realigned = self.kf.events.heading_realigned;
            while self.pos.front().is_some_and(|f| f.t <= tu) {
                let f = self.pos.pop_front().expect("front checked");
                let rec = self.kf.update_position(&f.value, &f.r());
                self.updates.push(rec);
            }
            while self.vel.front().is_some_and(|f| f.t <= tu) {
                let f = self.vel.pop_front().expect("front checked");
                let rec = self.kf.update_velocity(&f.value, &f.r());
                self.updates.push(rec);
            }
            while self.aided.front().is_some_and(|f| f.t <= tu) {
                let f = self.aided.pop_front().expect("front checked");
                let rec = self.kf.update_aided_velocity(&f.value, &f.r());
                self.updates.push(rec);
            }
            // a heading re-aligned on the velocity increments is a jump the smoother does not
            // cross, as a heading reset is
            self.end_node(self.kf.events.heading_realigned != realigned)?;
        }
        if sample.dt > 0.0 {
            self.kf.propagate(&sample);
        }
        self.apply_constraints()?;
        self.imu_used += 1;
        Ok(true)
    }

    /// What the IMU window cannot tell: no acceleration in the navigation frame, and a speed
    /// the filter itself finds compatible with rest.
    fn standing(&self, mean_f_b: &Vector3<f64>, z: &super::config::ZuptConfig) -> bool {
        let f_n = self.kf.nav.c_nb() * mean_f_b;
        let v = self.kf.nav.v_ned;
        let sv = (self.kf.p[(3, 3)] + self.kf.p[(4, 4)]).max(0.0).sqrt();
        f_n.x.hypot(f_n.y) <= z.accel_horizontal_max && v.x.hypot(v.y) <= z.speed_max.max(3.0 * sv)
    }

    /// ZUPT/ZARU while the detector says at rest, NHC while driving, each at its interval.
    fn apply_constraints(&mut self) -> CoreResult<()> {
        let t = self.kf.t;
        let z = self.kf.cfg.zupt;
        self.at_rest = false;
        if let Some(d) = self.detector.as_ref() {
            let still = d.is_static(&self.kf.bg) && self.standing(&d.mean_force(), &z);
            if !still {
                self.rest_since = f64::INFINITY;
            } else if self.rest_since.is_infinite() {
                self.rest_since = t;
            }
            if still && t - self.rest_since >= z.min_duration_s - 1e-9 {
                self.at_rest = true;
                self.constraints.static_epochs += 1;
                if t >= self.next_zupt {
                    let mean = d.mean_rate();
                    self.begin_node();
                    let rec = self.kf.update_zero_velocity(z.vel_std);
                    self.updates.push(rec);
                    self.constraints.zupt += 1;
                    if z.zaru {
                        let rec = self.kf.update_zero_rate(&mean, z.rate_std);
                        self.updates.push(rec);
                        self.constraints.zaru += 1;
                    }
                    self.end_node(false)?;
                    self.next_zupt = t + z.interval_s;
                }
            }
        }
        let h = self.kf.cfg.nhc;
        if h.enabled && !self.at_rest && t >= self.next_nhc {
            let (v_v, yaw_rate) = self.kf.vehicle_motion(&h.c_vb);
            if v_v.x.abs() >= h.min_speed && yaw_rate.abs() <= h.max_yaw_rate {
                self.begin_node();
                let rec = self.kf.update_nhc(&h.c_vb, h.std);
                self.updates.push(rec);
                self.end_node(false)?;
                self.constraints.nhc += 1;
                self.next_nhc = t + h.interval_s;
            }
        }
        Ok(())
    }

    /// Processes IMU rows (N x 7, flat) as they arrive and appends the navigation of each
    /// sample after the start to `out` (the streaming loop).
    pub fn push_rows(&mut self, rows: &[f64], out: &mut super::gins_batch::Track) -> CoreResult<()> {
        if rows.len() % 7 != 0 {
            return data_err("imu: expected 7 columns");
        }
        for (k, r) in rows.chunks_exact(7).enumerate() {
            if self.push_imu(r)? {
                self.check(k)?;
                super::gins_batch::write_epoch(out, &self.kf);
            }
        }
        Ok(())
    }

    /// Fails with the time and IMU row when the state or covariance is no longer finite.
    pub fn check(&self, row: usize) -> CoreResult<()> {
        if self.kf.healthy() {
            Ok(())
        } else {
            Err(CoreError::Numerical(format!(
                "filter diverged at t={:.3} (IMU row {row}): non-finite state or covariance",
                self.kf.t
            )))
        }
    }

    /// Fixes still waiting for IMU data past their time (position, velocity of either source).
    pub fn pending(&self) -> (usize, usize) {
        (self.pos.len(), self.vel.len() + self.aided.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::config::{AdaptiveMode, GinsConfig, ImuNoise};
    use crate::filter::gins::kind;
    use crate::ins::state::NavState;
    use nalgebra::Vector3;

    fn sequencer(t0: f64) -> Sequencer {
        let noise = ImuNoise { arw: 2e-4, vrw: 2e-3, gyro_bias_std: 1e-3, accel_bias_std: 1e-2, gyro_scale_std: 1e-4, accel_scale_std: 1e-4, corr_time: 3600.0 };
        let mut cfg = GinsConfig::with_noise(noise);
        cfg.adaptive = AdaptiveMode::Off;
        cfg.gate.chi2 = 0.0;
        let nav = NavState::new(Vector3::new(0.6, 1.0, 50.0), Vector3::zeros(), Vector3::zeros());
        let kf = GinsFilter::new(cfg, nav, t0).unwrap();
        Sequencer::new(kf, t0, Some(0.01))
    }

    /// A level IMU at rest, 0.01 s samples from t0.
    fn rest_row(t: f64) -> [f64; 7] {
        let g = crate::geodesy::earth::normal_gravity(0.6, 50.0);
        [t, 0.0, 0.0, 0.0, 0.0, 0.0, -g * 0.01]
    }

    fn fix(t: f64) -> Fix {
        Fix { t, value: Vector3::new(0.6, 1.0, 50.0), std: Vector3::new(0.5, 0.5, 1.0) }
    }

    #[test]
    fn a_fix_inside_an_interval_splits_it_and_is_applied_at_its_own_time() {
        let mut seq = sequencer(0.0);
        seq.push_position(fix(0.0437)).unwrap();
        for k in 1..=10 {
            seq.push_imu(&rest_row(k as f64 * 0.01)).unwrap();
        }
        assert_eq!(seq.updates.len(), 1);
        assert!((seq.updates[0].t - 0.0437).abs() < 1e-12, "applied at {}", seq.updates[0].t);
        // the split loses no time: the filter ends at the last sample
        assert!((seq.kf.t - 0.1).abs() < 1e-12);
        assert_eq!(seq.imu_used, 10);
    }

    #[test]
    fn fixes_at_one_instant_go_position_velocity_aiding_in_that_order() {
        let mut seq = sequencer(0.0);
        seq.push_aided_velocity(Fix { t: 0.05, value: Vector3::zeros(), std: Vector3::new(0.1, 0.1, 0.1) }).unwrap();
        seq.push_velocity(Fix { t: 0.05, value: Vector3::zeros(), std: Vector3::new(0.1, 0.1, 0.1) }).unwrap();
        seq.push_position(fix(0.05)).unwrap();
        seq.push_position(fix(0.08)).unwrap();
        for k in 1..=10 {
            seq.push_imu(&rest_row(k as f64 * 0.01)).unwrap();
        }
        let kinds: Vec<u8> = seq.updates.iter().map(|u| u.kind).collect();
        assert_eq!(kinds, vec![kind::POSITION, kind::VELOCITY, kind::AIDED_VELOCITY, kind::POSITION]);
        let times: Vec<f64> = seq.updates.iter().map(|u| u.t).collect();
        assert!(times.windows(2).all(|w| w[1] >= w[0]));
    }

    #[test]
    fn late_or_unordered_fixes_are_counted_or_refused() {
        let mut seq = sequencer(0.0);
        for k in 1..=5 {
            seq.push_imu(&rest_row(k as f64 * 0.01)).unwrap();
        }
        // a fix for a time the filter has passed is counted, not applied
        seq.push_position(fix(0.02)).unwrap();
        assert_eq!(seq.late, 1);
        seq.push_position(fix(0.09)).unwrap();
        assert!(seq.push_position(fix(0.07)).is_err(), "times must increase within a stream");
        assert!(seq.push_imu(&rest_row(0.04)).is_err(), "IMU times must increase");
        assert_eq!(seq.pending(), (1, 0));
    }
}
