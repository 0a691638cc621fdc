"""First-order rolling-shutter compensation: a rolling-shutter colour camera exposes its rows
one after another over the readout time, so under a fast turn (TUM fr1_rpy) every row sees the
scene from a slightly rotated camera and PnP explains the skew with a spurious translation.
Each feature is carried to where the camera would have seen it at mid-frame, by the rotation
rate of the motion model over its row's time offset (rotation only: over a few milliseconds a
hand-held camera's translation moves pixels far less than its rotation).

The readout time itself can be estimated from the frames (`readout_step`): a seventh parameter
beside each frame's pose in the PnP, its per-frame information accumulated over the run by the
tracker (an online self-calibration, as a temporal offset is estimated in visual-inertial
odometry).

Or, where neither the readout nor the rate is known well enough, each frame's rolling-shutter
rotation theta = readout x rotation rate (the turn between the top and the bottom row) is
estimated from the frame itself (`frame_rotation`): three parameters beside the pose in the
PnP (a linearised rolling-shutter PnP, as Albl et al.'s R6P) under a prior theta ~ readout x
rate (`frame_rotation_prior`). The readout in that prior is learnt from the frames themselves
(`ReadoutFit`: the slope of each frame's data-only theta against its rotation rate), and until
enough frames have been seen it is only bounded: a sensor reads out within one frame
interval. A global-shutter camera so learns a readout near 0 and its theta stays at ~0; the
motion model's rate is a frame old, which is why theta is estimated per frame rather than
taken as readout x rate."""
from __future__ import annotations

import numpy as np

from givnav import _core
from givnav.vo.camera import Camera


def row_time_offset_s(v_px: np.ndarray, camera: Camera, readout_s: float) -> np.ndarray:
    """Exposure time of image row ``v_px`` (distorted pixels) relative to mid-frame [s]."""
    return row_fraction(v_px, camera) * readout_s


def row_fraction(v_px: np.ndarray, camera: Camera) -> np.ndarray:
    """Position of image row ``v_px`` in the readout, -1/2 (top) .. +1/2 (bottom)."""
    return (np.asarray(v_px, float) - 0.5 * camera.height) / camera.height


def unroll(uv: np.ndarray, dt_s: np.ndarray, camera: Camera, rate_rad_s: np.ndarray) -> np.ndarray:
    """Undistorted pixels (N,2) each seen ``dt_s`` (N,) after mid-frame by a camera turning at
    ``rate_rad_s`` (3,) (rotation vector per second, camera frame: x_c(t + dt) = R(dt) x_c(t))
    -> the pixels of the same rays at mid-frame, x = R(dt)^T x_obs (Rodrigues, vectorised)."""
    uv = np.asarray(uv, float)
    rate = np.asarray(rate_rad_s, float).reshape(3)
    w = float(np.linalg.norm(rate))
    if len(uv) == 0 or w == 0.0:
        return uv.copy()
    k = rate / w
    th = -w * np.asarray(dt_s, float)  # the inverse rotation
    x = camera.backproject(uv, np.ones(len(uv)))
    c, s = np.cos(th)[:, None], np.sin(th)[:, None]
    xr = x * c + np.cross(k, x) * s + np.outer(x @ k, k) * (1.0 - c)
    return camera.project(xr)


def turned_back(uv: np.ndarray, v_px: np.ndarray, camera: Camera, theta_rad: np.ndarray) -> np.ndarray:
    """Undistorted pixels (N,2) detected on rows `v_px` (N,) of a frame whose rolling-shutter
    rotation is `theta_rad` (3,) (top row to bottom) -> the pixels of the same rays at mid-frame."""
    return unroll(uv, row_fraction(v_px, camera), camera, theta_rad)


def _projection_jacobian(pc: np.ndarray, camera: Camera) -> np.ndarray:
    """(N,2,6) derivative of the pixel of camera-frame points `pc` (N,3) by a left perturbation
    [rho, phi] of T_cw (the ordering of the PnP solver)."""
    x, y, z = pc.T
    iz = 1.0 / z
    jp = np.zeros((len(pc), 2, 3))
    jp[:, 0, 0], jp[:, 0, 2] = camera.fx * iz, -camera.fx * x * iz * iz
    jp[:, 1, 1], jp[:, 1, 2] = camera.fy * iz, -camera.fy * y * iz * iz
    jd = np.zeros((len(pc), 3, 6))
    jd[:, :, :3] = np.eye(3)
    jd[:, 0, 4], jd[:, 0, 5] = z, -y
    jd[:, 1, 3], jd[:, 1, 5] = -z, x
    jd[:, 2, 3], jd[:, 2, 4] = y, -x
    return jp @ jd


def readout_step(points_w: np.ndarray, uv_raw: np.ndarray, v_px: np.ndarray, weights: np.ndarray, pose_cw: np.ndarray,
                 rate_rad_s: np.ndarray, camera: Camera, readout_s: float, chi2_huber: float = 5.991):
    """One Gauss-Newton step on the readout time as a seventh PnP parameter beside the pose:
    the readout [s] this frame's inliers point to, and its information [1/s^2] (the pose
    marginalised out, scaled by the residuals' own variance), or None when the step is not
    determined. `uv_raw` (N,2) are undistorted pixels as exposed, `v_px` their detected rows,
    `weights` their inverse pixel variances, `pose_cw` the pose refined at `readout_s`."""
    eps = 1e-3
    at = lambda r: unroll(uv_raw, row_time_offset_s(v_px, camera, r), camera, rate_rad_s)
    pc = points_w @ pose_cw[:3, :3].T + pose_cw[:3, 3]
    if len(pc) < 8 or np.any(pc[:, 2] <= 0.0):
        return None
    d_uv = (at(readout_s + eps) - at(readout_s - eps)) / (2.0 * eps)
    r = at(readout_s) - camera.project(pc)
    e2 = weights * np.einsum("ni,ni->n", r, r)
    w = weights * np.where(e2 <= chi2_huber, 1.0, np.sqrt(chi2_huber / np.maximum(e2, 1e-12)))
    a = np.concatenate([_projection_jacobian(pc, camera), -d_uv[:, :, None]], axis=2)  # (N,2,7)
    h = np.einsum("n,nia,nib->ab", w, a, a)
    g = np.einsum("n,nia,ni->a", w, a, r)
    try:
        h_inv = np.linalg.inv(h)
    except np.linalg.LinAlgError:
        return None
    if not h_inv[6, 6] > 0.0 or not np.isfinite(h_inv).all():
        return None
    sigma2 = max(float(np.sum(w * np.einsum("ni,ni->n", r, r))) / max(2 * len(r) - 7, 1), 1e-6)
    return readout_s + float((h_inv @ g)[6]), 1.0 / (h_inv[6, 6] * sigma2)


#: floor of the per-frame rotation prior [rad]: a quarter pixel at the edge of a VGA image
#: (ORB's sub-pixel precision), so a still camera's theta stays at its prior
FRAME_ROTATION_FLOOR_RAD = 5e-4


def frame_rotation_prior(rate_rad_s: np.ndarray, rate_change_rad_s: float, frame_interval_s: float,
                         readout_s: float = 0.0, learnt: tuple | None = None) -> tuple:
    """(mean (3,), 1-sigma [rad]) of a frame's rolling-shutter rotation theta from the rotation
    rate of the last frame interval. A known `readout_s` gives theta = readout x rate; a
    `learnt` (readout [s], its sigma [s]) (`ReadoutFit`) the same with that sigma; otherwise the
    readout lies anywhere in [0, frame interval] (mean T/2, sigma T/sqrt(12)). Each way the rate
    itself is up to half its change over the last interval off at mid-frame."""
    rate = np.asarray(rate_rad_s, float).reshape(3)
    t = float(frame_interval_s)
    if readout_s > 0.0:
        mean, spread = readout_s * rate, 0.0
        lag = readout_s * rate_change_rad_s / 2.0
    elif learnt is not None:
        mean, spread = learnt[0] * rate, learnt[1] * float(np.linalg.norm(rate))
        lag = learnt[0] * rate_change_rad_s / 2.0
    else:
        mean, spread = 0.5 * t * rate, t / np.sqrt(12.0) * float(np.linalg.norm(rate))
        lag = t * rate_change_rad_s / 2.0
    return mean, float(np.sqrt(spread**2 + lag**2 + FRAME_ROTATION_FLOOR_RAD**2))


def frame_rotation(points_w: np.ndarray, uv_raw: np.ndarray, v_px: np.ndarray, weights: np.ndarray, pose_cw: np.ndarray,
                   camera: Camera, prior_rad: np.ndarray, prior_sigma_rad: float, iterations: int = 3,
                   chi2_huber: float = 5.991):
    """This frame's rolling-shutter rotation theta [rad] (3,) (camera frame, bottom row against
    top: x_c(row) = R(row_fraction * theta) x_c(mid-frame)), estimated with the pose as nine
    PnP parameters by Gauss-Newton under a Gaussian prior, the refined `pose_cw`, and what the
    frame alone says of theta (the prior taken out again, for `ReadoutFit`; None if singular);
    or None when not determined. `uv_raw` (N,2) are undistorted pixels as exposed, `v_px` their detected
    rows, `weights` their inverse pixel variances, `pose_cw` the pose refined without theta.
    The Gauss-Newton solve runs in Rust (`_core.rs_frame_rotation`, rust/vision/rolling_shutter.rs)."""
    if len(points_w) < 12:
        return None
    found = _core.rs_frame_rotation(np.ascontiguousarray(points_w, float), np.ascontiguousarray(uv_raw, float),
                                    np.ascontiguousarray(row_fraction(v_px, camera)), np.ascontiguousarray(weights, float),
                                    camera.k, np.ascontiguousarray(pose_cw, float), [float(x) for x in np.asarray(prior_rad).reshape(3)],
                                    float(prior_sigma_rad), iterations, chi2_huber)
    return None if found is None else (np.asarray(found[0]), np.asarray(found[1]), found[2])


#: frames a `ReadoutFit` needs before its readout replaces the frame-interval bound
READOUT_FIT_MIN_FRAMES = 20


class ReadoutFit:
    """The readout learnt from the frames: each frame's data-only rolling-shutter rotation
    against its rotation rate, theta_i = readout x rate_i + c + e on the x and y axes (z, the
    optical axis, is weakly seen), one slope and a static offset c per axis (a camera-model
    misfit that theta would otherwise read as a readout); its sigma from the scatter."""

    def __init__(self):
        self.n = 0
        self._s = np.zeros((5, 2))  # sums of rate, rate^2, theta, theta*rate, theta^2 per axis

    def add(self, rate_rad_s: np.ndarray, theta_rad: np.ndarray) -> None:
        w, t = np.asarray(rate_rad_s, float)[:2], np.asarray(theta_rad, float)[:2]
        if not (np.isfinite(w).all() and np.isfinite(t).all()):
            return
        self.n += 1
        self._s += np.array([w, w * w, t, t * w, t * t])

    def estimate(self, max_readout_s: float) -> tuple | None:
        """(readout [s] in [0, max_readout_s], its 1-sigma [s]), or None before
        READOUT_FIT_MIN_FRAMES frames or without rotation to see it by."""
        if self.n < READOUT_FIT_MIN_FRAMES:
            return None
        n = self.n
        sw, sww, st, stw, stt = self._s
        sxx = float(np.sum(sww - sw * sw / n))
        if not sxx > 0.0:
            return None
        sxy = float(np.sum(stw - sw * st / n))
        slope = sxy / sxx
        resid = max(float(np.sum(stt - st * st / n)) - slope * sxy, 0.0)
        sigma = float(np.sqrt(resid / max(2 * n - 3, 1) / sxx))
        return float(np.clip(slope, 0.0, max_readout_s)), sigma

