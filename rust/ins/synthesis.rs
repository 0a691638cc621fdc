//! IMU increments from a known trajectory, exactly consistent with the mechanization: each
//! interval's increments are `mechanization::invert` of the true velocity and attitude at its
//! end, so a noise-free log navigates back to the trajectory (what remains is the
//! mechanization's own trapezoidal position integration).

use super::imu::ImuSample;
use super::mechanization::invert;
use super::state::NavState;
use crate::error::{data_err, ensure_finite, ensure_increasing, CoreResult};
use nalgebra::Vector3;

pub const TRUTH_COLS: usize = 10; // t, lat, lon, h, vN, vE, vD, roll, pitch, yaw

/// `truth` rows [t, lat, lon rad, h m, vN, vE, vD m/s, roll, pitch, yaw rad]; returns the
/// (N-1) IMU rows [t, dtheta xyz rad, dvel xyz m/s] of the intervals between them.
pub fn synthesize(truth: &[f64]) -> CoreResult<Vec<f64>> {
    if truth.len() % TRUTH_COLS != 0 || truth.len() < 2 * TRUTH_COLS {
        return data_err("truth: expected at least two rows of 10 values (t, llh, v NED, roll/pitch/yaw)");
    }
    ensure_finite("truth", truth, TRUTH_COLS)?;
    let rows: Vec<&[f64]> = truth.chunks_exact(TRUTH_COLS).collect();
    let t: Vec<f64> = rows.iter().map(|r| r[0]).collect();
    ensure_increasing("truth", &t)?;
    let nav = |r: &[f64]| NavState::new(Vector3::new(r[1], r[2], r[3]), Vector3::new(r[4], r[5], r[6]), Vector3::new(r[7], r[8], r[9]));
    let mut state = nav(rows[0]);
    let mut prev = ImuSample::default();
    let mut out = Vec::with_capacity((rows.len() - 1) * 7);
    for k in 1..rows.len() {
        let target = nav(rows[k]);
        let dt = t[k] - t[k - 1];
        let (cur, next) = invert(&state, &prev, k == 1, &target.v_ned, &target.q_nb, t[k], dt);
        out.extend_from_slice(&[cur.t, cur.dtheta.x, cur.dtheta.y, cur.dtheta.z, cur.dvel.x, cur.dvel.y, cur.dvel.z]);
        prev = cur;
        state = next;
    }
    Ok(out)
}
