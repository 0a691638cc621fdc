//! Pseudo-measurements from the vehicle's own motion: zero velocity and zero angular rate at
//! standstill (ZUPT / ZARU), and the non-holonomic constraint of a land vehicle (no lateral
//! or vertical velocity in the vehicle frame).

use super::gins::{kind, GinsFilter, UpdateRecord, BG, N, PHI, V};
use crate::geodesy::earth::earth_rate_ned;
use crate::rotation::skew;
use nalgebra::{Matrix2, Matrix3, SMatrix, Vector2, Vector3};

impl GinsFilter {
    /// ZUPT: the IMU's velocity is zero (std `std` m/s).
    pub fn update_zero_velocity(&mut self, std: f64) -> UpdateRecord {
        let z = self.nav.v_ned;
        let mut hm = SMatrix::<f64, 3, N>::zeros();
        hm.fixed_view_mut::<3, 3>(0, V).copy_from(&Matrix3::identity());
        self.update_constraint(&z, &hm, &(Matrix3::identity() * std * std), kind::ZUPT)
    }

    /// ZARU: at rest the gyros measure the Earth's rotation only, so the mean measured rate
    /// `mean_rate` [rad/s] (raw, over the detector window) less the bias estimate and the
    /// Earth rate observes the gyro bias error (std `std` rad/s).
    pub fn update_zero_rate(&mut self, mean_rate: &Vector3<f64>, std: f64) -> UpdateRecord {
        let c_bn = self.nav.c_nb().transpose();
        let w_ie_b = c_bn * earth_rate_ned(self.nav.llh.x);
        let z = (mean_rate - self.bg).component_div(&self.sg.add_scalar(1.0)) - w_ie_b;
        let mut hm = SMatrix::<f64, 3, N>::zeros();
        hm.fixed_view_mut::<3, 3>(0, BG).copy_from(&Matrix3::identity());
        self.update_constraint(&z, &hm, &(Matrix3::identity() * std * std), kind::ZARU)
    }

    /// NHC: the lateral and vertical components of the velocity in the vehicle frame,
    /// v_v = C_vb C_bn v_n, are zero (std `std` m/s). With C_bn,est = C_bn (I + phi x):
    /// H_v = C_vb C_bn, H_phi = -C_vb C_bn [v x] (rows y, z).
    pub fn update_nhc(&mut self, c_vb: &Matrix3<f64>, std: f64) -> UpdateRecord {
        let c_vn = c_vb * self.nav.c_nb().transpose();
        let v_v = c_vn * self.nav.v_ned;
        let z = Vector2::new(v_v.y, v_v.z);
        let hv = c_vn;
        let hp = -c_vn * skew(&self.nav.v_ned);
        let mut hm = SMatrix::<f64, 2, N>::zeros();
        for r in 0..2 {
            for c in 0..3 {
                hm[(r, V + c)] = hv[(r + 1, c)];
                hm[(r, PHI + c)] = hp[(r + 1, c)];
            }
        }
        self.update_constraint(&z, &hm, &(Matrix2::identity() * std * std), kind::NHC)
    }

    /// The vehicle-frame velocity [m/s] and the yaw rate about the vehicle's down axis [rad/s]
    /// (to decide whether the NHC applies).
    pub fn vehicle_motion(&self, c_vb: &Matrix3<f64>) -> (Vector3<f64>, f64) {
        let v_v = c_vb * self.nav.c_nb().transpose() * self.nav.v_ned;
        let w_v = c_vb * self.w_ib;
        (v_v, w_v.z)
    }
}

#[cfg(test)]
mod tests {
    use crate::filter::config::{GinsConfig, ImuNoise};
    use crate::filter::gins::GinsFilter;
    use crate::ins::state::NavState;
    use nalgebra::{Matrix3, Vector3};

    fn filter() -> GinsFilter {
        let noise = ImuNoise { arw: 1e-4, vrw: 1e-3, gyro_bias_std: 1e-3, accel_bias_std: 1e-2, gyro_scale_std: 1e-3, accel_scale_std: 1e-3, corr_time: 3600.0 };
        GinsFilter::new(GinsConfig::with_noise(noise), NavState::new(Vector3::new(0.6, 1.9, 50.0), Vector3::zeros(), Vector3::zeros()), 0.0).unwrap()
    }

    #[test]
    fn zupt_pulls_velocity_to_zero_and_zaru_finds_the_gyro_bias() {
        let mut kf = filter();
        kf.nav.v_ned = Vector3::new(0.3, -0.2, 0.1);
        kf.update_zero_velocity(0.01);
        assert!(kf.nav.v_ned.norm() < 0.01);
        let bias = Vector3::new(2e-3, -1e-3, 5e-4);
        let earth = kf.nav.c_nb().transpose() * crate::geodesy::earth::earth_rate_ned(kf.nav.llh.x);
        for _ in 0..20 {
            kf.update_zero_rate(&(bias + earth), 1e-4);
        }
        assert!((kf.bg - bias).norm() < 1e-5, "{}", kf.bg);
    }

    #[test]
    fn nhc_removes_sideways_velocity_and_its_jacobian_matches_finite_differences() {
        let mut kf = filter();
        kf.nav = NavState::new(kf.nav.llh, Vector3::new(10.0, 1.0, 0.3), Vector3::new(0.0, 0.0, 0.0));
        let c_vb = Matrix3::identity();
        // finite-difference check of H_phi: perturb the attitude as the filter defines phi
        let (v0, _) = kf.vehicle_motion(&c_vb);
        let c_vn = kf.nav.c_nb().transpose();
        let hp = -c_vn * crate::rotation::skew(&kf.nav.v_ned);
        for i in 0..3 {
            let mut phi = Vector3::zeros();
            phi[i] = 1e-6;
            let mut k2 = kf.clone();
            // C_nb,est = (I - phi x) C_nb,true: an error phi means q_est = q(-phi) q_true
            k2.nav.q_nb = crate::rotation::quat_from_rotvec(&(-phi)) * kf.nav.q_nb;
            let (v1, _) = k2.vehicle_motion(&c_vb);
            let fd = (v1 - v0) / 1e-6;
            for r in 1..3 {
                assert!((fd[r] - hp[(r, i)]).abs() < 1e-4, "axis {i} row {r}: {} vs {}", fd[r], hp[(r, i)]);
            }
        }
        for _ in 0..5 {
            kf.update_nhc(&c_vb, 0.05);
        }
        let (v, _) = kf.vehicle_motion(&c_vb);
        assert!(v.y.abs() < 0.1 && v.z.abs() < 0.1, "{v}");
    }
}
