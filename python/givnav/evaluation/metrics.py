"""Per-axis and horizontal accuracy metrics (paper eq. 14)."""
from __future__ import annotations

import numpy as np

from givnav.errors import DataError
from givnav.trajectory import Trajectory


def default_max_gap_s(truth: Trajectory) -> float:
    """The longest truth gap interpolated across by default: 1.5x the truth's median spacing,
    at least 1 s (a 30 s station truth interpolates over 45 s, a 100 Hz mocap over 1 s)."""
    if len(truth) < 2:
        return float("inf")
    return float(max(1.0, 1.5 * np.median(np.diff(truth.t))))


def enu_errors(est: Trajectory, truth: Trajectory, max_gap_s: float | None = None):
    """(t, (K,3) ENU errors [m]) of ``est`` against ``truth`` interpolated to its epochs, in ENU
    about the truth's first position. Epochs outside the truth or in a truth gap longer than
    ``max_gap_s`` (default :func:`default_max_gap_s`) are left out (never extrapolated). A truth
    of one epoch is a static point (a station's known coordinates): every epoch is scored
    against it."""
    ref = tuple(truth.to_llh().pos[0])
    te, ee = truth.to_enu(ref), est.to_enu(ref)
    if len(te) == 1:
        return ee.t, ee.pos - te.pos[0]
    if max_gap_s is None:
        max_gap_s = default_max_gap_s(truth)
    lo, hi = te.t[0], te.t[-1]
    m = (ee.t >= lo) & (ee.t <= hi)
    if not m.any():
        hint = ""
        off = float(np.median(ee.t) - np.median(te.t))
        if abs(abs(off) - 315_964_800) < 60:
            hint = " (they differ by the GPS-Unix epoch offset: one is on GPS time, the other on Unix time)"
        raise DataError(f"estimate {est.t[0]:.1f}..{est.t[-1]:.1f} and truth {lo:.1f}..{hi:.1f} do not overlap in time{hint}")
    i = np.clip(np.searchsorted(te.t, ee.t[m]), 1, te.t.size - 1)
    gap = te.t[i] - te.t[i - 1]
    t = ee.t[m][gap <= max_gap_s]
    tru = np.column_stack([np.interp(t, te.t, te.pos[:, k]) for k in range(3)])
    return t, ee.pos[m][gap <= max_gap_s] - tru


def attitude_unscorable(est: Trajectory, truth: Trajectory) -> str:
    """Why the attitude of ``est`` cannot be scored against ``truth`` ("" when it can)."""
    if truth.quat is None or len(truth) < 2:
        return "the truth carries no attitude (a static point, or a file without qw..qz columns or a .nav's roll/pitch/yaw)"
    if est.quat is None:
        return f"{est.name or 'the estimate'} carries no attitude (qw..qz columns or a .nav's roll/pitch/yaw)"
    if "local" in (est.frame.kind, truth.frame.kind):
        return "attitude scoring needs an estimate and a truth in a global frame (a local-frame VO is scored by ATE)"
    return ""


def attitude_errors(est: Trajectory, truth: Trajectory, max_gap_s: float | None = None):
    """(t, (K,3) roll, pitch, yaw errors [rad], yaw wrapped to +-pi) of ``est`` against
    ``truth`` interpolated to its epochs (SLERP, no gap > ``max_gap_s``), both attitudes of the
    same body in a global frame (body-to-local-ENU quaternions, compared as roll, pitch, yaw of
    body to NED, as KF-GINS prints them)."""
    from givnav.fusion.timealign import interpolate
    from givnav.rotations import ned_euler_from_enu_quat

    if why := attitude_unscorable(est, truth):
        raise DataError(why)
    e, tr = est.to_llh(), truth.to_llh()
    if max_gap_s is None:
        max_gap_s = default_max_gap_s(truth)
    _, q, ok = interpolate(tr, e.t, max_gap_s)
    ok &= np.isfinite(e.quat).all(axis=1)
    if not ok.any():
        raise DataError(f"{est.name or 'estimate'}: no epoch within the truth's attitude without a gap > {max_gap_s} s")
    d = ned_euler_from_enu_quat(e.quat[ok]) - ned_euler_from_enu_quat(q[ok])
    d = np.angle(np.exp(1j * d))
    return e.t[ok], d


def attitude_metrics(err_rad: np.ndarray) -> dict:
    """RMSE and largest absolute error [deg] of roll, pitch and yaw errors (K,3) [rad]."""
    deg = np.degrees(err_rad)
    axes = ("roll", "pitch", "yaw")
    return {"rmse_deg": {a: float(np.sqrt(np.mean(deg[:, i] ** 2))) for i, a in enumerate(axes)},
            "max_deg": {a: float(np.max(np.abs(deg[:, i]))) for i, a in enumerate(axes)}, "n": int(len(deg))}


def availability(est: Trajectory, n_solved: int) -> float:
    """Solved epochs over the epochs the solver was given: ``est.epochs_given`` where the file
    says (givnav SPP), else the epochs the estimate's own median rate puts in its span."""
    given = est.epochs_given
    if given is None:
        if len(est) < 2:
            return 1.0
        dt = float(np.median(np.diff(est.t)))
        given = int(round((est.t[-1] - est.t[0]) / dt)) + 1 if dt > 0 else len(est)
    return float(min(1.0, n_solved / max(given, 1)))


def horizontal_metrics(err_enu: np.ndarray) -> dict:
    """{'std_m': {e, n, h}, 'rmse_m': {e, n, h}}: h = sqrt(e^2 + n^2) (eq. 14)."""
    e, n = err_enu[:, 0], err_enu[:, 1]
    std_e, std_n = float(np.std(e)), float(np.std(n))
    rmse_e, rmse_n = float(np.sqrt(np.mean(e * e))), float(np.sqrt(np.mean(n * n)))
    return {
        "std_m": {"e": std_e, "n": std_n, "h": float(np.hypot(std_e, std_n))},
        "rmse_m": {"e": rmse_e, "n": rmse_n, "h": float(np.hypot(rmse_e, rmse_n))},
        "n": int(err_enu.shape[0]),
    }


def challenge_metric(err_enu: np.ndarray) -> dict:
    """The Google Smartphone Decimeter Challenge score: the mean of the 50th and 95th
    percentile horizontal errors [m] (beside eq. 14's RMSE, which one bad stretch dominates)."""
    h = np.hypot(err_enu[:, 0], err_enu[:, 1])
    p50, p95 = (float(np.percentile(h, q)) for q in (50, 95))
    return {"p50_m": p50, "p95_m": p95, "score_m": 0.5 * (p50 + p95)}


def improvement_pct(base: float, new: float) -> float:
    """How much smaller `new` is than `base`, in percent of `base` (the paper's tables)."""
    return float(100.0 * (base - new) / base) if base > 0 else float("nan")
