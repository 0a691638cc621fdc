"""Absolute and relative trajectory error with the conventions of evo and the TUM benchmark:
pairs by nearest timestamp within ``max_diff`` (one-to-one), Umeyama SE(3) / Sim(3) alignment
of the estimate onto the reference, RMSE of the translational residuals."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from givnav.errors import DataError
from givnav.geometry import Similarity, umeyama
from givnav.rotations import quat_to_dcm
from givnav.trajectory import Trajectory
from givnav.timeutil import associate


@dataclass
class AteResult:
    rmse_m: float
    mean_m: float
    median_m: float
    max_m: float
    n_pairs: int
    alignment: Similarity
    t: np.ndarray
    errors_m: np.ndarray  # (K,) translational error after alignment
    est_index: np.ndarray = None  # the pairs: est rows, reference rows
    ref_index: np.ndarray = None

    def as_dict(self) -> dict:
        return {"ate_rmse_m": self.rmse_m, "ate_mean_m": self.mean_m, "ate_median_m": self.median_m,
                "ate_max_m": self.max_m, "n_pairs": self.n_pairs, "scale": self.alignment.s}


def _pairs(est: Trajectory, ref: Trajectory, max_diff: float):
    ie, ir = associate(est.t, ref.t, max_diff)
    if len(ie) < 3:
        raise DataError(f"ate: only {len(ie)} pose pairs within {max_diff} s (estimate {est.t[0]:.3f}..{est.t[-1]:.3f}, "
                        f"reference {ref.t[0]:.3f}..{ref.t[-1]:.3f})")
    return ie, ir


def ate(est: Trajectory, ref: Trajectory, max_diff: float = 0.01, align: str = "se3",
        offset_s: float = 0.0) -> AteResult:
    """ATE of ``est`` against ``ref``. ``align``: 'se3' (evo -a), 'sim3' (evo -as), 'yaw'
    (rotation about the vertical + translation) or 'none'. Positions must be in comparable
    frames (both local, or both ENU)."""
    shifted = Trajectory(est.t + offset_s, est.pos, est.frame, quat=est.quat) if offset_s else est
    ie, ir = _pairs(shifted, ref, max_diff)
    pe, pr = est.pos[ie], ref.pos[ir]
    if align == "none":
        sim = Similarity(np.eye(3), np.zeros(3), 1.0)
    elif align in ("se3", "sim3", "yaw"):
        sim = umeyama(pe, pr, with_scale=align == "sim3", yaw_only=align == "yaw")
    else:
        raise DataError(f"ate: align must be se3, sim3, yaw or none, not {align!r}")
    e = np.linalg.norm(sim.apply(pe) - pr, axis=1)
    return AteResult(float(np.sqrt(np.mean(e * e))), float(e.mean()), float(np.median(e)), float(e.max()),
                     len(ie), sim, ref.t[ir], e, ie, ir)


def rpe(est: Trajectory, ref: Trajectory, delta: int = 1, max_diff: float = 0.01) -> dict:
    """Relative pose error over ``delta`` paired poses (evo_rpe, translation part, no alignment
    needed): RMSE [m] of the translation of (ref_i^-1 ref_j)^-1 (est_i^-1 est_j)."""
    if est.quat is None or ref.quat is None:
        raise DataError("rpe needs attitude (quaternions) in both trajectories")
    ie, ir = _pairs(est, ref, max_diff)
    if len(ie) <= delta:
        raise DataError(f"rpe: {len(ie)} pairs is not more than delta={delta}")
    re_, rr = quat_to_dcm(est.quat[ie]), quat_to_dcm(ref.quat[ir])
    pe, pr = est.pos[ie], ref.pos[ir]
    i, j = np.arange(len(ie) - delta), np.arange(delta, len(ie))
    de = np.einsum("nji,nj->ni", re_[i], pe[j] - pe[i])  # R_i^T (p_j - p_i)
    dr = np.einsum("nji,nj->ni", rr[i], pr[j] - pr[i])
    rel_r = np.einsum("nji,njk->nik", rr[i], rr[j])  # R_ref_i^T R_ref_j
    # translation of E = Dref^-1 Dest: Rref_ij^T (dest - dref)
    err = np.einsum("nji,nj->ni", rel_r, de - dr)
    e = np.linalg.norm(err, axis=1)
    # rotation of E: Rref_ij^T Rest_ij, its angle (evo_rpe --pose_relation angle_deg)
    rel_e = np.einsum("nji,njk->nik", re_[i], re_[j])
    cos = (np.einsum("nji,nji->n", rel_r, rel_e) - 1.0) / 2.0
    a = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return {"rpe_rmse_m": float(np.sqrt(np.mean(e * e))), "rpe_mean_m": float(e.mean()),
            "rpe_rot_rmse_deg": float(np.sqrt(np.mean(a * a))), "n_pairs": int(len(e)), "delta": delta}
