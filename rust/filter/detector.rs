//! Standstill detection from the IMU alone, causal: over a trailing window of samples, the
//! spread of the specific force (vibration of an idling engine or a hand stays below it,
//! driving or walking does not) and the mean angular rate after the filter's bias estimate.

use nalgebra::Vector3;
use std::collections::VecDeque;

/// One sample in the window: dt [s], specific force f, f squared (per axis), angular rate w.
type WindowSample = (f64, Vector3<f64>, Vector3<f64>, Vector3<f64>);

#[derive(Clone, Debug)]
pub struct StaticDetector {
    window_s: f64,
    accel_std_max: f64,
    gyro_rate_max: f64,
    buf: VecDeque<WindowSample>,
    span: f64,
    sum_f: Vector3<f64>,
    sum_f2: Vector3<f64>,
    sum_w: Vector3<f64>,
    /// samples since the sums were last rebuilt from the buffer (keeps rounding bounded)
    since_rebuild: usize,
}

impl StaticDetector {
    pub fn new(window_s: f64, accel_std_max: f64, gyro_rate_max: f64) -> Self {
        StaticDetector {
            window_s,
            accel_std_max,
            gyro_rate_max,
            buf: VecDeque::new(),
            span: 0.0,
            sum_f: Vector3::zeros(),
            sum_f2: Vector3::zeros(),
            sum_w: Vector3::zeros(),
            since_rebuild: 0,
        }
    }

    /// Adds one raw interval (increments over `dt`); rates are per second.
    pub fn push(&mut self, dt: f64, dtheta: &Vector3<f64>, dvel: &Vector3<f64>) {
        if !(dt > 0.0) {
            return;
        }
        let f = dvel / dt;
        let w = dtheta / dt;
        let f2 = f.component_mul(&f);
        self.buf.push_back((dt, f, f2, w));
        self.span += dt;
        self.sum_f += f * dt;
        self.sum_f2 += f2 * dt;
        self.sum_w += *dtheta;
        while self.buf.len() > 2 && self.span - self.buf.front().map_or(0.0, |b| b.0) >= self.window_s {
            let (d, f, f2, w) = self.buf.pop_front().expect("len checked");
            self.span -= d;
            self.sum_f -= f * d;
            self.sum_f2 -= f2 * d;
            self.sum_w -= w * d;
        }
        self.since_rebuild += 1;
        if self.since_rebuild > 100_000 {
            self.rebuild();
        }
    }

    fn rebuild(&mut self) {
        self.span = 0.0;
        self.sum_f = Vector3::zeros();
        self.sum_f2 = Vector3::zeros();
        self.sum_w = Vector3::zeros();
        for (d, f, f2, w) in &self.buf {
            self.span += d;
            self.sum_f += f * *d;
            self.sum_f2 += f2 * *d;
            self.sum_w += w * *d;
        }
        self.since_rebuild = 0;
    }

    /// The window is full and its samples say "at rest", given the current gyro bias [rad/s].
    /// A smooth acceleration has little spread and barely changes |f|, so the caller also
    /// checks the horizontal specific force in the navigation frame (`mean_force`).
    pub fn is_static(&self, gyro_bias: &Vector3<f64>) -> bool {
        if self.span < 0.999 * self.window_s {
            return false;
        }
        let mean_f = self.sum_f / self.span;
        let var = (self.sum_f2 / self.span - mean_f.component_mul(&mean_f)).map(|v| v.max(0.0)).sum();
        let rate = (self.sum_w / self.span - gyro_bias).norm();
        var.sqrt() <= self.accel_std_max && rate <= self.gyro_rate_max
    }

    /// The mean specific force over the window [m/s^2] (body frame).
    pub fn mean_force(&self) -> Vector3<f64> {
        if self.span > 0.0 { self.sum_f / self.span } else { Vector3::zeros() }
    }

    /// The mean angular rate over the window [rad/s] (for the zero-rate update).
    pub fn mean_rate(&self) -> Vector3<f64> {
        if self.span > 0.0 { self.sum_w / self.span } else { Vector3::zeros() }
    }

    pub fn window_span(&self) -> f64 {
        self.span
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quiet_samples_are_static_and_shaking_is_not() {
        let mut d = StaticDetector::new(0.5, 0.3, 0.02);
        let g = Vector3::new(0.0, 0.0, -9.8);
        for k in 0..100 {
            let jitter = if k % 2 == 0 { 0.1 } else { -0.1 };
            d.push(0.01, &(Vector3::new(0.001, 0.0, 0.0) * 0.01), &((g + Vector3::new(jitter, 0.0, 0.0)) * 0.01));
        }
        assert!(d.is_static(&Vector3::new(0.001, 0.0, 0.0)));
        assert!(!d.is_static(&Vector3::new(0.05, 0.0, 0.0)), "an uncompensated rate of 0.05 rad/s is turning");
        for k in 0..30 {
            let shake = if k % 2 == 0 { 1.0 } else { -1.0 };
            d.push(0.01, &Vector3::zeros(), &((g + Vector3::new(shake, 0.0, 0.0)) * 0.01));
        }
        assert!(!d.is_static(&Vector3::zeros()));
        assert!(d.window_span() <= 0.51);
    }
}
