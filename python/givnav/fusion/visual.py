"""GNSS/IMU/visual fusion: the second adaptive filter (paper eq. 12-13, Rust core) over the
integrated navigation and the ENU-aligned VO, joined at the navigation epochs."""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from givnav import _core, rotations
from givnav.errors import ConfigError, DataError
from givnav.fusion.timealign import check_overlap, interpolate
from givnav.geometry import umeyama
from givnav.trajectory import Frame, Trajectory

NO_VIS, ACCEPTED, REJECTED = (_core.VISUAL_FLAGS.index(f) for f in ("no_vis", "accepted", "rejected"))


@dataclass
class VisualFusionConfig:
    """The second filter (eq. 12-13). The VO error walks with the VO's own covariance (see
    `givnav.vo`); the navigation's slowly varying error is Gauss-Markov, its std, correlation
    time and the white noise chosen by maximum likelihood from the run itself unless given."""

    #: PSD of white acceleration on the VO velocity error beyond what the VO's covariance
    #: says [m^2/s^3] (0: the covariance alone)
    q_vel_psd_m2_s3: float = 0.0
    init_vel_std_mps: float = 1e-3
    #: the VO's covariance increments are multiplied by this (1: as the VO reports them);
    #: None: chosen by maximum likelihood over `fit_vo_cov_scale` with the navigation model
    #: (a VO whose covariance is optimistic -- scale or heading drift it does not model --
    #: is then trusted as little as its innovations say). The grid starts at 1: a covariance
    #: from the normal equations is a Cramer-Rao bound, the VO is never better than it says
    vo_cov_scale: float | None = None
    fit_vo_cov_scale: tuple = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0)
    #: VO without a covariance (an ORB-SLAM2 file): its position error walks by this much per
    #: sqrt(metre) travelled -- 0.1 is 1 m after 100 m, the 1 % drift ORB-SLAM2-class RGB-D VO
    #: shows on the TUM benchmark
    default_vo_drift_m_per_sqrt_m: float = 0.1
    #: the aligned VO's initial error std where the alignment does not say [m]
    default_align_std_m: float = 1.0
    #: the aligned VO's heading and scale errors as states (dpsi_vis, ds_vis: each VO step
    #: turned and stretched by them), the heading's prior the alignment's own yaw std about the
    #: point it pins. Off by default, a trade: on the demo's walks (seeds 1-18, VO with its
    #: covariance) the extra freedom lets the navigation's correlated error in (causal fused /
    #: GNSS/IMU, mean 0.725 -> 0.756); on a VO without a covariance (the accuracy matrix's
    #: fusion rows) it helps on average (1.091 -> 1.043), and on field walks whose VO heading
    #: drifts (smoothed 2.81 -> 2.45 m, 1.94 -> 1.85 m with the heading walk by likelihood).
    #: "auto": with or without them, whichever the run's own innovations favour by BIC (the
    #: -2 log-likelihood of each model's best fit, plus ln(n) for the heading walk when it is
    #: fitted, n the horizontal innovations scored; the states' priors are integrated out, so
    #: their own cost is in the likelihood already)
    align_heading: bool | str = False
    #: the VO's heading error walks by this per sqrt(metre) travelled [rad/sqrt(m)] (with
    #: `align_heading`); None (or "fit" in a TOML file): chosen by maximum likelihood over
    #: `fit_yaw_walk`
    yaw_walk_rad_per_sqrt_m: float | None = 0.0
    fit_yaw_walk: tuple = (0.0, 0.001, 0.003, 0.01)
    #: std of the aligned VO's scale error (with `align_heading`; 0: none). 1 %: the
    #: depth-scale calibration error of structured-light RGB-D sensors (Khoshelham & Elberink
    #: 2012, Kinect: ~1 % of range)
    scale_std: float = 0.01
    #: the VO camera's heading against the navigation body's as a measurement of the VO's
    #: heading error (with `align_heading`; issue #26 item 2): z = dpsi_vis + c_head - dpsi_nav
    #: per epoch, taken relative to the segment's first epoch (so the camera's mounting need not
    #: be known: c_head is a state); the navigation's heading error dpsi_nav a Gauss-Markov
    #: state with the navigation's own heading std and its position error's correlation time
    #: (taken as white, a smooth heading error reads as VO drift). The VO's heading drift is
    #: then a rate state dw_vis, a constant per segment (prior
    #: `heading_rate_std_rad_s`: 0.01 rad/s = 0.57 deg/s, wider than any VO worth fusing) with
    #: an optional random walk `heading_rate_rw_rad_s_sqrt_s`. Off by default: on the accuracy
    #: matrix's fusion rows it is a trade (see README)
    heading_measurement: bool = False
    heading_rate_std_rad_s: float = 0.01
    heading_rate_rw_rad_s_sqrt_s: float = 0.0
    #: a heading measurement's white noise beyond the navigation's heading std [deg]
    heading_white_deg: float = 0.5
    #: the camera's axes in the body frame (3x3, camera-to-body), where the rig's mounting is
    #: calibrated: the heading measurement is then taken against it and its offset c_head's
    #: prior is `camera_to_body_std_deg`; None: unknown, relative to each segment's first epoch
    camera_to_body: tuple | None = None
    camera_to_body_std_deg: float = 1.0
    #: the alignment fits the whole segment, so it pins the VO error's mean over it, not its
    #: value at the start. True (default): the filter pins the VO's error (state dr_pin, prior
    #: the alignment's std) where the VO walk has run half its variance over the segment, and
    #: before that epoch the error runs back from it as a Brownian bridge (the start's prior
    #: is the alignment's variance plus the half walk). So a large first innovation -- a
    #: GNSS/IMU still converging, a VO whose drift the alignment centred -- is read as the walk
    #: it is and is not locked into the navigation's constant error b_nav, which the offset over
    #: the whole segment then determines. False: the start carries only the alignment's std
    #: (the model before issue #26's fix). Measured, causal fused / GNSS/IMU worst and runs
    #: >= 1: demo walks (VO with its covariance, seeds 1-18) 1.30, 2 -> 0.93, 0; the accuracy
    #: matrix's fusion rows (no covariance) seeds 1-12 2.39, 32 -> 1.40, 17, held-out seeds
    #: 13-24 1.89, 26 -> 1.31, 21. The smoothed result gains less (smoothed / the better
    #: input, mean: demo walks 1.008 -> 1.056, matrix 1.333 -> 1.198 and 1.157 -> 1.179)
    align_pins_mean: bool = True
    #: the navigation error model; None: maximum likelihood over `fit_*` grids
    nav_sigma_h_m: float | None = None
    nav_tau_s: float | None = None
    white_std_m: float | None = None
    #: vertical std of the navigation error as a multiple of the horizontal
    nav_vertical_ratio: float = 3.0
    #: a constant error of the navigation over each VO segment, its prior variance per axis
    #: the square of the mean offset between the aligned VO and the navigation there: that
    #: offset is the alignment's error or the navigation's bias, the innovations cannot say
    #: which, and the navigation's bias can be as large as the whole offset. False: no such
    #: state -- the offset is all given to the VO and the navigation's bias is kept
    nav_bias: bool = True
    fit_sigma_m: tuple = (0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)
    #: correlation times tried, those up to the VO's span only: an error correlated for
    #: longer than the run is a constant offset, which the alignment's uncertainty covers
    fit_tau_s: tuple = (5.0, 10.0, 20.0, 40.0, 80.0, 160.0, 320.0, 640.0)
    fit_white_m: tuple = (0.1, 0.3, 1.0)
    #: eq. (13): adapt the white R with eq. (10)-(11)
    adaptive: bool = True
    fading_b: float = 0.97
    r_floor_m2: float = 1e-4
    #: chi-square gate (3 dof) on the innovation; 0 disables it
    gate_chi2: float = 0.0
    #: Rauch-Tung-Striebel backward pass after the (causal, paper) filter: for batch
    #: reprocessing, every epoch then draws on the whole log
    smooth: bool = False
    #: VO is interpolated to a navigation epoch only inside keyframe gaps up to this [s]
    max_gap_s: float = 2.0

    def __post_init__(self):
        if self.align_heading not in (True, False, "auto"):
            raise ConfigError(f"fusion: align_heading must be true, false or \"auto\", got {self.align_heading!r}")
        if self.heading_measurement and self.align_heading == "auto":
            raise ConfigError("fusion: align_heading = \"auto\" chooses the heading states by the position innovations' "
                              "likelihood, which a heading measurement's own innovations would tilt; set "
                              "align_heading = true with heading_measurement")
        if not self.align_heading and (self.yaw_walk_rad_per_sqrt_m != 0.0 or self.scale_std != 0.01):
            raise ConfigError("fusion: yaw_walk_rad_per_sqrt_m and scale_std model the VO's heading and scale errors, "
                              "which are states only with align_heading = true")
        if self.heading_measurement and not self.align_heading:
            raise ConfigError("fusion: heading_measurement measures the VO's heading error, a state only with align_heading = true")
        if self.camera_to_body is not None:
            if not self.heading_measurement:
                raise ConfigError("fusion: camera_to_body is the mounting the heading measurement is taken against; "
                                  "set heading_measurement = true")
            m = np.asarray(self.camera_to_body, float)
            if m.shape != (3, 3) or not np.allclose(m @ m.T, np.eye(3), atol=1e-6) or not np.linalg.det(m) > 0:
                raise ConfigError(f"fusion: camera_to_body must be a 3x3 rotation (camera axes in the body frame), "
                                  f"got {self.camera_to_body!r}")
            self.camera_to_body = tuple(tuple(float(v) for v in row) for row in m)
        for name in ("heading_rate_std_rad_s", "heading_rate_rw_rad_s_sqrt_s", "heading_white_deg", "camera_to_body_std_deg"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(f"fusion: {name} must be finite and >= 0, got {v!r}")

    def to_core(self, nav_sigma_h_m: float | None = None, nav_tau_s: float | None = None,
                white_std_m: float | None = None, vo_cov_scale: float | None = None,
                yaw_walk: float | None = None) -> "_core.VisualCoreConfig":
        """The typed SI configuration the Rust filter runs with (the navigation error model and
        the VO variance scale as given here, else as fitted)."""
        sig = float(nav_sigma_h_m if nav_sigma_h_m is not None else (self.nav_sigma_h_m or 3.0))
        return _core.VisualCoreConfig(
            q_vel_psd_m2_s3=float(self.q_vel_psd_m2_s3), init_vel_std_mps=float(self.init_vel_std_mps),
            nav_sigma_h_m=sig, nav_sigma_v_m=sig * float(self.nav_vertical_ratio),
            nav_tau_s=float(nav_tau_s if nav_tau_s is not None else (self.nav_tau_s or 30.0)),
            white_std_m=float(white_std_m if white_std_m is not None else (self.white_std_m or 0.3)),
            adaptive=bool(self.adaptive), fading_b=float(self.fading_b), r_floor_m2=float(self.r_floor_m2),
            gate_chi2=float(self.gate_chi2), smooth=bool(self.smooth),
            vo_var_scale=float(vo_cov_scale if vo_cov_scale is not None else (self.vo_cov_scale or 1.0)),
            yaw_walk_rad_per_sqrt_m=float(yaw_walk if yaw_walk is not None else (self.yaw_walk_rad_per_sqrt_m or 0.0))
            if self.align_heading else 0.0,
            scale_std=float(self.scale_std) if self.align_heading else 0.0,
            heading_rate_std_rad_s=float(self.heading_rate_std_rad_s) if self.heading_measurement else 0.0,
            heading_rate_rw_rad_s_sqrt_s=float(self.heading_rate_rw_rad_s_sqrt_s) if self.heading_measurement else 0.0,
            heading_white_rad=float(np.radians(self.heading_white_deg)),
            heading_offset_std_rad=float(np.radians(self.camera_to_body_std_deg)) if self.camera_to_body is not None else 0.0,
        )

    @classmethod
    def from_dict(cls, d: dict) -> "VisualFusionConfig":
        from givnav.units import nearest_key

        known = set(cls.__dataclass_fields__)
        for k in d:
            if k not in known:
                raise ConfigError(f"fusion: unknown key {k!r}{nearest_key(k, known)}")
        d = dict(d)
        if d.get("yaw_walk_rad_per_sqrt_m") == "fit":  # TOML has no None
            d["yaw_walk_rad_per_sqrt_m"] = None
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


@dataclass
class FusionResult:
    fused: Trajectory  # ENU about ref_llh, at the navigation epochs
    flag: np.ndarray  # NO_VIS / ACCEPTED / REJECTED per epoch
    vo_error_enu: np.ndarray  # (K,3) estimated VO position error dr_vis [m]
    nis: np.ndarray
    r_diag: np.ndarray  # (K,3) R used [m^2]
    fallbacks: int
    resets: int
    #: the navigation error model used: sigma_h [m], tau [s], white [m], and whether fitted
    nav_model: dict = field(default_factory=dict)
    #: std of the fused position (the VO error's) per epoch, ENU [m]
    std_enu: np.ndarray | None = None
    #: with `align_heading`: per VO segment, the heading and scale corrections the filter
    #: estimated for the aligned VO at the segment's last epoch, with their stds:
    #: {segment: (dpsi [deg], its std [deg], ds, its std)}
    heading: dict = field(default_factory=dict)
    #: the adaptive R of eq. (13): {"on": bool, "adapted": updates whose R the innovations set,
    #: "not_identifiable": updates where the prediction's variance H P H^T exceeded the nominal
    #: R, so that the innovations could not measure R and the nominal one stood}
    adaptive: dict = field(default_factory=dict)
    #: with `heading_measurement`: per VO segment, the VO's heading rate the filter estimated
    #: at its last epoch, with its std: {segment: (rate [deg/min], std [deg/min])}
    heading_rate: dict = field(default_factory=dict)

    def summary(self) -> str:
        n = len(self.flag)
        a, r, v = (int((self.flag == k).sum()) for k in (ACCEPTED, REJECTED, NO_VIS))
        m = self.nav_model
        how = "fitted" if m.get("fitted") else "given"
        return (f"{n} epochs: {a} fused, {r} gated out, {v} without VO (navigation kept); "
                f"{self.resets} VO segment reset(s), {self._adaptive_note()}; navigation error ({how}) "
                f"{m.get('sigma_h_m', float('nan')):.2f} m over {m.get('tau_s', float('nan')):.0f} s + white {m.get('white_m', float('nan')):.2f} m"
                f", VO variance x{m.get('vo_cov_scale', float('nan')):g}"
                f", VO heading walk {1e3 * m.get('yaw_walk_rad_per_sqrt_m', float('nan')):g} mrad/sqrt(m)"
                + (f"; VO heading model {'chosen' if m['align_heading'] else 'not chosen'} by BIC (gain "
                   f"{m['heading_bic_gain']:+.1f})" if "heading_bic_gain" in m else "")
                + "".join(f"; segment {k}: heading {a:+.2f} +- {sa:.2f} deg, scale {100 * b:+.2f} +- {100 * sb:.2f} %"
                          for k, (a, sa, b, sb) in self.heading.items())
                + "".join(f"; segment {k}: VO heading rate {r:+.2f} +- {sr:.2f} deg/min (against the navigation's heading)"
                          for k, (r, sr) in self.heading_rate.items()))

    def _adaptive_note(self) -> str:
        a = self.adaptive
        if not a.get("on", True):
            return "adaptive R off (nominal R)"
        return (f"adaptive R (eq. 13) adapted at {a.get('adapted', 0)} update(s), nominal at {a.get('not_identifiable', 0)} "
                f"where H P H^T exceeded it (not identifiable), {self.fallbacks} fallback(s)")


def _vo_variance(vo_enu: Trajectory, t: np.ndarray, cfg: VisualFusionConfig) -> np.ndarray:
    """(K,3) variance of the VO's position error at the epochs `t` relative to its segment's
    start, ENU [m^2]: from its covariance, or from the distance travelled where it has none."""
    seg = np.asarray(vo_enu.extra.get("segment", np.zeros(len(vo_enu))), float)
    if vo_enu.cov is not None and np.isfinite(vo_enu.cov).all():
        var = np.diagonal(vo_enu.cov, axis1=1, axis2=2).copy()
    else:
        step = np.r_[0.0, np.linalg.norm(np.diff(vo_enu.pos, axis=0), axis=1)]
        step[np.r_[True, np.diff(seg) != 0]] = 0.0
        var = np.zeros((len(vo_enu), 3))
        for s in np.unique(seg):
            m = seg == s
            var[m] = (cfg.default_vo_drift_m_per_sqrt_m ** 2 * np.cumsum(step[m]))[:, None]
    return np.column_stack([np.interp(t, vo_enu.t, var[:, i]) for i in range(3)])


def fusion_rows(nav: Trajectory, vo_enu: Trajectory, cfg: VisualFusionConfig, ref) -> tuple:
    """(rows for the Rust filter, nav in ENU): navigation epochs with the VO interpolated to
    them, the VO's variance increments, each segment's initial uncertainty, the prior
    variance of the navigation's constant error over it (`VisualFusionConfig.nav_bias`) and
    the VO walk's variance still to come before the epoch the alignment pins
    (`VisualFusionConfig.align_pins_mean`)."""
    n_enu = nav.to_enu(ref)
    vis, q_vis, ok = interpolate(vo_enu, n_enu.t, cfg.max_gap_s)
    seg = np.zeros(len(n_enu))
    i = np.clip(np.searchsorted(vo_enu.t, n_enu.t, side="right") - 1, 0, len(vo_enu) - 1)
    if "segment" in vo_enu.extra:
        seg = np.asarray(vo_enu.extra["segment"], float)[i]
    if n_enu.cov is not None:
        std = np.sqrt(np.clip(np.diagonal(n_enu.cov, axis1=1, axis2=2), 0, None))
        std = np.where(np.isfinite(std) & (std > 0), std, 3.0)
    else:
        std = np.full((len(n_enu), 3), 3.0)
    var = _vo_variance(vo_enu, n_enu.t, cfg)
    inc = np.diff(var, axis=0, prepend=var[:1])
    inc[np.r_[True, np.diff(seg) != 0]] = 0.0
    inc = np.clip(np.where(np.isfinite(inc), inc, 0.0), 0.0, None)
    if all(f"align_std_{ax}" in vo_enu.extra for ax in "enu"):
        a = np.column_stack([np.asarray(vo_enu.extra[f"align_std_{ax}"], float)[i] for ax in "enu"])
    else:
        a = np.full((len(n_enu), 3), cfg.default_align_std_m)
    init_var = a * a
    extra = vo_enu.extra
    pinned = cfg.align_heading and all(k in extra for k in ("align_pin_e", "align_pin_n", "align_yaw_std"))
    yaw_var = np.asarray(extra["align_yaw_std"], float)[i] ** 2 if pinned else np.zeros(len(n_enu))
    offset = np.zeros((len(n_enu), 2))
    if pinned:
        pin = np.column_stack([np.asarray(extra[f"align_pin_{ax}"], float)[i] for ax in "en"])
    bias = np.zeros((len(n_enu), 3))
    to_pin = np.zeros((len(n_enu), 3))
    for s in np.unique(seg[ok]):
        m = ok & (seg == s)
        if cfg.nav_bias:
            bias[seg == s] = np.mean(vis[m] - n_enu.pos[m], axis=0) ** 2
        if cfg.align_pins_mean:
            # the walk's variance still to come before the epoch where it reaches half its
            # total over the segment: the alignment pins the VO there, the walk runs out from it
            # both ways (a Brownian bridge before it); about the segment's mean, which is what the
            # fit pins, a walk's variance at either end is a third of its total, here a half
            v = np.cumsum(inc[seg == s], axis=0)
            to_pin[seg == s] = np.clip(0.5 * v[-1] - v, 0.0, None)
        if pinned:
            first = np.flatnonzero(m)[0]
            offset[seg == s] = vis[first, :2] - pin[first]
    yaw_var = np.where(np.isfinite(yaw_var), yaw_var, 0.0)
    z_head, head_var = _heading_rows(n_enu, q_vis, ok, seg, cfg)
    rate_pin = _rate_pin(n_enu.t, vis, ok, seg) if cfg.heading_measurement else np.zeros((len(n_enu), 3))
    rows = np.column_stack([n_enu.t, seg, ok.astype(float), np.where(ok[:, None], vis, 0.0), n_enu.pos, std, inc, init_var,
                            bias, yaw_var, offset, to_pin, z_head, head_var, rate_pin])
    return np.ascontiguousarray(rows), n_enu


def _rate_pin(t: np.ndarray, vis: np.ndarray, ok: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """(K,3) per segment: T [s], minus the start's heading error per unit heading-rate error of
    the VO, and g (E, N) [m s/rad], the start's position error per unit rate, as the alignment
    leaves them: the segment's steps turned by a small rate (w0 (t - t_start)) and fitted back
    onto the unturned ones by a horizontal rotation and translation about their centroid (the
    alignment's own fit), the turn and offset it leaves at the start divided by w0. T is the
    time from the start to the epoch whose heading the fit pins."""
    out = np.zeros((len(t), 3))
    w0 = 1e-4
    for s in np.unique(seg[ok]):
        m = np.flatnonzero(ok & (seg == s))
        if m.size < 3:
            continue
        p = vis[m, :2]
        turn = w0 * (t[m] - t[m[0]])
        step = np.diff(p, axis=0)
        c, sn = np.cos(turn[:-1]), np.sin(turn[:-1])
        turned = np.vstack([p[:1], p[0] + np.cumsum(np.column_stack([c * step[:, 0] - sn * step[:, 1],
                                                                      sn * step[:, 0] + c * step[:, 1]]), axis=0)])
        flat = lambda xy: np.column_stack([xy, np.zeros(len(xy))])
        fit = umeyama(flat(turned), flat(p), yaw_only=True)
        start = fit.apply(flat(turned[:1]))[0, :2]
        out[seg == s] = [-fit.yaw_rad / w0, *((start - p[0]) / w0)]
    return out


def _heading_rows(n_enu: Trajectory, q_vis, ok: np.ndarray, seg: np.ndarray, cfg: VisualFusionConfig) -> tuple:
    """(z [rad], variance [rad^2]) per row: the aligned VO camera's heading minus the navigation
    body's (the up component of the rotation C_vis M0^T C_nav^T, M0 the camera-to-body rotation
    at the segment's first epoch), unwrapped along the segment, and the navigation's heading
    variance; zeros where there is no heading measurement (`heading_measurement` off, no
    attitude on either side, no heading std from the navigation)."""
    n = len(n_enu)
    z, var = np.zeros(n), np.zeros(n)
    ys = n_enu.extra.get("yaw_std_rad")
    if not cfg.heading_measurement or q_vis is None or n_enu.quat is None or ys is None:
        return z, var
    c_nav = rotations.quat_to_dcm(np.where(ok[:, None], n_enu.quat, [1.0, 0, 0, 0]))
    c_vis = rotations.quat_to_dcm(np.where(ok[:, None], q_vis, [1.0, 0, 0, 0]))
    good = ok & np.isfinite(ys) & (ys > 0)
    for s in np.unique(seg[good]):
        m = np.flatnonzero(good & (seg == s))
        m0 = np.asarray(cfg.camera_to_body, float) if cfg.camera_to_body is not None else c_nav[m[0]].T @ c_vis[m[0]]
        d = rotations.so3_log(np.einsum("nij,kj,nlk->nil", c_vis[m], m0, c_nav[m]))[:, 2]
        z[m] = np.unwrap(d)
        var[m] = ys[m] ** 2
    return z, var


def fuse(nav: Trajectory, vo_enu: Trajectory, config: VisualFusionConfig | None = None, ref_llh=None) -> FusionResult:
    """Fuses integrated navigation ``nav`` (any global frame) with VO already in ENU
    (`align_segments`), eq. (12)-(13). Output at the navigation epochs in the VO's ENU frame;
    epochs without VO keep the navigation position. ``vo_enu.extra['segment']`` marks
    re-aligned VO pieces (their errors restart at the alignment's uncertainty)."""
    cfg = config or VisualFusionConfig()
    if vo_enu.frame.kind != "enu":
        raise DataError(f"fuse: VO must be aligned to ENU first (align_segments), got {vo_enu.frame.describe()}")
    check_overlap(nav, vo_enu, "integrated navigation and VO")
    ref = tuple(ref_llh) if ref_llh is not None else vo_enu.frame.ref_llh
    bic_gain = None
    if cfg.align_heading == "auto":
        cfg, rows, n_enu, (sig, tau, white, k, yw), fitted, bic_gain = _heading_by_bic(nav, vo_enu, cfg, ref)
    else:
        rows, n_enu = fusion_rows(nav, vo_enu, cfg, ref)
        (sig, tau, white, k, yw), fitted, _ = _model(rows, cfg)
    out = _core.visual_run(rows, cfg.to_core(sig, tau, white, k, yw))
    std = out.std[:, :3]
    cov = np.zeros((len(n_enu), 3, 3))
    for ax in range(3):
        cov[:, ax, ax] = std[:, ax] ** 2
    fused = Trajectory(n_enu.t, out.fused, Frame.enu(ref), cov=cov, extra={"flag": out.flag.astype(float)}, name="fused")
    model = {"sigma_h_m": float(sig), "tau_s": float(tau), "white_m": float(white), "vo_cov_scale": float(k),
             "yaw_walk_rad_per_sqrt_m": float(yw), "fitted": bool(fitted), "align_heading": bool(cfg.align_heading)}
    if bic_gain is not None:
        model["heading_bic_gain"] = float(bic_gain)
    heading, heading_rate = {}, {}
    if cfg.align_heading:
        yaw, scale = _core.VISUAL_STATE.index("dpsi_vis"), _core.VISUAL_STATE.index("ds_vis")
        seg, has = rows[:, 1], rows[:, 2] > 0
        for sg in np.unique(seg[has]):
            last = np.flatnonzero(has & (seg == sg))[-1]
            heading[int(sg)] = (float(np.degrees(out.state[last, yaw])), float(np.degrees(out.std[last, yaw])),
                                float(out.state[last, scale]), float(out.std[last, scale]))
            if cfg.heading_measurement:
                rate = _core.VISUAL_STATE.index("dw_vis")
                heading_rate[int(sg)] = (float(np.degrees(out.state[last, rate]) * 60.0),
                                         float(np.degrees(out.std[last, rate]) * 60.0))
    adaptive = {"on": bool(cfg.adaptive), "adapted": int(out.adapted), "not_identifiable": int(out.not_identifiable)}
    return FusionResult(fused, out.flag, out.state[:, :3], out.nis, out.r_diag, out.fallbacks, out.resets, model, std,
                        heading, adaptive, heading_rate)


def _model(rows: np.ndarray, cfg: VisualFusionConfig, scored: bool = False) -> tuple:
    """((sigma_h, tau, white, VO variance scale, heading walk), fitted, -2 log L): the navigation
    error model, the VO's variance scale and heading walk as given, the rest by maximum
    likelihood over the `fit_*` grids (the correlation times those up to the VO's span);
    with `scored` the likelihood is computed even where everything is given (else NaN there)."""
    sig, tau, white, k = cfg.nav_sigma_h_m, cfg.nav_tau_s, cfg.white_std_m, cfg.vo_cov_scale
    yw = cfg.yaw_walk_rad_per_sqrt_m if cfg.align_heading else 0.0
    fitted = sig is None or tau is None or white is None or k is None or yw is None
    if not (fitted or scored):
        return (sig, tau, white, k, yw), False, float("nan")
    has = rows[:, 2] > 0
    span = float(rows[has, 0][-1] - rows[has, 0][0]) if has.sum() > 1 else 0.0
    taus = [float(v) for v in cfg.fit_tau_s if v <= span] or [float(min(cfg.fit_tau_s))]
    grid = lambda given, default: [float(given)] if given is not None else [float(v) for v in default]
    sig, tau, white, k, yw, neg2ll, _ = _core.visual_fit(
        rows, cfg.to_core(), grid(sig, cfg.fit_sigma_m), [float(tau)] if tau is not None else taus,
        grid(white, cfg.fit_white_m), grid(k, cfg.fit_vo_cov_scale), grid(yw, cfg.fit_yaw_walk))
    return (sig, tau, white, k, yw), fitted, float(neg2ll)


def _with_heading(cfg: VisualFusionConfig, on: bool) -> VisualFusionConfig:
    """`cfg` with the VO's heading and scale errors as states (`on`) or without them."""
    if on:
        return replace(cfg, align_heading=True)
    return replace(cfg, align_heading=False, yaw_walk_rad_per_sqrt_m=0.0, scale_std=VisualFusionConfig.scale_std)


def _heading_by_bic(nav: Trajectory, vo_enu: Trajectory, cfg: VisualFusionConfig, ref) -> tuple:
    """`align_heading = "auto"`: the model without the VO's heading and scale states and the one
    with them, each at its own best fit, compared by BIC on the same position innovations. The
    heading walk, where it is fitted over more than one value, is the one parameter more, at
    ln(n) for n scalar innovations. Returns (config chosen, its rows, nav in ENU, its model,
    fitted, BIC gain of the heading model: > 0 where it was chosen)."""
    tried = []
    for on in (False, True):
        c = _with_heading(cfg, on)
        rows, n_enu = fusion_rows(nav, vo_enu, c, ref)
        params, fitted, neg2ll = _model(rows, c, scored=True)
        tried.append((c, rows, n_enu, params, fitted, neg2ll))
    n = 2 * int(np.sum(tried[0][1][:, 2] > 0))  # E and N innovations per epoch with VO
    more_params = 1 if (cfg.yaw_walk_rad_per_sqrt_m is None and len(cfg.fit_yaw_walk) > 1) else 0
    gain = tried[0][5] - (tried[1][5] + more_params * np.log(max(n, 1)))
    if not np.isfinite(gain):
        raise DataError("fusion: align_heading = \"auto\": no finite likelihood to choose the heading model by")
    c, rows, n_enu, params, fitted, _ = tried[1] if gain > 0 else tried[0]
    return c, rows, n_enu, params, fitted, gain


def fuse_smoothed(nav_smoothed: Trajectory, vo_enu: Trajectory, config: VisualFusionConfig, causal: FusionResult,
                  ref_llh=None) -> FusionResult:
    """The batch answer (RTS pass) against the RTS-smoothed navigation ``nav_smoothed``, with the
    navigation error model and VO variance scale the causal run ``causal`` fitted: the smoothed
    navigation's error no longer lags its fixes, so the fused level no longer follows a lag
    (issue #26 item 3). ``ref_llh`` defaults to the causal result's ENU origin."""
    m = causal.nav_model
    if config.align_heading == "auto":  # the heading model the causal run chose
        config = _with_heading(config, m["align_heading"])
    cfg = replace(config, smooth=True, nav_sigma_h_m=m["sigma_h_m"], nav_tau_s=m["tau_s"], white_std_m=m["white_m"],
                  vo_cov_scale=m["vo_cov_scale"], yaw_walk_rad_per_sqrt_m=m["yaw_walk_rad_per_sqrt_m"])
    return fuse(nav_smoothed, vo_enu, cfg, ref_llh=ref_llh if ref_llh is not None else causal.fused.frame.ref_llh)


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
    out = np.column_stack([tm, rotations.enu_to_ned(v), s, s, s])[same]
    return np.ascontiguousarray(out)
