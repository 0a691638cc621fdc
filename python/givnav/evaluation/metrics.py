"""Per-axis and horizontal accuracy metrics (paper eq. 14)."""
from __future__ import annotations

import numpy as np

from givnav.errors import DataError
from givnav.trajectory import Trajectory


def enu_errors(est: Trajectory, truth: Trajectory, max_gap_s: float = 1.0):
    """(t, (K,3) ENU errors [m]) of ``est`` against ``truth`` interpolated to its epochs, in ENU
    about the truth's first position. Epochs outside the truth or in a truth gap longer than
    ``max_gap_s`` are left out (never extrapolated)."""
    ref = tuple(truth.to_llh().pos[0])
    te, ee = truth.to_enu(ref), est.to_enu(ref)
    lo, hi = te.t[0], te.t[-1]
    m = (ee.t >= lo) & (ee.t <= hi)
    if not m.any():
        raise DataError(f"estimate {est.t[0]:.1f}..{est.t[-1]:.1f} and truth {lo:.1f}..{hi:.1f} do not overlap in time")
    i = np.clip(np.searchsorted(te.t, ee.t[m]), 1, te.t.size - 1)
    gap = te.t[i] - te.t[i - 1]
    t = ee.t[m][gap <= max_gap_s]
    tru = np.column_stack([np.interp(t, te.t, te.pos[:, k]) for k in range(3)])
    return t, ee.pos[m][gap <= max_gap_s] - tru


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
