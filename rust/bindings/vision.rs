//! Bindings of `vision`: Gauss-Newton PnP on SE(3) (paper eq. 1-6), one frame or many; a frame's
//! rolling-shutter rotation beside its pose; guided matching; windowed bundle adjustment.

use super::convert::{flat, guarded, rows, to_2d, to_py, DataError};
use crate::vision::ba::{self, BaConfig, Observation};
use crate::vision::matching;
use crate::vision::pnp::{self, Intrinsics, PnpConfig, PnpStatus};
use crate::vision::rolling_shutter;
use crate::vision::se3::Pose;
use nalgebra::{Matrix3, Vector3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;

fn pose_from_4x4(name: &str, m: &[f64]) -> PyResult<Pose> {
    if m.len() != 16 || !m.iter().all(|v| v.is_finite()) {
        return Err(DataError::new_err(format!("{name}: expected a finite 4x4 matrix")));
    }
    Ok(Pose { r: Matrix3::from_row_slice(&[m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]]), t: Vector3::new(m[3], m[7], m[11]) })
}

fn pose_to_4x4(p: &Pose, out: &mut Vec<f64>) {
    for i in 0..3 {
        out.extend_from_slice(&[p.r[(i, 0)], p.r[(i, 1)], p.r[(i, 2)], p.t[i]]);
    }
    out.extend_from_slice(&[0.0, 0.0, 0.0, 1.0]);
}

/// (points, pixels, weights, intrinsics) checked and flat.
type PnpInputs<'a> = (&'a [f64], &'a [f64], &'a [f64], Intrinsics);

fn inputs<'a>(points: &'a PyReadonlyArray2<'a, f64>, pixels: &'a PyReadonlyArray2<'a, f64>, weights: &'a Option<PyReadonlyArray1<'a, f64>>, k: &[f64]) -> PyResult<PnpInputs<'a>> {
    let pts = rows("points", points, 3)?;
    let uv = rows("pixels", pixels, 2)?;
    let w = weight_slice(weights)?;
    pnp::check_inputs(pts, uv, w).map_err(to_py)?;
    Ok((pts, uv, w, Intrinsics::from_slice(k).map_err(to_py)?))
}

/// The per-point weights as a slice (empty: none given, all 1).
fn weight_slice<'a>(weights: &'a Option<PyReadonlyArray1<'a, f64>>) -> PyResult<&'a [f64]> {
    match weights {
        Some(w) => w.as_slice().map_err(|_| DataError::new_err("weights: array must be contiguous")),
        None => Ok(&[]),
    }
}

/// One frame's refined pose: pose (4,4) T_cw, inlier flags, counts, rms [px], status (index
/// into `PNP_STATUS`), and the 6x6 information matrix of the pose (rotation last).
#[pyclass(module = "givnav._core", frozen, get_all)]
pub struct PnpOutput {
    pose: Py<PyArray2<f64>>,
    inliers: Py<PyArray1<bool>>,
    n_inliers: usize,
    iterations: usize,
    rms_px: f64,
    status: u8,
    information: Py<PyArray2<f64>>,
}

/// Gauss-Newton PnP on SE(3) (paper eq. 1-6) for one frame. points (N,3) world [m],
/// pixels (N,2) undistorted [px], k [fx, fy, cx, cy], pose (4,4) initial T_cw.
#[pyfunction]
#[pyo3(signature = (points, pixels, k, pose, weights=None, max_iterations=10, rounds=3, chi2_outlier=9.21, huber_delta=None, min_inliers=6, step_tolerance=1e-5))]
#[allow(clippy::too_many_arguments)]
fn pnp_refine<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    pixels: PyReadonlyArray2<'py, f64>,
    k: Vec<f64>,
    pose: PyReadonlyArray2<'py, f64>,
    weights: Option<PyReadonlyArray1<'py, f64>>,
    max_iterations: usize,
    rounds: usize,
    chi2_outlier: f64,
    huber_delta: Option<f64>,
    min_inliers: usize,
    step_tolerance: f64,
) -> PyResult<PnpOutput> {
    let (pts, uv, w, kk) = inputs(&points, &pixels, &weights, &k)?;
    let cfg = PnpConfig::checked(max_iterations, rounds, chi2_outlier, huber_delta, min_inliers, step_tolerance).map_err(to_py)?;
    let init = pose_from_4x4("pose", pose.as_slice().map_err(|_| DataError::new_err("pose: array must be C-contiguous"))?)?;
    let r = guarded(py, "pnp_refine", || pnp::refine(&kk, pts, uv, w, &init, &cfg))?;
    let mut m = Vec::with_capacity(16);
    pose_to_4x4(&r.pose, &mut m);
    Ok(PnpOutput {
        pose: to_2d(py, m, 4).unbind(),
        inliers: PyArray1::from_vec(py, r.inliers).unbind(),
        n_inliers: r.n_inliers,
        iterations: r.iterations,
        rms_px: r.rms_px,
        status: r.status as u8,
        information: to_2d(py, r.information.transpose().as_slice().to_vec(), 6).unbind(),
    })
}

/// The 6x6 information J^T W J (rotation last) of pose (4,4) T_cw from world points (N,3) [m]
/// with weights (N,) 1/sigma^2 [px^-2] (None: all 1): the PnP's normal equations at that pose
/// under other weights than it solved with.
#[pyfunction]
#[pyo3(signature = (points, k, pose, weights=None))]
fn pnp_information<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    k: Vec<f64>,
    pose: PyReadonlyArray2<'py, f64>,
    weights: Option<PyReadonlyArray1<'py, f64>>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let pts = rows("points", &points, 3)?;
    let w = weight_slice(&weights)?;
    let kk = Intrinsics::from_slice(&k).map_err(to_py)?;
    let p = pose_from_4x4("pose", pose.as_slice().map_err(|_| DataError::new_err("pose: array must be C-contiguous"))?)?;
    let a = guarded(py, "pnp_information", || pnp::information(&kk, pts, w, &p))?;
    Ok(to_2d(py, a.transpose().as_slice().to_vec(), 6))
}

/// Many frames' refined poses: poses (F,4,4), inlier flags of all points, per frame counts,
/// status, rms and iterations.
#[pyclass(module = "givnav._core", frozen, get_all)]
pub struct PnpBatchOutput {
    poses: Py<PyArray3<f64>>,
    inliers: Py<PyArray1<bool>>,
    n_inliers: Py<PyArray1<i64>>,
    status: Py<PyArray1<u8>>,
    rms_px: Py<PyArray1<f64>>,
    iterations: Py<PyArray1<i64>>,
}

/// Refines many frames in one call across cores (GIL released). Frame f owns rows
/// offsets[f]..offsets[f+1] of points/pixels/weights; poses (F,4,4) are the seeds.
#[pyfunction]
#[pyo3(signature = (points, pixels, offsets, k, poses, weights=None, max_iterations=10, rounds=3, chi2_outlier=9.21, huber_delta=None, min_inliers=6, step_tolerance=1e-5, threads=None))]
#[allow(clippy::too_many_arguments)]
fn pnp_refine_batch<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    pixels: PyReadonlyArray2<'py, f64>,
    offsets: Vec<usize>,
    k: Vec<f64>,
    poses: PyReadonlyArray3<'py, f64>,
    weights: Option<PyReadonlyArray1<'py, f64>>,
    max_iterations: usize,
    rounds: usize,
    chi2_outlier: f64,
    huber_delta: Option<f64>,
    min_inliers: usize,
    step_tolerance: f64,
    threads: Option<usize>,
) -> PyResult<PnpBatchOutput> {
    let (pts, uv, w, kk) = inputs(&points, &pixels, &weights, &k)?;
    let cfg = PnpConfig::checked(max_iterations, rounds, chi2_outlier, huber_delta, min_inliers, step_tolerance).map_err(to_py)?;
    let shape = poses.shape();
    if shape.len() != 3 || shape[1] != 4 || shape[2] != 4 {
        return Err(DataError::new_err(format!("poses: expected shape (F, 4, 4), got {shape:?}")));
    }
    let ps = poses.as_slice().map_err(|_| DataError::new_err("poses: array must be C-contiguous"))?;
    let seeds: Vec<Pose> = (0..shape[0]).map(|i| pose_from_4x4(&format!("poses[{i}]"), &ps[16 * i..16 * i + 16])).collect::<PyResult<_>>()?;
    let results = guarded(py, "pnp_refine_batch", || pnp::refine_batch(&kk, pts, uv, w, &offsets, &seeds, &cfg, threads))?;
    let f = seeds.len();
    let (mut out_pose, mut inl, mut n_in, mut status, mut rms, mut iters) =
        (Vec::with_capacity(16 * f), Vec::with_capacity(pts.len() / 3), Vec::with_capacity(f), Vec::with_capacity(f), Vec::with_capacity(f), Vec::with_capacity(f));
    for r in results {
        let r = r.map_err(to_py)?;
        pose_to_4x4(&r.pose, &mut out_pose);
        inl.extend_from_slice(&r.inliers);
        n_in.push(r.n_inliers as i64);
        status.push(r.status as u8);
        rms.push(r.rms_px);
        iters.push(r.iterations as i64);
    }
    Ok(PnpBatchOutput {
        poses: numpy::ndarray::Array3::from_shape_vec((f, 4, 4), out_pose).expect("f x 4 x 4").into_pyarray(py).unbind(),
        inliers: PyArray1::from_vec(py, inl).unbind(),
        n_inliers: PyArray1::from_vec(py, n_in).unbind(),
        status: PyArray1::from_vec(py, status).unbind(),
        rms_px: PyArray1::from_vec(py, rms).unbind(),
        iterations: PyArray1::from_vec(py, iters).unbind(),
    })
}

fn desc_rows<'a>(name: &str, a: &'a PyReadonlyArray2<'a, u8>) -> PyResult<&'a [u8]> {
    let shape = a.shape();
    if shape[0] > 0 && shape[1] != matching::DESC_BYTES {
        return Err(DataError::new_err(format!("{name}: expected shape (N, 32) uint8 ORB descriptors, got {shape:?}")));
    }
    a.as_slice().map_err(|_| DataError::new_err(format!("{name}: array must be C-contiguous")))
}

/// Guided matching (ORB-SLAM2's SearchByProjection): projected map points (M,2) with their
/// descriptors (M,32) uint8 against features (N,2), (N,32); the best feature within
/// `radius_px` under `max_hamming` and the ratio test, one-to-one. Returns (map index (K,),
/// feature index (K,), Hamming distance (K,)), sorted by feature. GIL released.
#[pyfunction]
#[pyo3(signature = (proj_uv, map_desc, feat_uv, feat_desc, radius_px, max_hamming=50, ratio=0.9))]
#[allow(clippy::too_many_arguments)]
fn match_projected<'py>(py: Python<'py>, proj_uv: PyReadonlyArray2<'py, f64>, map_desc: PyReadonlyArray2<'py, u8>,
                        feat_uv: PyReadonlyArray2<'py, f64>, feat_desc: PyReadonlyArray2<'py, u8>, radius_px: f64,
                        max_hamming: u32, ratio: f64) -> PyResult<MatchArrays<'py>> {
    let pu = flat("proj_uv", &proj_uv, 2)?;
    let fu = flat("feat_uv", &feat_uv, 2)?;
    let md = desc_rows("map_desc", &map_desc)?;
    let fd = desc_rows("feat_desc", &feat_desc)?;
    let out = guarded(py, "match_projected", || matching::match_projected(pu, md, fu, fd, radius_px, max_hamming, ratio))?;
    let mi: Vec<i64> = out.iter().map(|m| m.0 as i64).collect();
    let fi: Vec<i64> = out.iter().map(|m| m.1 as i64).collect();
    let d: Vec<i32> = out.iter().map(|m| m.2 as i32).collect();
    Ok((mi.into_pyarray(py), fi.into_pyarray(py), d.into_pyarray(py)))
}

/// (map index, feature index, distance) arrays of `match_projected`.
type MatchArrays<'py> = (Bound<'py, PyArray1<i64>>, Bound<'py, PyArray1<i64>>, Bound<'py, PyArray1<i32>>);

/// A bundle-adjustment window's solution: poses (K,4,4) T_cw, points (P,3) [m], per-observation
/// inlier flags, the robust cost before and after the robust round, the plain chi-square of the
/// inliers with its degrees of freedom, the LM iterations, and the 6x6 marginal covariance of
/// the newest free pose ([rho, phi], in units of the weights) or None.
#[pyclass(module = "givnav._core", frozen, get_all)]
pub struct BaOutput {
    poses: Py<PyArray3<f64>>,
    points: Py<PyArray2<f64>>,
    inliers: Py<PyArray1<bool>>,
    initial_cost: f64,
    robust_cost: f64,
    final_chi2: f64,
    dof: usize,
    iterations: usize,
    covariance: Option<Py<PyArray2<f64>>>,
}

/// Windowed bundle adjustment (Levenberg-Marquardt, points eliminated by the Schur complement,
/// the reduced camera system solved with faer's Cholesky). poses (K,4,4) T_cw with `fixed`
/// (K,) flags; points (P,3) world [m]; obs_index (M,2) int64 [keyframe, point]; obs (M,3)
/// [u, v, u_r] px (u_r NaN: no depth); inv_sigma2 (M,) of the pixel; inv_sigma2_d (M,) of
/// the disparity row (NaN or omitted: the pixel's). `dense` solves the full normal equations
/// instead (the benchmark's peer). GIL released.
#[pyfunction]
#[pyo3(signature = (poses, fixed, points, obs_index, obs, inv_sigma2, k, bf=40.0, iterations=5, rounds=2, chi2_mono=5.991, chi2_stereo=7.815, dense=false, inv_sigma2_d=None))]
#[allow(clippy::too_many_arguments)]
fn bundle_adjust<'py>(
    py: Python<'py>,
    poses: PyReadonlyArray3<'py, f64>,
    fixed: PyReadonlyArray1<'py, bool>,
    points: PyReadonlyArray2<'py, f64>,
    obs_index: PyReadonlyArray2<'py, i64>,
    obs: PyReadonlyArray2<'py, f64>,
    inv_sigma2: PyReadonlyArray1<'py, f64>,
    k: Vec<f64>,
    bf: f64,
    iterations: usize,
    rounds: usize,
    chi2_mono: f64,
    chi2_stereo: f64,
    dense: bool,
    inv_sigma2_d: Option<PyReadonlyArray1<'py, f64>>,
) -> PyResult<BaOutput> {
    let kk = Intrinsics::from_slice(&k).map_err(to_py)?;
    let shape = poses.shape();
    if shape.len() != 3 || shape[1] != 4 || shape[2] != 4 {
        return Err(DataError::new_err(format!("poses: expected shape (K, 4, 4), got {shape:?}")));
    }
    let ps = poses.as_slice().map_err(|_| DataError::new_err("poses: array must be C-contiguous"))?;
    let init: Vec<Pose> = (0..shape[0]).map(|i| pose_from_4x4(&format!("poses[{i}]"), &ps[16 * i..16 * i + 16])).collect::<PyResult<_>>()?;
    let fx = fixed.as_slice().map_err(|_| DataError::new_err("fixed: array must be contiguous"))?.to_vec();
    let pts: Vec<Vector3<f64>> = rows("points", &points, 3)?.chunks_exact(3).map(|p| Vector3::new(p[0], p[1], p[2])).collect();
    let oi_shape = obs_index.shape();
    if oi_shape[1] != 2 {
        return Err(DataError::new_err(format!("obs_index: expected shape (M, 2), got {oi_shape:?}")));
    }
    let oi = obs_index.as_slice().map_err(|_| DataError::new_err("obs_index: array must be C-contiguous"))?;
    let ov = flat("obs", &obs, 3)?;
    let w = inv_sigma2.as_slice().map_err(|_| DataError::new_err("inv_sigma2: array must be contiguous"))?;
    let m = oi.len() / 2;
    if ov.len() != 3 * m || w.len() != m {
        return Err(DataError::new_err(format!("bundle_adjust: {m} observation indices but {} observations and {} weights", ov.len() / 3, w.len())));
    }
    if oi.iter().any(|&i| i < 0) {
        return Err(DataError::new_err("obs_index: negative index"));
    }
    let wd: Option<&[f64]> = match &inv_sigma2_d {
        Some(a) => Some(a.as_slice().map_err(|_| DataError::new_err("inv_sigma2_d: array must be contiguous"))?),
        None => None,
    };
    if let Some(d) = wd {
        if d.len() != m {
            return Err(DataError::new_err(format!("bundle_adjust: {m} observations but {} disparity weights", d.len())));
        }
    }
    let observations: Vec<Observation> = (0..m)
        .map(|i| Observation {
            kf: oi[2 * i] as usize,
            point: oi[2 * i + 1] as usize,
            u: ov[3 * i],
            v: ov[3 * i + 1],
            ur: ov[3 * i + 2],
            inv_sigma2: w[i],
            inv_sigma2_d: wd.map_or(f64::NAN, |d| d[i]),
        })
        .collect();
    let cfg = BaConfig::checked(bf, iterations, rounds, chi2_mono, chi2_stereo, dense).map_err(to_py)?;
    let r = guarded(py, "bundle_adjust", || ba::solve(&kk, &init, &fx, &pts, &observations, &cfg))?;
    let mut out_pose = Vec::with_capacity(16 * r.poses.len());
    r.poses.iter().for_each(|p| pose_to_4x4(p, &mut out_pose));
    let n = r.poses.len();
    let pv: Vec<f64> = r.points.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
    Ok(BaOutput {
        poses: numpy::ndarray::Array3::from_shape_vec((n, 4, 4), out_pose).map_err(|e| DataError::new_err(e.to_string()))?.into_pyarray(py).unbind(),
        points: to_2d(py, pv, 3).unbind(),
        inliers: PyArray1::from_vec(py, r.inliers).unbind(),
        initial_cost: r.initial_cost,
        robust_cost: r.robust_cost,
        final_chi2: r.final_chi2,
        dof: r.dof,
        iterations: r.iterations,
        covariance: r.covariance.map(|c| to_2d(py, c.transpose().as_slice().to_vec(), 6).unbind()),
    })
}

/// A frame's rolling-shutter rotation theta (3,) [rad] and T_cw (4,4) refined beside it, and
/// what the frame alone says of theta (or None); None when not determined.
type FrameRotationOut<'py> = Option<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>, Option<Bound<'py, PyArray1<f64>>>)>;

#[pyfunction]
#[pyo3(signature = (points, pixels, frac, weights, k, pose, prior, prior_sigma, iterations=3, chi2_huber=5.991))]
#[allow(clippy::too_many_arguments)]
fn rs_frame_rotation<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    pixels: PyReadonlyArray2<'py, f64>,
    frac: PyReadonlyArray1<'py, f64>,
    weights: PyReadonlyArray1<'py, f64>,
    k: Vec<f64>,
    pose: PyReadonlyArray2<'py, f64>,
    prior: [f64; 3],
    prior_sigma: f64,
    iterations: usize,
    chi2_huber: f64,
) -> PyResult<FrameRotationOut<'py>> {
    let pts = rows("points", &points, 3)?;
    let uv = rows("pixels", &pixels, 2)?;
    let fr = frac.as_slice().map_err(|_| DataError::new_err("frac: array must be contiguous"))?;
    let w = weights.as_slice().map_err(|_| DataError::new_err("weights: array must be contiguous"))?;
    if !fr.iter().chain(w.iter()).all(|v| v.is_finite()) {
        return Err(DataError::new_err("frac, weights: expected finite values"));
    }
    let kk = Intrinsics::from_slice(&k).map_err(to_py)?;
    let init = pose_from_4x4("pose", pose.as_slice().map_err(|_| DataError::new_err("pose: array must be C-contiguous"))?)?;
    let prior = Vector3::from(prior);
    let out = guarded(py, "rs_frame_rotation", || {
        rolling_shutter::frame_rotation(&kk, pts, uv, fr, w, &init, &prior, prior_sigma, iterations, chi2_huber)
    })?;
    Ok(out.map(|r| {
        let mut m = Vec::with_capacity(16);
        pose_to_4x4(&r.pose, &mut m);
        (PyArray1::from_slice(py, r.theta.as_slice()), to_2d(py, m, 4), r.theta_alone.map(|a| PyArray1::from_slice(py, a.as_slice())))
    }))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(rs_frame_rotation, m)?)?;
    m.add_class::<BaOutput>()?;
    m.add_function(wrap_pyfunction!(bundle_adjust, m)?)?;
    m.add_function(wrap_pyfunction!(match_projected, m)?)?;
    m.add_class::<PnpOutput>()?;
    m.add_class::<PnpBatchOutput>()?;
    m.add_function(wrap_pyfunction!(pnp_refine, m)?)?;
    m.add_function(wrap_pyfunction!(pnp_information, m)?)?;
    m.add_function(wrap_pyfunction!(pnp_refine_batch, m)?)?;
    let names: Vec<&str> = [PnpStatus::Converged, PnpStatus::MaxIterations, PnpStatus::TooFewInliers, PnpStatus::Degenerate]
        .iter()
        .map(|s| match s {
            PnpStatus::Converged => "converged",
            PnpStatus::MaxIterations => "max_iterations",
            PnpStatus::TooFewInliers => "too_few_inliers",
            PnpStatus::Degenerate => "degenerate",
        })
        .collect();
    m.add("PNP_STATUS", pyo3::types::PyTuple::new(m.py(), names)?)?;
    Ok(())
}
