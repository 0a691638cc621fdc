//! Navigation state: geodetic position, NED velocity and body-to-NED attitude.

use crate::rotation;
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NavState {
    /// [lat rad, lon rad, h m]
    pub llh: Vector3<f64>,
    /// velocity in NED [m/s]
    pub v_ned: Vector3<f64>,
    /// attitude, body (FRD) to NED
    pub q_nb: UnitQuaternion<f64>,
}

impl NavState {
    pub fn new(llh: Vector3<f64>, v_ned: Vector3<f64>, rpy: Vector3<f64>) -> Self {
        NavState { llh, v_ned, q_nb: rotation::dcm_to_quat(&rotation::euler_to_dcm(&rpy)) }
    }

    #[inline]
    pub fn c_nb(&self) -> Matrix3<f64> {
        rotation::quat_to_dcm(&self.q_nb)
    }

    /// [roll, pitch, yaw] [rad]
    pub fn euler(&self) -> Vector3<f64> {
        rotation::dcm_to_euler(&self.c_nb())
    }

    pub fn is_finite(&self) -> bool {
        self.llh.iter().chain(self.v_ned.iter()).all(|v| v.is_finite())
            && self.q_nb.coords.iter().all(|v| v.is_finite())
    }
}
