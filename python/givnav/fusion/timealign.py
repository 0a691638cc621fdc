"""Time alignment of asynchronous streams: VO keyframes at irregular times against 1 Hz
integrated navigation. Positions are interpolated linearly and attitudes by SLERP, never across
a gap longer than ``max_gap_s`` and never extrapolated; what cannot be interpolated is marked."""
from __future__ import annotations

import numpy as np

from givnav.errors import DataError
from givnav.rotations import slerp
from givnav.trajectory import Trajectory


def check_overlap(a: Trajectory, b: Trajectory, what: str = "streams") -> tuple:
    """The common time span; a DataError printing both spans when there is none."""
    lo, hi = max(a.t[0], b.t[0]), min(a.t[-1], b.t[-1])
    if not len(a) or not len(b) or hi <= lo:
        raise DataError(f"{what} do not overlap in time: {a.name or 'first'} {a.t[0]:.3f}..{a.t[-1]:.3f} s, "
                        f"{b.name or 'second'} {b.t[0]:.3f}..{b.t[-1]:.3f} s")
    return lo, hi


def bracket(t_src: np.ndarray, t_query: np.ndarray, max_gap_s: float):
    """(i0, i1, frac, ok): neighbours in ``t_src`` of each query time and whether it may be
    interpolated (inside the span, bracketing samples no more than ``max_gap_s`` apart)."""
    t_src = np.asarray(t_src, float)
    t_query = np.asarray(t_query, float)
    if t_src.size < 2:
        z = np.zeros(t_query.size, int)
        ok = np.isin(t_query, t_src)
        return z, z, np.zeros(t_query.size), ok
    i1 = np.clip(np.searchsorted(t_src, t_query, side="right"), 1, t_src.size - 1)
    i0 = i1 - 1
    dt = t_src[i1] - t_src[i0]
    frac = np.where(dt > 0, (t_query - t_src[i0]) / np.where(dt > 0, dt, 1.0), 0.0)
    inside = (t_query >= t_src[0]) & (t_query <= t_src[-1])
    ok = inside & (dt <= max_gap_s)
    return i0, i1, np.clip(frac, 0.0, 1.0), ok


def interpolate(traj: Trajectory, t_query, max_gap_s: float = 1.0) -> tuple:
    """(positions (Q,3), quaternions (Q,4) or None, ok (Q,)) of ``traj`` at ``t_query``; rows
    that may not be interpolated hold NaN."""
    i0, i1, f, ok = bracket(traj.t, t_query, max_gap_s)
    p = traj.pos[i0] + (traj.pos[i1] - traj.pos[i0]) * f[:, None]
    p[~ok] = np.nan
    q = None
    if traj.quat is not None:
        q = slerp(traj.quat[i0], traj.quat[i1], f)
        q[~ok] = np.nan
    return p, q, ok


def resample(traj: Trajectory, t_query, max_gap_s: float = 1.0, keep_missing: bool = False) -> Trajectory:
    """``traj`` at ``t_query`` (same frame); rows that cannot be interpolated are dropped, or
    kept as NaN with ``keep_missing``."""
    t_query = np.asarray(t_query, float)
    p, q, ok = interpolate(traj, t_query, max_gap_s)
    m = np.ones(t_query.size, bool) if keep_missing else ok
    if not m.any():
        raise DataError(f"resample: no epoch of {t_query[0]:.3f}..{t_query[-1]:.3f} s lies within "
                        f"{traj.name or 'the trajectory'} ({traj.t[0]:.3f}..{traj.t[-1]:.3f} s) without a gap > {max_gap_s} s")
    extra = {"interpolated": ok[m].astype(float)}
    return Trajectory(t_query[m], p[m], traj.frame, quat=None if q is None else q[m], extra=extra, name=traj.name)
