"""Windowed local bundle adjustment after each keyframe (ORB-SLAM2's local mapping): the last
K keyframes and the points they see are refined, older keyframes that see those points are
held fixed, the solve runs in Rust (`_core.bundle_adjust`: LM, Schur complement, faer
Cholesky), and outlier observations are removed from their keyframes.

The window's marginal covariance of the newest keyframe (the points marginalised, the fixed
keyframes held) is what the visual filter uses as the VO uncertainty (issue #17, item 2)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from givnav import _core
from givnav.geometry import inv_pose, se3_adjoint
from givnav.vo.map import Keyframe, PointMap


@dataclass
class Window:
    """One BA problem as whole arrays, in the layout `_core.bundle_adjust` takes."""

    keyframes: list[Keyframe]
    fixed: np.ndarray  # (K,) bool
    point_ids: np.ndarray  # (P,) map ids
    poses_cw: np.ndarray  # (K,4,4)
    points_w: np.ndarray  # (P,3)
    obs_index: np.ndarray  # (M,2) int64 [window keyframe, window point]
    obs: np.ndarray  # (M,3) [u, v, u_r]
    inv_sigma2: np.ndarray  # (M,) of the pixel
    inv_sigma2_d: np.ndarray  # (M,) of the disparity row, NaN: the pixel's
    #: per keyframe: its slice of the observations and the mask over its point_ids
    spans: list[tuple[int, int, np.ndarray]]


def build_window(keyframes: list[Keyframe], pmap: PointMap, window: int, max_fixed: int) -> Window | None:
    """The last `window` keyframes free, up to `max_fixed` older ones that see their points
    fixed (newest first); when none does, the oldest of the window is fixed (the gauge)."""
    win = keyframes[-window:]
    if len(win) < 2:
        return None
    pids = np.unique(np.concatenate([kf.point_ids for kf in win]))
    pids = pids[pmap.alive[pids]]
    if len(pids) == 0:
        return None
    older = keyframes[: len(keyframes) - len(win)]
    fixed_kfs = []
    for kf in reversed(older[-3 * window:]):
        if len(fixed_kfs) >= max_fixed:
            break
        if np.isin(kf.point_ids, pids, assume_unique=False).any():
            fixed_kfs.append(kf)
    kfs = fixed_kfs[::-1] + win
    fixed = np.array([True] * len(fixed_kfs) + [False] * len(win))
    if not fixed_kfs:
        fixed[0] = True
    idx, uvr, w, wd, spans = [], [], [], [], []
    start = 0
    for a, kf in enumerate(kfs):
        mask = np.isin(kf.point_ids, pids)
        j = np.searchsorted(pids, kf.point_ids[mask])
        idx.append(np.column_stack([np.full(len(j), a), j]))
        uvr.append(np.column_stack([kf.obs_uv[mask], kf.obs_ur[mask]]))
        w.append(kf.obs_w[mask])
        wd.append(np.full(len(j), 1.0 / kf.disparity_sigma_px ** 2))
        spans.append((start, start + len(j), mask))
        start += len(j)
    return Window(kfs, fixed, pids, np.stack([kf.pose_cw for kf in kfs]), pmap.pos[pids].copy(),
                  np.concatenate(idx).astype(np.int64), np.ascontiguousarray(np.concatenate(uvr)),
                  np.concatenate(w), np.concatenate(wd), spans)


def solve(win: Window, k: list, bf: float, iterations: int = 5, rounds: int = 2, dense: bool = False) -> "_core.BaOutput":
    return _core.bundle_adjust(win.poses_cw, win.fixed, win.points_w, win.obs_index, win.obs, win.inv_sigma2,
                               list(k), bf=bf, iterations=iterations, rounds=rounds, dense=dense,
                               inv_sigma2_d=win.inv_sigma2_d)


def disparity_sigma_px(z_measured_m: np.ndarray, z_predicted_m: np.ndarray, bf: float, min_points: int = 20) -> float:
    """A keyframe's disparity sigma [px]: the robust spread (1.4826 MAD about zero) of
    bf (1/z_measured - 1/z_predicted) over its tracked points, the depth it read at each
    against the depth its pose puts the known map point at; NaN with fewer than `min_points`.

    A structured-light sensor measures disparity, so its noise is one sigma in disparity at
    every range (sigma_z grows with z^2); what moves it from frame to frame is motion: under a
    fast turn the depth image, exposed at another time than the colour image, is read a few
    pixels off each feature's own surface (TUM fr1_rpy: 0.2 px at rest, 1.9 px in a blurred
    turn). The map points' own errors are in the spread too, so it bounds the depth's from above."""
    zm, zp = np.asarray(z_measured_m, float), np.asarray(z_predicted_m, float)
    ok = np.isfinite(zm) & np.isfinite(zp) & (zm > 0) & (zp > 0)
    if ok.sum() < min_points:
        return float("nan")
    r = bf * (1.0 / zm[ok] - 1.0 / zp[ok])
    return float(1.4826 * np.median(np.abs(r)))


def apply(win: Window, out: "_core.BaOutput", pmap: PointMap) -> int:
    """Writes the refined poses and points back and removes the outlier observations;
    returns how many were removed."""
    for kf, fx, pose in zip(win.keyframes, win.fixed, out.poses):
        if not fx:
            kf.pose_cw = pose.copy()
    pmap.pos[win.point_ids] = out.points
    removed = 0
    for kf, (a, b, mask) in zip(win.keyframes, win.spans):
        bad = ~out.inliers[a:b]
        if bad.any():
            keep = np.ones(len(kf.point_ids), bool)
            keep[np.flatnonzero(mask)[bad]] = False
            kf.drop_observations(keep)
            removed += int(bad.sum())
    return removed


def world_covariance(out: "_core.BaOutput", pose_cw: np.ndarray, anchor_cov: np.ndarray | None) -> np.ndarray | None:
    """The newest keyframe's covariance in the VO world frame ([rho, phi] of T_wc): the BA
    marginal scaled by the window's residual variance (chi^2 per degree of freedom), carried by
    the adjoint of T_wc, plus the fixed anchor's own."""
    if out.covariance is None:
        return None
    scale = max(out.final_chi2 / max(out.dof, 1), 0.09)
    ad = se3_adjoint(inv_pose(pose_cw))
    c = ad @ (out.covariance * scale) @ ad.T
    if anchor_cov is not None:
        c = c + anchor_cov
    return 0.5 * (c + c.T)
