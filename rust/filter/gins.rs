//! The 21-state loosely coupled GNSS/INS error-state filter of paper eq. (7)-(9):
//! x = [dr (NED, m), dv (NED, m/s), phi (rad), b_g, b_a, s_g, s_a], closed-loop feedback and
//! reset after every update, Joseph-form covariance update, adaptive R (eq. 10-11),
//! chi-square innovation gating, GNSS lever arm, optional GNSS velocity observation.
//!
//! Covariance propagation exploits the block structure of F: the 12 sensor-error states are
//! diagonal Gauss-Markov processes and feed only velocity and attitude, so
//! P = [Paa Pab; Pab^T Pbb] propagates in 9x9 / 9x12 / 12x12 fixed-size blocks.

use super::adaptive::AdaptiveR;
use super::config::GinsConfig;
use crate::error::{CoreError, CoreResult};
use crate::geodesy::earth::{earth_rate_ned, meridian_radius, normal_gravity, prime_vertical_radius, transport_rate_ned, OMEGA_E};
use crate::ins::imu::ImuSample;
use crate::ins::mechanization;
use crate::ins::state::NavState;
use crate::rotation::{quat_from_rotvec, skew};
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

pub const N: usize = 21;
pub type Mat21 = SMatrix<f64, N, N>;
pub type Vec21 = SVector<f64, N>;
type Mat9 = SMatrix<f64, 9, 9>;
type Mat9x12 = SMatrix<f64, 9, 12>;
type Mat12 = SMatrix<f64, 12, 12>;
type Mat3x21 = SMatrix<f64, 3, N>;

const R: usize = 0;
const V: usize = 3;
const PHI: usize = 6;
const BG: usize = 9;
const BA: usize = 12;
const SG: usize = 15;
const SA: usize = 18;

/// Outcome of one measurement update.
#[derive(Clone, Copy, Debug, Default)]
pub struct UpdateRecord {
    pub t: f64,
    /// 0 position, 1 velocity
    pub kind: u8,
    pub accepted: bool,
    /// normalised innovation squared z^T S^-1 z
    pub nis: f64,
    pub innovation: Vector3<f64>,
    /// diagonal of the R used (adaptive or nominal)
    pub r_diag: Vector3<f64>,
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
    prev: ImuSample,
    /// last compensated angular rate and specific force [rad/s, m/s^2] (for F and lever arm)
    w_ib: Vector3<f64>,
    f_b: Vector3<f64>,
    adapt_pos: AdaptiveR<3>,
    adapt_vel: AdaptiveR<3>,
    q_white: [f64; 6],
}

impl GinsFilter {
    pub fn new(cfg: GinsConfig, nav: NavState, t0: f64) -> CoreResult<Self> {
        cfg.validate()?;
        if !nav.is_finite() {
            return Err(CoreError::Data("initial navigation state is not finite".into()));
        }
        let n = cfg.noise;
        let mut p = Mat21::zeros();
        for i in 0..3 {
            p[(R + i, R + i)] = cfg.init_pos_std[i].powi(2);
            p[(V + i, V + i)] = cfg.init_vel_std[i].powi(2);
            p[(PHI + i, PHI + i)] = cfg.init_att_std[i].powi(2);
            p[(BG + i, BG + i)] = n.gyro_bias_std.powi(2).max(1e-30);
            p[(BA + i, BA + i)] = n.accel_bias_std.powi(2).max(1e-30);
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
            adapt_pos: AdaptiveR::new(cfg.fading_b, cfg.r_floor_pos),
            adapt_vel: AdaptiveR::new(cfg.fading_b, cfg.r_floor_vel),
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
        })
    }

    pub fn adaptive_fallbacks(&self) -> (usize, usize) {
        (self.adapt_pos.fallbacks, self.adapt_vel.fallbacks)
    }

    /// Propagates state and covariance over one raw IMU interval ending at `imu.t`.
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
        self.propagate_cov(&before, dt);
    }

    /// P <- Phi P Phi^T + Q dt with Phi = I + F dt, in blocks (see module doc).
    fn propagate_cov(&mut self, s: &NavState, dt: f64) {
        let lat = s.llh.x;
        let h = s.llh.z;
        let v = s.v_ned;
        let rm = meridian_radius(lat);
        let rn = prime_vertical_radius(lat);
        let rmh = rm + h;
        let rnh = rn + h;
        let g = normal_gravity(lat, h);
        let (sl, cl) = lat.sin_cos();
        let tl = sl / cl;
        let sec2 = 1.0 / (cl * cl);
        let we = OMEGA_E;
        let c_nb = s.c_nb();
        let wie = earth_rate_ned(lat);
        let wen = transport_rate_ned(lat, h, &v);
        let (vn, ve, vd) = (v.x, v.y, v.z);

        let f_rr = Matrix3::new(
            -vd / rmh, 0.0, vn / rmh,
            ve * tl / rnh, -(vd + vn * tl) / rnh, ve / rnh,
            0.0, 0.0, 0.0,
        );
        let f_vr = Matrix3::new(
            -2.0 * ve * we * cl / rmh - ve * ve * sec2 / (rmh * rnh), 0.0, vn * vd / (rmh * rmh) - ve * ve * tl / (rnh * rnh),
            2.0 * we * (vn * cl - vd * sl) / rmh + vn * ve * sec2 / (rmh * rnh), 0.0, (ve * vd + vn * ve * tl) / (rnh * rnh),
            2.0 * we * ve * sl / rmh, 0.0, -ve * ve / (rnh * rnh) - vn * vn / (rmh * rmh) + 2.0 * g / ((rm * rn).sqrt() + h),
        );
        let f_vv = Matrix3::new(
            vd / rmh, -2.0 * (we * sl + ve * tl / rnh), vn / rmh,
            2.0 * we * sl + ve * tl / rnh, (vd + vn * tl) / rnh, 2.0 * we * cl + ve / rnh,
            -2.0 * vn / rmh, -2.0 * (we * cl + ve / rnh), 0.0,
        );
        let f_pr = Matrix3::new(
            -we * sl / rmh, 0.0, ve / (rnh * rnh),
            0.0, 0.0, -vn / (rmh * rmh),
            -we * cl / rmh - ve * sec2 / (rmh * rnh), 0.0, -ve * tl / (rnh * rnh),
        );
        let f_pv = Matrix3::new(0.0, 1.0 / rnh, 0.0, -1.0 / rmh, 0.0, 0.0, 0.0, -tl / rnh, 0.0);
        let f_vphi = skew(&(c_nb * self.f_b));
        let f_pp = -skew(&(wie + wen));

        let mut phi_aa = Mat9::identity();
        phi_aa.fixed_view_mut::<3, 3>(R, R).add_assign(&(f_rr * dt));
        phi_aa.fixed_view_mut::<3, 3>(R, V).add_assign(&(Matrix3::identity() * dt));
        phi_aa.fixed_view_mut::<3, 3>(V, R).add_assign(&(f_vr * dt));
        phi_aa.fixed_view_mut::<3, 3>(V, V).add_assign(&(f_vv * dt));
        phi_aa.fixed_view_mut::<3, 3>(V, PHI).add_assign(&(f_vphi * dt));
        phi_aa.fixed_view_mut::<3, 3>(PHI, R).add_assign(&(f_pr * dt));
        phi_aa.fixed_view_mut::<3, 3>(PHI, V).add_assign(&(f_pv * dt));
        phi_aa.fixed_view_mut::<3, 3>(PHI, PHI).add_assign(&(f_pp * dt));

        // sensor errors -> velocity (b_a, s_a) and attitude (b_g, s_g): Phi_ab has four 3x3
        // blocks only, so products with it are done block by block (see `PhiAb::mul`)
        let cdt = c_nb * dt;
        let phi_ab = PhiAb {
            v_ba: cdt,
            v_sa: cdt * Matrix3::from_diagonal(&self.f_b),
            p_bg: -cdt,
            p_sg: -cdt * Matrix3::from_diagonal(&self.w_ib),
        };

        let d = 1.0 - dt / self.cfg.noise.corr_time;

        let paa: Mat9 = self.p.fixed_view::<9, 9>(0, 0).into_owned();
        let pab: Mat9x12 = self.p.fixed_view::<9, 12>(0, 9).into_owned();
        let pbb: Mat12 = self.p.fixed_view::<12, 12>(9, 9).into_owned();

        let x = phi_aa * paa + phi_ab.mul(&pab.transpose());
        let y = phi_aa * pab + phi_ab.mul(&pbb);
        let mut naa = x * phi_aa.transpose() + phi_ab.mul(&y.transpose()).transpose();
        let nab = y * d;
        let mut nbb = pbb * (d * d);

        // process noise, first order in dt: white noise on dv and phi (rotated to n), GM drivers
        let q = &self.q_white;
        let qv = c_nb * Matrix3::from_diagonal_element(q[0] * dt) * c_nb.transpose();
        let qp = c_nb * Matrix3::from_diagonal_element(q[1] * dt) * c_nb.transpose();
        naa.fixed_view_mut::<3, 3>(V, V).add_assign(&qv);
        naa.fixed_view_mut::<3, 3>(PHI, PHI).add_assign(&qp);
        for i in 0..3 {
            nbb[(i, i)] += q[2] * dt;
            nbb[(3 + i, 3 + i)] += q[3] * dt;
            nbb[(6 + i, 6 + i)] += q[4] * dt;
            nbb[(9 + i, 9 + i)] += q[5] * dt;
        }
        naa = 0.5 * (naa + naa.transpose());
        self.p.fixed_view_mut::<9, 9>(0, 0).copy_from(&naa);
        self.p.fixed_view_mut::<9, 12>(0, 9).copy_from(&nab);
        self.p.fixed_view_mut::<12, 9>(9, 0).copy_from(&nab.transpose());
        self.p.fixed_view_mut::<12, 12>(9, 9).copy_from(&nbb);
    }

    /// Position update (eq. 9): z = r_INS(antenna) - r_GNSS in NED metres, `r_ned` its nominal
    /// covariance [m^2]. Returns what happened; the state is corrected and reset if accepted.
    pub fn update_position(&mut self, llh_gnss: &Vector3<f64>, r_ned: &Matrix3<f64>) -> UpdateRecord {
        let lat = self.nav.llh.x;
        let h = self.nav.llh.z;
        let rmh = meridian_radius(lat) + h;
        let rnh = prime_vertical_radius(lat) + h;
        let c_nb = self.nav.c_nb();
        let lever_n = c_nb * self.cfg.lever_arm;
        let d = self.nav.llh - llh_gnss;
        let z = Vector3::new(d.x * rmh, d.y * rnh * lat.cos(), -d.z) + lever_n;
        let mut hm = Mat3x21::zeros();
        hm.fixed_view_mut::<3, 3>(0, R).copy_from(&Matrix3::identity());
        hm.fixed_view_mut::<3, 3>(0, PHI).copy_from(&skew(&lever_n));
        let rec = self.update(z, &hm, r_ned, 0);
        rec
    }

    /// Velocity update: z = v_INS(antenna) - v_GNSS (NED, m/s).
    pub fn update_velocity(&mut self, v_gnss: &Vector3<f64>, r_ned: &Matrix3<f64>) -> UpdateRecord {
        let c_nb = self.nav.c_nb();
        let l = self.cfg.lever_arm;
        let lat = self.nav.llh.x;
        let win = earth_rate_ned(lat) + transport_rate_ned(lat, self.nav.llh.z, &self.nav.v_ned);
        let lever_v = c_nb * self.w_ib.cross(&l) - win.cross(&(c_nb * l));
        let z = self.nav.v_ned + lever_v - v_gnss;
        let mut hm = Mat3x21::zeros();
        hm.fixed_view_mut::<3, 3>(0, V).copy_from(&Matrix3::identity());
        let h_phi = -skew(&win) * skew(&(c_nb * l)) - skew(&(c_nb * l.cross(&self.w_ib)));
        hm.fixed_view_mut::<3, 3>(0, PHI).copy_from(&h_phi);
        hm.fixed_view_mut::<3, 3>(0, BG).copy_from(&(-c_nb * skew(&l)));
        hm.fixed_view_mut::<3, 3>(0, SG).copy_from(&(-c_nb * skew(&l) * Matrix3::from_diagonal(&self.w_ib)));
        self.update(z, &hm, r_ned, 1)
    }

    fn update(&mut self, z: Vector3<f64>, hm: &Mat3x21, r_nom: &Matrix3<f64>, kind: u8) -> UpdateRecord {
        let pht = self.p * hm.transpose(); // 21x3
        let hph = hm * pht;
        let r = if self.cfg.adaptive {
            let ad = if kind == 0 { &mut self.adapt_pos } else { &mut self.adapt_vel };
            ad.estimate(&z, &hph, r_nom)
        } else {
            *r_nom
        };
        let s = hph + r;
        let mut rec = UpdateRecord { t: self.t, kind, accepted: false, nis: f64::NAN, innovation: z, r_diag: r.diagonal() };
        let s_inv = match s.try_inverse() {
            Some(v) => v,
            None => return rec,
        };
        let nis = (z.transpose() * s_inv * z)[(0, 0)];
        rec.nis = nis;
        if !nis.is_finite() || (self.cfg.gate_chi2 > 0.0 && nis > self.cfg.gate_chi2) {
            return rec;
        }
        let k = pht * s_inv; // 21x3
        let dx: Vec21 = k * z;
        // Joseph form: P = (I - K H) P (I - K H)^T + K R K^T
        let ikh = Mat21::identity() - k * hm;
        let mut p = ikh * self.p * ikh.transpose() + k * r * k.transpose();
        p = 0.5 * (p + p.transpose());
        self.p = p;
        self.feedback(&dx);
        rec.accepted = true;
        rec
    }

    /// Closed-loop correction of the navigation state and sensor errors; the error state is
    /// then zero again (reset).
    fn feedback(&mut self, dx: &Vec21) {
        let lat = self.nav.llh.x;
        let h = self.nav.llh.z;
        let rmh = meridian_radius(lat) + h;
        let rnh = prime_vertical_radius(lat) + h;
        let dr = dx.fixed_rows::<3>(R);
        self.nav.llh.x -= dr[0] / rmh;
        self.nav.llh.y -= dr[1] / (rnh * lat.cos());
        self.nav.llh.z += dr[2];
        self.nav.v_ned -= dx.fixed_rows::<3>(V).into_owned();
        let phi: Vector3<f64> = dx.fixed_rows::<3>(PHI).into_owned();
        self.nav.q_nb = quat_from_rotvec(&phi) * self.nav.q_nb;
        self.nav.q_nb.renormalize();
        self.bg += dx.fixed_rows::<3>(BG).into_owned();
        self.ba += dx.fixed_rows::<3>(BA).into_owned();
        self.sg += dx.fixed_rows::<3>(SG).into_owned();
        self.sa += dx.fixed_rows::<3>(SA).into_owned();
    }

    /// Standard deviations of the 21 error states.
    pub fn std(&self) -> Vec21 {
        Vec21::from_iterator((0..N).map(|i| self.p[(i, i)].max(0.0).sqrt()))
    }

    pub fn healthy(&self) -> bool {
        self.nav.is_finite() && self.p.iter().all(|v| v.is_finite()) && (0..N).all(|i| self.p[(i, i)] >= 0.0)
    }
}

/// The sensor-error block of the transition matrix (rows dr, dv, phi x columns bg, ba, sg, sa).
struct PhiAb {
    v_ba: Matrix3<f64>,
    v_sa: Matrix3<f64>,
    p_bg: Matrix3<f64>,
    p_sg: Matrix3<f64>,
}

impl PhiAb {
    /// Phi_ab * m for a 12-row `m`, using only the non-zero blocks.
    #[inline]
    fn mul<const K: usize>(&self, m: &SMatrix<f64, 12, K>) -> SMatrix<f64, 9, K> {
        let mut out = SMatrix::<f64, 9, K>::zeros();
        let rows = |r: usize| m.fixed_view::<3, K>(r, 0);
        out.fixed_view_mut::<3, K>(V, 0).copy_from(&(self.v_ba * rows(BA - BG) + self.v_sa * rows(SA - BG)));
        out.fixed_view_mut::<3, K>(PHI, 0).copy_from(&(self.p_bg * rows(0) + self.p_sg * rows(SG - BG)));
        out
    }
}

trait AddAssignView {
    fn add_assign(&mut self, m: &Matrix3<f64>);
}

impl<'a, S: nalgebra::StorageMut<f64, nalgebra::Const<3>, nalgebra::Const<3>>> AddAssignView
    for nalgebra::Matrix<f64, nalgebra::Const<3>, nalgebra::Const<3>, S>
{
    #[inline]
    fn add_assign(&mut self, m: &Matrix3<f64>) {
        *self += m;
    }
}
