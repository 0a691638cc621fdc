//! Strapdown mechanization in the local-level NED frame from IMU increments, with two-sample
//! coning and sculling corrections, WGS84 normal gravity, Earth rate and transport rate
//! (the KF-GINS / Shin & El-Sheimy algorithm: velocity, then position, then attitude).

use super::imu::ImuSample;
use super::state::NavState;
use crate::geodesy::earth::{earth_rate_ned, meridian_radius, normal_gravity, prime_vertical_radius, transport_rate_ned};
use crate::rotation::{quat_from_rotvec, skew};
use nalgebra::Vector3;

/// One mechanization step: `prev` and `cur` are consecutive compensated IMU intervals
/// (`prev` supplies the coning/sculling history), `state` is the state at the start of `cur`.
pub fn step(state: &NavState, prev: &ImuSample, cur: &ImuSample) -> NavState {
    let dt = cur.dt;
    let (lat0, h0) = (state.llh.x, state.llh.z);
    let v0 = state.v_ned;

    // --- velocity -------------------------------------------------------------------------
    // Frame rates at the middle of the interval, from the position extrapolated with v0
    // (the velocity change inside one IMU interval moves them by < 1e-9 relative).
    let lat_mid = lat0 + 0.5 * v0.x * dt / (meridian_radius(lat0) + h0);
    let h_mid = h0 - 0.5 * v0.z * dt;
    let wie = earth_rate_ned(lat_mid);
    let wen = transport_rate_ned(lat_mid, h_mid, &v0);
    let win = wie + wen;
    let g = Vector3::new(0.0, 0.0, normal_gravity(lat_mid, h_mid));

    // sculling: rotation and sculling terms of the velocity increment in the body frame
    let dv_rot = 0.5 * cur.dtheta.cross(&cur.dvel);
    let dv_scul = (prev.dtheta.cross(&cur.dvel) + prev.dvel.cross(&cur.dtheta)) / 12.0;
    let dv_b = cur.dvel + dv_rot + dv_scul;
    let zeta = win * dt;
    let c_nb = state.c_nb();
    let dv_f_n = (nalgebra::Matrix3::identity() - 0.5 * skew(&zeta)) * (c_nb * dv_b);
    // Coriolis at the predicted mid-interval velocity (not at v0): second order in dt, which
    // keeps vehicle-dynamics drift of a noise-free IMU under a millimetre in 300 s
    let v_pred = v0 + 0.5 * (dv_f_n + (g - (2.0 * wie + wen).cross(&v0)) * dt);
    let wen_mid = transport_rate_ned(lat_mid, h_mid, &v_pred);
    let dv_gcor = (g - (2.0 * wie + wen_mid).cross(&v_pred)) * dt;
    let v1 = v0 + dv_f_n + dv_gcor;

    // --- position (trapezoidal velocity) ------------------------------------------------------
    let v_mid = 0.5 * (v0 + v1);
    let h1 = h0 - v_mid.z * dt;
    let h_m = 0.5 * (h0 + h1);
    let lat1 = lat0 + v_mid.x * dt / (meridian_radius(lat0) + h_m);
    let lat_m = 0.5 * (lat0 + lat1);
    let lon1 = state.llh.y + v_mid.y * dt / ((prime_vertical_radius(lat_m) + h_m) * lat_m.cos());

    // --- attitude ---------------------------------------------------------------------------
    let wie_m = earth_rate_ned(lat_m);
    let wen_m = transport_rate_ned(lat_m, h_m, &v_mid);
    let q_nn = quat_from_rotvec(&(-(wie_m + wen_m) * dt));
    let coning = prev.dtheta.cross(&cur.dtheta) / 12.0;
    let q_bb = quat_from_rotvec(&(cur.dtheta + coning));
    let mut q1 = q_nn * state.q_nb * q_bb;
    q1.renormalize();
    NavState { llh: Vector3::new(lat1, lon1, h1), v_ned: v1, q_nb: q1 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geodesy::earth::OMEGA_E;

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
}
