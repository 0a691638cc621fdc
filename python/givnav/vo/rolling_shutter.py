"""First-order rolling-shutter compensation: a rolling-shutter colour camera exposes its rows
one after another over the readout time, so under a fast turn (TUM fr1_rpy) every row sees the
scene from a slightly rotated camera and PnP explains the skew with a spurious translation.
Each feature is carried to where the camera would have seen it at mid-frame, by the rotation
rate of the motion model over its row's time offset (rotation only: over a few milliseconds a
hand-held camera's translation moves pixels far less than its rotation)."""
from __future__ import annotations

import numpy as np

from givnav.vo.camera import Camera


def row_time_offset_s(v_px: np.ndarray, camera: Camera, readout_s: float) -> np.ndarray:
    """Exposure time of image row ``v_px`` (distorted pixels) relative to mid-frame [s]."""
    return (np.asarray(v_px, float) - 0.5 * camera.height) / camera.height * readout_s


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
    return np.column_stack([camera.fx * xr[:, 0] / xr[:, 2] + camera.cx, camera.fy * xr[:, 1] / xr[:, 2] + camera.cy])
