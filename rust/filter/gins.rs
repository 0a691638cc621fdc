//! The 21-state loosely coupled GNSS/INS error-state filter of paper eq. (7)-(9):
//! x = [dr (NED, m), dv (NED, m/s), phi (rad), b_g, b_a, s_g, s_a], closed-loop feedback and
//! reset after every update, Joseph-form covariance update, adaptive R (eq. 10-11), an
//! innovation gate that cannot lock the filter out, GNSS lever arm, optional GNSS velocity,
//! and the vehicle constraints of `constraints.rs`.
//!
//! Conventions (KF-GINS): dr = r_est - r_true, dv = v_est - v_true, C_nb,est = (I - phi x) C_nb,true,
//! and the sensor states are the corrections to add to the estimates (b_true - b_est).

use super::adaptive::{AdaptiveCounts, AdaptiveR};
use super::config::{AdaptiveMode, GinsConfig};
use super::heading_check::{HeadingCheck, MAX_GAP_S};
pub use super::transition::{Mat21, Vec21, BA, BG, N, PHI, R, SA, SG, V};
use super::transition::TransitionRows;
use crate::error::{CoreError, CoreResult};
use crate::geodesy::earth::{meridian_radius, normal_gravity, prime_vertical_radius};
use crate::ins::imu::ImuSample;
use crate::ins::mechanization;
use crate::ins::state::NavState;
use crate::rotation::{quat_from_rotvec, skew};
use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector2, Vector3};
use std::collections::VecDeque;

/// Kinds of measurement update (the `kind` column of the update records).
pub mod kind {
    pub const POSITION: u8 = 0;
    pub const VELOCITY: u8 = 1;
    pub const ZUPT: u8 = 2;
    pub const ZARU: u8 = 3;
    pub const NHC: u8 = 4;
    /// a velocity from another sensor (VO displacements): its own R, never adapted
    pub const AIDED_VELOCITY: u8 = 5;
    pub const NAMES: [&str; 6] = ["position", "velocity", "zupt", "zaru", "nhc", "aided_velocity"];
}

/// What became of an update (the `status` column).
pub mod status {
    pub const REJECTED: u8 = 0;
    pub const ACCEPTED: u8 = 1;
    /// accepted after a run of rejections that agreed with each other: the covariance was
    /// inflated to take it
    pub const RECOVERED: u8 = 2;
    /// beyond the gate but within the rejection bound: accepted with its R scaled up
    pub const DOWNWEIGHTED: u8 = 3;
    pub const NAMES: [&str; 4] = ["rejected", "accepted", "recovered", "downweighted"];
}

/// Outcome of one measurement update.
#[derive(Clone, Copy, Debug, Default)]
pub struct UpdateRecord {
    pub t: f64,
    pub kind: u8,
    pub status: u8,
    /// normalised innovation squared z^T S^-1 z
    pub nis: f64,
    /// innovation (first M components; the rest 0)
    pub innovation: Vector3<f64>,
    /// diagonal of the R used (adaptive or nominal)
    pub r_diag: Vector3<f64>,
}

impl UpdateRecord {
    pub fn accepted(&self) -> bool {
        self.status != status::REJECTED
    }
}

/// Interventions the filter made on its own, counted for the run summary.
#[derive(Clone, Copy, Debug, Default)]
pub struct Events {
    /// runs of consistent rejected fixes that made the filter inflate P and take them
    pub recoveries: usize,
    /// windows of inconsistent innovations (mean NIS too high) that inflated P
    pub nis_resets: usize,
    /// heading set from the GNSS course once moving
    pub heading_resets: usize,
    /// heading re-aligned on the GNSS velocity increments (`heading_check`)
    pub heading_realigned: usize,
}

/// Rejected fixes in a row, for the lock-out recovery.
#[derive(Clone, Debug, Default)]
struct GateTrack {
    run: VecDeque<(f64, Vector3<f64>, Vector3<f64>)>, // t, innovation, nominal variance
}

impl GateTrack {
    /// The rejected innovations agree with each other: a straight line in time fits each
    /// axis to within the fixes' own noise (or a quarter of the innovation), which a filter
    /// that has drifted off consistent fixes produces and scattered outliers do not.
    /// Returns (innovation now, its rate) from that line.
    fn consistent(&self) -> Option<(Vector3<f64>, Vector3<f64>)> {
        let n = self.run.len() as f64;
        if n < 3.0 {
            return None;
        }
        let tm = self.run.iter().map(|r| r.0).sum::<f64>() / n;
        let stt = self.run.iter().map(|r| (r.0 - tm).powi(2)).sum::<f64>();
        let zm = self.run.iter().fold(Vector3::zeros(), |a, r| a + r.1) / n;
        let slope = if stt > 0.0 { self.run.iter().fold(Vector3::zeros(), |a, r| a + r.1 * (r.0 - tm)) / stt } else { Vector3::zeros() };
        let mut ok = true;
        for ax in 0..3 {
            let var_nom = self.run.iter().map(|r| r.2[ax]).sum::<f64>() / n;
            let res = self.run.iter().map(|r| (r.1[ax] - zm[ax] - slope[ax] * (r.0 - tm)).powi(2)).sum::<f64>() / n;
            let tol = (3.0 * var_nom.sqrt()).max(0.25 * zm[ax].abs());
            ok &= res.sqrt() <= tol;
        }
        let last = self.run.back().map_or(tm, |r| r.0);
        if ok { Some((zm + slope * (last - tm), slope)) } else { None }
    }
}

/// IMU intervals whose covariance propagation is pending (`cov_interval_s` > 0).
#[derive(Clone, Copy, Debug)]
struct CovBlock {
    dt: f64,
    dtheta: Vector3<f64>,
    dvel: Vector3<f64>,
    mid: NavState,
}

#[derive(Clone, Debug)]
pub struct GinsFilter {
    pub cfg: GinsConfig,
    pub nav: NavState,
    pub bg: Vector3<f64>,
    pub ba: Vector3<f64>,
    pub sg: Vector3<f64>,
    pub sa: Vector3<f64>,
    pub p: Mat21,
    pub t: f64,
    /// the last compensated interval (coning/sculling history of the next step)
    pub prev: ImuSample,
    /// last compensated angular rate and specific force [rad/s, m/s^2] (for F and lever arm)
    pub w_ib: Vector3<f64>,
    pub f_b: Vector3<f64>,
    adapt_pos: AdaptiveR<3>,
    adapt_vel: AdaptiveR<3>,
    q_white: [f64; 6],
    block: Option<CovBlock>,
    gates: [GateTrack; 2],
    nis_window: VecDeque<f64>,
    heading: HeadingCheck,
    /// time and antenna velocity after the last GNSS velocity update
    last_velocity: Option<(f64, Vector3<f64>)>,
    /// the velocity fixes' noise variance as the last velocity update had it [m^2/s^2, NED
    /// diagonal]: the adaptive estimate (eq. 10) before any gate scaled it
    velocity_r: Option<Vector3<f64>>,
    /// time and antenna velocity before the first GNSS update at that time (a position fix
    /// taken first moves the velocity too: the mechanization's increment is the one before)
    epoch_velocity: Option<(f64, Vector3<f64>)>,
    pub events: Events,
    /// the transition accumulated since it was last reset (smoother nodes), when tracked
    pub phi_acc: Option<Box<[[f64; N]; N]>>,
    /// the sum of the corrections fed back since it was last taken (smoother nodes)
    pub dx_acc: Vec21,
    /// covariance the filter added on its own (recovery, inflation) since it was last taken:
    /// process noise for the smoother
    pub p_added: Mat21,
    /// every covariance transition applied, when recorded (the smoother's re-run)
    pub record_transitions: Option<Vec<TransitionRows>>,
}

impl GinsFilter {
    pub fn new(cfg: GinsConfig, nav: NavState, t0: f64) -> CoreResult<Self> {
        cfg.validate()?;
        if !nav.is_finite() {
            return Err(CoreError::Data("initial navigation state is not finite".into()));
        }
        let n = cfg.noise;
        let mut p = Mat21::zeros();
        let bg0 = initial_gyro_bias_std(&cfg);
        let ba0 = if cfg.init_ba_std > 0.0 { cfg.init_ba_std } else { n.accel_bias_std };
        for i in 0..3 {
            p[(R + i, R + i)] = cfg.init_pos_std[i].powi(2);
            p[(V + i, V + i)] = cfg.init_vel_std[i].powi(2);
            p[(PHI + i, PHI + i)] = cfg.init_att_std[i].powi(2);
            p[(BG + i, BG + i)] = bg0.powi(2).max(1e-30);
            p[(BA + i, BA + i)] = ba0.powi(2).max(1e-30);
            p[(SG + i, SG + i)] = n.gyro_scale_std.powi(2).max(1e-30);
            p[(SA + i, SA + i)] = n.accel_scale_std.powi(2).max(1e-30);
        }
        let t2 = 2.0 / n.corr_time;
        let q_white = [
            n.vrw * n.vrw,
            n.arw * n.arw,
            t2 * n.gyro_bias_std.powi(2),
            t2 * n.accel_bias_std.powi(2),
            t2 * n.gyro_scale_std.powi(2),
            t2 * n.accel_scale_std.powi(2),
        ];
        let g = normal_gravity(nav.llh.x, nav.llh.z);
        let (bg, ba) = (cfg.init_bg, cfg.init_ba);
        Ok(GinsFilter {
            adapt_pos: AdaptiveR::new(cfg.adaptive, cfg.fading_b, cfg.r_floor_pos)
                .with_relative_floor(cfg.r_floor_rel)
                .with_relative_cap(cfg.r_cap_rel)
                .with_warmup(cfg.adaptive_warmup),
            adapt_vel: AdaptiveR::new(cfg.adaptive, cfg.fading_b, cfg.r_floor_vel)
                .with_relative_floor(cfg.r_floor_rel_vel)
                .with_innovation_floor(cfg.r_floor_innov_vel)
                .with_relative_cap(cfg.r_cap_rel)
                .with_warmup(cfg.adaptive_warmup),
            cfg,
            nav,
            bg,
            ba,
            sg: Vector3::zeros(),
            sa: Vector3::zeros(),
            p,
            t: t0,
            prev: ImuSample { t: t0, dt: 0.0, dtheta: Vector3::zeros(), dvel: Vector3::zeros() },
            w_ib: Vector3::zeros(),
            f_b: Vector3::new(0.0, 0.0, -g),
            q_white,
            block: None,
            gates: [GateTrack::default(), GateTrack::default()],
            nis_window: VecDeque::new(),
            heading: HeadingCheck::default(),
            last_velocity: None,
            velocity_r: None,
            epoch_velocity: None,
            events: Events::default(),
            phi_acc: None,
            dx_acc: Vec21::zeros(),
            p_added: Mat21::zeros(),
            record_transitions: None,
        })
    }

    /// What the position and velocity R estimators did.
    pub fn adaptive_counts(&self) -> [AdaptiveCounts; 2] {
        [self.adapt_pos.counts(), self.adapt_vel.counts()]
    }

    pub fn adaptive_fallbacks(&self) -> (usize, usize) {
        (self.adapt_pos.fallbacks, self.adapt_vel.fallbacks)
    }

    pub fn q_white(&self) -> &[f64; 6] {
        &self.q_white
    }

    /// Propagates the state over one raw IMU interval ending at `imu.t`; the covariance
    /// follows at once or, with `cov_interval_s`, once per block of intervals.
    pub fn propagate(&mut self, imu: &ImuSample) {
        let dt = imu.dt;
        if dt <= 0.0 {
            return;
        }
        let c = imu.compensated(&self.bg, &self.ba, &self.sg, &self.sa);
        let prev = if self.prev.dt > 0.0 { self.prev } else { c };
        let before = self.nav;
        self.nav = mechanization::step(&before, &prev, &c);
        self.prev = c;
        self.w_ib = c.dtheta / dt;
        self.f_b = c.dvel / dt;
        self.t = imu.t;
        let interval = self.cfg.cov_interval_s;
        if interval <= 0.0 {
            let a = TransitionRows::new(&before, dt, &self.w_ib, &self.f_b, self.cfg.noise.corr_time);
            self.apply_transition(&a);
            return;
        }
        let b = self.block.get_or_insert(CovBlock { dt: 0.0, dtheta: Vector3::zeros(), dvel: Vector3::zeros(), mid: before });
        if b.dt < 0.5 * interval && b.dt + dt >= 0.5 * interval {
            b.mid = before;
        }
        b.dt += dt;
        b.dtheta += c.dtheta;
        b.dvel += c.dvel;
        if b.dt >= interval * (1.0 - 1e-9) {
            self.flush_cov();
        }
    }

    /// How much of the covariance propagation is pending in the current block [s] (0: P is
    /// at the filter's time).
    pub fn pending_cov_s(&self) -> f64 {
        self.block.as_ref().map_or(0.0, |b| b.dt)
    }

    /// Brings the covariance up to the filter's time (before an update or a snapshot).
    pub fn flush_cov(&mut self) {
        if let Some(b) = self.block.take() {
            if b.dt > 0.0 {
                let a = TransitionRows::new(&b.mid, b.dt, &(b.dtheta / b.dt), &(b.dvel / b.dt), self.cfg.noise.corr_time);
                self.apply_transition(&a);
            }
        }
    }

    fn apply_transition(&mut self, a: &TransitionRows) {
        a.propagate(&mut self.p, &self.q_white);
        if let Some(phi) = self.phi_acc.as_mut() {
            a.premultiply(phi);
        }
        if let Some(v) = self.record_transitions.as_mut() {
            v.push(*a);
        }
    }

    /// Sets the 12 sensor-error estimates [bg rad/s, ba m/s^2, sg, sa].
    pub fn set_sensors(&mut self, s: &[f64; 12]) {
        for i in 0..3 {
            self.bg[i] = s[i];
            self.ba[i] = s[3 + i];
            self.sg[i] = s[6 + i];
            self.sa[i] = s[9 + i];
        }
    }

    /// Position update (eq. 9): z = r_INS(antenna) - r_GNSS in NED metres, `r_ned` its nominal
    /// covariance [m^2]. Returns what happened; the state is corrected and reset if accepted.
    pub fn update_position(&mut self, llh_gnss: &Vector3<f64>, r_ned: &Matrix3<f64>) -> UpdateRecord {
        self.note_epoch_velocity();
        let lat = self.nav.llh.x;
        let h = self.nav.llh.z;
        let rmh = meridian_radius(lat) + h;
        let rnh = prime_vertical_radius(lat) + h;
        let c_nb = self.nav.c_nb();
        let lever_n = c_nb * self.cfg.lever_arm;
        let d = self.nav.llh - llh_gnss;
        let z = Vector3::new(d.x * rmh, d.y * rnh * lat.cos(), -d.z) + lever_n;
        let mut hm = SMatrix::<f64, 3, N>::zeros();
        hm.fixed_view_mut::<3, 3>(0, R).copy_from(&Matrix3::identity());
        hm.fixed_view_mut::<3, 3>(0, PHI).copy_from(&skew(&lever_n));
        self.update(z, &hm, r_ned, kind::POSITION)
    }

    /// The antenna's velocity as the INS has it [m/s, NED], and the lever-arm terms of its
    /// Jacobian (attitude, gyro bias, gyro scale).
    fn antenna_velocity(&self) -> (Vector3<f64>, Matrix3<f64>, Matrix3<f64>, Matrix3<f64>) {
        let c_nb = self.nav.c_nb();
        let l = self.cfg.lever_arm;
        let lat = self.nav.llh.x;
        let win = crate::geodesy::earth::earth_rate_ned(lat) + crate::geodesy::earth::transport_rate_ned(lat, self.nav.llh.z, &self.nav.v_ned);
        let lever_v = c_nb * self.w_ib.cross(&l) - win.cross(&(c_nb * l));
        let h_phi = -skew(&win) * skew(&(c_nb * l)) - skew(&(c_nb * l.cross(&self.w_ib)));
        (self.nav.v_ned + lever_v, h_phi, -c_nb * skew(&l), -c_nb * skew(&l) * Matrix3::from_diagonal(&self.w_ib))
    }

    /// Velocity update: z = v_INS(antenna) - v_GNSS (NED, m/s). First the heading check
    /// (`heading_check`): where the velocity increments since the last fixes say the heading
    /// is off by more than `heading_check_min_rad` and by more than 3 sigma of the check and
    /// of the filter's own heading uncertainty together, the attitude is turned about the
    /// vertical by that angle, the heading restarts at the check's uncertainty and the gyro
    /// bias along the vertical -- what turned it off -- at its prior.
    pub fn update_velocity(&mut self, v_gnss: &Vector3<f64>, r_ned: &Matrix3<f64>) -> UpdateRecord {
        self.flush_cov();
        self.note_epoch_velocity();
        if self.cfg.heading_check {
            self.check_heading(v_gnss, r_ned);
        }
        let (v_ant, h_phi, h_bg, h_sg) = self.antenna_velocity();
        let z = v_ant - v_gnss;
        let mut hm = SMatrix::<f64, 3, N>::zeros();
        hm.fixed_view_mut::<3, 3>(0, V).copy_from(&Matrix3::identity());
        hm.fixed_view_mut::<3, 3>(0, PHI).copy_from(&h_phi);
        hm.fixed_view_mut::<3, 3>(0, BG).copy_from(&h_bg);
        hm.fixed_view_mut::<3, 3>(0, SG).copy_from(&h_sg);
        let rec = self.update(z, &hm, r_ned, kind::VELOCITY);
        self.last_velocity = Some((self.t, self.antenna_velocity().0));
        rec
    }

    fn note_epoch_velocity(&mut self) {
        if self.epoch_velocity.map_or(true, |(t, _)| t != self.t) {
            self.epoch_velocity = Some((self.t, self.antenna_velocity().0));
        }
    }

    fn check_heading(&mut self, v_gnss: &Vector3<f64>, r_ned: &Matrix3<f64>) {
        let Some((t_last, v_last)) = self.last_velocity else { return };
        let dt = self.t - t_last;
        if !(dt > 0.0 && dt <= MAX_GAP_S) {
            self.heading.clear();
            return;
        }
        let v_pred = self.epoch_velocity.map_or_else(|| self.antenna_velocity().0, |e| e.1);
        let a = Vector2::new(v_pred.x - v_last.x, v_pred.y - v_last.y);
        let b = Vector2::new(v_gnss.x - v_last.x, v_gnss.y - v_last.y);
        // the two increments differ by the innovation (both start at the last velocity), whose
        // variance is the predicted velocity's and the fix's: the mechanization's own error
        // over the interval (tilt, accelerometer bias) is in it, not only the fix's noise. The
        // fix's is its stated R, or where that is only an assumed std (0.3 m/s where the SPP
        // states none, ~10x a phone Doppler velocity's, which hides every manoeuvre below the
        // check's SNR) the adaptive R the last update used
        let r = match (self.cfg.vel_std_assumed, self.velocity_r) {
            (true, Some(r)) => r,
            _ => r_ned.diagonal(),
        };
        let var = (self.p[(V, V)] + r[0]).max(self.p[(V + 1, V + 1)] + r[1]);
        self.heading.push(self.t, a, b, var);
        let Some(fit) = self.heading.fit() else { return };
        let limit2 = 9.0 * (fit.std * fit.std + self.p[(PHI + 2, PHI + 2)]);
        if fit.angle.abs() >= self.cfg.heading_check_min_rad && fit.angle * fit.angle >= limit2 {
            self.realign_heading(fit.angle, fit.std, v_gnss);
        }
    }

    /// Turns the attitude by `angle` [rad] about the vertical and restarts the heading at
    /// `std` [rad], the vertical gyro bias at its prior and the velocity at the fix `v_gnss`.
    fn realign_heading(&mut self, angle: f64, std: f64, v_gnss: &Vector3<f64>) {
        self.turn_heading(angle, std);
        // the gyro bias along the vertical, in the body frame, back to its prior
        let d = self.nav.c_nb().transpose() * Vector3::new(0.0, 0.0, 1.0);
        let along = d.dot(&(self.bg - self.cfg.init_bg));
        self.bg -= along * d;
        let proj = Matrix3::identity() - d * d.transpose();
        let rows: SMatrix<f64, 3, N> = proj * self.p.fixed_rows::<3>(BG);
        self.p.fixed_rows_mut::<3>(BG).copy_from(&rows);
        let cols: SMatrix<f64, N, 3> = self.p.fixed_columns::<3>(BG) * proj;
        self.p.fixed_columns_mut::<3>(BG).copy_from(&cols);
        let bg0 = initial_gyro_bias_std(&self.cfg);
        let prior = d * d.transpose() * bg0 * bg0;
        let mut blk = self.p.fixed_view_mut::<3, 3>(BG, BG);
        blk += prior;
        // the velocity was integrated through the manoeuvre with the wrong heading: widen it to
        // what the fix says, as a recovery from a lock-out does
        let z = self.antenna_velocity().0 - v_gnss;
        for k in 0..3 {
            self.p[(V + k, V + k)] += z[k] * z[k];
            self.p_added[(V + k, V + k)] += z[k] * z[k];
        }
        self.p = 0.5 * (self.p + self.p.transpose());
        self.heading.clear();
        self.events.heading_realigned += 1;
    }

    /// A NED velocity [m/s] from an aiding sensor other than GNSS (VO displacements between
    /// keyframes): taken with its own R, which the GNSS adaptive estimator never sees (the
    /// two sensors' errors have nothing in common), gated and down-weighted like a fix but
    /// never used to recover from a lock-out (the GNSS fixes do that).
    pub fn update_aided_velocity(&mut self, v: &Vector3<f64>, r: &Matrix3<f64>) -> UpdateRecord {
        let z = self.nav.v_ned - v;
        let mut hm = SMatrix::<f64, 3, N>::zeros();
        hm.fixed_view_mut::<3, 3>(0, V).copy_from(&Matrix3::identity());
        self.flush_cov();
        let hph = hm * self.p * hm.transpose();
        let mut rec = UpdateRecord { t: self.t, kind: kind::AIDED_VELOCITY, status: status::REJECTED, nis: f64::NAN, innovation: z, r_diag: r.diagonal() };
        let Some(s_inv) = (hph + r).try_inverse() else { return rec };
        let nis = (z.transpose() * s_inv * z)[(0, 0)];
        rec.nis = nis;
        let gate = self.cfg.gate;
        if !nis.is_finite() || (gate.chi2 > 0.0 && nis > gate.reject_chi2.max(gate.chi2)) {
            return rec;
        }
        if gate.chi2 > 0.0 && nis > gate.chi2 {
            let r_dw = r * (nis / gate.chi2);
            let rec = self.apply_update(&z, &hm, &r_dw, r, kind::AIDED_VELOCITY);
            return UpdateRecord { status: if rec.accepted() { status::DOWNWEIGHTED } else { rec.status }, nis, ..rec };
        }
        self.apply_update(&z, &hm, r, r, kind::AIDED_VELOCITY)
    }

    /// A GNSS update (position or velocity, M = 3): adaptive R, the gate, and the recovery
    /// from a lock-out.
    fn update(&mut self, z: Vector3<f64>, hm: &SMatrix<f64, 3, N>, r_nom: &Matrix3<f64>, k: u8) -> UpdateRecord {
        self.flush_cov();
        let pht = self.p * hm.transpose();
        let hph = hm * pht;
        let r = match k {
            kind::POSITION => self.adapt_pos.before_update(&z, &hph, r_nom),
            _ => self.adapt_vel.before_update(&z, &hph, r_nom),
        };
        if k == kind::VELOCITY {
            self.velocity_r = Some(r.diagonal());
        }
        let mut rec = UpdateRecord { t: self.t, kind: k, status: status::REJECTED, nis: f64::NAN, innovation: z, r_diag: r.diagonal() };
        let s = hph + r;
        let Some(s_inv) = s.try_inverse() else { return rec };
        let nis = (z.transpose() * s_inv * z)[(0, 0)];
        rec.nis = nis;
        if !nis.is_finite() {
            return rec;
        }
        let gi = k as usize;
        let gate = self.cfg.gate;
        if gate.chi2 > 0.0 && nis > gate.chi2 && nis <= gate.reject_chi2 {
            // larger than the model expects but not absurd: the fix is taken with its R scaled
            // so that its NIS is the gate's (IGG-III-style down-weighting), not thrown away
            self.gates[gi].run.clear();
            let r_dw = r * (nis / gate.chi2);
            let rec = self.apply_update(&z, hm, &r_dw, r_nom, k);
            // the record keeps the NIS the fix had before its R was scaled
            return UpdateRecord { status: if rec.accepted() { status::DOWNWEIGHTED } else { rec.status }, nis, ..rec };
        }
        if gate.chi2 > 0.0 && nis > gate.chi2 {
            let tr = &mut self.gates[gi];
            tr.run.push_back((self.t, z, r_nom.diagonal()));
            let keep = gate.recover_after.max(3);
            while tr.run.len() > keep {
                tr.run.pop_front();
            }
            if gate.recover_after == 0 || tr.run.len() < gate.recover_after {
                return rec;
            }
            let Some((z_now, rate)) = tr.consistent() else { return rec };
            // the fixes agree with each other, not with the filter: the filter has drifted
            // off them. Widen its position (or velocity) uncertainty to what the fixes say.
            let b0 = if k == kind::POSITION { R } else { V };
            for i in 0..3 {
                let add = z_now[i] * z_now[i];
                self.p[(b0 + i, b0 + i)] += add;
                self.p_added[(b0 + i, b0 + i)] += add;
                if k == kind::POSITION {
                    self.p[(V + i, V + i)] += rate[i] * rate[i];
                    self.p_added[(V + i, V + i)] += rate[i] * rate[i];
                }
            }
            tr.run.clear();
            self.events.recoveries += 1;
            self.nis_window.clear();
            let rec2 = self.apply_update(&z, hm, &r, r_nom, k);
            return UpdateRecord { status: status::RECOVERED, ..rec2 };
        }
        self.gates[gi].run.clear();
        let rec = self.apply_update(&z, hm, &r, r_nom, k);
        if k == kind::POSITION && gate.nis_reset > 0.0 {
            self.nis_window.push_back(rec.nis / 3.0);
            if self.nis_window.len() > gate.nis_window {
                self.nis_window.pop_front();
            }
            if self.nis_window.len() == gate.nis_window {
                let mean = self.nis_window.iter().sum::<f64>() / gate.nis_window as f64;
                if mean > gate.nis_reset {
                    // innovations persistently larger than the filter expects: its navigation
                    // covariance is too small; scale it by the excess (a fading-memory step)
                    for i in 0..9 {
                        for j in 0..N {
                            self.p[(i, j)] *= mean.sqrt();
                            self.p[(j, i)] *= mean.sqrt();
                        }
                    }
                    self.nis_window.clear();
                    self.events.nis_resets += 1;
                }
            }
        }
        rec
    }

    /// The Kalman update itself (Joseph form, feedback, reset), with the given R; feeds the
    /// residual form of the adaptive R.
    fn apply_update<const M: usize>(&mut self, z: &SVector<f64, M>, hm: &SMatrix<f64, M, N>, r: &SMatrix<f64, M, M>, r_nom: &SMatrix<f64, M, M>, k: u8) -> UpdateRecord {
        self.flush_cov();
        let pht = self.p * hm.transpose();
        let hph = hm * pht;
        let s = hph + r;
        let mut rec = UpdateRecord { t: self.t, kind: k, status: status::REJECTED, nis: f64::NAN, innovation: pad3(z), r_diag: pad3(&r.diagonal()) };
        let Some(s_inv) = s.try_inverse() else { return rec };
        rec.nis = (z.transpose() * s_inv * z)[(0, 0)];
        if !rec.nis.is_finite() {
            return rec;
        }
        let kg = pht * s_inv;
        let dx: Vec21 = kg * z;
        let ikh = Mat21::identity() - kg * hm;
        let mut p = ikh * self.p * ikh.transpose() + kg * r * kg.transpose();
        p = 0.5 * (p + p.transpose());
        if self.cfg.adaptive == AdaptiveMode::Residual && M == 3 && (k == kind::POSITION || k == kind::VELOCITY) {
            let e = z - hm * dx;
            let hph_post = hm * p * hm.transpose();
            let (e3, h3, r3) = (to3(&e), to33(&hph_post), to33(r_nom));
            if k == kind::POSITION {
                self.adapt_pos.after_update(&e3, &h3, &r3);
            } else {
                self.adapt_vel.after_update(&e3, &h3, &r3);
            }
        }
        self.p = p;
        self.feedback(&dx);
        rec.status = status::ACCEPTED;
        rec
    }

    /// An update that is not gated or adapted (the vehicle constraints).
    pub fn update_constraint<const M: usize>(&mut self, z: &SVector<f64, M>, hm: &SMatrix<f64, M, N>, r: &SMatrix<f64, M, M>, k: u8) -> UpdateRecord {
        self.apply_update(z, hm, r, r, k)
    }

    /// Closed-loop correction of the navigation state and sensor errors; the error state is
    /// then zero again (reset).
    pub fn feedback(&mut self, dx: &Vec21) {
        self.dx_acc += dx;
        self.nav = corrected(&self.nav, dx);
        self.bg += dx.fixed_rows::<3>(BG).into_owned();
        self.ba += dx.fixed_rows::<3>(BA).into_owned();
        self.sg += dx.fixed_rows::<3>(SG).into_owned();
        self.sa += dx.fixed_rows::<3>(SA).into_owned();
    }

    /// Sets the heading [rad] (e.g. from the GNSS course once moving), turning the velocity
    /// with it, and restarts the heading's uncertainty at `std` [rad] with no correlations.
    pub fn reset_heading(&mut self, yaw: f64, std: f64) {
        self.flush_cov();
        let rz = self.turn_heading(yaw - self.nav.euler().z, std);
        self.nav.v_ned = rz * self.nav.v_ned;
        self.events.heading_resets += 1;
    }

    /// Turns the attitude by `angle` [rad] about the vertical and restarts the heading's
    /// uncertainty at `std` [rad] with no correlations; returns the turn.
    fn turn_heading(&mut self, angle: f64, std: f64) -> UnitQuaternion<f64> {
        let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle);
        self.nav.q_nb = rz * self.nav.q_nb;
        let i = PHI + 2;
        for j in 0..N {
            self.p[(i, j)] = 0.0;
            self.p[(j, i)] = 0.0;
        }
        self.p[(i, i)] = std * std;
        rz
    }

    /// Standard deviations of the 21 error states.
    pub fn std(&self) -> Vec21 {
        Vec21::from_iterator((0..N).map(|i| self.p[(i, i)].max(0.0).sqrt()))
    }

    /// The 12 sensor-error estimates [bg rad/s, ba m/s^2, sg, sa].
    pub fn sensors(&self) -> [f64; 12] {
        let mut s = [0.0; 12];
        for i in 0..3 {
            s[i] = self.bg[i];
            s[3 + i] = self.ba[i];
            s[6 + i] = self.sg[i];
            s[9 + i] = self.sa[i];
        }
        s
    }

    /// Cheap per-epoch check: a non-finite entry anywhere in P reaches its diagonal within one
    /// propagation step, so the state and the diagonal suffice between full checks.
    #[inline]
    pub fn healthy(&self) -> bool {
        self.nav.is_finite() && (0..N).all(|i| self.p[(i, i)] >= 0.0 && self.p[(i, i)].is_finite())
    }

    /// Every entry of P finite and its diagonal non-negative.
    pub fn healthy_full(&self) -> bool {
        self.healthy() && self.p.iter().all(|v| v.is_finite())
    }
}

/// The gyro bias's initial sigma [rad/s]: the configured one, else the IMU's turn-on figure.
fn initial_gyro_bias_std(cfg: &GinsConfig) -> f64 {
    if cfg.init_bg_std > 0.0 { cfg.init_bg_std } else { cfg.noise.gyro_bias_std }
}

/// The navigation state corrected by an error-state estimate (dr, dv, phi of `dx`).
pub fn corrected(nav: &NavState, dx: &Vec21) -> NavState {
    let lat = nav.llh.x;
    let h = nav.llh.z;
    let rmh = meridian_radius(lat) + h;
    let rnh = prime_vertical_radius(lat) + h;
    let mut out = *nav;
    out.llh.x -= dx[R] / rmh;
    out.llh.y -= dx[R + 1] / (rnh * lat.cos());
    out.llh.z += dx[R + 2];
    out.v_ned -= dx.fixed_rows::<3>(V).into_owned();
    let phi: Vector3<f64> = dx.fixed_rows::<3>(PHI).into_owned();
    out.q_nb = quat_from_rotvec(&phi) * out.q_nb;
    out.q_nb.renormalize();
    out
}

fn pad3<const M: usize>(v: &SVector<f64, M>) -> Vector3<f64> {
    let mut o = Vector3::zeros();
    for i in 0..M.min(3) {
        o[i] = v[i];
    }
    o
}

fn to3<const M: usize>(v: &SVector<f64, M>) -> Vector3<f64> {
    pad3(v)
}

fn to33<const M: usize>(m: &SMatrix<f64, M, M>) -> Matrix3<f64> {
    let mut o = Matrix3::zeros();
    for i in 0..M.min(3) {
        for j in 0..M.min(3) {
            o[(i, j)] = m[(i, j)];
        }
    }
    o
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::config::ImuNoise;

    fn noise() -> ImuNoise {
        ImuNoise { arw: 1e-4, vrw: 1e-3, gyro_bias_std: 1e-4, accel_bias_std: 1e-2, gyro_scale_std: 1e-3, accel_scale_std: 1e-3, corr_time: 3600.0 }
    }

    fn at_rest(cfg: GinsConfig) -> GinsFilter {
        let nav = NavState::new(Vector3::new(0.6, 1.9, 50.0), Vector3::zeros(), Vector3::zeros());
        GinsFilter::new(cfg, nav, 0.0).unwrap()
    }

    fn step(kf: &mut GinsFilter, n: usize) {
        let g = normal_gravity(kf.nav.llh.x, kf.nav.llh.z);
        for _ in 0..n {
            let t = kf.t + 0.01;
            kf.propagate(&ImuSample { t, dt: 0.01, dtheta: Vector3::zeros(), dvel: Vector3::new(0.0, 0.0, -g * 0.01) });
        }
    }

    #[test]
    fn joseph_update_keeps_p_symmetric_positive_definite() {
        let mut kf = at_rest(GinsConfig::with_noise(noise()));
        step(&mut kf, 100);
        let fix = kf.nav.llh + Vector3::new(1e-7, -2e-7, 0.5);
        let rec = kf.update_position(&fix, &Matrix3::identity());
        assert!(rec.accepted());
        assert_eq!((kf.p - kf.p.transpose()).abs().max(), 0.0);
        assert!(kf.p.cholesky().is_some());
    }

    #[test]
    fn gate_rejects_an_outlier_and_recovers_from_a_lock_out() {
        let mut cfg = GinsConfig::with_noise(noise());
        cfg.adaptive = AdaptiveMode::Off;
        cfg.gate.reject_chi2 = cfg.gate.chi2; // reject everything beyond the gate
        cfg.init_pos_std = Vector3::new(0.01, 0.01, 0.01);
        cfg.init_vel_std = Vector3::new(0.01, 0.01, 0.01);
        let mut kf = at_rest(cfg);
        let r = Matrix3::identity() * 1e-4;
        step(&mut kf, 10);
        let truth = kf.nav.llh;
        // one 5 m outlier: rejected, the filter keeps its state
        let rec = kf.update_position(&(truth + Vector3::new(5.0 / 6.37e6, 0.0, 0.0)), &r);
        assert_eq!(rec.status, status::REJECTED);
        // the fixes jump 2 m and stay there (the filter was wrong): after a run of consistent
        // rejections the filter inflates and takes them
        let moved = truth + Vector3::new(2.0 / 6.37e6, 0.0, 0.0);
        let mut statuses = vec![];
        for _ in 0..8 {
            step(&mut kf, 25);
            statuses.push(kf.update_position(&moved, &r).status);
        }
        assert_eq!(&statuses[..4], &[status::REJECTED; 4]);
        assert_eq!(statuses[4], status::RECOVERED);
        assert!(statuses[5..].iter().all(|s| *s == status::ACCEPTED), "{statuses:?}");
        assert_eq!(kf.events.recoveries, 1);
        assert!(((kf.nav.llh.x - moved.x) * 6.37e6).abs() < 0.05);
    }

    #[test]
    fn fixes_a_little_beyond_the_gate_are_down_weighted_not_rejected() {
        let mut cfg = GinsConfig::with_noise(noise());
        cfg.adaptive = AdaptiveMode::Off;
        cfg.init_pos_std = Vector3::new(0.01, 0.01, 0.01);
        cfg.init_vel_std = Vector3::new(0.01, 0.01, 0.01);
        let mut kf = at_rest(cfg);
        let r = Matrix3::identity() * 1e-4;
        let truth = kf.nav.llh;
        // 8 cm against ~1.4 cm of innovation std: NIS ~ 32, beyond 16.27, within 162.7
        let rec = kf.update_position(&(truth + Vector3::new(0.08 / 6.37e6, 0.0, 0.0)), &r);
        assert_eq!(rec.status, status::DOWNWEIGHTED);
        assert!((rec.r_diag.x - 1e-4 * rec.nis / 16.27).abs() < 1e-9, "R scaled by NIS/gate");
        // 50 cm is an outlier
        let rec = kf.update_position(&(truth + Vector3::new(0.5 / 6.37e6, 0.0, 0.0)), &r);
        assert_eq!(rec.status, status::REJECTED);
    }

    #[test]
    fn scattered_outliers_do_not_trigger_a_recovery() {
        let mut cfg = GinsConfig::with_noise(noise());
        cfg.adaptive = AdaptiveMode::Off;
        cfg.gate.reject_chi2 = cfg.gate.chi2;
        cfg.init_pos_std = Vector3::new(0.01, 0.01, 0.01);
        cfg.init_vel_std = Vector3::new(0.01, 0.01, 0.01);
        let mut kf = at_rest(cfg);
        let r = Matrix3::identity() * 1e-4;
        let truth = kf.nav.llh;
        for i in 0..10 {
            step(&mut kf, 25);
            let jump = if i % 2 == 0 { 8.0 } else { -6.0 };
            assert_eq!(kf.update_position(&(truth + Vector3::new(jump / 6.37e6, 0.0, 0.0)), &r).status, status::REJECTED);
        }
        assert_eq!(kf.events.recoveries, 0);
    }

    #[test]
    fn heading_reset_turns_attitude_and_velocity_and_clears_correlations() {
        let mut kf = at_rest(GinsConfig::with_noise(noise()));
        kf.nav.v_ned = Vector3::new(1.0, 0.0, 0.0);
        kf.p[(PHI + 2, V)] = 0.1;
        kf.p[(V, PHI + 2)] = 0.1;
        kf.reset_heading(std::f64::consts::FRAC_PI_2, 0.2);
        assert!((kf.nav.euler().z - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((kf.nav.v_ned - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
        assert_eq!(kf.p[(PHI + 2, V)], 0.0);
        assert!((kf.p[(PHI + 2, PHI + 2)] - 0.04).abs() < 1e-15);
    }

    /// A body heading `true_heading_deg` (the filter has it at 0, sure to 10 deg), slowing from
    /// 1.5 m/s to rest along its own forward axis, GNSS velocity every second.
    fn stop_with_heading(check: bool, true_heading_deg: f64) -> GinsFilter {
        let mut cfg = GinsConfig::with_noise(noise());
        cfg.adaptive = AdaptiveMode::Off;
        cfg.heading_check = check;
        let mut kf = at_rest(cfg);
        let psi = true_heading_deg.to_radians();
        let dir = Vector3::new(psi.cos(), psi.sin(), 0.0);
        kf.nav.v_ned = 1.5 * dir;
        kf.p[(PHI + 2, PHI + 2)] = 10f64.to_radians().powi(2);
        let g = normal_gravity(kf.nav.llh.x, kf.nav.llh.z);
        let speed = |t: f64| if t < 3.0 { 1.5 } else if t < 5.0 { 1.5 - 0.75 * (t - 3.0) } else { 0.0 };
        let r = Matrix3::identity() * 0.05f64.powi(2);
        for k in 1..=800 {
            let t = k as f64 * 0.01;
            let a = if (3.0..5.0).contains(&(t - 0.005)) { -0.75 } else { 0.0 };
            kf.propagate(&ImuSample { t, dt: 0.01, dtheta: Vector3::zeros(), dvel: Vector3::new(a * 0.01, 0.0, -g * 0.01) });
            if k % 100 == 0 {
                kf.update_velocity(&(speed(t) * dir), &r);
            }
        }
        kf
    }

    #[test]
    fn a_heading_gone_past_ninety_degrees_is_realigned_on_the_velocity_increments() {
        let kf = stop_with_heading(true, 150.0);
        let yaw = kf.nav.euler().z;
        assert!(kf.events.heading_realigned >= 1);
        // within the small-angle model's reach (measured 7.3 deg: the window also holds the
        // increments the filter's own wrong-way updates were made on)
        assert!((yaw - 150f64.to_radians()).abs() < 10f64.to_radians(), "yaw {}", yaw.to_degrees());
        assert!(kf.nav.v_ned.norm() < 0.1, "{}", kf.nav.v_ned);
        // without the check the small-angle update cannot turn it back
        let off = stop_with_heading(false, 150.0);
        assert_eq!(off.events.heading_realigned, 0);
        assert!((off.nav.euler().z - 150f64.to_radians()).abs() > 30f64.to_radians(), "yaw {}", off.nav.euler().z.to_degrees());
    }

    /// The stop of `stop_with_heading` (true heading 150 deg) after a minute at constant speed,
    /// the fixes exact but given with a nominal 0.3 m/s, stated (`assumed` false) or assumed.
    fn stop_after_a_minute(assumed: bool) -> GinsFilter {
        let mut cfg = GinsConfig::with_noise(noise());
        cfg.adaptive = AdaptiveMode::Innovation;
        cfg.r_floor_rel_vel = 0.0;
        cfg.vel_std_assumed = assumed;
        let mut kf = at_rest(cfg);
        let psi = 150f64.to_radians();
        let dir = Vector3::new(psi.cos(), psi.sin(), 0.0);
        kf.nav.v_ned = 1.5 * dir;
        kf.p[(PHI + 2, PHI + 2)] = 10f64.to_radians().powi(2);
        let g = normal_gravity(kf.nav.llh.x, kf.nav.llh.z);
        let r = Matrix3::identity() * 0.3f64.powi(2);
        let t_stop = 60.0;
        let speed = |t: f64| if t < t_stop + 3.0 { 1.5 } else if t < t_stop + 5.0 { 1.5 - 0.75 * (t - t_stop - 3.0) } else { 0.0 };
        for k in 1..=6800 {
            let t = k as f64 * 0.01;
            let a = if (t_stop + 3.0..t_stop + 5.0).contains(&(t - 0.005)) { -0.75 } else { 0.0 };
            kf.propagate(&ImuSample { t, dt: 0.01, dtheta: Vector3::zeros(), dvel: Vector3::new(a * 0.01, 0.0, -g * 0.01) });
            if k % 100 == 0 {
                kf.update_velocity(&(speed(t) * dir), &r);
            }
        }
        kf
    }

    #[test]
    fn an_assumed_velocity_std_is_replaced_by_the_adaptive_r_in_the_check() {
        // the adaptive R (eq. 10) learns over the minute that the fixes are exact, and the
        // check takes the whole stop on it
        let kf = stop_after_a_minute(true);
        assert!(kf.velocity_r.unwrap().x < 0.01 * 0.09, "adapted R {:?}", kf.velocity_r);
        assert!(kf.events.heading_realigned >= 1);
        // measured 1.8 deg off; on the nominal R the check passes its SNR only at the end of
        // the stop, on the few increments left in its window: 14.6 deg off
        let err = |f: &GinsFilter| (f.nav.euler().z - 150f64.to_radians()).abs().to_degrees();
        assert!(err(&kf) < 3.0, "yaw {}", kf.nav.euler().z.to_degrees());
        let stated = stop_after_a_minute(false);
        assert!(err(&stated) > 10.0, "yaw {}", stated.nav.euler().z.to_degrees());
    }

    #[test]
    fn a_right_heading_is_left_alone_through_the_same_stop() {
        let kf = stop_with_heading(true, 0.0);
        assert_eq!(kf.events.heading_realigned, 0);
        assert!(kf.nav.euler().z.abs() < 1f64.to_radians());
    }

    #[test]
    fn block_covariance_propagation_is_close_to_per_sample() {
        let mut a = at_rest(GinsConfig::with_noise(noise()));
        let mut cfg = GinsConfig::with_noise(noise());
        cfg.cov_interval_s = 0.05;
        let mut b = at_rest(cfg);
        for kf in [&mut a, &mut b] {
            kf.nav.v_ned = Vector3::new(10.0, 2.0, 0.0);
            let g = normal_gravity(kf.nav.llh.x, kf.nav.llh.z);
            for k in 0..500 {
                let t = kf.t + 0.01;
                let turn = 0.2 * (k as f64 * 0.01).sin();
                kf.propagate(&ImuSample { t, dt: 0.01, dtheta: Vector3::new(0.0, 0.0, turn * 0.01), dvel: Vector3::new(0.5 * 0.01, turn * 10.0 * 0.01, -g * 0.01) });
            }
            kf.flush_cov();
        }
        let rel = (0..9).map(|i| ((a.p[(i, i)] - b.p[(i, i)]) / a.p[(i, i)]).abs()).fold(0.0, f64::max);
        assert!(rel < 0.02, "largest relative difference of the nav variances {rel}");
        assert_eq!(a.nav, b.nav, "the mechanization does not depend on the covariance interval");
    }
}
