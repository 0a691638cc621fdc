"""Rigid-body helpers shared by VO, alignment and evaluation: pose inversion and Umeyama's
closed-form alignment of point sets (SE(3), Sim(3) and a yaw-plus-translation variant for
level motion). Rotations themselves live in `givnav.rotations`."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from givnav.errors import DataError


def inv_pose(t: np.ndarray) -> np.ndarray:
    """Inverse of 4x4 rigid transforms (..., 4, 4)."""
    t = np.asarray(t, dtype=np.float64)
    out = np.zeros_like(t)
    rt = np.swapaxes(t[..., :3, :3], -1, -2)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rt, t[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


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


def se3_adjoint(t_wc: np.ndarray) -> np.ndarray:
    """Adjoint of a pose for [rho, phi] perturbations: [[R, [t]x R], [0, R]]."""
    r, t = t_wc[:3, :3], t_wc[:3, 3]
    tx = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    ad = np.zeros((6, 6))
    ad[:3, :3] = r
    ad[:3, 3:] = tx @ r
    ad[3:, 3:] = r
    return ad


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
