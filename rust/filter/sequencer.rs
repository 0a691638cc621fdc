//! Time ordering for the GNSS/INS filter: IMU intervals arrive in time order, GNSS position and
//! velocity fixes are queued, and every fix is applied at its own time by splitting the IMU
//! interval that contains it. The batch run and the streaming API both drive this one type, so
//! a log pushed in chunks gives the same result as the whole log at once.

use super::gins::{GinsFilter, UpdateRecord};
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

#[derive(Clone, Debug)]
pub struct Sequencer {
    pub kf: GinsFilter,
    t0: f64,
    /// nominal IMU interval [s]: the first sample's length, and 5x it flags a gap
    nominal_dt: Option<f64>,
    prev_t: Option<f64>,
    pos: VecDeque<Fix>,
    vel: VecDeque<Fix>,
    pub updates: Vec<UpdateRecord>,
    pub gaps: usize,
    pub imu_used: usize,
    /// fixes pushed for a time the filter had already passed (not applied)
    pub late: usize,
}

impl Sequencer {
    pub fn new(kf: GinsFilter, t0: f64, nominal_dt: Option<f64>) -> Self {
        Sequencer {
            kf,
            t0,
            nominal_dt,
            prev_t: None,
            pos: VecDeque::new(),
            vel: VecDeque::new(),
            updates: Vec::new(),
            gaps: 0,
            imu_used: 0,
            late: 0,
        }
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
        if t_prev < self.t0 {
            sample = sample.split(self.t0).1;
        }
        // updates inside this interval, in time order (position before velocity at a tie)
        loop {
            let tg = self.pos.front().map_or(f64::INFINITY, |f| f.t);
            let tv = self.vel.front().map_or(f64::INFINITY, |f| f.t);
            let tu = tg.min(tv);
            if tu > sample.t {
                break;
            }
            if tu < sample.t {
                let (first, second) = sample.split(tu);
                self.kf.propagate(&first);
                sample = second;
            } else if sample.dt > 0.0 {
                // a fix at the end of the interval: the whole interval first
                self.kf.propagate(&sample);
                sample.dt = 0.0;
            }
            let rec = if tg <= tv {
                let f = self.pos.pop_front().expect("front checked");
                self.kf.update_position(&f.value, &f.r())
            } else {
                let f = self.vel.pop_front().expect("front checked");
                self.kf.update_velocity(&f.value, &f.r())
            };
            self.updates.push(rec);
        }
        if sample.dt > 0.0 {
            self.kf.propagate(&sample);
        }
        self.imu_used += 1;
        Ok(true)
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

    /// Fixes still waiting for IMU data past their time (position, velocity).
    pub fn pending(&self) -> (usize, usize) {
        (self.pos.len(), self.vel.len())
    }
}
