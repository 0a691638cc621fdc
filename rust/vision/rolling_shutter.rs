//! A frame's rolling-shutter rotation beside its pose: the Gauss-Newton PnP of eq. (1-6) with
//! three more parameters, theta = readout x rotation rate (the turn between the top and the
//! bottom row). A feature exposed at row fraction f (-1/2 top .. +1/2 bottom) is carried back
//! to mid-frame by R(f theta)^T before it is compared with the projected map point, and theta
//! has a Gaussian prior (the tracker's: readout x the tracked rate).

use super::pnp::Intrinsics;
use super::se3::Pose;
use crate::error::{data_err, CoreResult};
use crate::rotation::so3_exp;
use nalgebra::{Matrix2x3, SMatrix, SVector, Vector2, Vector3};

type Mat9 = SMatrix<f64, 9, 9>;
type Vec9 = SVector<f64, 9>;

/// Step of the central differences of the unrolled pixel by theta [rad]
const EPS: f64 = 1e-4;

pub struct FrameRotation {
    /// the rolling-shutter rotation [rad], camera frame
    pub theta: Vector3<f64>,
    /// T_cw refined with it
    pub pose: Pose,
    /// what the frame alone says of theta (the prior taken out of the normal equations, the
    /// pose marginalised); None where that information is singular
    pub theta_alone: Option<Vector3<f64>>,
}

/// The undistorted pixel `uv` seen at row fraction `frac` carried to mid-frame:
/// x = R(-frac theta) x_obs on the ray (Rodrigues), then projected again.
pub fn unroll(k: &Intrinsics, uv: &Vector2<f64>, frac: f64, theta: &Vector3<f64>) -> Vector2<f64> {
    let w = theta.norm();
    if w == 0.0 {
        return *uv;
    }
    let axis = theta / w;
    let x = Vector3::new((uv.x - k.cx) / k.fx, (uv.y - k.cy) / k.fy, 1.0);
    let (s, c) = (-w * frac).sin_cos();
    let xr = x * c + axis.cross(&x) * s + axis * (axis.dot(&x) * (1.0 - c));
    Vector2::new(k.fx * xr.x / xr.z + k.cx, k.fy * xr.y / xr.z + k.cy)
}

/// d(pixel)/d(left perturbation [rho, phi] of T_cw) at camera-frame point `pc` (eq. 6).
fn projection_jacobian(k: &Intrinsics, pc: &Vector3<f64>) -> SMatrix<f64, 2, 6> {
    let (x, y, z) = (pc.x, pc.y, pc.z);
    let iz = 1.0 / z;
    let jp = Matrix2x3::new(k.fx * iz, 0.0, -k.fx * x * iz * iz, 0.0, k.fy * iz, -k.fy * y * iz * iz);
    let mut jd = SMatrix::<f64, 3, 6>::zeros();
    jd.fixed_view_mut::<3, 3>(0, 0).copy_from(&nalgebra::Matrix3::identity());
    jd[(0, 4)] = z;
    jd[(0, 5)] = -y;
    jd[(1, 3)] = -z;
    jd[(1, 5)] = x;
    jd[(2, 3)] = y;
    jd[(2, 4)] = -x;
    jp * jd
}

/// Theta and the pose by `iterations` Gauss-Newton steps on the nine parameters, Huber-weighted
/// at `chi2_huber` (whitened, 2 dof), under the prior N(`prior`, `prior_sigma`^2 I). `pts` (N*3)
/// world points, `uv` (N*2) undistorted pixels as exposed, `frac` (N) their row fractions,
/// `inv_sigma2` (N) their weights. Ok(None) when fewer than 12 points, a point is behind the
/// camera or the normal equations are singular.
#[allow(clippy::too_many_arguments)]
pub fn frame_rotation(k: &Intrinsics, pts: &[f64], uv: &[f64], frac: &[f64], inv_sigma2: &[f64], init: &Pose,
                      prior: &Vector3<f64>, prior_sigma: f64, iterations: usize, chi2_huber: f64) -> CoreResult<Option<FrameRotation>> {
    let n = frac.len();
    if pts.len() != 3 * n || uv.len() != 2 * n || inv_sigma2.len() != n {
        return data_err(format!("frame_rotation: {} points, {} pixels, {} row fractions, {} weights",
                                pts.len() / 3, uv.len() / 2, n, inv_sigma2.len()));
    }
    if !(prior_sigma.is_finite() && prior_sigma > 0.0 && prior.iter().all(|v| v.is_finite())) {
        return data_err(format!("frame_rotation: the prior must be finite with sigma > 0, got sigma {prior_sigma}"));
    }
    if !(chi2_huber.is_finite() && chi2_huber > 0.0) {
        return data_err(format!("frame_rotation: chi2_huber must be > 0, got {chi2_huber}"));
    }
    if n < 12 {
        return Ok(None);
    }
    let info_prior = 1.0 / (prior_sigma * prior_sigma);
    let mut theta = *prior;
    let mut pose = *init;
    let mut h_data = Mat9::zeros();
    for _ in 0..iterations {
        let mut h = Mat9::zeros();
        let mut g = Vec9::zeros();
        for i in 0..n {
            let p = Vector3::new(pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]);
            let pc = pose.transform(&p);
            if !(pc.z > 0.0) {
                return Ok(None);
            }
            let obs = Vector2::new(uv[2 * i], uv[2 * i + 1]);
            let mut a = SMatrix::<f64, 2, 9>::zeros();
            a.fixed_view_mut::<2, 6>(0, 0).copy_from(&projection_jacobian(k, &pc));
            for j in 0..3 {
                let mut e = Vector3::zeros();
                e[j] = EPS;
                let d = (unroll(k, &obs, frac[i], &(theta + e)) - unroll(k, &obs, frac[i], &(theta - e))) / (2.0 * EPS);
                a[(0, 6 + j)] = -d.x;
                a[(1, 6 + j)] = -d.y;
            }
            let proj = Vector2::new(k.fx * pc.x / pc.z + k.cx, k.fy * pc.y / pc.z + k.cy);
            let r = unroll(k, &obs, frac[i], &theta) - proj;
            let e2 = inv_sigma2[i] * r.norm_squared();
            let w = inv_sigma2[i] * if e2 <= chi2_huber { 1.0 } else { (chi2_huber / e2.max(1e-12)).sqrt() };
            h += a.transpose() * a * w;
            g += a.transpose() * r * w;
        }
        h_data = h;
        for j in 0..3 {
            h[(6 + j, 6 + j)] += info_prior;
            g[6 + j] -= info_prior * (theta[j] - prior[j]);
        }
        let step = match h.cholesky() {
            Some(c) => c.solve(&g),
            None => return Ok(None),
        };
        if !step.iter().all(|v| v.is_finite()) {
            return Ok(None);
        }
        let rot = so3_exp(&Vector3::new(step[3], step[4], step[5]));
        pose = Pose { r: rot * pose.r, t: rot * pose.t + Vector3::new(step[0], step[1], step[2]) };
        theta += Vector3::new(step[6], step[7], step[8]);
    }
    Ok(Some(FrameRotation { theta, pose, theta_alone: alone(&h_data, &theta, prior, info_prior) }))
}

/// theta_alone = I^-1 ((I + I_prior) theta - I_prior prior), I the data's information on theta
/// with the pose marginalised (Schur complement).
fn alone(h: &Mat9, theta: &Vector3<f64>, prior: &Vector3<f64>, info_prior: f64) -> Option<Vector3<f64>> {
    let hpp = h.fixed_view::<6, 6>(0, 0).into_owned();
    let hpt = h.fixed_view::<6, 3>(0, 6).into_owned();
    let htt = h.fixed_view::<3, 3>(6, 6).into_owned();
    let info = htt - hpt.transpose() * hpp.cholesky()?.solve(&hpt);
    let rhs = (info + nalgebra::Matrix3::identity() * info_prior) * theta - prior * info_prior;
    let out = info.lu().solve(&rhs)?;
    out.iter().all(|v| v.is_finite()).then_some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k() -> Intrinsics {
        Intrinsics { fx: 517.3, fy: 516.5, cx: 318.6, cy: 255.3 }
    }

    #[test]
    fn recovers_a_turning_cameras_rotation() {
        // points seen row by row by a camera turning at `rate` with a 20 ms readout
        let rate = Vector3::new(0.4, -0.8, 0.3);
        let truth = rate * 0.02;
        let (mut pts, mut uv, mut frac) = (vec![], vec![], vec![]);
        let mut s = 7u64;
        let mut rnd = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..300 {
            let pc = Vector3::new(rnd() * 2.0 - 1.0, rnd() * 1.4 - 0.7, 1.0 + 3.0 * rnd());
            let mut v = k().fy * pc.y / pc.z + k().cy;
            let mut seen = Vector2::zeros();
            for _ in 0..5 {
                let f = (v - 240.0) / 480.0;
                let x = so3_exp(&(truth * f)) * pc;
                seen = Vector2::new(k().fx * x.x / x.z + k().cx, k().fy * x.y / x.z + k().cy);
                v = seen.y;
            }
            pts.extend_from_slice(pc.as_slice());
            uv.extend_from_slice(seen.as_slice());
            frac.push((v - 240.0) / 480.0);
        }
        let w = vec![1.0; 300];
        let nudged = Pose { r: so3_exp(&Vector3::new(0.0, 0.0009, 0.0)), t: Vector3::new(0.001, 0.0, 0.0) };
        let out = frame_rotation(&k(), &pts, &uv, &frac, &w, &nudged, &Vector3::zeros(), 0.05, 3, 5.991).unwrap().unwrap();
        assert!((out.theta - truth).amax() < 1e-4, "{:?}", out.theta);
        assert!(out.pose.t.amax() < 1e-4);
        assert!((out.theta_alone.unwrap() - truth).amax() < 2e-4);
        let held = frame_rotation(&k(), &pts, &uv, &frac, &w, &nudged, &Vector3::zeros(), 1e-6, 3, 5.991).unwrap().unwrap();
        assert!(held.theta.amax() < 1e-5);
        // too few points: none; mismatched lengths or a bad prior: an error, not a panic
        assert!(frame_rotation(&k(), &pts[..15], &uv[..10], &frac[..5], &w[..5], &nudged, &Vector3::zeros(), 0.05, 3, 5.991).unwrap().is_none());
        assert!(frame_rotation(&k(), &pts, &uv[..10], &frac, &w, &nudged, &Vector3::zeros(), 0.05, 3, 5.991).is_err());
        assert!(frame_rotation(&k(), &pts, &uv, &frac, &w, &nudged, &Vector3::zeros(), 0.0, 3, 5.991).is_err());
    }
}
