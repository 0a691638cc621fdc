"""Vectorised geodesy on (N,3) arrays; the heavy lifting is in the Rust core.

LLH is (lat rad, lon rad, h m) on WGS84. ENU functions take an explicit reference. Rotations
live in `givnav.rotations`.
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
