//! IMU increments and their error compensation.

use nalgebra::Vector3;

/// One IMU interval ending at `t`: angle increment [rad] and velocity increment [m/s] over `dt`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ImuSample {
    pub t: f64,
    pub dt: f64,
    pub dtheta: Vector3<f64>,
    pub dvel: Vector3<f64>,
}

impl ImuSample {
    /// Removes bias [rad/s, m/s^2] and scale-factor error [-] from the increments:
    /// measured = (1 + s) * true + b * dt, so true = (measured - b dt) / (1 + s).
    #[inline]
    pub fn compensated(&self, bg: &Vector3<f64>, ba: &Vector3<f64>, sg: &Vector3<f64>, sa: &Vector3<f64>) -> ImuSample {
        let dth = (self.dtheta - bg * self.dt).component_div(&sg.add_scalar(1.0));
        let dv = (self.dvel - ba * self.dt).component_div(&sa.add_scalar(1.0));
        ImuSample { t: self.t, dt: self.dt, dtheta: dth, dvel: dv }
    }

    /// Splits the interval at time `tm` (t - dt < tm < t) assuming constant rates inside it:
    /// returns (first part ending at tm, second part ending at t).
    pub fn split(&self, tm: f64) -> (ImuSample, ImuSample) {
        let t0 = self.t - self.dt;
        let a = ((tm - t0) / self.dt).clamp(0.0, 1.0);
        let first = ImuSample { t: tm, dt: tm - t0, dtheta: self.dtheta * a, dvel: self.dvel * a };
        let second = ImuSample { t: self.t, dt: self.t - tm, dtheta: self.dtheta * (1.0 - a), dvel: self.dvel * (1.0 - a) };
        (first, second)
    }
}
