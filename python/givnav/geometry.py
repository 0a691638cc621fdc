"""Rigid-body helpers shared by VO, alignment and evaluation: rotation <-> quaternion (Hamilton,
[w, x, y, z]), pose inversion, SLERP, and Umeyama's closed-form alignment of point sets
(SE(3), Sim(3) and a yaw-plus-translation variant for level motion)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from givnav.errors import DataError


def rot_to_quat(r: np.ndarray) -> np.ndarray:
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


def quat_to_rot(q: np.ndarray) -> np.ndarray:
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


def inv_pose(t: np.ndarray) -> np.ndarray:
    """Inverse of 4x4 rigid transforms (..., 4, 4)."""
    t = np.asarray(t, dtype=np.float64)
    out = np.zeros_like(t)
    rt = np.swapaxes(t[..., :3, :3], -1, -2)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rt, t[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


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


@dataclass
class Similarity:
    """x_dst = s R x_src + t."""

    r: np.ndarray
    t: np.ndarray
    s: float = 1.0

    def apply(self, x: np.ndarray) -> np.ndarray:
        return self.s * (np.asarray(x) @ self.r.T) + self.t

    def apply_rot(self, r: np.ndarray) -> np.ndarray:
        return self.r @ r

    @property
    def yaw_rad(self) -> float:
        return float(np.arctan2(self.r[1, 0], self.r[0, 0]))


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = False, yaw_only: bool = False,
            weights: np.ndarray | None = None) -> Similarity:
    """Least-squares (s,) R, t with dst ~ s R src + t (Umeyama 1991), as evo aligns.
    ``yaw_only`` restricts R to a rotation about z (level motion in ENU: x=east, y=north, up=z)."""
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3:
        raise DataError(f"umeyama: expected two (N,3) arrays of equal shape, got {src.shape} and {dst.shape}")
    need = 2 if yaw_only else 3
    if len(src) < need:
        raise DataError(f"umeyama: need at least {need} point pairs, got {len(src)}")
    w = np.ones(len(src)) if weights is None else np.asarray(weights, float)
    w = w / w.sum()
    mu_s = w @ src
    mu_d = w @ dst
    xs, xd = src - mu_s, dst - mu_d
    if yaw_only:
        a = w @ (xs[:, 0] * xd[:, 1] - xs[:, 1] * xd[:, 0])
        b = w @ (xs[:, 0] * xd[:, 0] + xs[:, 1] * xd[:, 1])
        yaw = np.arctan2(a, b)
        c, s_ = np.cos(yaw), np.sin(yaw)
        r = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
        var = w @ np.sum(xs * xs, axis=1)
        scale = float((b * c + a * s_ + w @ (xs[:, 2] * xd[:, 2])) / var) if with_scale and var > 0 else 1.0
    else:
        cov = (xd * w[:, None]).T @ xs
        u, d, vt = np.linalg.svd(cov)
        sgn = np.eye(3)
        if np.linalg.det(u) * np.linalg.det(vt) < 0:
            sgn[2, 2] = -1.0
        r = u @ sgn @ vt
        var = w @ np.sum(xs * xs, axis=1)
        scale = float(np.trace(np.diag(d) @ sgn) / var) if with_scale and var > 0 else 1.0
    t = mu_d - scale * r @ mu_s
    return Similarity(r, t, scale)
