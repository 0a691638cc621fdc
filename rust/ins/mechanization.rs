//! Strapdown mechanization in the local-level NED frame from IMU increments, with two-sample
//! coning and sculling corrections, WGS84 normal gravity, Earth rate and transport rate
//! (the KF-GINS / Shin & El-Sheimy algorithm: velocity, then position, then attitude).

use super::imu::ImuSample;
use super::state::NavState;
use crate::geodesy::earth::{LocalEarth, WGS84_A};
use crate::rotation::{quat_from_rotvec, skew};
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// Navigation-frame rates and gravity at the middle of an interval, from the position
/// extrapolated with v0. One evaluation serves the whole step: inside one IMU interval the
/// latitude moves by ~1e-8 rad, which changes these by < 1e-9 relative.
struct MidFrame {
    e: LocalEarth,
    wie: Vector3<f64>,
    wen: Vector3<f64>,
    g: Vector3<f64>,
}

fn mid_frame(state: &NavState, dt: f64) -> MidFrame {
    let (lat0, h0) = (state.llh.x, state.llh.z);
    let v0 = state.v_ned;
    // the radius only scales a 1e-8 rad extrapolation: the semi-major axis is close enough
    let lat = lat0 + 0.5 * v0.x * dt / (WGS84_A + h0);
    let h = h0 - 0.5 * v0.z * dt;
    let e = LocalEarth::new(lat, h);
    MidFrame { wie: e.earth_rate(), wen: e.transport_rate(h, &v0), g: Vector3::new(0.0, 0.0, e.g), e }
}

/// Gravity and Coriolis velocity change, the Coriolis term at the predicted mid-interval
/// velocity (not at v0): second order in dt, which keeps vehicle-dynamics drift of a
/// noise-free IMU under a millimetre in 300 s.
fn gravity_coriolis(state: &NavState, m: &MidFrame, dv_f_n: &Vector3<f64>, dt: f64) -> Vector3<f64> {
    let v0 = state.v_ned;
    let v_pred = v0 + 0.5 * (dv_f_n + (m.g - (2.0 * m.wie + m.wen).cross(&v0)) * dt);
    let wen_mid = m.e.transport_rate(m.e.h, &v_pred);
    (m.g - (2.0 * m.wie + wen_mid).cross(&v_pred)) * dt
}

/// The unit quaternion of a rotation vector below 0.01 rad (the navigation frame's turn in one
/// interval, ~1e-6 rad; the body's at ordinary rates): the series to fourth order is exact in
/// double precision there (the first term left out is theta^6 / 46080 < 3e-17).
#[inline]
fn small_rotation(phi: &Vector3<f64>) -> UnitQuaternion<f64> {
    let t2 = phi.norm_squared();
    let w = 1.0 - t2 / 8.0 + t2 * t2 / 384.0;
    let k = 0.5 * (1.0 - t2 / 24.0);
    UnitQuaternion::new_unchecked(Quaternion::new(w, k * phi.x, k * phi.y, k * phi.z))
}

#[inline]
fn rotation(phi: &Vector3<f64>) -> UnitQuaternion<f64> {
    if phi.norm_squared() < 1e-4 { small_rotation(phi) } else { quat_from_rotvec(phi) }
}

/// Position by trapezoidal velocity; returns (llh1, rotation of the navigation frame over
/// the interval, q_nn).
fn position_and_frame_rotation(state: &NavState, m: &MidFrame, v1: &Vector3<f64>, dt: f64) -> (Vector3<f64>, UnitQuaternion<f64>) {
    let (lat0, h0) = (state.llh.x, state.llh.z);
    let v_mid = 0.5 * (state.v_ned + v1);
    let h1 = h0 - v_mid.z * dt;
    let h_m = 0.5 * (h0 + h1);
    let lat1 = lat0 + v_mid.x * dt / (m.e.rm + h_m);
    let lon1 = state.llh.y + v_mid.y * dt / ((m.e.rn + h_m) * m.e.cos_lat);
    let turn = -(m.wie + m.e.transport_rate(h_m, &v_mid)) * dt;
    let q_nn = rotation(&turn);
    (Vector3::new(lat1, lon1, h1), q_nn)
}

/// One mechanization step: `prev` and `cur` are consecutive compensated IMU intervals
/// (`prev` supplies the coning/sculling history), `state` is the state at the start of `cur`.
pub fn step(state: &NavState, prev: &ImuSample, cur: &ImuSample) -> NavState {
    let dt = cur.dt;
    let m = mid_frame(state, dt);
    // --- velocity: rotation and sculling terms of the velocity increment in the body frame
    let dv_rot = 0.5 * cur.dtheta.cross(&cur.dvel);
    let dv_scul = (prev.dtheta.cross(&cur.dvel) + prev.dvel.cross(&cur.dtheta)) / 12.0;
    let dv_b = cur.dvel + dv_rot + dv_scul;
    let zeta = (m.wie + m.wen) * dt;
    let dv_n = state.q_nb * dv_b;
    let dv_f_n = dv_n - 0.5 * zeta.cross(&dv_n); // (I - 0.5 [zeta x]) C_nb dv_b
    let v1 = state.v_ned + dv_f_n + gravity_coriolis(state, &m, &dv_f_n, dt);
    // --- position, then attitude
    let (llh1, q_nn) = position_and_frame_rotation(state, &m, &v1, dt);
    let coning = prev.dtheta.cross(&cur.dtheta) / 12.0;
    let q_bb = rotation(&(cur.dtheta + coning));
    let mut q1 = q_nn * state.q_nb * q_bb;
    q1.renormalize();
    NavState { llh: llh1, v_ned: v1, q_nb: q1 }
}

/// The inverse of `step`: the increments `cur` (over `dt`, after `prev`) that take `state` to
/// velocity `v1` and attitude `q1` exactly, and the state `step` then reaches (its position
/// is the mechanization's own). `first` marks the log's first interval, where `step` has no
/// history and uses the interval itself (coning and sculling vanish).
pub fn invert(state: &NavState, prev: &ImuSample, first: bool, v1: &Vector3<f64>, q1: &UnitQuaternion<f64>, t: f64, dt: f64) -> (ImuSample, NavState) {
    let m = mid_frame(state, dt);
    let (llh1, q_nn) = position_and_frame_rotation(state, &m, v1, dt);
    // attitude: q1 = q_nn q0 q_bb with q_bb = exp(dtheta + prev x dtheta / 12)
    let q_bb = (q_nn * state.q_nb).inverse() * q1;
    let phi = q_bb.scaled_axis();
    let a_th = if first { Matrix3::identity() } else { Matrix3::identity() + skew(&prev.dtheta) / 12.0 };
    let dtheta = a_th.lu().solve(&phi).unwrap_or(phi);
    // velocity: v1 - v0 = dv_f_n + gravity_coriolis(dv_f_n), a contraction in dv_f_n
    let mut dv_f_n = v1 - state.v_ned - (m.g * dt);
    for _ in 0..6 {
        dv_f_n = v1 - state.v_ned - gravity_coriolis(state, &m, &dv_f_n, dt);
    }
    let zeta = (m.wie + m.wen) * dt;
    let dv_b = state.c_nb().transpose() * (Matrix3::identity() - 0.5 * skew(&zeta)).lu().solve(&dv_f_n).unwrap_or(dv_f_n);
    // dv_b = dv + 0.5 dtheta x dv + (prev_th x dv + prev_dv x dtheta) / 12
    let (a_v, rhs) = if first {
        (Matrix3::identity() + 0.5 * skew(&dtheta), dv_b)
    } else {
        (Matrix3::identity() + 0.5 * skew(&dtheta) + skew(&prev.dtheta) / 12.0, dv_b - prev.dvel.cross(&dtheta) / 12.0)
    };
    let dvel = a_v.lu().solve(&rhs).unwrap_or(rhs);
    let cur = ImuSample { t, dt, dtheta, dvel };
    let mut q = q_nn * state.q_nb * rotation(&(dtheta + if first { Vector3::zeros() } else { prev.dtheta.cross(&dtheta) / 12.0 }));
    q.renormalize();
    (cur, NavState { llh: llh1, v_ned: *v1, q_nb: q })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geodesy::earth::{earth_rate_ned, normal_gravity, OMEGA_E};

    /// A stationary IMU must stay put: it senses -g (up) and Earth rotation only.
    #[test]
    fn stationary_stays_put() {
        let lat: f64 = 0.6;
        let h = 50.0;
        let dt = 0.005;
        let mut s = NavState::new(Vector3::new(lat, 1.0, h), Vector3::zeros(), Vector3::zeros());
        let g = normal_gravity(lat, h);
        // body = NED (level, north-facing): f = -g in D, omega_ie in NED
        let w = earth_rate_ned(lat);
        let imu = ImuSample { t: 0.0, dt, dtheta: w * dt, dvel: Vector3::new(0.0, 0.0, -g * dt) };
        let mut prev = imu;
        for _ in 0..(200 * 300) {
            s = step(&s, &prev, &imu);
            prev = imu;
        }
        let dn = (s.llh.x - lat) * 6.36e6;
        let de = (s.llh.y - 1.0) * 6.38e6 * lat.cos();
        assert!(dn.abs() < 1e-3 && de.abs() < 1e-3 && (s.llh.z - h).abs() < 1e-3, "{dn} {de} {}", s.llh.z - h);
        assert!(s.v_ned.norm() < 1e-5);
        let _ = OMEGA_E;
    }

    /// `invert` then `step` reproduces the target velocity and attitude.
    #[test]
    fn invert_is_exact() {
        let s0 = NavState::new(Vector3::new(0.6, 1.9, 100.0), Vector3::new(1.2, -0.4, 0.1), Vector3::new(0.03, -0.02, 1.0));
        let prev = ImuSample { t: 0.0, dt: 0.01, dtheta: Vector3::new(1e-3, -2e-3, 5e-3), dvel: Vector3::new(0.02, 0.01, -0.098) };
        let v1 = Vector3::new(1.25, -0.41, 0.09);
        let q1 = quat_from_rotvec(&Vector3::new(0.002, -0.001, 0.004)) * s0.q_nb;
        let (cur, s1) = invert(&s0, &prev, false, &v1, &q1, 0.01, 0.01);
        let s2 = step(&s0, &prev, &cur);
        assert!((s2.v_ned - v1).norm() < 1e-12, "{}", (s2.v_ned - v1).norm());
        assert!(s2.q_nb.angle_to(&q1) < 1e-12);
        assert!((s2.llh - s1.llh).norm() < 1e-15);
    }
}
