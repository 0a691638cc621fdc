//! Filter configuration in SI units (the Python layer converts datasheet units once, in
//! `GinsConfig.to_core()`).

use crate::error::{config_err, CoreResult};
use nalgebra::{Matrix3, Vector3};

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

/// How the measurement noise R adapts (paper eq. 10-11).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AdaptiveMode {
    /// the nominal R of each fix: a plain EKF
    Off,
    /// eq. (10) as the paper states it, from the innovations: R = (1-b_k) R + b_k (z z^T - H P- H^T);
    /// where that is not positive definite the nominal R is used (counted as a fallback)
    Innovation,
    /// the same recursion on the post-fit residuals e = z - H dx: R = (1-b_k) R + b_k (e e^T + H P+ H^T),
    /// positive definite by construction (Mohamed & Schwarz 1999, Akhlaghi et al. 2017)
    Residual,
}

impl AdaptiveMode {
    pub fn from_code(c: u8) -> CoreResult<Self> {
        match c {
            0 => Ok(AdaptiveMode::Off),
            1 => Ok(AdaptiveMode::Innovation),
            2 => Ok(AdaptiveMode::Residual),
            _ => config_err(format!("adaptive mode: expected 0 (off), 1 (innovation, eq. 10) or 2 (residual), got {c}")),
        }
    }
}

/// The innovation gate and what happens when it keeps rejecting.
#[derive(Clone, Copy, Debug)]
pub struct GateConfig {
    /// chi-square gate on the normalised innovation squared (3 dof); 0 disables gating
    pub chi2: f64,
    /// NIS beyond the gate up to this is down-weighted (R scaled by NIS / chi2), beyond it
    /// rejected; at or below `chi2`: every fix beyond the gate is rejected
    pub reject_chi2: f64,
    /// consecutive rejected fixes of one kind after which, when they agree with each other,
    /// the filter inflates its covariance to take them (0: never)
    pub recover_after: usize,
    /// mean NIS per degree of freedom over `nis_window` accepted position fixes above which the
    /// filter is inconsistent and its navigation covariance is inflated (0: never)
    pub nis_reset: f64,
    pub nis_window: usize,
}

/// Zero-velocity and zero-angular-rate updates at standstill, detected from the IMU alone
/// (a trailing window of the specific force's spread and the mean angular rate).
#[derive(Clone, Copy, Debug)]
pub struct ZuptConfig {
    pub enabled: bool,
    /// detector window [s]
    pub window_s: f64,
    /// at rest when the specific force's standard deviation over the window is below this
    /// [m/s^2] ...
    pub accel_std_max: f64,
    /// ... and the bias-compensated mean angular rate is below this [rad/s] ...
    pub gyro_rate_max: f64,
    /// ... and the horizontal specific force in the navigation frame (acceleration) is below
    /// this [m/s^2] ...
    pub accel_horizontal_max: f64,
    /// ... and the filter's horizontal speed is below this, or below 3 sigma of its own
    /// velocity uncertainty [m/s]
    pub speed_max: f64,
    /// the tests above must have held this long before the first zero update [s] (the end of
    /// a smooth stop looks static to a short window while still creeping)
    pub min_duration_s: f64,
    /// measurement std of the zero velocity [m/s] and zero angular rate [rad/s]
    pub vel_std: f64,
    pub rate_std: f64,
    /// apply the zero updates at most this often [s]
    pub interval_s: f64,
    /// zero angular rate updates on the gyro biases as well (ZARU)
    pub zaru: bool,
}

/// Non-holonomic constraint: a land vehicle does not slide sideways or leave the road, so
/// its lateral and vertical velocity in the vehicle frame are zero.
#[derive(Clone, Copy, Debug)]
pub struct NhcConfig {
    pub enabled: bool,
    /// rotation from the body (IMU, FRD) frame to the vehicle frame
    pub c_vb: Matrix3<f64>,
    /// std of the lateral and vertical vehicle-frame velocity [m/s]
    pub std: f64,
    /// applied when faster than this [m/s] ...
    pub min_speed: f64,
    /// ... and turning slower than this [rad/s]
    pub max_yaw_rate: f64,
    /// at most this often [s]
    pub interval_s: f64,
}

#[derive(Clone, Debug)]
pub struct GinsConfig {
    pub noise: ImuNoise,
    /// initial std: position [m] (N,E,D), velocity [m/s], attitude [rad] (roll,pitch,yaw)
    pub init_pos_std: Vector3<f64>,
    pub init_vel_std: Vector3<f64>,
    pub init_att_std: Vector3<f64>,
    /// initial sensor error estimates (bg rad/s, ba m/s^2)
    pub init_bg: Vector3<f64>,
    pub init_ba: Vector3<f64>,
    /// initial std of the gyro / accelerometer biases [rad/s, m/s^2] (0: the GM std of `noise`)
    pub init_bg_std: f64,
    pub init_ba_std: f64,
    /// GNSS antenna lever arm in the body frame (FRD) [m]
    pub lever_arm: Vector3<f64>,
    /// paper eq. (10)-(11): how R adapts
    pub adaptive: AdaptiveMode,
    /// fading factor b of eq. (11)
    pub fading_b: f64,
    /// smallest adaptive position variance [m^2] / velocity variance [(m/s)^2]: model error
    /// (lever arm, time tags, antenna phase centre) that no fix's own sigma contains
    pub r_floor_pos: f64,
    pub r_floor_vel: f64,
    /// smallest adaptive position variance as a fraction of the nominal variance
    pub r_floor_rel: f64,
    /// the same for the velocity variance
    pub r_floor_rel_vel: f64,
    /// smallest adaptive velocity variance as a fraction of the faded innovation variance
    /// (`AdaptiveR::with_innovation_floor`; 0: none)
    pub r_floor_innov_vel: f64,
    /// largest adaptive variance as a multiple of the nominal (0: none)
    pub r_cap_rel: f64,
    /// position/velocity updates with the nominal R before the adaptation starts
    pub adaptive_warmup: usize,
    pub gate: GateConfig,
    /// use GNSS (Doppler) velocity as a second observation where given
    pub use_velocity: bool,
    /// check the heading against the GNSS velocity increments and re-align it where it is off
    /// (`heading_check.rs`)
    pub heading_check: bool,
    /// the smallest heading error the check re-aligns [rad]
    pub heading_check_min_rad: f64,
    /// the velocity fixes' R is an assumed std, not one their source stated: the heading
    /// check then weighs them by the adaptive R (eq. 10) the filter learnt, not by the
    /// assumption (a stated std is the better measure where the adaptive R is not yet right,
    /// e.g. just after an outage)
    pub vel_std_assumed: bool,
    pub zupt: ZuptConfig,
    pub nhc: NhcConfig,
    /// propagate the covariance once per this interval [s] with the transition of the summed
    /// increments (0: at every IMU sample). The mechanization always runs at every sample.
    pub cov_interval_s: f64,
}

impl GinsConfig {
    /// A configuration with the given noise and the defaults of `GinsConfig` in Python.
    pub fn with_noise(noise: ImuNoise) -> Self {
        GinsConfig {
            noise,
            init_pos_std: Vector3::new(5.0, 5.0, 10.0),
            init_vel_std: Vector3::new(0.5, 0.5, 0.5),
            init_att_std: Vector3::new(2.0, 2.0, 10.0) * std::f64::consts::PI / 180.0,
            init_bg: Vector3::zeros(),
            init_ba: Vector3::zeros(),
            init_bg_std: 0.0,
            init_ba_std: 0.0,
            lever_arm: Vector3::zeros(),
            adaptive: AdaptiveMode::Residual,
            fading_b: 0.97,
            r_floor_pos: 1e-4,
            r_floor_vel: 1e-4,
            r_floor_rel: 0.1,
            r_floor_rel_vel: 0.1,
            r_floor_innov_vel: 0.0,
            r_cap_rel: 25.0,
            adaptive_warmup: 30,
            gate: GateConfig { chi2: 16.27, reject_chi2: 162.7, recover_after: 5, nis_reset: 0.0, nis_window: 20 },
            use_velocity: true,
            heading_check: true,
            heading_check_min_rad: 45f64.to_radians(),
            vel_std_assumed: false,
            zupt: ZuptConfig {
                enabled: false,
                window_s: 0.5,
                accel_std_max: 0.3,
                gyro_rate_max: 0.02,
                accel_horizontal_max: 0.2,
                speed_max: 0.3,
                min_duration_s: 1.0,
                vel_std: 0.02,
                rate_std: 0.002,
                interval_s: 0.1,
                zaru: true,
            },
            nhc: NhcConfig { enabled: false, c_vb: Matrix3::identity(), std: 0.1, min_speed: 2.0, max_yaw_rate: 0.5, interval_s: 0.1 },
            cov_interval_s: 0.0,
        }
    }

    pub fn validate(&self) -> CoreResult<()> {
        let n = &self.noise;
        for (name, v) in [
            ("arw", n.arw), ("vrw", n.vrw), ("gyro_bias_std", n.gyro_bias_std), ("accel_bias_std", n.accel_bias_std),
            ("gyro_scale_std", n.gyro_scale_std), ("accel_scale_std", n.accel_scale_std),
            ("init_bg_std", self.init_bg_std), ("init_ba_std", self.init_ba_std),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return config_err(format!("imu noise {name} must be finite and >= 0, got {v}"));
            }
        }
        if !(n.corr_time.is_finite() && n.corr_time > 0.0) {
            return config_err(format!("corr_time must be > 0 s, got {}", n.corr_time));
        }
        if self.adaptive != AdaptiveMode::Off && !(self.fading_b > 0.0 && self.fading_b < 1.0) {
            return config_err(format!("fading factor b must be in (0, 1) (paper: 0.9-0.999), got {}", self.fading_b));
        }
        if !(self.gate.chi2 >= 0.0 && self.gate.chi2.is_finite()) {
            return config_err(format!("gate_chi2 must be >= 0, got {}", self.gate.chi2));
        }
        if !(self.gate.nis_reset >= 0.0) || self.gate.nis_window == 0 {
            return config_err("nis_reset must be >= 0 and nis_window >= 1");
        }
        for v in self.init_pos_std.iter().chain(self.init_vel_std.iter()).chain(self.init_att_std.iter()) {
            if !(v.is_finite() && *v > 0.0) {
                return config_err("initial standard deviations must be finite and > 0");
            }
        }
        for (name, v) in [("r_floor_pos", self.r_floor_pos), ("r_floor_vel", self.r_floor_vel), ("r_floor_rel", self.r_floor_rel), ("r_floor_rel_vel", self.r_floor_rel_vel), ("r_cap_rel", self.r_cap_rel)] {
            if !(v.is_finite() && v >= 0.0) {
                return config_err(format!("{name} must be finite and >= 0, got {v}"));
            }
        }
        if !(self.r_floor_innov_vel.is_finite() && (0.0..1.0).contains(&self.r_floor_innov_vel)) {
            return config_err(format!("r_floor_innov_vel must be in [0, 1) (a fraction of the innovation variance), got {}", self.r_floor_innov_vel));
        }
        if !(self.heading_check_min_rad.is_finite() && self.heading_check_min_rad >= 0.0 && self.heading_check_min_rad <= std::f64::consts::PI) {
            return config_err(format!("heading_check_min_deg must be in [0, 180], got {}", self.heading_check_min_rad.to_degrees()));
        }
        let z = &self.zupt;
        if z.enabled {
            for (name, v) in [("zupt_window_s", z.window_s), ("zupt_accel_std", z.accel_std_max), ("zupt_gyro_rate", z.gyro_rate_max), ("zupt_accel_horizontal", z.accel_horizontal_max), ("zupt_speed_max", z.speed_max),
                              ("zupt_vel_std", z.vel_std), ("zaru_rate_std", z.rate_std), ("zupt_interval_s", z.interval_s)] {
                if !(v.is_finite() && v > 0.0) {
                    return config_err(format!("{name} must be finite and > 0, got {v}"));
                }
            }
            if !(z.min_duration_s.is_finite() && z.min_duration_s >= 0.0) {
                return config_err(format!("zupt_min_duration_s must be >= 0, got {}", z.min_duration_s));
            }
        }
        let h = &self.nhc;
        if h.enabled {
            for (name, v) in [("nhc_std", h.std), ("nhc_interval_s", h.interval_s), ("nhc_max_yaw_rate", h.max_yaw_rate)] {
                if !(v.is_finite() && v > 0.0) {
                    return config_err(format!("{name} must be finite and > 0, got {v}"));
                }
            }
            if !(h.min_speed.is_finite() && h.min_speed >= 0.0 && h.c_vb.iter().all(|v| v.is_finite())) {
                return config_err("nhc_min_speed must be >= 0 and the vehicle mounting finite");
            }
            let ortho = (h.c_vb * h.c_vb.transpose() - Matrix3::identity()).abs().max();
            if ortho > 1e-6 {
                return config_err("nhc vehicle mounting is not a rotation matrix");
            }
        }
        if !(self.cov_interval_s.is_finite() && self.cov_interval_s >= 0.0 && self.cov_interval_s <= 1.0) {
            return config_err(format!("cov_interval_s must be in [0, 1] s, got {}", self.cov_interval_s));
        }
        Ok(())
    }
}
