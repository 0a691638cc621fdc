"""Vectorised geodesy on (N,3) arrays; the heavy lifting is in the Rust core.

LLH is (lat rad, lon rad, h m) on WGS84. ENU functions take an explicit reference.
"""
from __future__ import annotations

import numpy as np

from givnav import _core


def _rows(a) -> np.ndarray:
    return np.ascontiguousarray(np.atleast_2d(np.asarray(a, dtype=np.float64)))


def llh_to_ecef(llh) -> np.ndarray:
    return _core.llh_to_ecef(_rows(llh))


def ecef_to_llh(ecef) -> np.ndarray:
    return _core.ecef_to_llh(_rows(ecef))


def enu_rotation(llh) -> np.ndarray:
    """(N,3,3) rotations R with v_enu = R v_ecef at each (lat, lon)."""
    llh = _rows(llh)
    sl, cl = np.sin(llh[:, 0]), np.cos(llh[:, 0])
    so, co = np.sin(llh[:, 1]), np.cos(llh[:, 1])
    z = np.zeros_like(sl)
    return np.stack(
        [np.stack([-so, co, z], 1), np.stack([-sl * co, -sl * so, cl], 1), np.stack([cl * co, cl * so, sl], 1)], 1
    )


def ecef_to_enu(ecef, ref_llh) -> np.ndarray:
    ref = np.asarray(ref_llh, dtype=float).reshape(1, 3)
    r = enu_rotation(ref)[0]
    return (_rows(ecef) - llh_to_ecef(ref)[0]) @ r.T


def enu_to_ecef(enu, ref_llh) -> np.ndarray:
    ref = np.asarray(ref_llh, dtype=float).reshape(1, 3)
    r = enu_rotation(ref)[0]
    return _rows(enu) @ r + llh_to_ecef(ref)[0]


def quat_to_dcm(q) -> np.ndarray:
    """(N,4) [w,x,y,z] -> (N,3,3)."""
    q = _rows(q)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], 1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], 1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], 1),
        ],
        1,
    )


def dcm_to_quat(r) -> np.ndarray:
    """(N,3,3) -> (N,4) [w,x,y,z] with w >= 0 (Shepperd's method, stable for all angles)."""
    r = np.asarray(r, dtype=float).reshape(-1, 3, 3)
    tr = np.trace(r, axis1=1, axis2=2)
    cand = np.stack([tr, r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]], 1)
    k = np.argmax(cand, 1)
    q = np.empty((r.shape[0], 4))
    for case in range(4):
        m = k == case
        if not np.any(m):
            continue
        R = r[m]
        if case == 0:
            s = 2 * np.sqrt(1 + tr[m])
            q[m] = np.stack([s / 4, (R[:, 2, 1] - R[:, 1, 2]) / s, (R[:, 0, 2] - R[:, 2, 0]) / s, (R[:, 1, 0] - R[:, 0, 1]) / s], 1)
        elif case == 1:
            s = 2 * np.sqrt(1 + R[:, 0, 0] - R[:, 1, 1] - R[:, 2, 2])
            q[m] = np.stack([(R[:, 2, 1] - R[:, 1, 2]) / s, s / 4, (R[:, 0, 1] + R[:, 1, 0]) / s, (R[:, 0, 2] + R[:, 2, 0]) / s], 1)
        elif case == 2:
            s = 2 * np.sqrt(1 + R[:, 1, 1] - R[:, 0, 0] - R[:, 2, 2])
            q[m] = np.stack([(R[:, 0, 2] - R[:, 2, 0]) / s, (R[:, 0, 1] + R[:, 1, 0]) / s, s / 4, (R[:, 1, 2] + R[:, 2, 1]) / s], 1)
        else:
            s = 2 * np.sqrt(1 + R[:, 2, 2] - R[:, 0, 0] - R[:, 1, 1])
            q[m] = np.stack([(R[:, 1, 0] - R[:, 0, 1]) / s, (R[:, 0, 2] + R[:, 2, 0]) / s, (R[:, 1, 2] + R[:, 2, 1]) / s, s / 4], 1)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q


def rotate_quat(r_new_old, q) -> np.ndarray:
    """Attitude quaternions re-expressed after the frame rotation ``r_new_old`` (N,3,3)."""
    return dcm_to_quat(np.einsum("nij,njk->nik", r_new_old, quat_to_dcm(q)))


def so3_exp(phi) -> np.ndarray:
    return _core.so3_exp(_rows(phi))


def so3_log(r) -> np.ndarray:
    return _core.so3_log(np.ascontiguousarray(np.asarray(r, dtype=np.float64).reshape(-1, 3, 3)))


def euler_to_dcm(rpy) -> np.ndarray:
    return _core.euler_to_dcm(_rows(rpy))


def dcm_to_euler(c) -> np.ndarray:
    return _core.dcm_to_euler(np.ascontiguousarray(np.asarray(c, dtype=np.float64).reshape(-1, 3, 3)))
