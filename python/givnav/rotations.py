"""Rotations, one module for all of givnav: DCM <-> quaternion (Hamilton, [w, x, y, z]) <->
Euler ([roll, pitch, yaw], ZYX), SO(3) exp/log, and the ENU <-> NED frame swap.

A DCM ``c_nb`` maps body vectors into the navigation frame (v_n = C_nb v_b). Functions take
one rotation or a stack of them and return the same. The heavy lifting is in the Rust core."""
from __future__ import annotations

import numpy as np

from givnav import _core

#: v_enu = R_ENU_NED v_ned (and its own inverse)
R_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def ned_to_enu(v) -> np.ndarray:
    """(..., 3) NED vectors -> ENU (east, north, up)."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def enu_to_ned(v) -> np.ndarray:
    """(..., 3) ENU vectors -> NED."""
    return ned_to_enu(v)


def ned_cov_to_enu(cov_ned) -> np.ndarray:
    """(..., 3, 3) NED covariances -> ENU."""
    c = np.asarray(cov_ned, dtype=float)
    return np.einsum("ij,...jk,lk->...il", R_ENU_NED, c, R_ENU_NED)


def _stack(a, tail) -> tuple:
    a = np.asarray(a, dtype=np.float64)
    single = a.ndim == len(tail)
    return np.ascontiguousarray(a.reshape((-1,) + tail)), single


def _each(core_fn, x, tail: tuple) -> np.ndarray:
    """`core_fn` over one item of shape `tail` or a stack of them, keeping the caller's form."""
    a, single = _stack(x, tail)
    out = core_fn(a)
    return out[0] if single else out


def euler_to_dcm(rpy) -> np.ndarray:
    """[roll, pitch, yaw] [rad] (3,) or (N,3) -> C_nb (3,3) or (N,3,3)."""
    return _each(_core.euler_to_dcm, rpy, (3,))


def dcm_to_euler(c) -> np.ndarray:
    """C_nb (3,3) or (N,3,3) -> [roll, pitch, yaw] [rad]."""
    return _each(_core.dcm_to_euler, c, (3, 3))


def quat_enu_from_ned_euler(rpy) -> np.ndarray:
    """(N,3) roll, pitch, yaw [rad] of body (FRD) to NED -> (N,4) body-to-ENU quaternions
    [w,x,y,z]: the attitude convention of a `Trajectory` in a global frame."""
    rpy = np.asarray(rpy, dtype=np.float64).reshape(-1, 3)
    if not len(rpy):
        return np.zeros((0, 4))
    return dcm_to_quat(np.einsum("ij,njk->nik", R_ENU_NED, euler_to_dcm(rpy)))


def ned_euler_from_enu_quat(q) -> np.ndarray:
    """(N,4) body-to-ENU quaternions [w,x,y,z] -> (N,3) roll, pitch, yaw [rad] of body (FRD)
    to NED (the inverse of `quat_enu_from_ned_euler`)."""
    q = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    if not len(q):
        return np.zeros((0, 3))
    return dcm_to_euler(np.einsum("ij,njk->nik", R_ENU_NED, quat_to_dcm(q)))


def so3_exp(phi) -> np.ndarray:
    """Rotation vectors [rad] (3,) or (N,3) -> DCMs."""
    return _each(_core.so3_exp, phi, (3,))


def so3_log(r) -> np.ndarray:
    """DCMs (3,3) or (N,3,3) -> rotation vectors [rad]."""
    return _each(_core.so3_log, r, (3, 3))


def dcm_to_quat(r) -> np.ndarray:
    """(N,3,3) or (3,3) rotation matrices -> [w,x,y,z] with w >= 0 (Shepperd's method)."""
    r = np.asarray(r, dtype=np.float64)
    single = r.ndim == 2
    r = r.reshape(-1, 3, 3)
    tr = np.trace(r, axis1=1, axis2=2)
    cand = np.stack([tr, r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]], axis=1)
    k = np.argmax(cand, axis=1)
    q = np.empty((len(r), 4))
    for case in range(4):
        m = k == case
        if not m.any():
            continue
        rr = r[m]
        if case == 0:
            s = 2.0 * np.sqrt(1.0 + tr[m])
            q[m] = np.column_stack([0.25 * s, (rr[:, 2, 1] - rr[:, 1, 2]) / s, (rr[:, 0, 2] - rr[:, 2, 0]) / s, (rr[:, 1, 0] - rr[:, 0, 1]) / s])
        else:
            i = case - 1
            j, l = (i + 1) % 3, (i + 2) % 3
            s = 2.0 * np.sqrt(1.0 + rr[:, i, i] - rr[:, j, j] - rr[:, l, l])
            qq = np.empty((m.sum(), 4))
            qq[:, 0] = (rr[:, l, j] - rr[:, j, l]) / s
            qq[:, 1 + i] = 0.25 * s
            qq[:, 1 + j] = (rr[:, j, i] + rr[:, i, j]) / s
            qq[:, 1 + l] = (rr[:, l, i] + rr[:, i, l]) / s
            q[m] = qq
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q[0] if single else q


def quat_to_dcm(q) -> np.ndarray:
    """[w,x,y,z] (N,4) or (4,) -> rotation matrices."""
    q = np.asarray(q, dtype=np.float64)
    single = q.ndim == 1
    q = q.reshape(-1, 4)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    r = np.empty((len(q), 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - w * z)
    r[:, 0, 2] = 2 * (x * z + w * y)
    r[:, 1, 0] = 2 * (x * y + w * z)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - w * x)
    r[:, 2, 0] = 2 * (x * z - w * y)
    r[:, 2, 1] = 2 * (y * z + w * x)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return r[0] if single else r


def rotate_quat(r_new_old, q) -> np.ndarray:
    """Attitude quaternions re-expressed after the frame rotation ``r_new_old`` (N,3,3)."""
    return dcm_to_quat(np.einsum("nij,njk->nik", r_new_old, quat_to_dcm(q)))


def slerp(q0: np.ndarray, q1: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Row-wise SLERP between [w,x,y,z] quaternions (N,4) at fractions f (N,)."""
    q0 = np.asarray(q0, float)
    q1 = np.asarray(q1, float).copy()
    f = np.asarray(f, float)[:, None]
    d = np.sum(q0 * q1, axis=1, keepdims=True)
    q1 = np.where(d < 0, -q1, q1)
    d = np.abs(d)
    th = np.arccos(np.clip(d, -1.0, 1.0))
    s = np.sin(th)
    small = s < 1e-9
    a = np.where(small, 1 - f, np.sin((1 - f) * th) / np.where(small, 1, s))
    b = np.where(small, f, np.sin(f * th) / np.where(small, 1, s))
    q = a * q0 + b * q1
    return q / np.linalg.norm(q, axis=1, keepdims=True)
