//! SE(3) helpers for camera poses. A pose `T_cw` maps world points into the camera frame:
//! P_c = R P_w + t. Twists are ordered [rho (translation), phi (rotation)], matching eq. (6).

use crate::rotation::{skew, so3_exp};
use nalgebra::{Matrix3, Vector3, Vector6};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub r: Matrix3<f64>,
    pub t: Vector3<f64>,
}

impl Pose {
    pub fn identity() -> Self {
        Pose { r: Matrix3::identity(), t: Vector3::zeros() }
    }

    #[inline]
    pub fn transform(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.r * p + self.t
    }

    /// exp(xi^) * self: the left perturbation used by the Jacobian of eq. (6).
    pub fn left_update(&self, xi: &Vector6<f64>) -> Pose {
        let d = se3_exp(xi);
        Pose { r: d.r * self.r, t: d.r * self.t + d.t }
    }

    /// Re-orthonormalises R (keeps long GN chains on SO(3)).
    pub fn orthonormalized(&self) -> Pose {
        let svd = self.r.svd(true, true);
        let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
        let mut r = u * vt;
        if r.determinant() < 0.0 {
            let mut u2 = u;
            u2.column_mut(2).neg_mut();
            r = u2 * vt;
        }
        Pose { r, t: self.t }
    }
}

/// Exponential map of a twist [rho, phi] to a pose.
pub fn se3_exp(xi: &Vector6<f64>) -> Pose {
    let rho = Vector3::new(xi[0], xi[1], xi[2]);
    let phi = Vector3::new(xi[3], xi[4], xi[5]);
    let th = phi.norm();
    let k = skew(&phi);
    // V = I + (1-cos th)/th^2 K + (th - sin th)/th^3 K^2 (series below 1e-6 rad)
    let v = if th < 1e-6 {
        Matrix3::identity() + 0.5 * k + (1.0 / 6.0) * k * k
    } else {
        let th2 = th * th;
        Matrix3::identity() + ((1.0 - th.cos()) / th2) * k + ((th - th.sin()) / (th2 * th)) * k * k
    };
    Pose { r: so3_exp(&phi), t: v * rho }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_of_pure_translation_and_small_rotation() {
        let p = se3_exp(&Vector6::new(1.0, 2.0, 3.0, 0.0, 0.0, 0.0));
        assert_eq!(p.t, Vector3::new(1.0, 2.0, 3.0));
        // a twist with rotation about z moves a point on a helix; check against composition of
        // many small steps, which converges to the exponential
        let xi = Vector6::new(0.3, -0.1, 0.2, 0.1, -0.2, 0.4);
        let mut acc = Pose::identity();
        let n = 20000;
        for _ in 0..n {
            acc = acc.left_update(&(xi / n as f64));
        }
        let e = se3_exp(&xi);
        assert!((acc.r - e.r).abs().max() < 1e-6);
        assert!((acc.t - e.t).norm() < 1e-6);
    }
}
