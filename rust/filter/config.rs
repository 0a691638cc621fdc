//! Filter configuration in SI units (the Python layer converts datasheet units once).

use crate::error::{config_err, CoreResult};
use nalgebra::Vector3;

/// IMU error model: white noise (random walks) and first-order Gauss-Markov biases and
/// scale factors with one correlation time.
#[derive(Clone, Copy, Debug)]
pub struct ImuNoise {
    /// angle random walk [rad/sqrt(s)]
    pub arw: f64,
    /// velocity random walk [m/s/sqrt(s)]
    pub vrw: f64,
    /// gyro bias instability (GM std) [rad/s]
    pub gyro_bias_std: f64,
    /// accelerometer bias instability (GM std) [m/s^2]
    pub accel_bias_std: f64,
    /// gyro scale-factor std [-]
    pub gyro_scale_std: f64,
    /// accelerometer scale-factor std [-]
    pub accel_scale_std: f64,
    /// Gauss-Markov correlation time [s]
    pub corr_time: f64,
}

#[derive(Clone, Debug)]
pub struct GinsConfig {
    pub noise: ImuNoise,
    /// initial std: position [m] (N,E,D), velocity [m/s], attitude [rad] (roll,pitch,yaw)
    pub init_pos_std: Vector3<f64>,
    pub init_vel_std: Vector3<f64>,
    pub init_att_std: Vector3<f64>,
    /// initial sensor error estimates and their std (bg rad/s, ba m/s^2, sg, sa)
    pub init_bg: Vector3<f64>,
    pub init_ba: Vector3<f64>,
    /// GNSS antenna lever arm in the body frame (FRD) [m]
    pub lever_arm: Vector3<f64>,
    /// paper eq. (10)-(11): adapt R; false runs the same filter as a plain EKF
    pub adaptive: bool,
    /// fading factor b of eq. (11)
    pub fading_b: f64,
    /// smallest adaptive position variance [m^2] / velocity variance [(m/s)^2]
    pub r_floor_pos: f64,
    pub r_floor_vel: f64,
    /// smallest adaptive position variance as a fraction of the nominal variance
    pub r_floor_rel: f64,
    /// position/velocity updates with the nominal R before the adaptation starts
    pub adaptive_warmup: usize,
    /// chi-square gate on the normalised innovation squared (3 dof); 0 disables gating
    pub gate_chi2: f64,
    /// use GNSS (Doppler) velocity as a second observation where given
    pub use_velocity: bool,
}

impl GinsConfig {
    pub fn validate(&self) -> CoreResult<()> {
        let n = &self.noise;
        for (name, v) in [
            ("arw", n.arw), ("vrw", n.vrw), ("gyro_bias_std", n.gyro_bias_std), ("accel_bias_std", n.accel_bias_std),
            ("gyro_scale_std", n.gyro_scale_std), ("accel_scale_std", n.accel_scale_std),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return config_err(format!("imu noise {name} must be finite and >= 0, got {v}"));
            }
        }
        if !(n.corr_time.is_finite() && n.corr_time > 0.0) {
            return config_err(format!("corr_time must be > 0 s, got {}", n.corr_time));
        }
        if self.adaptive && !(self.fading_b > 0.0 && self.fading_b < 1.0) {
            return config_err(format!("fading factor b must be in (0, 1) (paper: 0.9-0.999), got {}", self.fading_b));
        }
        if !(self.gate_chi2 >= 0.0) {
            return config_err(format!("gate_chi2 must be >= 0, got {}", self.gate_chi2));
        }
        for v in self.init_pos_std.iter().chain(self.init_vel_std.iter()).chain(self.init_att_std.iter()) {
            if !(v.is_finite() && *v > 0.0) {
                return config_err("initial standard deviations must be finite and > 0");
            }
        }
        Ok(())
    }
}
