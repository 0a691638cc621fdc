//! Gauss-Newton PnP on SE(3) (paper eq. 1-6).
//!
//! Minimises sum_i rho(||e_i||^2 / sigma_i^2) with e_i = u_i - pi(K exp(xi^) T P_i) (eq. 2-3),
//! using the analytic 2x6 Jacobian J = de/dP' * dP'/d(delta xi) (eq. 4-6) under a left
//! perturbation, the normal equations A = J^T W J, b = -J^T W e solved directly (6x6 Cholesky),
//! and a Huber kernel. As in ORB-SLAM2's pose optimisation, the solve runs in rounds and points
//! whose chi-square exceeds the threshold after a round are flagged outliers and left out of
//! the next one (they are re-tested each round, so a point can come back).

use super::se3::Pose;
use crate::error::{data_err, CoreResult};
use crate::rotation::skew;
use nalgebra::{Matrix2x6, Matrix6, SMatrix, Vector2, Vector3, Vector6};

/// Pinhole intrinsics [px]; pixels given to the solver are already undistorted.
#[derive(Clone, Copy, Debug)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

#[derive(Clone, Copy, Debug)]
pub struct PnpConfig {
    /// Gauss-Newton iterations per round
    pub max_iterations: usize,
    /// outlier-classification rounds: the first half robust (Huber), the rest plain least squares
    /// on the inliers (ORB-SLAM2 uses 4; 3 gives the same accuracy here in fewer iterations)
    pub rounds: usize,
    /// Huber threshold on the whitened residual norm (sqrt of chi-square, 2 dof)
    pub huber_delta: f64,
    /// chi-square (2 dof) above which a point is an outlier: 9.21 is the 99% quantile (5.991,
    /// ORB-SLAM2's 95%, rejects more good points and costs ~8% accuracy on clean data)
    pub chi2_outlier: f64,
    /// stop a round when the update's norm falls below this ([m] and [rad] mixed: 1e-5 is far
    /// below any pixel noise)
    pub step_tolerance: f64,
    /// fewer inliers than this: the pose is reported as failed
    pub min_inliers: usize,
}

impl Default for PnpConfig {
    fn default() -> Self {
        PnpConfig { max_iterations: 10, rounds: 3, huber_delta: 5.991f64.sqrt(), chi2_outlier: 9.21, step_tolerance: 1e-5, min_inliers: 6 }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum PnpStatus {
    Converged = 0,
    /// ran out of iterations in the last round; the pose is the best found
    MaxIterations = 1,
    TooFewInliers = 2,
    /// the normal matrix was singular (degenerate geometry, e.g. all points on a line)
    Degenerate = 3,
}

#[derive(Clone, Debug)]
pub struct PnpResult {
    pub pose: Pose,
    pub inliers: Vec<bool>,
    pub n_inliers: usize,
    pub iterations: usize,
    /// RMS reprojection error over the inliers [px]
    pub rms_px: f64,
    pub status: PnpStatus,
    /// 6x6 information matrix J^T W J at the solution (ordering [rho, phi]); its inverse is the
    /// pose covariance in the tangent space
    pub information: Matrix6<f64>,
}

/// Eq. (2): reprojection error of one point at the camera-frame point `pc`.
#[inline]
fn reprojection(k: &Intrinsics, pc: &Vector3<f64>, uv: &Vector2<f64>) -> Vector2<f64> {
    let iz = 1.0 / pc.z;
    Vector2::new(uv.x - (k.fx * pc.x * iz + k.cx), uv.y - (k.fy * pc.y * iz + k.cy))
}

/// The product of eq. (4) written out: rows d e_u / d(delta xi) and d e_v / d(delta xi).
/// `residual_jacobian` is the literal eq. (4)-(6) form; a test keeps the two equal.
#[inline]
fn residual_jacobian_rows(k: &Intrinsics, pc: &Vector3<f64>, uv: &Vector2<f64>) -> (Vector2<f64>, [f64; 6], [f64; 6]) {
    let iz = 1.0 / pc.z;
    let iz2 = iz * iz;
    let (x, y) = (pc.x, pc.y);
    let e = Vector2::new(uv.x - (k.fx * x * iz + k.cx), uv.y - (k.fy * y * iz + k.cy));
    let ju = [-k.fx * iz, 0.0, k.fx * x * iz2, k.fx * x * y * iz2, -k.fx * (1.0 + x * x * iz2), k.fx * y * iz];
    let jv = [0.0, -k.fy * iz, k.fy * y * iz2, k.fy * (1.0 + y * y * iz2), -k.fy * x * y * iz2, -k.fy * x * iz];
    (e, ju, jv)
}

fn unpack_symmetric(u: &[f64; 21]) -> Matrix6<f64> {
    let mut a = Matrix6::zeros();
    let mut idx = 0;
    for r in 0..6 {
        for c in r..6 {
            a[(r, c)] = u[idx];
            a[(c, r)] = u[idx];
            idx += 1;
        }
    }
    a
}

/// Eq. (4)-(6): residual and 2x6 Jacobian of one point at the camera-frame point `pc`.
#[cfg_attr(not(test), allow(dead_code))]
fn residual_jacobian(k: &Intrinsics, pc: &Vector3<f64>, uv: &Vector2<f64>) -> (Vector2<f64>, Matrix2x6<f64>) {
    let iz = 1.0 / pc.z;
    let (x, y) = (pc.x, pc.y);
    let e = Vector2::new(uv.x - (k.fx * x * iz + k.cx), uv.y - (k.fy * y * iz + k.cy)); // eq. (2)
    // de/dP' (eq. 5), with the leading minus sign
    let de_dp = SMatrix::<f64, 2, 3>::new(-k.fx * iz, 0.0, k.fx * x * iz * iz, 0.0, -k.fy * iz, k.fy * y * iz * iz);
    // dP'/d(delta xi) = [I, -P'^] (eq. 6)
    let mut dp_dxi = SMatrix::<f64, 3, 6>::zeros();
    dp_dxi.fixed_view_mut::<3, 3>(0, 0).copy_from(&nalgebra::Matrix3::identity());
    dp_dxi.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-skew(pc)));
    (e, de_dp * dp_dxi) // eq. (4)
}

/// Refines `init` (T_cw) against world points `pts` (N*3) and pixels `uv` (N*2). `inv_sigma2`
/// (N) weights each point (e.g. 1/scale^2 of the ORB octave); empty means all 1.
pub fn refine(k: &Intrinsics, pts: &[f64], uv: &[f64], inv_sigma2: &[f64], init: &Pose, cfg: &PnpConfig) -> CoreResult<PnpResult> {
    let n = pts.len() / 3;
    if pts.len() != 3 * n || uv.len() != 2 * n {
        return data_err(format!("pnp: {} points but {} pixel coordinates", pts.len() / 3, uv.len() / 2));
    }
    if !inv_sigma2.is_empty() && inv_sigma2.len() != n {
        return data_err(format!("pnp: {n} points but {} weights", inv_sigma2.len()));
    }
    let ones;
    let wts: &[f64] = if inv_sigma2.is_empty() {
        ones = vec![1.0; n];
        &ones
    } else {
        inv_sigma2
    };
    let points = || pts.chunks_exact(3).map(|p| Vector3::new(p[0], p[1], p[2]));
    let pixels = || uv.chunks_exact(2).map(|u| Vector2::new(u[0], u[1]));

    let mut pose = *init;
    let mut inliers = vec![true; n];
    let mut iterations = 0;
    let mut status = PnpStatus::Converged;
    let mut info = Matrix6::zeros();
    let huber2 = cfg.huber_delta * cfg.huber_delta;
    let rounds = cfg.rounds.max(1);
    // as ORB-SLAM2: robust rounds first, then plain least squares on the inlier set, which has
    // the efficiency of LS once the outliers are gone
    let robust_rounds = if rounds == 1 { 1 } else { rounds / 2 };
    let mut last_converged = false;
    'rounds: for round in 0..rounds {
        let robust = round < robust_rounds;
        let mut converged = false;
        for it in 0..cfg.max_iterations.max(1) {
            // the first pass of a later round re-classifies every point at the current pose
            // (outliers too: ORB-SLAM2 lets them back in) while it accumulates
            let classify = it == 0 && round > 0;
            let mut changed = false;
            let mut a = [0.0f64; 21]; // upper triangle of J^T W J, row-major
            let mut b = Vector6::<f64>::zeros();
            let mut used = 0;
            for ((p, u), (inl, &w)) in points().zip(pixels()).zip(inliers.iter_mut().zip(wts)) {
                if !classify && !*inl {
                    continue;
                }
                let pc = pose.transform(&p);
                if pc.z <= 1e-6 {
                    changed |= *inl;
                    *inl = false; // behind the camera: no information, and not an inlier
                    continue;
                }
                let (e, ju, jv) = residual_jacobian_rows(k, &pc, &u);
                let r2 = e.norm_squared() * w;
                if classify {
                    let ok = r2 <= cfg.chi2_outlier;
                    changed |= ok != *inl;
                    *inl = ok;
                    if !ok {
                        continue;
                    }
                }
                let wh = if robust && r2 > huber2 { w * cfg.huber_delta / r2.sqrt() } else { w };
                let mut idx = 0;
                for rr in 0..6 {
                    let (ur, vr) = (wh * ju[rr], wh * jv[rr]);
                    for cc in rr..6 {
                        a[idx] += ur * ju[cc] + vr * jv[cc];
                        idx += 1;
                    }
                    b[rr] -= ur * e.x + vr * e.y;
                }
                used += 1;
            }
            // nothing re-classified and the kernel unchanged: this round would repeat the last
            if classify && !changed && last_converged && robust == (round - 1 < robust_rounds) {
                break 'rounds;
            }
            iterations += 1;
            if used < 3 {
                status = PnpStatus::TooFewInliers;
                break 'rounds;
            }
            let a = unpack_symmetric(&a);
            let Some(ch) = a.cholesky() else {
                status = PnpStatus::Degenerate;
                break 'rounds;
            };
            let dx = ch.solve(&b);
            if !dx.iter().all(|v| v.is_finite()) {
                status = PnpStatus::Degenerate;
                break 'rounds;
            }
            pose = pose.left_update(&dx);
            info = a;
            if dx.norm() < cfg.step_tolerance {
                converged = true;
                break;
            }
        }
        last_converged = converged;
        status = if converged { PnpStatus::Converged } else { PnpStatus::MaxIterations };
    }
    if last_converged && status == PnpStatus::MaxIterations {
        status = PnpStatus::Converged;
    }
    // final classification at the solution, and the RMS over its inliers
    pose = pose.orthonormalized();
    let mut sse = 0.0;
    let mut n_in = 0;
    for ((p, u), (inl, &w)) in points().zip(pixels()).zip(inliers.iter_mut().zip(wts)) {
        let pc = pose.transform(&p);
        let e2 = if pc.z > 1e-6 { reprojection(k, &pc, &u).norm_squared() } else { f64::INFINITY };
        *inl = e2 * w <= cfg.chi2_outlier;
        if *inl {
            sse += e2;
            n_in += 1;
        }
    }
    if !matches!(status, PnpStatus::Degenerate) && n_in < cfg.min_inliers {
        status = PnpStatus::TooFewInliers;
    }
    let rms_px = if n_in > 0 { (sse / n_in as f64).sqrt() } else { f64::NAN };
    Ok(PnpResult { pose, inliers, n_inliers: n_in, iterations, rms_px, status, information: info })
}

impl PnpConfig {
    /// A checked configuration (`huber_delta` None: sqrt of the 95 % chi-square for 2 dof).
    pub fn checked(max_iterations: usize, rounds: usize, chi2_outlier: f64, huber_delta: Option<f64>, min_inliers: usize, step_tolerance: f64) -> CoreResult<PnpConfig> {
        if !(chi2_outlier > 0.0) || max_iterations == 0 || rounds == 0 {
            return crate::error::config_err("pnp: max_iterations and rounds must be >= 1 and chi2_outlier > 0");
        }
        let huber_delta = huber_delta.unwrap_or(5.991f64.sqrt());
        if !(huber_delta > 0.0) || !(step_tolerance >= 0.0) {
            return crate::error::config_err("pnp: huber_delta must be > 0 and step_tolerance >= 0");
        }
        Ok(PnpConfig { max_iterations, rounds, huber_delta, chi2_outlier, step_tolerance, min_inliers })
    }
}

impl Intrinsics {
    /// From [fx, fy, cx, cy], checked.
    pub fn from_slice(k: &[f64]) -> CoreResult<Intrinsics> {
        if k.len() != 4 || k.iter().any(|v| !v.is_finite()) || k[0] <= 0.0 || k[1] <= 0.0 {
            return data_err("k: expected [fx, fy, cx, cy] with fx, fy > 0");
        }
        Ok(Intrinsics { fx: k[0], fy: k[1], cx: k[2], cy: k[3] })
    }
}

/// Checks one frame's correspondences: points (N,3) and pixels (N,2) of equal length, and
/// weights empty or one positive finite value per point.
/// The information J^T W J (eq. 4-6, rotation last) of the pose `pose` (T_cw) from world
/// points `pts` (N*3) weighted by `inv_sigma2` (N; empty: all 1): the normal-equation matrix
/// the solver ends on, evaluated with other weights than it solved with (the pixels' own, where
/// the solve inflated them by the map's uncertainty). Points behind the camera add nothing.
pub fn information(k: &Intrinsics, pts: &[f64], inv_sigma2: &[f64], pose: &Pose) -> CoreResult<Matrix6<f64>> {
    if pts.len() % 3 != 0 {
        return data_err(format!("points: {} values, expected N*3", pts.len()));
    }
    check_weights(pts.len() / 3, inv_sigma2)?;
    let mut a = Matrix6::zeros();
    for (i, p) in pts.chunks_exact(3).enumerate() {
        let pc = pose.transform(&Vector3::new(p[0], p[1], p[2]));
        if !(pc.z > 1e-6) {
            continue;
        }
        let w = inv_sigma2.get(i).copied().unwrap_or(1.0);
        let (_, ju, jv) = residual_jacobian_rows(k, &pc, &Vector2::zeros());
        let (ju, jv) = (Vector6::from_column_slice(&ju), Vector6::from_column_slice(&jv));
        a += w * (ju * ju.transpose() + jv * jv.transpose());
    }
    Ok(a)
}

pub fn check_inputs(pts: &[f64], uv: &[f64], w: &[f64]) -> CoreResult<()> {
    if pts.len() % 3 != 0 || uv.len() % 2 != 0 || pts.len() / 3 != uv.len() / 2 {
        return data_err(format!("points has {} rows but pixels has {}", pts.len() / 3, uv.len() / 2));
    }
    check_weights(pts.len() / 3, w)
}

/// `w` is empty (all 1) or one positive finite weight for each of `n` points.
fn check_weights(n: usize, w: &[f64]) -> CoreResult<()> {
    if !w.is_empty() && (w.len() != n || w.iter().any(|v| !(v.is_finite() && *v > 0.0))) {
        return data_err("weights: expected one positive finite weight per point");
    }
    Ok(())
}

/// Refines many frames across cores (`threads` None: all). Frame f owns rows
/// offsets[f]..offsets[f+1] of the point, pixel and weight arrays; `seeds` are the initial poses.
#[allow(clippy::too_many_arguments)]
pub fn refine_batch(k: &Intrinsics, pts: &[f64], uv: &[f64], w: &[f64], offsets: &[usize], seeds: &[Pose], cfg: &PnpConfig, threads: Option<usize>) -> CoreResult<Vec<CoreResult<PnpResult>>> {
    check_inputs(pts, uv, w)?;
    let n = pts.len() / 3;
    let f = seeds.len();
    if offsets.len() != f + 1 || offsets[0] != 0 || offsets[f] != n || offsets.windows(2).any(|p| p[1] < p[0]) {
        return data_err(format!("offsets: expected F+1 = {} non-decreasing values from 0 to {n}", f + 1));
    }
    use rayon::prelude::*;
    let work = || -> Vec<CoreResult<PnpResult>> {
        (0..f)
            .into_par_iter()
            .map(|i| {
                let (a, b) = (offsets[i], offsets[i + 1]);
                let wi = if w.is_empty() { &[][..] } else { &w[a..b] };
                refine(k, &pts[3 * a..3 * b], &uv[2 * a..2 * b], wi, &seeds[i], cfg)
            })
            .collect()
    };
    crate::parallel::on_local_pool(threads, work)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::se3::se3_exp;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    fn scene(n: usize, noise_px: f64, outlier_frac: f64) -> (Intrinsics, Pose, Vec<f64>, Vec<f64>) {
        let k = Intrinsics { fx: 525.0, fy: 525.0, cx: 320.0, cy: 240.0 };
        let truth = se3_exp(&Vector6::new(0.1, -0.05, 0.2, 0.05, -0.1, 0.08));
        let inv = Pose { r: truth.r.transpose(), t: -(truth.r.transpose() * truth.t) };
        let mut s = 11u64;
        let (mut pts, mut uv) = (Vec::new(), Vec::new());
        for i in 0..n {
            let pc = Vector3::new((lcg(&mut s) - 0.5) * 3.0, (lcg(&mut s) - 0.5) * 2.0, 1.0 + 3.0 * lcg(&mut s));
            let pw = inv.transform(&pc);
            let mut u = k.fx * pc.x / pc.z + k.cx + noise_px * (lcg(&mut s) - 0.5) * 3.46;
            let mut v = k.fy * pc.y / pc.z + k.cy + noise_px * (lcg(&mut s) - 0.5) * 3.46;
            if (i as f64) < outlier_frac * n as f64 {
                u += 40.0 + 60.0 * lcg(&mut s);
                v -= 30.0 + 50.0 * lcg(&mut s);
            }
            pts.extend_from_slice(pw.as_slice());
            uv.extend_from_slice(&[u, v]);
        }
        (k, truth, pts, uv)
    }

    #[test]
    fn recovers_pose_from_perturbed_seed_with_outliers() {
        let (k, truth, pts, uv) = scene(200, 1.0, 0.1);
        let seed = truth.left_update(&Vector6::new(0.05, -0.03, 0.04, 0.02, 0.03, -0.02));
        let r = refine(&k, &pts, &uv, &[], &seed, &PnpConfig::default()).unwrap();
        let dt = (r.pose.t - truth.t).norm();
        let dr = crate::rotation::so3_log(&(r.pose.r * truth.r.transpose())).norm();
        assert!(dt < 5e-3 && dr < 1e-3, "dt {dt} dr {dr}");
        assert!(r.inliers[..20].iter().all(|x| !x), "outliers flagged");
        assert!(r.n_inliers >= 170);
        assert!(r.rms_px < 1.5);
    }

    #[test]
    fn closed_form_jacobian_equals_eq_4_to_6_and_finite_differences() {
        let k = Intrinsics { fx: 500.0, fy: 510.0, cx: 320.0, cy: 240.0 };
        let pc = Vector3::new(0.3, -0.2, 2.0);
        let uv = Vector2::new(300.0, 200.0);
        let (e, j) = residual_jacobian(&k, &pc, &uv);
        let (e2, ju, jv) = residual_jacobian_rows(&k, &pc, &uv);
        assert!((e - e2).norm() < 1e-12);
        for c in 0..6 {
            assert!((j[(0, c)] - ju[c]).abs() < 1e-9 && (j[(1, c)] - jv[c]).abs() < 1e-9);
            // left perturbation: P' -> exp(h e_c^) P'
            let mut xi = Vector6::zeros();
            xi[c] = 1e-6;
            let pp = se3_exp(&xi).transform(&pc);
            let fd = (reprojection(&k, &pp, &uv) - e) / 1e-6;
            assert!((fd.x - ju[c]).abs() < 1e-3 && (fd.y - jv[c]).abs() < 1e-3, "col {c}: {fd:?}");
        }
    }

    #[test]
    fn information_at_the_solution_is_the_solvers_own() {
        let (k, truth, pts, uv) = scene(200, 0.5, 0.0);
        let w: Vec<f64> = (0..200).map(|i| 1.0 / (1.0 + (i % 3) as f64)).collect();
        let r = refine(&k, &pts, &uv, &w, &truth, &PnpConfig { rounds: 1, ..PnpConfig::default() }).unwrap();
        let a = information(&k, &pts, &w, &r.pose).unwrap();
        assert!((a - r.information).norm() < 1e-4 * a.norm(), "{}", (a - r.information).norm() / a.norm());
        // the weights scale it, and bad input is an error, not a panic
        let half: Vec<f64> = w.iter().map(|v| 0.5 * v).collect();
        assert!((information(&k, &pts, &half, &r.pose).unwrap() - 0.5 * a).norm() < 1e-9 * a.norm());
        assert!(information(&k, &pts[..5], &[], &r.pose).is_err());
        assert!(information(&k, &pts, &[0.0; 200], &r.pose).is_err());
    }

    #[test]
    fn noise_free_is_exact_and_degenerate_is_reported() {
        let (k, truth, pts, uv) = scene(50, 0.0, 0.0);
        let seed = truth.left_update(&Vector6::new(0.02, 0.0, 0.0, 0.0, 0.01, 0.0));
        let r = refine(&k, &pts, &uv, &[], &seed, &PnpConfig::default()).unwrap();
        assert!((r.pose.t - truth.t).norm() < 1e-9);
        assert_eq!(r.status, PnpStatus::Converged);
        // two points only: the 6x6 system is rank 4
        let r2 = refine(&k, &pts[..6], &uv[..4], &[], &seed, &PnpConfig::default()).unwrap();
        assert_ne!(r2.status, PnpStatus::Converged);
        assert!(r2.pose.t.iter().all(|v| v.is_finite()));
        assert!(refine(&k, &pts[..6], &uv[..2], &[], &seed, &PnpConfig::default()).is_err());
    }
}
