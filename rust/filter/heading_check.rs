//! The heading checked against the GNSS velocity increments.
//!
//! Between two GNSS velocity fixes the mechanization turns the measured specific force into a
//! velocity change through the filter's attitude; the fixes measure the same change. With a
//! heading error psi the horizontal part of the first is the second turned by -psi, at any size
//! of psi. So over a few seconds of manoeuvre (a stop, a start, a turn) the angle from the
//! predicted to the measured increments -- a 2-D Wahba fit -- is a direct, non-linear measure
//! of the heading error, which the error-state filter's small-angle update is not: once a
//! weakly observable heading has drifted past ~90 deg (walking at constant speed, a gyro bias
//! along the vertical the fixes cannot see) the linearised update turns it the wrong way, and
//! the filter then states a heading of a few degrees' uncertainty that is wrong by 150.
//!
//! The check only reports; the filter re-aligns where the angle is large and well outside what
//! its own heading uncertainty allows (`GinsFilter::update_velocity`).

use nalgebra::Vector2;
use std::collections::VecDeque;

/// Increments older than this are dropped [s]: a few seconds of manoeuvre, short enough that
/// the heading error is one angle over it.
pub const WINDOW_S: f64 = 5.0;
/// Two fixes further apart than this do not give an increment [s] (a gap in the fixes).
pub const MAX_GAP_S: f64 = 3.0;
/// The measured increments' energy must be this many times what their noise alone gives: a
/// manoeuvre, not a walk at constant speed, where the angle is noise and its first-order
/// standard deviation no longer holds.
pub const MIN_SNR: f64 = 10.0;

/// What the window says about the heading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeadingFit {
    /// angle that turns the predicted increments onto the measured ones [rad], about the
    /// down axis (positive from north towards east)
    pub angle: f64,
    /// its standard deviation from the fixes' noise [rad]
    pub std: f64,
    /// increments in the fit
    pub n: usize,
}

/// Horizontal velocity increments over the last `WINDOW_S`: (time [s], predicted by the
/// mechanization [m/s, N E], measured by the fixes [m/s, N E], variance of one measured
/// component [m^2/s^2]).
#[derive(Clone, Debug, Default)]
pub struct HeadingCheck {
    win: VecDeque<(f64, Vector2<f64>, Vector2<f64>, f64)>,
}

impl HeadingCheck {
    pub fn clear(&mut self) {
        self.win.clear();
    }

    /// Adds one increment at time `t` and drops those older than `WINDOW_S`.
    pub fn push(&mut self, t: f64, predicted: Vector2<f64>, measured: Vector2<f64>, var: f64) {
        if !(predicted.iter().chain(measured.iter()).all(|v| v.is_finite()) && var.is_finite() && var >= 0.0) {
            return;
        }
        self.win.push_back((t, predicted, measured, var));
        while self.win.front().is_some_and(|w| w.0 < t - WINDOW_S) {
            self.win.pop_front();
        }
    }

    /// The least-squares angle from the predicted to the measured increments, and its
    /// standard deviation: var(angle) = sum(var_i |a_i|^2) / |sum a_i^* b_i|^2 (first order in
    /// the measured increments' noise). None with fewer than two increments, or where the
    /// measured increments are not `MIN_SNR` times above their noise (sum |b_i|^2 against
    /// sum 2 var_i).
    pub fn fit(&self) -> Option<HeadingFit> {
        if self.win.len() < 2 {
            return None;
        }
        let (mut cross, mut dot, mut noise, mut energy, mut expected) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (_, a, b, var) in &self.win {
            cross += a.x * b.y - a.y * b.x;
            dot += a.dot(b);
            noise += var * a.norm_squared();
            energy += b.norm_squared();
            expected += 2.0 * var;
        }
        let mag2 = cross * cross + dot * dot;
        if !(mag2 > 0.0) || energy < MIN_SNR * expected {
            return None;
        }
        Some(HeadingFit { angle: cross.atan2(dot), std: (noise / mag2).sqrt(), n: self.win.len() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn turned(v: Vector2<f64>, a: f64) -> Vector2<f64> {
        Vector2::new(a.cos() * v.x - a.sin() * v.y, a.sin() * v.x + a.cos() * v.y)
    }

    #[test]
    fn the_angle_from_predicted_to_measured_increments_at_any_size() {
        for &psi in &[0.0, 0.3, -1.2, 2.6, -3.0] {
            let mut c = HeadingCheck::default();
            for (k, m) in [Vector2::new(0.0, -0.8), Vector2::new(0.1, -0.4), Vector2::new(0.5, 0.2)].iter().enumerate() {
                c.push(k as f64, turned(*m, -psi), *m, 0.0025);
            }
            let f = c.fit().unwrap();
            assert!((f.angle - psi).abs() < 1e-12, "{psi} {f:?}");
            // 0.05 m/s noise on increments of about 1 m/s: a few degrees
            assert!(f.std > 0.02 && f.std < 0.1, "{f:?}");
        }
    }

    #[test]
    fn old_increments_leave_the_window_and_a_still_window_says_nothing() {
        let mut c = HeadingCheck::default();
        c.push(0.0, Vector2::new(1.0, 0.0), Vector2::new(0.0, 1.0), 0.01);
        assert!(c.fit().is_none(), "one increment");
        c.push(10.0, Vector2::new(1.0, 0.0), Vector2::new(1.0, 0.0), 0.01);
        c.push(11.0, Vector2::new(1.0, 0.0), Vector2::new(1.0, 0.0), 0.01);
        assert_eq!(c.fit().unwrap().n, 2);
        assert!(c.fit().unwrap().angle.abs() < 1e-12);
        let mut still = HeadingCheck::default();
        still.push(0.0, Vector2::zeros(), Vector2::zeros(), 0.01);
        still.push(1.0, Vector2::zeros(), Vector2::new(0.01, 0.0), 0.01);
        assert!(still.fit().is_none());
        // increments of the size of their noise (a walk at constant speed): no angle
        let mut walk = HeadingCheck::default();
        for k in 0..5 {
            let s = if k % 2 == 0 { 1.0 } else { -1.0 };
            walk.push(k as f64, Vector2::new(0.1 * s, 0.05), Vector2::new(-0.05, 0.1 * s), 0.005);
        }
        assert!(walk.fit().is_none());
        still.push(2.0, Vector2::new(f64::NAN, 0.0), Vector2::zeros(), 0.01);
        assert_eq!(still.win.len(), 2, "a non-finite increment is not taken");
    }
}
