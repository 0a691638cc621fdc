//! The 21-state loosely coupled GNSS/INS error-state filter of paper eq. (7)-(9):
//! x = [dr (NED, m), dv (NED, m/s), phi (rad), b_g, b_a, s_g, s_a], closed-loop feedback and
//! reset after every update, Joseph-form covariance update, adaptive R (eq. 10-11),
//! chi-square innovation gating, GNSS lever arm, optional GNSS velocity observation.
//!
//! Covariance propagation exploits the block structure of F: the 12 sensor-error states are
//! diagonal Gauss-Markov processes and feed only velocity and attitude, so
//! P = [Paa Pab; Pab^T Pbb] propagates by rows: Phi = I + A is never formed, A is applied
//! through its non-zero entries only (see `TransitionRows`).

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
            adapt_pos: AdaptiveR::new(cfg.fading_b, cfg.r_floor_pos).with_relative_floor(cfg.r_floor_rel).with_warmup(cfg.adaptive_warmup),
            adapt_vel: AdaptiveR::new(cfg.fading_b, cfg.r_floor_vel).with_warmup(cfg.adaptive_warmup),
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

        let a = TransitionRows {
            rr: f_rr * dt,
            rv: dt,
            vr: f_vr * dt,
            vv: f_vv * dt,
            vphi: f_vphi * dt,
            pr: f_pr * dt,
            pv: f_pv * dt,
            pp: f_pp * dt,
            cdt: c_nb * dt,
            f_b: self.f_b,
            w_ib: self.w_ib,
        };
        let d = 1.0 - dt / self.cfg.noise.corr_time;

        // P <- Phi P Phi^T without forming Phi: the rows of W = Phi P are P's rows plus A times
        // them (P is symmetric, so its rows are its contiguous columns); then N_aa = W_a Phi_a^T
        // the same way on the columns of W_a. A's element sparsity cuts the work of the dense
        // block product by half, and every inner loop is a fixed-length axpy.
        let pc: &[[f64; N]; N] = &self.p.data.0;
        let mut w = [[0.0f64; N]; 9]; // rows 0..9 of W
        w.copy_from_slice(&pc[..9]);
        a.add_times(&mut w, pc);
        let mut wt = [[0.0f64; 9]; N]; // wt[j] = column j of W_a
        for (i, row) in w.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                wt[j][i] = *v;
            }
        }
        let mut ncols = [[0.0f64; 9]; 9]; // columns of N_aa
        ncols.copy_from_slice(&wt[..9]);
        a.add_times(&mut ncols, &wt);
        // write back in place: P_aa = sym(N_aa) + Q_aa, P_ab = d W_ab, P_bb = d^2 P_bb + Q_bb.
        // The white noise on dv and phi is isotropic, so rotating it to n leaves it q I.
        let q = &self.q_white;
        for c in 0..3 {
            ncols[V + c][V + c] += q[0] * dt;
            ncols[PHI + c][PHI + c] += q[1] * dt;
        }
        let pm = &mut self.p.data.0;
        for k in 0..9 {
            for i in 0..=k {
                let v = 0.5 * (ncols[k][i] + ncols[i][k]);
                pm[k][i] = v;
                pm[i][k] = v;
            }
        }
        for c in 9..N {
            for i in 0..9 {
                let v = d * wt[c][i];
                pm[c][i] = v;
                pm[i][c] = v;
            }
            for i in 9..N {
                pm[c][i] *= d * d;
            }
        }
        for i in 0..3 {
            pm[BG + i][BG + i] += q[2] * dt;
            pm[BA + i][BA + i] += q[3] * dt;
            pm[SG + i][SG + i] += q[4] * dt;
            pm[SA + i][SA + i] += q[5] * dt;
        }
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

/// The dr, dv, phi rows of A = Phi - I = F dt, by blocks. `add_times` knows which entries
/// of each block are structurally zero (e.g. F_rr, F_pv) and skips them.
struct TransitionRows {
    rr: Matrix3<f64>,
    rv: f64, // dt I
    vr: Matrix3<f64>,
    vv: Matrix3<f64>,
    vphi: Matrix3<f64>, // skew
    pr: Matrix3<f64>,
    pv: Matrix3<f64>,
    pp: Matrix3<f64>, // skew
    /// C_nb dt: dv <- b_a + diag(f) s_a, phi <- -(b_g + diag(w) s_g)
    cdt: Matrix3<f64>,
    f_b: Vector3<f64>,
    w_ib: Vector3<f64>,
}

const NZ_RR: [(usize, usize); 5] = [(0, 0), (0, 2), (1, 0), (1, 1), (1, 2)];
const NZ_VR: [(usize, usize); 6] = [(0, 0), (0, 2), (1, 0), (1, 2), (2, 0), (2, 2)];
const NZ_VV: [(usize, usize); 8] = [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2), (2, 0), (2, 1)];
const NZ_SKEW: [(usize, usize); 6] = [(0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)];
const NZ_PR: [(usize, usize); 5] = [(0, 0), (0, 2), (1, 2), (2, 0), (2, 2)];
const NZ_PV: [(usize, usize); 3] = [(0, 1), (1, 0), (2, 1)];

impl TransitionRows {
    /// dst[k] += sum_j A[k][j] src[j] for the nine rows k of dr, dv, phi; `src` holds the 21
    /// rows j (each of length L) that A multiplies.
    #[inline(always)]
    fn add_times<const L: usize>(&self, dst: &mut [[f64; L]], src: &[[f64; L]]) {
        #[inline(always)]
        fn sparse<const L: usize, const K: usize>(
            dst: &mut [[f64; L]], r0: usize, m: &Matrix3<f64>, nz: &[(usize, usize); K], src: &[[f64; L]], c0: usize,
        ) {
            for &(r, c) in nz {
                axpy(&mut dst[r0 + r], m[(r, c)], &src[c0 + c]);
            }
        }
        sparse(dst, R, &self.rr, &NZ_RR, src, R);
        for r in 0..3 {
            axpy(&mut dst[R + r], self.rv, &src[V + r]);
        }
        sparse(dst, V, &self.vr, &NZ_VR, src, R);
        sparse(dst, V, &self.vv, &NZ_VV, src, V);
        sparse(dst, V, &self.vphi, &NZ_SKEW, src, PHI);
        sparse(dst, PHI, &self.pr, &NZ_PR, src, R);
        sparse(dst, PHI, &self.pv, &NZ_PV, src, V);
        sparse(dst, PHI, &self.pp, &NZ_SKEW, src, PHI);
        // sensor errors enter through C_nb only: combine bias and scale rows first
        let mut ua = [[0.0f64; L]; 3];
        let mut ug = [[0.0f64; L]; 3];
        for c in 0..3 {
            ua[c] = src[BA + c];
            axpy(&mut ua[c], self.f_b[c], &src[SA + c]);
            ug[c] = src[BG + c];
            axpy(&mut ug[c], self.w_ib[c], &src[SG + c]);
        }
        for c in 0..3 {
            for r in 0..3 {
                axpy(&mut dst[V + r], self.cdt[(r, c)], &ua[c]);
                axpy(&mut dst[PHI + r], -self.cdt[(r, c)], &ug[c]);
            }
        }
    }
}

#[inline(always)]
fn axpy<const L: usize>(y: &mut [f64; L], a: f64, x: &[f64; L]) {
    for i in 0..L {
        y[i] += a * x[i];
    }
}
