"""Placing relative VO poses in the absolute ENU frame with GNSS (or integrated-navigation)
positions: Umeyama SE(3) / Sim(3) over an initial window or the whole overlap, or a yaw plus
translation variant for a level VO frame; outlier fixes are trimmed iteratively. The residual
deviation after alignment is the paper's Figure 2."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from givnav.errors import DataError
from givnav.fusion.timealign import check_overlap, interpolate
from givnav.geometry import Similarity, umeyama
from givnav.rotations import dcm_to_quat, quat_to_dcm
from givnav.trajectory import Frame, Trajectory


@dataclass
class VoAlignment:
    transform: Similarity  # ENU = s R vo + t
    ref_llh: tuple
    t: np.ndarray  # epochs used for the fit (reference epochs)
    deviation_enu: np.ndarray  # (K,3) reference - aligned VO at those epochs [m]
    used: np.ndarray  # (K,) bool: kept by the outlier trimming
    mode: str

    @property
    def rms_m(self) -> dict:
        d = self.deviation_enu[self.used]
        r = np.sqrt(np.mean(d * d, axis=0))
        return {"e": float(r[0]), "n": float(r[1]), "u": float(r[2]), "h": float(np.hypot(r[0], r[1]))}

    def apply(self, vo: Trajectory) -> Trajectory:
        """VO (local frame) -> ENU about ``ref_llh``; attitudes rotated too."""
        pos = self.transform.apply(vo.pos)
        quat = None
        if vo.quat is not None:
            quat = dcm_to_quat(np.einsum("ij,njk->nik", self.transform.r, quat_to_dcm(vo.quat)))
        return Trajectory(vo.t, pos, Frame.enu(self.ref_llh), quat=quat, extra=dict(vo.extra), name=vo.name + "_enu")

    def summary(self) -> str:
        r = self.rms_m
        return (f"{self.mode} alignment on {int(self.used.sum())}/{len(self.used)} fixes, scale {self.transform.s:.4f}, "
                f"yaw {np.degrees(self.transform.yaw_rad):.1f} deg; deviation RMS E {r['e']:.2f} N {r['n']:.2f} U {r['u']:.2f} m")


def align_vo(vo: Trajectory, ref: Trajectory, mode: str = "se3", window_s: float | None = None,
             max_gap_s: float = 3.0, trim_sigma: float = 3.0, iterations: int = 5, ref_llh=None) -> VoAlignment:
    """Fits ENU = s R vo + t against ``ref`` (a global trajectory: SPP or integrated navigation),
    using ``ref``'s epochs within the first ``window_s`` seconds of overlap (None: all), at which
    VO is interpolated (no gap longer than ``max_gap_s``). Fixes whose residual exceeds
    ``trim_sigma`` robust sigmas are dropped and the fit repeated."""
    if mode not in ("se3", "sim3", "yaw"):
        raise DataError(f"align: mode must be se3, sim3 or yaw, not {mode!r}")
    if vo.frame.kind != "local":
        raise DataError(f"align: VO must be in a local frame, got {vo.frame.describe()}")
    lo, hi = check_overlap(vo, ref, "VO and reference positions")
    ref_llh = tuple(ref_llh) if ref_llh is not None else tuple(ref.to_llh().pos[0])
    r_enu = ref.to_enu(ref_llh)
    m = (r_enu.t >= lo) & (r_enu.t <= hi)
    if window_s is not None:
        m &= r_enu.t <= lo + window_s
    t = r_enu.t[m]
    dst = r_enu.pos[m]
    src, _, ok = interpolate(vo, t, max_gap_s)
    t, src, dst = t[ok], src[ok], dst[ok]
    need = 2 if mode == "yaw" else 3
    if len(t) < need + 2:
        raise DataError(f"align: only {len(t)} reference epochs overlap VO without gaps (need {need + 2})")
    used = np.ones(len(t), bool)
    for _ in range(max(1, iterations)):
        sim = umeyama(src[used], dst[used], with_scale=mode == "sim3", yaw_only=mode == "yaw")
        res = np.linalg.norm(dst - sim.apply(src), axis=1)
        sigma = 1.4826 * np.median(np.abs(res[used] - np.median(res[used]))) + np.median(res[used])
        new = res <= max(trim_sigma * sigma, 1e-6)
        if new.sum() < need + 2 or np.array_equal(new, used):
            break
        used = new
    sim = umeyama(src[used], dst[used], with_scale=mode == "sim3", yaw_only=mode == "yaw")
    return VoAlignment(sim, ref_llh, t, dst - sim.apply(src), used, mode)


def align_segments(vo: Trajectory, ref: Trajectory, mode: str = "se3", min_fixes: int = 10, **kw):
    """Aligns each VO segment (``vo.extra['segment']``: pieces between tracking losses, each
    in its own start frame) on its own. Returns (ENU trajectory of the segments that could be
    aligned, {segment: VoAlignment}, {segment: reason it was skipped})."""
    seg = np.asarray(vo.extra.get("segment", np.zeros(len(vo))), float)
    parts, fits, skipped = [], {}, {}
    ref_llh = kw.pop("ref_llh", None) or tuple(ref.to_llh().pos[0])
    for s in np.unique(seg):
        piece = vo.select(seg == s)
        try:
            al = align_vo(piece, ref, mode=mode, ref_llh=ref_llh, **kw)
        except DataError as e:
            skipped[int(s)] = str(e)
            continue
        if int(al.used.sum()) < min_fixes:
            skipped[int(s)] = f"only {int(al.used.sum())} fixes overlap (need {min_fixes})"
            continue
        fits[int(s)] = al
        parts.append(al.apply(piece))
    if not parts:
        raise DataError("align: no VO segment overlaps enough reference fixes: " + "; ".join(f"segment {k}: {v}" for k, v in skipped.items()))
    t = np.concatenate([p.t for p in parts])
    order = np.argsort(t, kind="stable")
    pos = np.vstack([p.pos for p in parts])[order]
    quat = np.vstack([p.quat for p in parts])[order] if all(p.quat is not None for p in parts) else None
    extra = {k: np.concatenate([np.asarray(p.extra[k], float) for p in parts])[order] for k in parts[0].extra if all(k in p.extra for p in parts)}
    return Trajectory(t[order], pos, Frame.enu(ref_llh), quat=quat, extra=extra, name="vo_enu"), fits, skipped
