//! The error-state dynamics of paper eq. (7) for the 21 states of eq. (8), as the rows of
//! A = Phi - I = F dt, and P <- Phi P Phi^T + Q dt without forming Phi.
//!
//! F's block structure is exploited: the 12 sensor-error states are diagonal Gauss-Markov
//! processes that feed only velocity and attitude, so P = [Paa Pab; Pab^T Pbb] propagates by
//! rows and A is applied through its non-zero entries only.

use crate::geodesy::earth::{LocalEarth, OMEGA_E};
use crate::ins::state::NavState;
use crate::rotation::skew;
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

pub const N: usize = 21;
pub type Mat21 = SMatrix<f64, N, N>;
pub type Vec21 = SVector<f64, N>;

pub const R: usize = 0;
pub const V: usize = 3;
pub const PHI: usize = 6;
pub const BG: usize = 9;
pub const BA: usize = 12;
pub const SG: usize = 15;
pub const SA: usize = 18;

/// The dr, dv, phi rows of A = Phi - I = F dt, by blocks. `add_times` knows which entries
/// of each block are structurally zero (e.g. F_rr, F_pv) and skips them. `decay` is the
/// sensor states' Gauss-Markov transition 1 - dt / tau.
#[derive(Clone, Copy, Debug)]
pub struct TransitionRows {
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
    pub decay: f64,
    pub dt: f64,
}

const NZ_RR: [(usize, usize); 5] = [(0, 0), (0, 2), (1, 0), (1, 1), (1, 2)];
const NZ_VR: [(usize, usize); 6] = [(0, 0), (0, 2), (1, 0), (1, 2), (2, 0), (2, 2)];
const NZ_VV: [(usize, usize); 8] = [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2), (2, 0), (2, 1)];
const NZ_SKEW: [(usize, usize); 6] = [(0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)];
const NZ_PR: [(usize, usize); 5] = [(0, 0), (0, 2), (1, 2), (2, 0), (2, 2)];
const NZ_PV: [(usize, usize); 3] = [(0, 1), (1, 0), (2, 1)];

impl TransitionRows {
    /// A over `dt` about the state `s` with compensated body rate `w_ib` [rad/s] and specific
    /// force `f_b` [m/s^2] (the KF-GINS / Shin error model in NED).
    pub fn new(s: &NavState, dt: f64, w_ib: &Vector3<f64>, f_b: &Vector3<f64>, corr_time: f64) -> Self {
        // one evaluation of the place (one sine/cosine, one square root) and one reciprocal
        // per radius: this runs once per covariance block, where the separate helpers cost
        // nine trigonometric calls, five square roots and a dozen divisions
        let e = LocalEarth::new(s.llh.x, s.llh.z);
        let h = e.h;
        let v = s.v_ned;
        let (rm, rn) = (e.rm, e.rn);
        let irm = 1.0 / (rm + h);
        let irn = 1.0 / (rn + h);
        let g = e.g;
        let (sl, cl) = (e.sin_lat, e.cos_lat);
        let icl = 1.0 / cl;
        let tl = sl * icl;
        let sec2 = icl * icl;
        let we = OMEGA_E;
        let c_nb = s.c_nb();
        let wie = e.earth_rate();
        let wen = Vector3::new(v.y * irn, -v.x * irm, -v.y * tl * irn);
        let (vn, ve, vd) = (v.x, v.y, v.z);
        let irm2 = irm * irm;
        let irn2 = irn * irn;
        let irmn = irm * irn;

        let f_rr = Matrix3::new(
            -vd * irm, 0.0, vn * irm,
            ve * tl * irn, -(vd + vn * tl) * irn, ve * irn,
            0.0, 0.0, 0.0,
        );
        let f_vr = Matrix3::new(
            -2.0 * ve * we * cl * irm - ve * ve * sec2 * irmn, 0.0, vn * vd * irm2 - ve * ve * tl * irn2,
            2.0 * we * (vn * cl - vd * sl) * irm + vn * ve * sec2 * irmn, 0.0, (ve * vd + vn * ve * tl) * irn2,
            2.0 * we * ve * sl * irm, 0.0, -ve * ve * irn2 - vn * vn * irm2 + 2.0 * g / ((rm * rn).sqrt() + h),
        );
        let f_vv = Matrix3::new(
            vd * irm, -2.0 * (we * sl + ve * tl * irn), vn * irm,
            2.0 * we * sl + ve * tl * irn, (vd + vn * tl) * irn, 2.0 * we * cl + ve * irn,
            -2.0 * vn * irm, -2.0 * (we * cl + ve * irn), 0.0,
        );
        let f_pr = Matrix3::new(
            -we * sl * irm, 0.0, ve * irn2,
            0.0, 0.0, -vn * irm2,
            -we * cl * irm - ve * sec2 * irmn, 0.0, -ve * tl * irn2,
        );
        let f_pv = Matrix3::new(0.0, irn, 0.0, -irm, 0.0, 0.0, 0.0, -tl * irn, 0.0);
        let f_vphi = skew(&(c_nb * f_b));
        let f_pp = -skew(&(wie + wen));
        TransitionRows {
            rr: f_rr * dt,
            rv: dt,
            vr: f_vr * dt,
            vv: f_vv * dt,
            vphi: f_vphi * dt,
            pr: f_pr * dt,
            pv: f_pv * dt,
            pp: f_pp * dt,
            cdt: c_nb * dt,
            f_b: *f_b,
            w_ib: *w_ib,
            decay: 1.0 - dt / corr_time,
            dt,
        }
    }

    /// dst[k] += sum_j A[k][j] src[j] for the nine rows k of dr, dv, phi; `src` holds the 21
    /// rows j (each of length L) that A multiplies.
    #[inline(always)]
    pub fn add_times<const L: usize>(&self, dst: &mut [[f64; L]], src: &[[f64; L]]) {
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

    /// P <- Phi P Phi^T + Q dt in place. `q_white` = [vrw^2, arw^2, and the four sensor
    /// states' driving-noise PSDs]: the white noise on dv and phi is isotropic, so rotating it
    /// to n leaves it q I.
    pub fn propagate(&self, p: &mut Mat21, q_white: &[f64; 6]) {
        let dt = self.dt;
        let d = self.decay;
        // the rows of W = Phi P are P's rows plus A times them (P is symmetric, so its rows
        // are its contiguous columns); then N_aa = W_a Phi_a^T the same way on the columns of W_a
        let pc: &[[f64; N]; N] = &p.data.0;
        let mut w = [[0.0f64; N]; 9];
        w.copy_from_slice(&pc[..9]);
        self.add_times(&mut w, pc);
        let mut wt = [[0.0f64; 9]; N];
        for (i, row) in w.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                wt[j][i] = *v;
            }
        }
        let mut ncols = [[0.0f64; 9]; 9];
        ncols.copy_from_slice(&wt[..9]);
        self.add_times(&mut ncols, &wt);
        let q = q_white;
        for c in 0..3 {
            ncols[V + c][V + c] += q[0] * dt;
            ncols[PHI + c][PHI + c] += q[1] * dt;
        }
        let pm = &mut p.data.0;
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
            for v in pm[c].iter_mut().skip(9) {
                *v *= d * d;
            }
        }
        for i in 0..3 {
            pm[BG + i][BG + i] += q[2] * dt;
            pm[BA + i][BA + i] += q[3] * dt;
            pm[SG + i][SG + i] += q[4] * dt;
            pm[SA + i][SA + i] += q[5] * dt;
        }
    }

    /// M <- Phi M for a 21-column matrix stored by rows (the transition accumulated between
    /// smoother nodes: Phi_total <- Phi_step Phi_total).
    pub fn premultiply(&self, m: &mut [[f64; N]; N]) {
        let mut w = [[0.0f64; N]; 9];
        w.copy_from_slice(&m[..9]);
        self.add_times(&mut w, &m[..]);
        m[..9].copy_from_slice(&w);
        for row in m[9..].iter_mut() {
            for v in row.iter_mut() {
                *v *= self.decay;
            }
        }
    }

    /// y <- Phi^T y (the adjoint, for the smoother's backward sweep).
    pub fn transpose_times(&self, y: &Vec21) -> Vec21 {
        // Phi^T y = y + A^T y on the nav columns; the sensor part decays
        let mut e = [[0.0f64; N]; N];
        for (i, row) in e.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        // rows of A (nav rows only) applied to the identity give A's nav rows
        let mut a_rows = [[0.0f64; N]; 9];
        self.add_times(&mut a_rows, &e);
        let mut out = *y;
        for j in 9..N {
            out[j] *= self.decay;
        }
        for k in 0..9 {
            for j in 0..N {
                out[j] += a_rows[k][j] * y[k];
            }
        }
        out
    }
}

#[inline(always)]
fn axpy<const L: usize>(y: &mut [f64; L], a: f64, x: &[f64; L]) {
    for i in 0..L {
        y[i] += a * x[i];
    }
}

/// The dense Phi = I + A (tests and the smoother's intermediate epochs).
pub fn dense_phi(a: &TransitionRows) -> Mat21 {
    let mut m = [[0.0f64; N]; N];
    for (i, row) in m.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    a.premultiply(&mut m);
    let mut out = Mat21::zeros();
    for i in 0..N {
        for j in 0..N {
            out[(i, j)] = m[i][j];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> (TransitionRows, Mat21) {
        let s = NavState::new(Vector3::new(0.6, 1.9, 120.0), Vector3::new(12.0, -3.0, 0.4), Vector3::new(0.05, -0.03, 1.2));
        let a = TransitionRows::new(&s, 0.01, &Vector3::new(0.01, -0.02, 0.3), &Vector3::new(0.5, 0.2, -9.7), 3600.0);
        // a random symmetric positive definite P
        let mut seed = 3u64;
        let mut u = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 11) as f64) / (1u64 << 53) as f64 - 0.5
        };
        let l = Mat21::from_fn(|_, _| u());
        (a, l * l.transpose() + Mat21::identity())
    }

    #[test]
    fn propagation_matches_dense_phi_p_phi_t_plus_q() {
        let (a, p0) = sample();
        let q = [1e-4, 2e-6, 3e-9, 4e-7, 5e-9, 6e-9];
        let mut p = p0;
        a.propagate(&mut p, &q);
        let phi = dense_phi(&a);
        let mut qd = Mat21::zeros();
        for i in 0..3 {
            qd[(V + i, V + i)] = q[0] * a.dt;
            qd[(PHI + i, PHI + i)] = q[1] * a.dt;
            qd[(BG + i, BG + i)] = q[2] * a.dt;
            qd[(BA + i, BA + i)] = q[3] * a.dt;
            qd[(SG + i, SG + i)] = q[4] * a.dt;
            qd[(SA + i, SA + i)] = q[5] * a.dt;
        }
        let dense = phi * p0 * phi.transpose() + qd;
        let err = (p - dense).abs().max();
        assert!(err < 1e-12 * dense.abs().max(), "max difference {err}");
        assert!((p - p.transpose()).abs().max() == 0.0);
    }

    #[test]
    fn adjoint_is_the_transpose() {
        let (a, _) = sample();
        let phi = dense_phi(&a);
        let y = Vec21::from_fn(|i, _| (i as f64 * 0.37).sin());
        let d = (a.transpose_times(&y) - phi.transpose() * y).abs().max();
        assert!(d < 1e-13, "{d}");
    }
}
