"""GNSS/IMU/visual fusion: the second adaptive filter (paper eq. 12-13, Rust core) over the
integrated navigation and the ENU-aligned VO, joined at the navigation epochs."""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from givnav import _core
from givnav.errors import ConfigError, DataError
from givnav.fusion.timealign import check_overlap, interpolate
from givnav.trajectory import Frame, Trajectory

NO_VIS, ACCEPTED, REJECTED = (_core.VISUAL_FLAGS.index(f) for f in ("no_vis", "accepted", "rejected"))


@dataclass
class VisualFusionConfig:
    #: PSD of the white acceleration of the VO error [m^2/s^3]: how fast VO drift may change
    q_vel_psd_m2_s3: float = 1e-4
    #: std of the aligned VO's initial position error (the alignment's uncertainty) [m]
    init_pos_std_m: float = 1.0
    init_vel_std_mps: float = 0.05
    #: VO position noise added to the navigation's nominal R [m]
    vis_std_m: float = 0.05
    adaptive: bool = True
    fading_b: float = 0.97
    r_floor_m2: float = 0.01
    #: chi-square gate (3 dof) on the innovation; 0 disables it
    gate_chi2: float = 0.0
    #: Rauch-Tung-Striebel backward pass after the (causal, paper) filter: for batch
    #: reprocessing, every epoch then draws on the whole log
    smooth: bool = False
    #: VO is interpolated to a navigation epoch only inside keyframe gaps up to this [s]
    max_gap_s: float = 2.0
    #: navigation position std used where the trajectory carries no covariance [m]
    default_nav_std_m: float = 3.0

    def to_core(self) -> "_core.VisualCoreConfig":
        """The typed SI configuration the Rust filter runs with."""
        return _core.VisualCoreConfig(
            q_vel_psd_m2_s3=float(self.q_vel_psd_m2_s3), init_pos_std_m=float(self.init_pos_std_m),
            init_vel_std_mps=float(self.init_vel_std_mps), vis_std_m=float(self.vis_std_m), adaptive=bool(self.adaptive),
            fading_b=float(self.fading_b), r_floor_m2=float(self.r_floor_m2), gate_chi2=float(self.gate_chi2),
            smooth=bool(self.smooth),
        )

    @staticmethod
    def rgbd_local_map(fading_b: float = 0.97) -> "VisualFusionConfig":
        """For givnav's own RGB-D VO (local-map tracking, metric depth): it drifts about 0.4 %
        of the distance walked (measured on the rendered walks: 0.6 m over 220 m), i.e. a
        velocity error near 0.005 m/s at walking pace that changes slowly."""
        return VisualFusionConfig(init_vel_std_mps=0.005, q_vel_psd_m2_s3=1e-6, fading_b=fading_b)

    @classmethod
    def from_dict(cls, d: dict) -> "VisualFusionConfig":
        bad = set(d) - set(cls.__dataclass_fields__)
        if bad:
            raise ConfigError(f"fusion: unknown keys {sorted(bad)}; expected some of {sorted(cls.__dataclass_fields__)}")
        return cls(**d)


@dataclass
class FusionResult:
    fused: Trajectory  # ENU about ref_llh, at the navigation epochs
    flag: np.ndarray  # NO_VIS / ACCEPTED / REJECTED per epoch
    vo_error_enu: np.ndarray  # (K,3) estimated VO position error dr_vis [m]
    nis: np.ndarray
    r_diag: np.ndarray  # (K,3) R used [m^2]
    fallbacks: int
    resets: int

    def summary(self) -> str:
        n = len(self.flag)
        a, r, v = (int((self.flag == k).sum()) for k in (ACCEPTED, REJECTED, NO_VIS))
        return (f"{n} epochs: {a} fused, {r} gated out, {v} without VO (navigation kept); "
                f"{self.resets} VO segment reset(s), {self.fallbacks} adaptive-R fallback(s)")


def fuse(nav: Trajectory, vo_enu: Trajectory, config: VisualFusionConfig | None = None, ref_llh=None) -> FusionResult:
    """Fuses integrated navigation ``nav`` (any global frame, with covariance if known) with VO
    already in ENU (``align_vo(...).apply``). Output at the navigation epochs in the VO's ENU
    frame; epochs without VO keep the navigation position. ``vo_enu.extra['segment']`` marks
    re-aligned VO pieces (their errors restart)."""
    cfg = config or VisualFusionConfig()
    if vo_enu.frame.kind != "enu":
        raise DataError(f"fuse: VO must be aligned to ENU first (align_vo), got {vo_enu.frame.describe()}")
    check_overlap(nav, vo_enu, "integrated navigation and VO")
    ref = tuple(ref_llh) if ref_llh is not None else vo_enu.frame.ref_llh
    n_enu = nav.to_enu(ref)
    vis, _, ok = interpolate(vo_enu, n_enu.t, cfg.max_gap_s)
    seg = np.zeros(len(n_enu))
    if "segment" in vo_enu.extra:
        i = np.clip(np.searchsorted(vo_enu.t, n_enu.t, side="right") - 1, 0, len(vo_enu) - 1)
        seg = np.asarray(vo_enu.extra["segment"], float)[i]
    if n_enu.cov is not None:
        std = np.sqrt(np.clip(np.diagonal(n_enu.cov, axis1=1, axis2=2), 0, None))
        std = np.where(np.isfinite(std) & (std > 0), std, cfg.default_nav_std_m)
    else:
        std = np.full((len(n_enu), 3), cfg.default_nav_std_m)
    rows = np.column_stack([n_enu.t, seg, ok.astype(float), np.where(ok[:, None], vis, 0.0), n_enu.pos, std])
    out = _core.visual_run(np.ascontiguousarray(rows), cfg.to_core())
    fused = Trajectory(n_enu.t, out.fused, Frame.enu(ref), extra={"flag": out.flag.astype(float)}, name="fused")
    return FusionResult(fused, out.flag, out.state[:, :3], out.nis, out.r_diag, out.fallbacks, out.resets)


def vo_velocity_updates(vo_enu: Trajectory, pos_std_m: float = 0.05, keyframes_only: bool = True,
                        min_dt_s: float = 0.2) -> np.ndarray:
    """The second mode: VO displacement between consecutive (key)frames as an average-velocity
    observation at the interval's midpoint, for the 21-state filter's velocity update.
    ``pos_std_m`` is the VO's relative position noise between the two frames.
    Returns (K,7) [t, vN, vE, vD, std N, E, D] in m/s (NED, as the filter takes it)."""
    tr = vo_enu
    if keyframes_only and "keyframe" in tr.extra:
        tr = tr.select(np.asarray(tr.extra["keyframe"]) > 0)
    # thin to at least min_dt apart so each observation has a displacement well above VO noise
    keep = [0]
    for i in range(1, len(tr)):
        if tr.t[i] - tr.t[keep[-1]] >= min_dt_s:
            keep.append(i)
    t, p = tr.t[keep], tr.pos[keep]
    if len(t) < 2:
        return np.empty((0, 7))
    seg = np.asarray(tr.extra.get("segment", np.zeros(len(tr))), float)[keep]
    dt = np.diff(t)
    v = np.diff(p, axis=0) / dt[:, None]
    same = np.diff(seg) == 0
    tm = 0.5 * (t[1:] + t[:-1])
    # an average velocity from two VO positions of relative std s has std sqrt(2) s / dt
    s = np.sqrt(2.0) * pos_std_m / dt
    out = np.column_stack([tm, v[:, 1], v[:, 0], -v[:, 2], s, s, s])[same]
    return np.ascontiguousarray(out)
