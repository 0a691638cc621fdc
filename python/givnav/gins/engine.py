"""Batch GNSS/IMU processing: whole arrays into the Rust filter (GIL released), a
`GinsResult` with the navigation solution (and its smoothed twin), every update, the
counters and the diagnostics a user needs to trust it (acceptance, mounting, time offset)."""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from givnav import _core, rotations
from givnav.errors import DataError
from givnav.gins.alignment import Alignment, align
from givnav.gins.config import GinsConfig
from givnav.fixes import GnssFixes
from givnav.imulog import ImuLog
from givnav.navsolution import NavSolution
from givnav.trajectory import Trajectory
from givnav.units import DEG, G0

KIND = {name: i for i, name in enumerate(_core.UPDATE_KINDS)}
STATUS = {name: i for i, name in enumerate(_core.UPDATE_STATUS)}
UPD = {name: i for i, name in enumerate(_core.UPDATE_COLUMNS)}


@dataclass
class TimeOffset:
    """The IMU clock against GNSS time, as applied: `estimate_s` seconds added to the IMU
    time tags at `t_ref` (the first IMU sample) and `rate_ppm` of their age after it."""

    estimate_s: float
    std_s: float
    #: (offset s, cost) of the constant-rate search, for a plot
    curve: np.ndarray
    rate_ppm: float = 0.0
    #: the rate's 1-sigma [ppm] from the windows' scatter (None: not determined)
    rate_std_ppm: float | None = None
    t_ref: float = 0.0
    #: (offset s, rate ppm) the search found, before "auto" kept only what is significant
    found: tuple = ()
    #: what was applied: "offset", "rate", both or "nothing"
    applied: str = ""
    #: the cost (sum of position NIS, ~ -2 log L) the estimate lowers against the time tags as
    #: given, and the innovations' integrated autocorrelation time [fixes] it is weighed by
    #: ("auto" applies only beyond 9 of it: 3 sigma)
    cost_drop: float = float("nan")
    correlation_fixes: float = 1.0


@dataclass
class GinsResult:
    forward: NavSolution
    updates: np.ndarray  # (K, len(_core.UPDATE_COLUMNS))
    alignment: Alignment
    config: GinsConfig  # as run (noise and thresholds after the static start's estimates)
    counters: dict
    notes: list = field(default_factory=list)
    smoothed: NavSolution | None = None
    #: the smoothed solution at every update epoch
    smoothed_updates: NavSolution | None = None
    time_offset: TimeOffset | None = None

    # the forward solution's arrays, as before the smoother existed
    @property
    def t(self):
        return self.forward.t

    @property
    def llh(self):
        return self.forward.llh

    @property
    def v_ned(self):
        return self.forward.v_ned

    @property
    def rpy(self):
        return self.forward.rpy

    @property
    def std(self):
        return self.forward.std

    @property
    def sensors(self):
        return self.forward.sensors

    @property
    def adaptive_fallbacks(self) -> tuple:
        return self.counters.get("fallbacks_pos", 0), self.counters.get("fallbacks_vel", 0)

    def solution(self, smoothed: bool | None = None) -> NavSolution:
        """The smoothed solution where there is one (or when asked), else the forward one."""
        if smoothed or (smoothed is None and self.smoothed is not None):
            if self.smoothed is None:
                raise DataError("no smoothed solution: run with smooth=True")
            return self.smoothed
        return self.forward

    def trajectory(self, at=None, smoothed: bool | None = None) -> Trajectory:
        """The integrated navigation as a `Trajectory` (LLH, ENU velocity, attitude and
        covariance); `at` picks epochs, interpolated linearly."""
        return self.solution(smoothed).trajectory(at)

    def _updates(self, kind: str) -> np.ndarray:
        return self.updates[self.updates[:, UPD["kind"]] == KIND[kind]]

    @property
    def accepted_fraction(self) -> float:
        pos = self._updates("position")
        return float((pos[:, UPD["status"]] != STATUS["rejected"]).mean()) if pos.size else 0.0

    def summary(self) -> str:
        pos, vel = self._updates("position"), self._updates("velocity")
        acc = lambda u: int((u[:, UPD["status"]] != STATUS["rejected"]).sum())
        c = self.counters
        s = (f"{self.t.size} epochs {self.t[0]:.1f}..{self.t[-1]:.1f}; position updates {acc(pos)}/{len(pos)} accepted"
             f", velocity {acc(vel)}/{len(vel)}; alignment: {self.alignment.method}")
        aided = self._updates("aided_velocity")
        if len(aided):
            s += f"; aiding velocity {acc(aided)}/{len(aided)} accepted"
        extra = [f"{c[k]} {k.replace('_', ' ')}" for k in ("recoveries", "nis_resets", "zupt", "nhc") if c.get(k)]
        if c.get("heading_realigned"):
            extra.append(f"heading re-aligned on the GNSS velocity increments {c['heading_realigned']} time(s)")
        if extra:
            s += "; " + ", ".join(extra)
        if self.config.adaptive:
            s += (f"; adaptive R ({self.config.adaptive_form}) adapted {c.get('adapted_pos', 0)}, floored {c.get('floored_pos', 0)}"
                  f", fell back to nominal {c.get('fallbacks_pos', 0)} of {len(pos)} position updates")
        if self.time_offset is not None and self.time_offset.applied != "nothing":
            s += f"; IMU time offset {self.time_offset.estimate_s * 1e3:+.1f} +- {self.time_offset.std_s * 1e3:.1f} ms"
            if self.time_offset.rate_ppm:
                s += f", clock rate {self.time_offset.rate_ppm:+.0f} ppm"
        if self.smoothed is not None:
            s += "; RTS-smoothed"
        return s


def _effective_config(cfg: GinsConfig, al: Alignment, notes: list) -> GinsConfig:
    """The configuration after what the static start measured: the gyro bias, white noise no
    lower than at rest, and the standstill detector's threshold from the vibration there."""
    st = al.static
    if al.gyro_bias_rad_s is not None and not np.any(cfg.init_gyro_bias_deg_per_h):
        cfg = cfg.with_(init_gyro_bias_deg_per_h=tuple(float(v) for v in np.degrees(al.gyro_bias_rad_s) * 3600.0))
    if st is None:
        return cfg
    spec = cfg.imu
    if cfg.noise_from_static and st.gyro_noise_dps_per_sqrt_hz is not None and st.accel_noise_ug_per_sqrt_hz is not None:
        g = max(spec.gyro_dps_per_sqrt_hz, st.gyro_noise_dps_per_sqrt_hz)
        a = max(spec.accel_ug_per_sqrt_hz, st.accel_noise_ug_per_sqrt_hz)
        if g > spec.gyro_dps_per_sqrt_hz * 1.05 or a > spec.accel_ug_per_sqrt_hz * 1.05:
            notes.append(f"IMU noise measured at rest ({st.duration_s:.0f} s): gyro {st.gyro_noise_dps_per_sqrt_hz:.4f} dps/sqrt(Hz)"
                         f", accel {st.accel_noise_ug_per_sqrt_hz:.0f} ug/sqrt(Hz) (the {spec.name} spec: "
                         f"{spec.gyro_dps_per_sqrt_hz:.4f}, {spec.accel_ug_per_sqrt_hz:.0f}); the filter uses the larger")
            spec = spec.with_noise(g, a, f"white noise raised to the levels measured at rest over {st.duration_s:.0f} s")
    zacc = cfg.zupt_accel_std_mps2
    if zacc is None and cfg.zupt:
        # at rest the specific force scatters this much (engine idle, a hand): twice that is
        # still standstill, driving or walking is far above (never above the preset's bound)
        zacc = float(np.clip(2.0 * st.accel_spread_mps2, 0.05, spec.zupt_accel_std_mps2))
    g_err = st.gravity_mps2 - _core.normal_gravity(float(al.llh[0]), float(al.llh[2]))
    if abs(g_err) > 0.05:
        notes.append(f"at rest the accelerometers read {st.gravity_mps2:.3f} m/s^2 against {st.gravity_mps2 - g_err:.3f} of "
                     f"normal gravity ({g_err / (G0 * 1e-3):+.0f} mg): a scale or bias error the filter has to learn")
    return cfg.with_(imu=spec, zupt_accel_std_mps2=zacc)


def _bias_wander_config(cfg: GinsConfig, body: ImuLog, gnss: GnssFixes, notes: list) -> GinsConfig:
    """The preset's gyro-bias Gauss-Markov sigma lowered to the wander the log's standstills
    measured (`givnav.gins.noise`); the initial bias error keeps the preset's turn-on figure."""
    from dataclasses import replace

    from givnav.gins.noise import bias_wander

    bw = bias_wander(body, gnss)
    spec = cfg.imu
    if bw is None:
        return cfg
    sigma = bw.gm_sigma_deg_per_h(spec.corr_time_h * 3600.0)
    axis = "xyz"[bw.axis]
    if sigma >= spec.gyro_bias_deg_per_h:
        notes.append(f"gyro-bias wander between {len(bw.stops)} standstills over {bw.span_s:.0f} s: at most "
                     f"{bw.k_deg_h_per_sqrt_s:.2f} deg/h/sqrt(s) ({axis} axis), no less than the {spec.name} figure; kept")
        return cfg
    notes.append(f"gyro-bias wander measured between {len(bw.stops)} standstills over {bw.span_s:.0f} s: at most "
                 f"{bw.k_deg_h_per_sqrt_s:.2f} deg/h/sqrt(s) (body {axis} axis, the largest of the three): bias sigma {sigma:.0f} deg/h "
                 f"over {spec.corr_time_h:g} h instead of the {spec.name} turn-on figure {spec.gyro_bias_deg_per_h:.0f} deg/h")
    init = cfg.init_gyro_bias_std_deg_per_h if cfg.init_gyro_bias_std_deg_per_h is not None else spec.gyro_bias_deg_per_h
    spec = replace(spec, gyro_bias_deg_per_h=float(sigma), source=f"{spec.source}; gyro-bias wander from the log's standstills")
    return cfg.with_(imu=spec, init_gyro_bias_std_deg_per_h=float(init))


def _velocity_std_note(cfg: GinsConfig, gnss: GnssFixes, notes: list) -> None:
    """Says where the velocity std is only assumed, and what floor the run puts under it."""
    v = float(np.median(gnss.vel_std_ned))
    floor, innov = cfg.r_floor_rel_vel, cfg.r_floor_innov_vel or 0.0
    if floor == 0.0:
        how = f"at {np.sqrt(cfg.r_floor_vel_m2s2):g} m/s, not relative to the assumption"
        if innov > 0.0:
            how += f", and at {innov:g} of the innovations' own variance (r_floor_innov_vel), faded as eq. (10)"
    else:
        how = (f"at {floor:g} of its variance ({v * np.sqrt(floor):.3f} m/s; r_floor_rel_vel = \"auto\" floors it "
               f"from the innovations instead)")
    notes.append(f"velocity std {v:g} m/s assumed (the GNSS source states none; the SPP's doppler_sigma_from_data "
                 f"states it from the log): the adaptive velocity R is floored {how}")


def _prepare(imu: ImuLog, gnss: GnssFixes, config: GinsConfig | None, alignment: Alignment | None,
             velocity_updates: np.ndarray | None):
    cfg = config or GinsConfig()
    cfg.validate()
    if len(gnss.t) == 0:
        raise DataError("no GNSS fixes")
    notes = imu.check()
    if cfg.use_velocity and cfg.velocity_consistency:
        gnss = gnss.with_consistent_velocity_std(notes)
    cfg, vel_std_assumed = cfg.for_velocity_fixes(gnss)
    if vel_std_assumed:
        _velocity_std_note(cfg, gnss, notes)
    if cfg.imu_time_offset_s or cfg.imu_clock_rate_ppm:
        imu = imu.retimed(cfg.imu_time_offset_s, cfg.imu_clock_rate_ppm * 1e-6, imu.t[0])
    body = imu.rotated(cfg.c_body_sensor) if np.any(cfg.mounting_rpy_deg) else imu
    yaw = None if cfg.yaw_deg is None else float(np.radians(cfg.yaw_deg))
    al = alignment or align(body, gnss, use_static_start=cfg.static_start, yaw_rad=yaw)
    notes += al.notes
    run_cfg = _effective_config(cfg, al, notes)
    if run_cfg.bias_from_standstills:
        run_cfg = _bias_wander_config(run_cfg, body, gnss, notes)
    if al.yaw_std_rad is not None:
        att = list(run_cfg.init_att_std_deg)
        att[2] = max(att[2], float(np.degrees(al.yaw_std_rad)))
        run_cfg = run_cfg.with_(init_att_std_deg=tuple(att))
    if al.static is not None:
        run_cfg = run_cfg.with_(init_vel_std_mps=tuple(min(v, 0.05) for v in run_cfg.init_vel_std_mps))
    pos, vel = gnss.core_arrays(run_cfg.use_velocity)
    aided = None
    if velocity_updates is not None and len(velocity_updates):
        aided = np.asarray(velocity_updates, dtype=np.float64).reshape(-1, 7)
        aided = aided[np.argsort(aided[:, 0], kind="stable")]
        aided = np.ascontiguousarray(aided[np.concatenate([[True], np.diff(aided[:, 0]) > 0])])
    return body, pos, (vel, aided, vel_std_assumed), al, run_cfg, notes


def _result(out, al: Alignment, cfg: GinsConfig, notes: list) -> GinsResult:
    counters = dict(out.counters)
    if counters.get("gaps"):
        notes.append(f"propagated through {counters['gaps']} IMU gap(s)")
    fwd = NavSolution.from_core(out.nav, out.std, out.sensors)
    sm = None
    if out.smoothed_nav is not None:
        sm = NavSolution.from_core(out.smoothed_nav, out.smoothed_std, out.smoothed_sensors, "gnss_imu_smoothed")
    nodes = None
    if out.node_nav is not None:
        nodes = NavSolution.from_core(out.node_nav, out.node_std, np.zeros((out.node_nav.shape[0], 12)), "gnss_imu_smoothed")
    res = GinsResult(fwd, out.updates, al, cfg, counters, notes, sm, nodes)
    _diagnose(res)
    return res


def _diagnose(res: GinsResult):
    """Warnings a user should read: few fixes accepted, a mounting the data contradict."""
    notes = res.notes
    pos = res._updates("position")
    if len(pos) >= 10 and res.accepted_fraction < 0.9:
        notes.append(f"WARNING: only {res.accepted_fraction:.0%} of the position fixes were accepted: check the mounting, "
                     "the lever arm and the IMU time offset (--estimate-time-offset)")
    if res.counters.get("recoveries"):
        notes.append(f"the filter drifted off consistent fixes {res.counters['recoveries']} time(s) and widened its covariance to take them")
    cfg = res.config
    st = res.alignment.static
    vehicle = cfg.nhc or np.any(cfg.mounting_rpy_deg)
    if vehicle and st is not None and max(abs(st.roll), abs(st.pitch)) > 5.0 * DEG:
        notes.append(f"WARNING: at rest the body frame is tilted (roll {np.degrees(st.roll):+.1f}, pitch {np.degrees(st.pitch):+.1f} deg): "
                     "a vehicle standing level says the mounting's roll/pitch are off by that much")
    # the direction of travel in the body frame (the NHC's premise): median over steady driving
    f = res.forward
    if len(f) > 10:
        c_bn = np.swapaxes(rotations.euler_to_dcm(f.rpy), 1, 2)
        vb = np.einsum("nij,nj->ni", c_bn, f.v_ned)
        turn = np.abs(np.gradient(np.unwrap(f.rpy[:, 2]), f.t))
        steady = (np.hypot(vb[:, 0], vb[:, 1]) > 3.0) & (turn < 5.0 * DEG)
        if steady.sum() > 50:
            yaw_b = float(np.degrees(np.median(np.arctan2(vb[steady, 1], vb[steady, 0]))))
            pitch_b = float(np.degrees(np.median(np.arctan2(-vb[steady, 2], np.hypot(vb[steady, 0], vb[steady, 1])))))
            res.counters["travel_yaw_in_body_deg"] = yaw_b
            res.counters["travel_pitch_in_body_deg"] = pitch_b
            if vehicle and (abs(yaw_b) > 3.0 or abs(pitch_b) > 3.0):
                notes.append(f"WARNING: while driving the body-frame velocity points {yaw_b:+.1f} deg in yaw and {pitch_b:+.1f} deg "
                             "in pitch off the body x axis: the mounting (or the vehicle frame of the NHC) is off by that much")


def _core_run(body: ImuLog, pos, vel, al: Alignment, cfg: GinsConfig, output_stride: int, smooth: bool):
    gnss_vel, aided, assumed = vel
    return _core.gins_run(body.as_array(), pos, gnss_vel, float(al.t0), al.as_init(), cfg.to_core(smooth, assumed), int(output_stride),
                          heading_reset=al.heading_reset, smooth=bool(smooth), aided_vel=aided)


def run(imu: ImuLog, gnss: GnssFixes, config: GinsConfig | None = None, alignment: Alignment | None = None,
        output_stride: int = 1, velocity_updates: np.ndarray | None = None, smooth: bool | None = None) -> GinsResult:
    """Runs the GNSS/IMU filter over whole logs. ``imu`` is in the sensor frame; the config's
    mounting rotation takes it to body FRD. ``velocity_updates`` (K,7) [t, vN, vE, vD, std N,
    E, D] are NED velocity observations from another sensor (VO displacements, fusion mode 2):
    taken with their own R, which the GNSS adaptive R (eq. 10) never mixes with the fixes'. ``smooth`` (default: the config's) adds the
    RTS-smoothed solution; ``config.estimate_time_offset`` first finds the IMU clock's offset
    and rate against GNSS time (`estimate_time_offset`; by default where the log determines them)."""
    cfg = config or GinsConfig()
    smooth = cfg.smooth if smooth is None else smooth
    cfg, offset, learnt = _self_calibrated(imu, gnss, cfg, alignment, velocity_updates)
    body, pos, vel, al, run_cfg, notes = _prepare(imu, gnss, cfg, alignment, velocity_updates)
    out = _core_run(body, pos, vel, al, run_cfg, output_stride, smooth)
    res = _result(out, al, run_cfg, notes)
    res.time_offset = offset
    res.notes += learnt
    return res


def _self_calibrated(imu: ImuLog, gnss: GnssFixes, cfg: GinsConfig, alignment: Alignment | None,
                     velocity_updates: np.ndarray | None = None) -> tuple:
    """(config, TimeOffset or None, notes): the configuration with what the log itself
    determines -- the IMU clock (`estimate_time_offset`), then the sensor-error priors
    (`sensor_priors_from_data`, with that clock) -- and what was found."""
    offset, notes = None, []
    wanted, why_not = clock_wanted(cfg, gnss)
    if wanted:
        offset = estimate_time_offset(imu, gnss, cfg, alignment)
        cfg = cfg.with_(imu_time_offset_s=offset.estimate_s, imu_clock_rate_ppm=offset.rate_ppm)
        rate = (f", rate {offset.found[1]:+.0f} +- {offset.rate_std_ppm:.0f} ppm" if offset.rate_std_ppm is not None
                else ", rate not determined")
        notes.append(f"IMU clock against GNSS time estimated from the position innovations: offset "
                     f"{offset.found[0] * 1e3:+.1f} +- {offset.std_s * 1e3:.1f} ms at the first IMU sample{rate} "
                     f"(cost {-offset.cost_drop:+.1f} against the time tags as given, fixes correlated over "
                     f"{offset.correlation_fixes:.1f}); "
                     f"applied: {offset.applied}" + ("" if offset.applied == "nothing" else
                                                      " (IMU time tags moved; outputs are in GNSS time)"))
    elif why_not:
        notes.append(why_not)
    wanted, why_not = priors_wanted(cfg, gnss)
    if wanted:
        cfg, note = estimate_sensor_priors(imu, gnss, cfg, alignment, velocity_updates)
        notes.append(note)
    elif why_not:
        notes.append(why_not)
    return cfg, offset, notes


#: "auto" estimates the IMU clock only on logs whose fixes span at most this long [s]: the
#: search runs the filter about 20 times over the whole log
AUTO_CLOCK_MAX_SPAN_S = 3600.0
#: windows of the log whose best offsets give the clock rate (their line's slope)
CLOCK_WINDOWS = 8


def log_wanted(mode, gnss: GnssFixes, key: str = "", skipped: str = "") -> tuple:
    """(run the estimate?, why not) for a True / False / "auto" setting `key` on these fixes:
    "auto" only on logs whose fixes span at most AUTO_CLOCK_MAX_SPAN_S (its note then says
    `skipped`). Without fixes nothing is estimated (the run itself says there are none)."""
    if not len(gnss.t) or mode is False:
        return False, ""
    if mode is True:
        return True, ""
    span = float(gnss.t[-1] - gnss.t[0])
    if span > AUTO_CLOCK_MAX_SPAN_S:
        return False, (f"{skipped}: the fixes span {span / 3600:.1f} h, over the {AUTO_CLOCK_MAX_SPAN_S / 3600:g} h "
                       f"that {key} = \"auto\" takes (true forces it)")
    return True, ""


def clock_wanted(cfg: GinsConfig, gnss: GnssFixes) -> tuple:
    """(estimate the IMU clock?, why not) for `cfg.estimate_time_offset` on these fixes."""
    return log_wanted(cfg.estimate_time_offset, gnss, "estimate_time_offset", "IMU clock not estimated")


def priors_wanted(cfg: GinsConfig, gnss: GnssFixes) -> tuple:
    """(refine the sensor priors?, why not) for `cfg.sensor_priors_from_data` on these fixes."""
    return log_wanted(cfg.sensor_priors_from_data, gnss, "sensor_priors_from_data", "sensor priors not refined")


#: a scale factor whose smoothed sigma at the start stays above this fraction of its prior is
#: not determined by the log: it is held at nominal instead of estimated
SCALE_UNDETERMINED = 0.9
#: [gyro bias deg/h, accel bias mg, gyro scale ppm, accel scale ppm] per error-state unit
_PRIOR_UNITS = (np.degrees(1.0) * 3600.0, 1e3 / G0, 1e6, 1e6)


def estimate_sensor_priors(imu: ImuLog, gnss: GnssFixes, config: GinsConfig, alignment: Alignment | None = None,
                           velocity_updates: np.ndarray | None = None) -> tuple:
    """The sensor-error priors refined by the log's own fixes: (config, note). One EM step on
    the initial state of an RTS-smoothed run (Shumway & Stoffer's update of the initial
    covariance with the prior mean held): each initial bias sigma becomes the RMS over its axes
    of sqrt((x0|N - x0)^2 + P0|N), what the whole log says the bias was at the start; a scale
    factor whose smoothed sigma at the start stays above SCALE_UNDETERMINED of its prior is
    one the log cannot tell from the bias it is collinear with (an axis that always sees the
    same specific force), and estimating it only lets the two wander together: it is held at
    nominal (1 ppm). The accelerometer bias has no separate turn-on figure, so its refined sigma
    is also its Gauss-Markov sigma (the gyro's wander comes from the standstills). The preset's
    figures are the prior; no truth is read."""
    from dataclasses import replace

    # without the heading check: a re-alignment is a barrier the smoother does not cross, and
    # the smoothed start would lose what the log after it says
    body, pos, vel, al, run_cfg, _ = _prepare(imu, gnss, config.with_(smooth=True, heading_check=False), alignment, velocity_updates)
    res = _result(_core_run(body, pos, vel, al, run_cfg, 1000, True), al, run_cfg, [])
    f, s = res.forward, res.smoothed
    dx = s.sensors[0] - f.sensors[0]
    em = np.sqrt(dx ** 2 + s.std[0, 9:21] ** 2)
    ratio = s.std[0, 9:21] / np.maximum(f.std[0, 9:21], 1e-300)
    grp = lambda a, g: float(np.sqrt(np.mean(a[3 * g:3 * g + 3] ** 2)))
    spec = config.imu
    bg, ba = grp(em, 0) * _PRIOR_UNITS[0], grp(em, 1) * _PRIOR_UNITS[1]
    prior_bg = config.init_gyro_bias_std_deg_per_h if config.init_gyro_bias_std_deg_per_h is not None else spec.gyro_bias_deg_per_h
    held = [name for g, name in ((2, "gyro"), (3, "accel")) if np.all(ratio[3 * g:3 * g + 3] > SCALE_UNDETERMINED)]
    new = replace(spec, accel_bias_mg=ba,
                  gyro_scale_ppm=1.0 if "gyro" in held else spec.gyro_scale_ppm,
                  accel_scale_ppm=1.0 if "accel" in held else spec.accel_scale_ppm,
                  source=f"{spec.source}; bias priors and scale factors refined by the log (EM on the smoothed start)")
    note = (f"sensor priors from the log (one EM step on the RTS-smoothed start): initial gyro bias sigma "
            f"{prior_bg:.0f} -> {bg:.0f} deg/h, accel bias {spec.accel_bias_mg:.1f} -> {ba:.1f} mg; "
            + (f"{' and '.join(held)} scale factors not determined by the log (smoothed sigma within "
               f"{100 * (1 - SCALE_UNDETERMINED):.0f} % of the prior): held at nominal" if held else "scale factors estimated"))
    return config.with_(imu=new, init_gyro_bias_std_deg_per_h=bg), note


def _window_minima(x: np.ndarray, j: np.ndarray) -> np.ndarray:
    """The minimum of each column of costs `j` (len(x), W) by a parabola through its lowest
    three points; NaN where the minimum is at the grid's edge or the parabola opens down."""
    out = np.full(j.shape[1], np.nan)
    for w in range(j.shape[1]):
        k = int(np.argmin(j[:, w]))
        if 0 < k < len(x) - 1:
            a, b, _ = np.polyfit(x[k - 1:k + 2] - x[k], j[k - 1:k + 2, w], 2)
            if a > 0:
                out[w] = x[k] - b / (2 * a)
    return out


def _line(t: np.ndarray, y: np.ndarray):
    """(intercept, slope, slope sigma from the scatter) of y over t, or None below 4 points."""
    ok = np.isfinite(y)
    if ok.sum() < 4:
        return None
    a = np.column_stack([np.ones(ok.sum()), t[ok]])
    coef, *_ = np.linalg.lstsq(a, y[ok], rcond=None)
    r = y[ok] - a @ coef
    cov = (r @ r) / (ok.sum() - 2) * np.linalg.inv(a.T @ a)
    return float(coef[0]), float(coef[1]), float(np.sqrt(cov[1, 1]))


def correlation_time(x: np.ndarray, max_lag: int = 100) -> float:
    """Integrated autocorrelation time [samples] of the columns of `x` (N, k): 1 + 2 sum of the
    autocorrelations over the initial positive sequence (Geyer), the largest over the columns;
    1 for white noise, the factor by which correlated samples count fewer than N."""
    x = np.asarray(x, float)
    x = x[np.all(np.isfinite(x), axis=1)]
    n = x.shape[0]
    if n < 8:
        return 1.0
    tau = 1.0
    for col in (x - x.mean(axis=0)).T:
        var = float(col @ col)
        if var <= 0.0:
            continue
        s = 0.0
        for k in range(1, min(max_lag, n // 4) + 1):
            rho = float(col[:-k] @ col[k:]) / var
            if rho <= 0.0:
                break
            s += rho
        tau = max(tau, 1.0 + 2.0 * s)
    return tau


def estimate_time_offset(imu: ImuLog, gnss: GnssFixes, config: GinsConfig, alignment: Alignment | None = None,
                         step_s: float = 0.02) -> TimeOffset:
    """The IMU clock against GNSS time -- an offset and a rate -- that minimises the position
    innovations: the filter (plain EKF, no gate, so that every fix counts) is run at offsets
    around `config.imu_time_offset_s` across cores; the sum of the position NIS is about
    -2 log-likelihood, so the curvature of a parabola through the minimum gives the offset's
    std. The same runs give the best offset in each of CLOCK_WINDOWS windows of the log; a
    line through them is the clock's rate (its sigma from their scatter), and where it is
    significant the search is repeated on that rate. The offset's std counts the fixes'
    correlation in time (`correlation_time` of the innovations). `config.estimate_time_offset`
    "auto" applies each of offset and rate only where the log determines it (a bracketed
    minimum beyond 3 sigma, and a likelihood-ratio test at 3 sigma on the cost); True always
    applies the offset."""
    base = config.with_(estimate_time_offset=False, sensor_priors_from_data=False, adaptive=False, gate_chi2=0.0,
                        nis_reset=0.0, heading_check=False, smooth=False)
    c0, r0 = float(config.imu_time_offset_s), float(config.imu_clock_rate_ppm)
    half = float(config.time_offset_search_s)
    t_ref = float(imu.t[0])
    edges = np.linspace(gnss.t[0], gnss.t[-1], CLOCK_WINDOWS + 1)
    mids = 0.5 * (edges[:-1] + edges[1:]) - t_ref

    innovations = {}

    def costs(offsets, rate_ppm):
        jobs = [(imu, gnss, base.with_(imu_time_offset_s=float(o), imu_clock_rate_ppm=float(rate_ppm))) for o in offsets]
        # a core's worth of runs at a time: each holds its own copy of the log
        step = max(2, os.cpu_count() or 2)
        results = [r for i in range(0, len(jobs), step) for r in run_many(jobs[i:i + step], output_stride=1000, alignment=alignment)]
        total, per = [], np.zeros((len(offsets), CLOCK_WINDOWS))
        for i, r in enumerate(results):
            p = r._updates("position")
            t, nis = p[:, UPD["t"]], p[:, UPD["nis"]]
            ok = np.isfinite(nis)
            # the first fixes measure the start error, not the clock
            first = np.flatnonzero(ok)
            ok[first[: min(30, first.size // 4)]] = False
            total.append(float(np.sum(nis[ok])))
            w = np.clip(np.searchsorted(edges, t[ok], side="right") - 1, 0, CLOCK_WINDOWS - 1)
            np.add.at(per[i], w, nis[ok])
            innovations[float(offsets[i]), float(rate_ppm)] = p[ok][:, [UPD["innovation_x"], UPD["innovation_y"], UPD["innovation_z"]]]
        return np.array(total), per

    def parabola(x, y):
        """(minimum, its std) of a cost curve near its lowest point."""
        order = np.argsort(x)
        x, y = x[order], y[order]
        k = int(np.argmin(y))
        near = np.abs(x - x[k]) <= 2.5 * step_s
        a, b, _ = np.polyfit(x[near] - x[k], y[near], 2) if near.sum() >= 3 else (0.0, 0.0, 0.0)
        if a > 0:
            return float(np.clip(x[k] - b / (2 * a), x[near].min(), x[near].max())), float(np.sqrt(2.0 / (2.0 * a)))
        return float(x[k]), float(step_s)  # J = -2 log L: 1/sigma^2 = J'' / 2

    coarse = c0 + np.arange(-half, half + 1e-9, max(step_s * 2.5, 0.05))
    j1, w1 = costs(coarse, r0)
    k = int(np.argmin(j1))
    bracketed = 0 < k < len(coarse) - 1
    fine = coarse[k] + np.arange(-2.0, 2.0 + 1e-9, 1.0) * step_s
    j2, _ = costs(fine, r0)
    est, std = parabola(np.concatenate([coarse, fine]), np.concatenate([j1, j2]))
    curve = np.column_stack([np.concatenate([coarse, fine]), np.concatenate([j1, j2])])
    curve = curve[np.argsort(curve[:, 0])]
    j_start = float(j1[int(np.argmin(np.abs(coarse - c0)))])  # the time tags as given
    j_const = float(min(j1.min(), j2.min()))  # the constant-rate search's best
    line = _line(mids, _window_minima(coarse, w1)) if bracketed else None
    rate, rate_std = r0, (line[2] * 1e6 if line is not None else None)
    j_rate = None
    # (a rate beyond what imu_clock_rate_ppm accepts is no clock: a log that cannot see it)
    if line is not None and abs(line[1]) > 3.0 * line[2] and abs(r0 + line[1] * 1e6) <= 1e4:
        # the offset drifts across the log: search again on that rate, about the line's start
        again = line[0] + np.arange(-2.0, 2.0 + 1e-9, 1.0) * step_s
        j3, w3 = costs(again, r0 + line[1] * 1e6)
        refit = _line(mids, _window_minima(again, w3))
        if refit is not None:
            est_r, std_r = parabola(again, j3)
            rate_r, rate_std = r0 + (line[1] + refit[1]) * 1e6, refit[2] * 1e6
            j_rate = float(j3.min())
            est_c, std_c = est, std
            est, std, rate = est_r, std_r, rate_r
    found = (est, rate)
    # the curvature and the cost differences count every fix as independent; the fixes' errors
    # are correlated in time (multipath, atmosphere), so each carries less information: the
    # offset's std grows by the square root of the innovations' own integrated autocorrelation
    # time (in fixes), and the cost differences shrink by it
    nearest = min(innovations, key=lambda k: (k[1] != rate, abs(k[0] - est)))
    tau = float(correlation_time(innovations[nearest]))
    std *= np.sqrt(tau)
    if config.estimate_time_offset == "auto":
        # a likelihood-ratio test on each, at 3 sigma (J = -2 log L): the rate only where it
        # lowers the cost beyond the constant-rate search's best, the offset only where the
        # best lowers it beyond the time tags as given. The curvature alone can be steep on a
        # flat cost curve (fixes that cannot see the offset: its jitter from which IMU samples
        # fall before each fix)
        rate_kept = j_rate is not None and (j_const - j_rate) / tau > 9.0
        if j_rate is not None and not rate_kept:
            est, std, rate = est_c, std_c * np.sqrt(tau), r0
        j_best = j_rate if rate_kept else j_const
        if not (bracketed and abs(est - c0) > 3.0 * std and (j_start - j_best) / tau > 9.0):
            est = c0
    applied = ", ".join(n for n, on in (("offset", est != c0), ("rate", rate != r0)) if on) or "nothing"
    j_found = j_rate if j_rate is not None else j_const
    return TimeOffset(est, std, curve, rate_ppm=rate, rate_std_ppm=rate_std, t_ref=t_ref, found=found, applied=applied,
                      cost_drop=j_start - j_found, correlation_fixes=tau)


def run_many(jobs, output_stride: int = 1, threads: int | None = None, alignment: Alignment | None = None) -> list:
    """Many independent filters in one Rust call across cores (GIL released): ``jobs`` is a
    list of (imu, gnss, config) -- one per log, or the same log under a grid of configs for a
    parameter sweep. Returns the GinsResults in order, each as `run` gives it: the IMU clock
    and the sensor priors a job's config asks for are found first, one job at a time."""
    resolved = [(imu, gnss) + _self_calibrated(imu, gnss, cfg, alignment) for imu, gnss, cfg in jobs]
    prepared = [_prepare(imu, gnss, cfg, alignment, None) for imu, gnss, cfg, _, _ in resolved]
    outs = _core.gins_run_many([p[0].as_array() for p in prepared], [p[1] for p in prepared], [p[2][0] for p in prepared],
                               [float(p[3].t0) for p in prepared], [p[3].as_init() for p in prepared],
                               [p[4].to_core(smooth=False, vel_std_assumed=p[2][2]) for p in prepared], int(output_stride), threads,
                               [p[3].heading_reset for p in prepared])
    results = [_result(o, p[3], p[4], p[5]) for o, p in zip(outs, prepared)]
    for r, (_, _, _, offset, learnt) in zip(results, resolved):
        r.time_offset = offset
        r.notes += learnt
    return results
