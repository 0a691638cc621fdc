//! Windowed local bundle adjustment (ORB-SLAM2's LocalBundleAdjustment for RGB-D).
//!
//! Unknowns: the free keyframe poses T_cw (left perturbation, twist [rho, phi] as in eq. 6) and
//! the 3-D points. Each observation is a pixel (u, v) and, where the keyframe had depth, the
//! virtual right-image coordinate u_r = u - bf / z (ORB-SLAM2's RGB-D "stereo" observation), so
//! the residual is eq. (2) extended by one row. That row is the disparity d = u - u_r = bf / z,
//! not u_r itself: the depth was read at the pixel, so u_r's error is u's error plus the
//! depth's, and ORB-SLAM2's independent rows (u, v, u_r) count u's error twice and tie the
//! depth to it. (u, v, d) at one sigma each is that model with u_r's covariance
//! [[s2, s2], [s2, 2 s2]] against u made explicit (`tests`: the GTSAM peer solves exactly it).
//! Cost: sum of Huber rho(chi^2), chi^2 = w |e|^2, w = 1/sigma^2 of the ORB octave for u, v
//! and of the keyframe's own disparity sigma for d (the tracker measures it from the depth it
//! read at its tracked points; `local_ba.disparity_sigma_px`).
//!
//! Levenberg-Marquardt on the normal equations. The camera block H_cc is block-diagonal and the
//! point block H_pp is 3x3-block-diagonal, so the points are eliminated by the Schur complement
//! S = H_cc - H_cp H_pp^-1 H_pc; S (6 n_free square) is solved densely with faer's Cholesky and
//! the point steps follow by back-substitution. As ORB-SLAM2: a robust round, then the
//! observations whose chi-square exceeds the 95 % quantile are flagged outliers and a plain
//! least-squares round runs on the rest. The marginal covariance of the newest free pose is the
//! matching 6x6 block of S^-1 at the solution (the points marginalised, the fixed keyframes held).

use super::pnp::Intrinsics;
use super::se3::Pose;
use crate::error::{config_err, data_err, CoreResult};
use crate::rotation::skew;
use faer::linalg::solvers::DenseSolveCore;
use faer::prelude::*;
use nalgebra::{Matrix3, Matrix6, SMatrix, Vector3, Vector6};

type Matrix6x3 = SMatrix<f64, 6, 3>;
/// (pose steps 6 n_free, point steps; None where a point is held)
type StepVectors = (Vec<f64>, Vec<Option<Vector3<f64>>>);

/// smallest/largest eigenvalue of a point's information below which the point is held fixed
const POINT_CONDITION: f64 = 1e-6;

/// One observation of point `point` by keyframe `kf`: pixel (u, v) [px], u_r [px] or NaN when
/// the keyframe had no depth there (a monocular observation), weight 1/sigma^2 [px^-2] of the
/// pixel and `inv_sigma2_d` [px^-2] of the disparity row (the depth's own error: for a Kinect
/// a constant disparity sigma, sigma_z growing with z^2); `inv_sigma2_d` NaN: the pixel's.
#[derive(Clone, Copy, Debug)]
pub struct Observation {
    pub kf: usize,
    pub point: usize,
    pub u: f64,
    pub v: f64,
    pub ur: f64,
    pub inv_sigma2: f64,
    pub inv_sigma2_d: f64,
}

impl Observation {
    /// sqrt of the disparity row's weight relative to the pixel rows' (whitening factor)
    #[inline]
    fn disparity_scale(&self) -> f64 {
        if self.inv_sigma2_d.is_finite() {
            (self.inv_sigma2_d / self.inv_sigma2).sqrt()
        } else {
            1.0
        }
    }
}

#[derive(Clone, Copy, Debug)]
pub struct BaConfig {
    /// LM iterations of each round
    pub iterations: usize,
    /// 1: one robust round, no outlier removal (the form the GTSAM peer solves); 2: robust,
    /// flag outliers, then plain least squares on the inliers (ORB-SLAM2)
    pub rounds: usize,
    /// chi-square above which an observation is an outlier: 5.991 (2 dof) and 7.815 (3 dof),
    /// the 95 % quantiles ORB-SLAM2 uses; their square roots are the Huber thresholds
    pub chi2_mono: f64,
    pub chi2_stereo: f64,
    /// focal length times the virtual baseline [px m] of the u_r coordinate
    pub bf: f64,
    /// stop when the relative decrease of the cost falls below this
    pub cost_tolerance: f64,
    /// solve the full normal equations densely instead of by the Schur complement (the
    /// benchmark's peer; O((6K + 3P)^3))
    pub dense: bool,
}

impl Default for BaConfig {
    fn default() -> Self {
        BaConfig { iterations: 5, rounds: 2, chi2_mono: 5.991, chi2_stereo: 7.815, bf: 40.0, cost_tolerance: 1e-6, dense: false }
    }
}

impl BaConfig {
    pub fn checked(bf: f64, iterations: usize, rounds: usize, chi2_mono: f64, chi2_stereo: f64, dense: bool) -> CoreResult<BaConfig> {
        if !(bf.is_finite() && bf > 0.0) {
            return config_err(format!("bundle adjustment: bf must be > 0 px m, got {bf}"));
        }
        if !(chi2_mono > 0.0 && chi2_stereo > 0.0) {
            return config_err("bundle adjustment: chi-square thresholds must be > 0");
        }
        if iterations == 0 || !(1..=2).contains(&rounds) {
            return config_err(format!("bundle adjustment: iterations must be >= 1 and rounds 1 or 2, got {iterations} and {rounds}"));
        }
        Ok(BaConfig { iterations, rounds, chi2_mono, chi2_stereo, bf, dense, ..Default::default() })
    }
}

#[derive(Clone, Debug)]
pub struct BaResult {
    pub poses: Vec<Pose>,
    pub points: Vec<Vector3<f64>>,
    /// per observation: kept (true) or flagged an outlier / behind the camera
    pub inliers: Vec<bool>,
    /// robust cost at the start and at the end of the first round (same factors, same kernel)
    pub initial_cost: f64,
    pub robust_cost: f64,
    /// plain chi-square sum over the inliers at the solution, and its degrees of freedom
    pub final_chi2: f64,
    pub dof: usize,
    pub iterations: usize,
    /// marginal covariance of the newest free pose (tangent space, [rho, phi]) in units of the
    /// observation weights; None when no pose is free or S is singular
    pub covariance: Option<Matrix6<f64>>,
}

struct Linearized {
    /// per free pose: H_cc block and gradient
    hcc: Vec<Matrix6<f64>>,
    bc: Vec<Vector6<f64>>,
    /// per point: H_pp block and gradient
    hpp: Vec<Matrix3<f64>>,
    bp: Vec<Vector3<f64>>,
    /// per observation: H_cp block (zero when the pose is fixed)
    hcp: Vec<Matrix6x3>,
}

/// Residual z - h(x) of one observation at camera-frame point `pc`, its rows (2 or 3: u, v and
/// the disparity u - u_r = bf / z, scaled by the observation's `disparity_scale` so that one
/// weight, the pixel's, whitens all rows), and dh/dpc.
#[inline]
fn residual(k: &Intrinsics, bf: f64, o: &Observation, pc: &Vector3<f64>) -> ([f64; 3], [[f64; 3]; 3], usize) {
    let iz = 1.0 / pc.z;
    let iz2 = iz * iz;
    let u = k.fx * pc.x * iz + k.cx;
    let v = k.fy * pc.y * iz + k.cy;
    let du = [k.fx * iz, 0.0, -k.fx * pc.x * iz2];
    let dv = [0.0, k.fy * iz, -k.fy * pc.y * iz2];
    if o.ur.is_finite() {
        let s = o.disparity_scale();
        let dd = [0.0, 0.0, -s * bf * iz2];
        ([o.u - u, o.v - v, s * ((o.u - o.ur) - bf * iz)], [du, dv, dd], 3)
    } else {
        ([o.u - u, o.v - v, 0.0], [du, dv, [0.0; 3]], 2)
    }
}

#[inline]
fn huber(chi2: f64, delta2: f64) -> (f64, f64) {
    // (cost, IRLS weight factor)
    if chi2 <= delta2 {
        (chi2, 1.0)
    } else {
        let s = chi2.sqrt();
        let d = delta2.sqrt();
        (2.0 * d * s - delta2, d / s)
    }
}

struct Problem<'a> {
    k: Intrinsics,
    cfg: BaConfig,
    obs: &'a [Observation],
    /// pose index -> position among the free poses
    free_index: Vec<Option<usize>>,
    n_free: usize,
    /// CSR of observations by point
    by_point_start: Vec<usize>,
    by_point: Vec<usize>,
}

impl Problem<'_> {
    fn chi2_threshold(&self, o: &Observation) -> f64 {
        if o.ur.is_finite() {
            self.cfg.chi2_stereo
        } else {
            self.cfg.chi2_mono
        }
    }

    /// Robust (or plain) cost of the active observations.
    fn cost(&self, poses: &[Pose], points: &[Vector3<f64>], active: &[bool], robust: bool) -> f64 {
        let mut c = 0.0;
        for (o, _) in self.obs.iter().zip(active).filter(|(_, &a)| a) {
            let pc = poses[o.kf].transform(&points[o.point]);
            if pc.z <= 1e-6 {
                c += 1e6; // a step that puts a point behind a camera is never better
                continue;
            }
            let (e, _, m) = residual(&self.k, self.cfg.bf, o, &pc);
            let chi2 = o.inv_sigma2 * e[..m].iter().map(|x| x * x).sum::<f64>();
            c += if robust { huber(chi2, self.chi2_threshold(o)).0 } else { chi2 };
        }
        c
    }

    fn linearize(&self, poses: &[Pose], points: &[Vector3<f64>], active: &[bool], robust: bool) -> Linearized {
        let np = points.len();
        let mut lin = Linearized {
            hcc: vec![Matrix6::zeros(); self.n_free],
            bc: vec![Vector6::zeros(); self.n_free],
            hpp: vec![Matrix3::zeros(); np],
            bp: vec![Vector3::zeros(); np],
            hcp: vec![Matrix6x3::zeros(); self.obs.len()],
        };
        for (idx, o) in self.obs.iter().enumerate() {
            if !active[idx] {
                continue;
            }
            let pose = &poses[o.kf];
            let pc = pose.transform(&points[o.point]);
            if pc.z <= 1e-6 {
                continue;
            }
            let (e, dh, m) = residual(&self.k, self.cfg.bf, o, &pc);
            let chi2 = o.inv_sigma2 * e[..m].iter().map(|x| x * x).sum::<f64>();
            let w = if robust { o.inv_sigma2 * huber(chi2, self.chi2_threshold(o)).1 } else { o.inv_sigma2 };
            // dpc/dxi = [I, -pc^] (eq. 6), dpc/dp = R
            let neg_skew = -skew(&pc);
            let mut jc = [[0.0f64; 6]; 3];
            let mut jp = [[0.0f64; 3]; 3];
            for r in 0..m {
                for c in 0..3 {
                    jc[r][c] = dh[r][c];
                    let mut s = 0.0;
                    let mut q = 0.0;
                    for l in 0..3 {
                        s += dh[r][l] * neg_skew[(l, c)];
                        q += dh[r][l] * pose.r[(l, c)];
                    }
                    jc[r][3 + c] = s;
                    jp[r][c] = q;
                }
            }
            let fi = self.free_index[o.kf];
            let (hpp, bp) = (&mut lin.hpp[o.point], &mut lin.bp[o.point]);
            for r in 0..m {
                for a in 0..3 {
                    bp[a] += w * jp[r][a] * e[r];
                    for b in 0..3 {
                        hpp[(a, b)] += w * jp[r][a] * jp[r][b];
                    }
                }
            }
            if let Some(f) = fi {
                let (hcc, bc, hcp) = (&mut lin.hcc[f], &mut lin.bc[f], &mut lin.hcp[idx]);
                for r in 0..m {
                    for a in 0..6 {
                        let wa = w * jc[r][a];
                        bc[a] += wa * e[r];
                        for b in 0..6 {
                            hcc[(a, b)] += wa * jc[r][b];
                        }
                        for b in 0..3 {
                            hcp[(a, b)] += wa * jp[r][b];
                        }
                    }
                }
            }
        }
        lin
    }

    /// The reduced camera system S, rhs with the points eliminated (damping `lambda` added to
    /// every diagonal first), and the damped inverse point blocks.
    /// One LM step by the Schur complement: (pose steps, point steps; None = point held).
    fn step_schur(&self, lin: &Linearized, active: &[bool], lambda: f64) -> Option<StepVectors> {
        let (s, rhs, hinv) = self.reduce(lin, active, lambda);
        let dc = if self.n_free > 0 {
            let llt = s.llt(faer::Side::Lower).ok()?;
            let x = llt.solve(Mat::<f64>::from_fn(rhs.len(), 1, |i, _| rhs[i]));
            (0..rhs.len()).map(|i| x[(i, 0)]).collect::<Vec<f64>>()
        } else {
            vec![]
        };
        let dp = hinv
            .iter()
            .enumerate()
            .map(|(j, inv)| {
                let inv = (*inv)?;
                let mut b = lin.bp[j];
                for &oi in &self.by_point[self.by_point_start[j]..self.by_point_start[j + 1]] {
                    if active[oi] {
                        if let Some(f) = self.free_index[self.obs[oi].kf] {
                            b -= lin.hcp[oi].transpose() * Vector6::from_column_slice(&dc[6 * f..6 * f + 6]);
                        }
                    }
                }
                Some(inv * b)
            })
            .collect();
        Some((dc, dp))
    }

    /// The same step from the full (poses + points) normal equations solved densely: the peer
    /// the Schur complement is measured against (same points held, same damping).
    fn step_dense(&self, lin: &Linearized, active: &[bool], lambda: f64) -> Option<StepVectors> {
        let hinv = self.held_points(lin, lambda);
        let mut col = vec![None; lin.hpp.len()];
        let mut n = 6 * self.n_free;
        for (j, h) in hinv.iter().enumerate() {
            if h.is_some() {
                col[j] = Some(n);
                n += 3;
            }
        }
        let mut h = Mat::<f64>::zeros(n, n);
        let mut g = Mat::<f64>::zeros(n, 1);
        for f in 0..self.n_free {
            for a in 0..6 {
                for b in 0..6 {
                    h[(6 * f + a, 6 * f + b)] = lin.hcc[f][(a, b)];
                }
                h[(6 * f + a, 6 * f + a)] += lambda;
                g[(6 * f + a, 0)] = lin.bc[f][a];
            }
        }
        for (j, c) in col.iter().enumerate() {
            let Some(c) = *c else { continue };
            for a in 0..3 {
                for b in 0..3 {
                    h[(c + a, c + b)] = lin.hpp[j][(a, b)];
                }
                h[(c + a, c + a)] += lambda;
                g[(c + a, 0)] = lin.bp[j][a];
            }
        }
        for (oi, o) in self.obs.iter().enumerate() {
            let (Some(f), Some(c)) = (self.free_index[o.kf], col[o.point]) else { continue };
            if !active[oi] {
                continue;
            }
            for a in 0..6 {
                for b in 0..3 {
                    h[(6 * f + a, c + b)] += lin.hcp[oi][(a, b)];
                    h[(c + b, 6 * f + a)] += lin.hcp[oi][(a, b)];
                }
            }
        }
        let x = h.llt(faer::Side::Lower).ok()?.solve(g);
        let dc = (0..6 * self.n_free).map(|i| x[(i, 0)]).collect();
        let dp = col.iter().map(|c| c.map(|c| Vector3::new(x[(c, 0)], x[(c + 1, 0)], x[(c + 2, 0)]))).collect();
        Some((dc, dp))
    }

    /// Which points are eliminated (the condition test of `reduce`), without the Schur work.
    fn held_points(&self, lin: &Linearized, lambda: f64) -> Vec<Option<Matrix3<f64>>> {
        lin.hpp.iter().map(|h| Self::point_inverse(h, lambda)).collect()
    }

    /// The damped inverse of a point block, or None when the point is held (see `reduce`).
    fn point_inverse(hpp: &Matrix3<f64>, lambda: f64) -> Option<Matrix3<f64>> {
        // a point its observations do not fix in 3-D (one monocular ray, or rays from
        // nearly the same centre) is held where it is: along the ray it has no information,
        // and a damped step there is noise
        let eig = hpp.symmetric_eigenvalues();
        let (lo, hi) = (eig.min(), eig.max());
        if !(hi > 0.0 && lo > POINT_CONDITION * hi) {
            return None;
        }
        (hpp + Matrix3::identity() * lambda).try_inverse()
    }

    fn reduce(&self, lin: &Linearized, active: &[bool], lambda: f64) -> (Mat<f64>, Vec<f64>, Vec<Option<Matrix3<f64>>>) {
        let n = 6 * self.n_free;
        let mut s = Mat::<f64>::zeros(n, n);
        let mut rhs = vec![0.0; n];
        for f in 0..self.n_free {
            for a in 0..6 {
                for b in 0..6 {
                    s[(6 * f + a, 6 * f + b)] = lin.hcc[f][(a, b)];
                }
                s[(6 * f + a, 6 * f + a)] += lambda;
                rhs[6 * f + a] = lin.bc[f][a];
            }
        }
        let mut hinv = vec![None; lin.hpp.len()];
        for (j, slot) in hinv.iter_mut().enumerate() {
            let Some(inv) = Self::point_inverse(&lin.hpp[j], lambda) else { continue };
            *slot = Some(inv);
            let obs = &self.by_point[self.by_point_start[j]..self.by_point_start[j + 1]];
            // Y_i = H_ip H_pp^-1 for each free observer i of point j
            let ys: Vec<(usize, Matrix6x3, Matrix6x3)> = obs
                .iter()
                .filter(|&&oi| active[oi])
                .filter_map(|&oi| self.free_index[self.obs[oi].kf].map(|f| (f, lin.hcp[oi] * inv, lin.hcp[oi])))
                .collect();
            for (yi, (fi, y, _)) in ys.iter().enumerate() {
                let yb = y * lin.bp[j];
                for a in 0..6 {
                    rhs[6 * fi + a] -= yb[a];
                }
                for (fk, _, hk) in ys.iter().skip(yi) {
                    let blk = y * hk.transpose();
                    for a in 0..6 {
                        for b in 0..6 {
                            s[(6 * fi + a, 6 * fk + b)] -= blk[(a, b)];
                            if fi != fk {
                                s[(6 * fk + b, 6 * fi + a)] -= blk[(a, b)];
                            }
                        }
                    }
                }
            }
        }
        (s, rhs, hinv)
    }
}

/// Runs the window. `poses` T_cw, `fixed` flags (same length), `points` world [m], `obs`.
pub fn solve(k: &Intrinsics, poses: &[Pose], fixed: &[bool], points: &[Vector3<f64>], obs: &[Observation], cfg: &BaConfig) -> CoreResult<BaResult> {
    if fixed.len() != poses.len() {
        return data_err(format!("bundle adjustment: {} poses but {} fixed flags", poses.len(), fixed.len()));
    }
    for (i, o) in obs.iter().enumerate() {
        if o.kf >= poses.len() || o.point >= points.len() {
            return data_err(format!("bundle adjustment: observation {i} refers to keyframe {} / point {} of {} / {}", o.kf, o.point, poses.len(), points.len()));
        }
        if !(o.u.is_finite() && o.v.is_finite() && o.inv_sigma2.is_finite() && o.inv_sigma2 > 0.0) {
            return data_err(format!("bundle adjustment: observation {i} is not finite or has weight <= 0"));
        }
        if !(o.inv_sigma2_d.is_nan() || (o.inv_sigma2_d.is_finite() && o.inv_sigma2_d > 0.0)) {
            return data_err(format!("bundle adjustment: observation {i} has a disparity weight that is not > 0 (NaN: the pixel's)"));
        }
    }
    if points.iter().any(|p| !p.iter().all(|v| v.is_finite())) {
        return data_err("bundle adjustment: points must be finite");
    }
    let mut free_index = vec![None; poses.len()];
    let mut n_free = 0;
    for (i, &f) in fixed.iter().enumerate() {
        if !f {
            free_index[i] = Some(n_free);
            n_free += 1;
        }
    }
    let mut counts = vec![0usize; points.len() + 1];
    for o in obs {
        counts[o.point + 1] += 1;
    }
    for j in 0..points.len() {
        counts[j + 1] += counts[j];
    }
    let mut by_point = vec![0usize; obs.len()];
    let mut fill = counts.clone();
    for (i, o) in obs.iter().enumerate() {
        by_point[fill[o.point]] = i;
        fill[o.point] += 1;
    }
    let prob = Problem { k: *k, cfg: *cfg, obs, free_index, n_free, by_point_start: counts, by_point };

    let mut poses = poses.to_vec();
    let mut points = points.to_vec();
    let mut active = vec![true; obs.len()];
    for (i, o) in obs.iter().enumerate() {
        active[i] = poses[o.kf].transform(&points[o.point]).z > 1e-6;
    }
    let initial_cost = prob.cost(&poses, &points, &active, true);
    let mut robust_cost = initial_cost;
    let mut iterations = 0;
    let rounds = cfg.rounds.max(1);
    for round in 0..rounds {
        let robust = round + 1 < rounds || rounds == 1;
        let mut cost = prob.cost(&poses, &points, &active, robust);
        let mut lambda = -1.0;
        for _ in 0..cfg.iterations.max(1) {
            let lin = prob.linearize(&poses, &points, &active, robust);
            if lambda < 0.0 {
                let mut m: f64 = 0.0;
                lin.hcc.iter().for_each(|h| (0..6).for_each(|a| m = m.max(h[(a, a)])));
                lin.hpp.iter().for_each(|h| (0..3).for_each(|a| m = m.max(h[(a, a)])));
                lambda = 1e-5 * m.max(1e-9);
            }
            iterations += 1;
            let mut accepted = false;
            for _ in 0..8 {
                let Some((dc, dp)) = (if cfg.dense { prob.step_dense(&lin, &active, lambda) } else { prob.step_schur(&lin, &active, lambda) }) else {
                    lambda *= 10.0;
                    continue;
                };
                let mut new_poses = poses.clone();
                for (i, p) in new_poses.iter_mut().enumerate() {
                    if let Some(f) = prob.free_index[i] {
                        let xi = Vector6::from_column_slice(&dc[6 * f..6 * f + 6]);
                        *p = p.left_update(&xi);
                    }
                }
                let mut new_points = points.clone();
                for (p, d) in new_points.iter_mut().zip(&dp) {
                    if let Some(d) = d {
                        *p += d;
                    }
                }
                let new_cost = prob.cost(&new_poses, &new_points, &active, robust);
                if new_cost < cost {
                    let rel = (cost - new_cost) / cost.max(1e-300);
                    poses = new_poses;
                    points = new_points;
                    cost = new_cost;
                    lambda = (lambda / 3.0).max(1e-12);
                    accepted = true;
                    if rel < cfg.cost_tolerance {
                        accepted = false; // converged: no further iteration helps
                    }
                    break;
                }
                lambda *= 4.0;
            }
            if !accepted {
                break;
            }
        }
        if round == 0 {
            robust_cost = cost;
        }
        if rounds > 1 {
            // ORB-SLAM2: flag outliers and points behind a camera after each round
            for (i, o) in obs.iter().enumerate() {
                let pc = poses[o.kf].transform(&points[o.point]);
                if pc.z <= 1e-6 {
                    active[i] = false;
                    continue;
                }
                let (e, _, m) = residual(k, cfg.bf, o, &pc);
                let chi2 = o.inv_sigma2 * e[..m].iter().map(|x| x * x).sum::<f64>();
                active[i] = chi2 <= prob.chi2_threshold(o);
            }
        }
    }
    let final_chi2 = prob.cost(&poses, &points, &active, false);
    let rows: usize = obs.iter().zip(&active).filter(|(_, &a)| a).map(|(o, _)| if o.ur.is_finite() { 3 } else { 2 }).sum();
    let dof = rows.saturating_sub(6 * n_free + 3 * points.len());
    let covariance = if n_free > 0 {
        let lin = prob.linearize(&poses, &points, &active, false);
        let (s, _, _) = prob.reduce(&lin, &active, 0.0);
        s.llt(faer::Side::Lower).ok().map(|llt| {
            let inv = llt.inverse();
            let o = 6 * (n_free - 1);
            Matrix6::from_fn(|a, b| inv[(o + a, o + b)])
        })
    } else {
        None
    };
    Ok(BaResult { poses, points, inliers: active, initial_cost, robust_cost, final_chi2, dof, iterations, covariance })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::se3::se3_exp;

    /// A synthetic window: `n_kf` cameras on a line looking at a wall of points.
    fn window(n_kf: usize, noise: f64, seed: u64) -> (Intrinsics, Vec<Pose>, Vec<Vector3<f64>>, Vec<Observation>) {
        let k = Intrinsics { fx: 500.0, fy: 500.0, cx: 320.0, cy: 240.0 };
        let mut state = seed;
        let mut rnd = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let poses: Vec<Pose> = (0..n_kf).map(|i| se3_exp(&Vector6::new(-0.1 * i as f64, 0.0, 0.0, 0.0, 0.02 * i as f64, 0.0))).collect();
        let points: Vec<Vector3<f64>> = (0..200).map(|_| Vector3::new(4.0 * rnd(), 3.0 * rnd(), 3.0 + 2.0 * rnd())).collect();
        let mut obs = vec![];
        for (i, p) in poses.iter().enumerate() {
            for (j, x) in points.iter().enumerate() {
                let pc = p.transform(x);
                let u = k.fx * pc.x / pc.z + k.cx + noise * rnd();
                let v = k.fy * pc.y / pc.z + k.cy + noise * rnd();
                let ur = if j % 3 == 0 { f64::NAN } else { u - 40.0 / pc.z + noise * rnd() };
                obs.push(Observation { kf: i, point: j, u, v, ur, inv_sigma2: 1.0, inv_sigma2_d: f64::NAN });
            }
        }
        (k, poses, points, obs)
    }

    #[test]
    fn recovers_perturbed_poses_and_points() {
        let (k, truth, pts, obs) = window(6, 0.0, 1);
        let mut fixed = vec![false; 6];
        fixed[0] = true;
        fixed[1] = true;
        let mut init: Vec<Pose> = truth.clone();
        for p in init.iter_mut().skip(2) {
            *p = p.left_update(&Vector6::new(0.02, -0.01, 0.03, 0.004, -0.003, 0.002));
        }
        let init_pts: Vec<Vector3<f64>> = pts.iter().enumerate().map(|(j, p)| p + Vector3::new(0.01, -0.02, 0.03) * ((j % 5) as f64 - 2.0)).collect();
        let cfg = BaConfig { iterations: 20, ..Default::default() };
        let r = solve(&k, &init, &fixed, &init_pts, &obs, &cfg).unwrap();
        for (a, b) in r.poses.iter().zip(&truth) {
            assert!((a.t - b.t).norm() < 1e-6, "{:?} vs {:?}", a.t, b.t);
        }
        assert!(r.final_chi2 < 1e-8 && r.initial_cost > 1e3);
        assert!(r.inliers.iter().all(|&x| x));
        assert!(r.covariance.is_some());
    }

    #[test]
    fn flags_gross_outliers_and_keeps_the_rest() {
        let (k, truth, pts, mut obs) = window(5, 1.0, 2);
        for o in obs.iter_mut().step_by(37) {
            o.u += 60.0;
        }
        let fixed = [true, false, false, false, false];
        let r = solve(&k, &truth, &fixed, &pts, &obs, &BaConfig::default()).unwrap();
        for (i, &inl) in r.inliers.iter().enumerate() {
            if i % 37 == 0 {
                assert!(!inl, "outlier {i} kept");
            }
        }
        let kept = r.inliers.iter().filter(|&&x| x).count();
        assert!(kept as f64 > 0.9 * obs.len() as f64);
        for (a, b) in r.poses.iter().zip(&truth) {
            assert!((a.t - b.t).norm() < 5e-3);
        }
    }

    #[test]
    fn covariance_matches_the_dense_inverse_of_the_full_normal_matrix() {
        let (k, truth, pts, obs) = window(4, 0.5, 3);
        let fixed = [true, false, false, false];
        let cfg = BaConfig { rounds: 1, ..Default::default() };
        let r = solve(&k, &truth, &fixed, &pts, &obs, &cfg).unwrap();
        // the full (poses + points) normal matrix, inverted densely: its last pose block
        let active = vec![true; obs.len()];
        let free_index = vec![None, Some(0), Some(1), Some(2)];
        let counts: Vec<usize> = (0..=pts.len()).map(|j| j * 4).collect();
        let by_point: Vec<usize> = {
            let mut v = vec![];
            for j in 0..pts.len() {
                for i in 0..4 {
                    v.push(i * pts.len() + j);
                }
            }
            v
        };
        let prob = Problem { k, cfg, obs: &obs, free_index, n_free: 3, by_point_start: counts, by_point };
        let lin = prob.linearize(&r.poses, &r.points, &active, false);
        let n = 18 + 3 * pts.len();
        let mut h = Mat::<f64>::zeros(n, n);
        for f in 0..3 {
            for a in 0..6 {
                for b in 0..6 {
                    h[(6 * f + a, 6 * f + b)] = lin.hcc[f][(a, b)];
                }
            }
        }
        for j in 0..pts.len() {
            for a in 0..3 {
                for b in 0..3 {
                    h[(18 + 3 * j + a, 18 + 3 * j + b)] = lin.hpp[j][(a, b)];
                }
            }
        }
        for (oi, o) in obs.iter().enumerate() {
            if let Some(f) = prob.free_index[o.kf] {
                for a in 0..6 {
                    for b in 0..3 {
                        h[(6 * f + a, 18 + 3 * o.point + b)] = lin.hcp[oi][(a, b)];
                        h[(18 + 3 * o.point + b, 6 * f + a)] = lin.hcp[oi][(a, b)];
                    }
                }
            }
        }
        let inv = h.llt(faer::Side::Lower).unwrap().inverse();
        let c = r.covariance.unwrap();
        for a in 0..6 {
            for b in 0..6 {
                let d = inv[(12 + a, 12 + b)];
                assert!((c[(a, b)] - d).abs() <= 1e-6 * d.abs().max(1e-9), "{a},{b}: {} vs {d}", c[(a, b)]);
            }
        }
    }

    #[test]
    fn the_dense_peer_takes_the_same_steps() {
        let (k, truth, pts, obs) = window(4, 0.7, 5);
        let mut init = truth.clone();
        for p in init.iter_mut().skip(1) {
            *p = p.left_update(&Vector6::new(0.01, 0.0, -0.01, 0.002, 0.0, 0.001));
        }
        let fixed = [true, false, false, false];
        let cfg = BaConfig { rounds: 1, iterations: 4, ..Default::default() };
        let a = solve(&k, &init, &fixed, &pts, &obs, &cfg).unwrap();
        let b = solve(&k, &init, &fixed, &pts, &obs, &BaConfig { dense: true, ..cfg }).unwrap();
        assert_eq!(a.iterations, b.iterations);
        assert!((a.robust_cost - b.robust_cost).abs() <= 1e-7 * a.robust_cost.max(1.0));
        for (p, q) in a.poses.iter().zip(&b.poses) {
            assert!((p.t - q.t).norm() < 1e-9);
        }
    }

    /// One point seen by two cameras of `window`: camera 0 monocular and exact, camera 1 with
    /// its pixel `du` px off in u and the depth there read as `depth_factor` times the true one.
    fn two_views(seed: u64, du: f64, depth_factor: f64) -> (Intrinsics, Vec<Pose>, Vector3<f64>, Vec<Observation>) {
        let (k, poses, _, _) = window(2, 0.0, seed);
        let x = Vector3::new(0.3, -0.2, 3.0);
        let obs = poses
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let pc = p.transform(&x);
                let u = k.fx * pc.x / pc.z + k.cx + if i == 1 { du } else { 0.0 };
                let ur = if i == 1 { u - 40.0 / (depth_factor * pc.z) } else { f64::NAN };
                Observation { kf: i, point: 0, u, v: k.fy * pc.y / pc.z + k.cy, ur, inv_sigma2: 1.0, inv_sigma2_d: f64::NAN }
            })
            .collect();
        (k, poses, x, obs)
    }

    #[test]
    fn a_stereo_observation_counts_its_pixel_once() {
        // one point seen by two held cameras: camera 0 monocular and exact, camera 1 with its
        // pixel 3 px off in u and the depth read there exact (u_r carries the same 3 px). The
        // two u rows weigh alike, so their residuals are equal (measured 0.84 / 0.84 px); with
        // u_r as its own row beside u, camera 1's pixel counted twice (0.39 / 0.88 px)
        let (k, poses, x, obs) = two_views(6, 3.0, 1.0);
        let cfg = BaConfig { iterations: 30, rounds: 1, ..Default::default() };
        let r = solve(&k, &poses, &[true, true], &[x], &obs, &cfg).unwrap();
        let e: Vec<f64> = obs.iter().map(|o| residual(&k, 40.0, o, &poses[o.kf].transform(&r.points[0])).0[0]).collect();
        assert!((e[0].abs() - e[1].abs()).abs() < 0.05 * e[1].abs(), "u residuals {e:?}");
    }

    #[test]
    fn a_disparity_row_weighs_by_its_own_sigma() {
        // one point seen by two held cameras, exact pixels, camera 1's depth read 10 % long:
        // at the pixel's sigma the depth pulls the point off the rays' intersection (measured
        // 0.16 m off); at a 100 px disparity sigma the rays place it (0.04 mm)
        let (k, poses, x, mut obs) = two_views(7, 0.0, 1.1);
        let start = [x + Vector3::new(0.0, 0.0, 0.3)];
        let cfg = BaConfig { iterations: 50, rounds: 1, ..Default::default() };
        let tight = solve(&k, &poses, &[true, true], &start, &obs, &cfg).unwrap();
        obs[1].inv_sigma2_d = 1e-4;
        let loose = solve(&k, &poses, &[true, true], &start, &obs, &cfg).unwrap();
        let (et, el) = ((tight.points[0] - x).norm(), (loose.points[0] - x).norm());
        assert!(et > 0.05 && el < 1e-3, "pixel sigma {et} m, 100 px {el} m");
        obs[1].inv_sigma2_d = -1.0;
        assert!(solve(&k, &poses, &[true, true], &start, &obs, &cfg).is_err());
    }

    #[test]
    fn bad_indices_are_errors() {
        let (k, truth, pts, mut obs) = window(2, 0.0, 4);
        obs[3].point = 10_000;
        assert!(solve(&k, &truth, &[true, false], &pts, &obs, &BaConfig::default()).is_err());
    }
}
