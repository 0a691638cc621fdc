"""Camera pose from 3D-2D matches: a minimal-solver RANSAC seed (OpenCV) refined by the Rust
Gauss-Newton solver on SE(3) (paper eq. 1-6, Huber kernel, outlier rounds).

Poses are ``T_cw`` 4x4 (world -> camera); pixels are undistorted.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from givnav import _core

#: status codes of the Rust solver (indices into `_core.PNP_STATUS`)
CONVERGED, MAX_ITERATIONS, TOO_FEW_INLIERS, DEGENERATE = (
    _core.PNP_STATUS.index(s) for s in ("converged", "max_iterations", "too_few_inliers", "degenerate"))


@dataclass
class PnpSolution:
    pose_cw: np.ndarray  # (4,4)
    inliers: np.ndarray  # (N,) bool
    n_inliers: int
    rms_px: float
    status: int
    iterations: int
    #: 6x6 information J^T W J of the left perturbation of T_cw, ordering [rho, phi] (the
    #: inverse is the pose covariance for unit-variance weighted residuals)
    information: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        return self.status in (CONVERGED, MAX_ITERATIONS)


def refine(points_w, pixels, k, pose_cw, weights=None, **opts) -> PnpSolution:
    """Gauss-Newton refinement of ``pose_cw`` against world points (N,3) [m] and pixels (N,2).
    ``k`` is [fx, fy, cx, cy]; ``weights`` (N,) are inverse pixel variances (1/sigma^2)."""
    d = _core.pnp_refine(
        np.ascontiguousarray(points_w, dtype=np.float64), np.ascontiguousarray(pixels, dtype=np.float64),
        [float(v) for v in k], np.ascontiguousarray(pose_cw, dtype=np.float64),
        None if weights is None else np.ascontiguousarray(weights, dtype=np.float64), **opts,
    )
    return PnpSolution(d.pose, d.inliers, d.n_inliers, d.rms_px, d.status, d.iterations, d.information)


def information(points_w, k, pose_cw, weights=None) -> np.ndarray:
    """6x6 information J^T W J of the left perturbation [rho, phi] of ``pose_cw`` from world
    points (N,3) [m] with ``weights`` (N,) 1/sigma^2 [px^-2]: the normal equations `refine`
    ends on, under other weights than it solved with."""
    return _core.pnp_information(np.ascontiguousarray(points_w, dtype=np.float64), [float(v) for v in k],
                                 np.ascontiguousarray(pose_cw, dtype=np.float64),
                                 None if weights is None else np.ascontiguousarray(weights, dtype=np.float64))


def refine_batch(points_w, pixels, offsets, k, poses_cw, weights=None, **opts) -> "_core.PnpBatchOutput":
    """Refines many frames in one call across cores; frame f owns rows offsets[f]:offsets[f+1]."""
    return _core.pnp_refine_batch(
        np.ascontiguousarray(points_w, dtype=np.float64), np.ascontiguousarray(pixels, dtype=np.float64),
        [int(o) for o in offsets], [float(v) for v in k], np.ascontiguousarray(poses_cw, dtype=np.float64),
        None if weights is None else np.ascontiguousarray(weights, dtype=np.float64), **opts,
    )


def ransac_seed(points_w, pixels, k, reproj_px: float = 4.0, iterations: int = 100, confidence: float = 0.99):
    """A minimal-solver (AP3P) RANSAC pose, the seed where no motion model is available.
    Returns (pose_cw (4,4) or None, inlier mask (N,) bool)."""
    n = len(points_w)
    mask = np.zeros(n, dtype=bool)
    if n < 6:
        return None, mask
    kmat = np.array([[k[0], 0, k[2]], [0, k[1], k[3]], [0, 0, 1.0]])
    try:
        ok, rvec, tvec, idx = cv2.solvePnPRansac(
            np.asarray(points_w, dtype=np.float64), np.asarray(pixels, dtype=np.float64), kmat, None,
            iterationsCount=iterations, reprojectionError=reproj_px, confidence=confidence, flags=cv2.SOLVEPNP_AP3P,
        )
    except cv2.error:
        return None, mask
    if not ok or idx is None or len(idx) < 6 or not np.all(np.isfinite(tvec)):
        return None, mask
    mask[idx.ravel()] = True
    t = np.eye(4)
    t[:3, :3] = cv2.Rodrigues(rvec)[0]
    t[:3, 3] = tvec.ravel()
    return t, mask
