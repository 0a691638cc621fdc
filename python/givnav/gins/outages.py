"""Simulated GNSS outages: drop the fixes in given windows, run the filter, and measure how far
the coasting solution drifts from the withheld reference fixes -- the standard way to judge an
INS where the only reference is the GNSS itself.

Schedules are reproducible so that a peer's can be replayed:

* ``EVERY:LENGTH`` -- windows of LENGTH s every EVERY s, the first 40 s after the first fix at
  which the vehicle moves (givnav's historical schedule);
* ``START:EVERY:LENGTH`` -- the first window START s after the first GNSS fix (rtklibexplorer's
  GNSS_IMU: ``start_coast``, every, ``coast_len``);
* a file of windows, one ``start end`` pair of GPS seconds per line (``#`` comments).

No window ends later than 30 s before the last fix."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from givnav import geodesy, rotations
from givnav.errors import ConfigError, format_error
from givnav.fixes import GnssFixes
from givnav.gins.engine import GinsResult, run


@dataclass
class OutageDrift:
    start: float  # GPS s
    length_s: float
    speed_mps: float  # mean reference speed during the outage
    drift_end_m: float  # horizontal error at the last withheld fix
    drift_max_m: float  # largest horizontal error during the outage
    drift_up_end_m: float
    #: the filter's own horizontal 1-sigma position std at the outage end [m] (what it claimed)
    sigma_end_m: float = float("nan")
    #: its heading 1-sigma [deg] and its gyro-bias 1-sigma about the vertical [deg/h] as the
    #: outage starts (the states that decide a free-inertial drift)
    yaw_sigma_start_deg: float = float("nan")
    gyro_bias_z_sigma_start_dph: float = float("nan")

    @property
    def consistency(self) -> float:
        """Realised drift over claimed sigma: above ~3 the filter was overconfident."""
        return self.drift_end_m / self.sigma_end_m if self.sigma_end_m > 0 else float("nan")


@dataclass
class OutageReport:
    outages: list
    result: GinsResult
    schedule: str
    smoothed: list | None = None

    def summary(self) -> dict:
        def stats(rows, tag=""):
            end = np.array([o.drift_end_m for o in rows])
            mx = np.array([o.drift_max_m for o in rows])
            return {f"drift_end_mean_m{tag}": float(end.mean()), f"drift_end_median_m{tag}": float(np.median(end)),
                    f"drift_end_max_m{tag}": float(end.max()), f"drift_max_m{tag}": float(mx.max()),
                    f"drift_max_rms_m{tag}": float(np.sqrt(np.mean(mx ** 2)))}

        s = {"outages": len(self.outages), "schedule": self.schedule, **stats(self.outages)}
        if self.smoothed:
            s.update(stats(self.smoothed, "_smoothed"))
        return s

    def table_markdown(self) -> str:
        sm = self.smoothed
        head = ("| # | start [s] | length [s] | speed [m/s] | drift at end H [m] | max H [m] | end U [m] | filter sigma H at end [m] "
                "| drift / sigma | yaw sigma at start [deg] | gyro bias z sigma at start [deg/h] |")
        if sm:
            head += " smoothed max H [m] |"
        lines = [head, "|" + "---|" * (head.count("|") - 1)]
        t0 = self.result.t[0]
        for i, o in enumerate(self.outages, 1):
            row = (f"| {i} | {o.start - t0:.1f} | {o.length_s:.1f} | {o.speed_mps:.1f} | {o.drift_end_m:.2f} | {o.drift_max_m:.2f} "
                   f"| {o.drift_up_end_m:+.2f} | {o.sigma_end_m:.2f} | {o.consistency:.1f} | {o.yaw_sigma_start_deg:.2f} "
                   f"| {o.gyro_bias_z_sigma_start_dph:.0f} |")
            if sm:
                row += f" {sm[i - 1].drift_max_m:.3f} |"
            lines.append(row)
        s = self.summary()
        lines.append(f"\n{s['outages']} outages ({self.schedule}): drift at the end mean {s['drift_end_mean_m']:.2f} m, "
                     f"median {s['drift_end_median_m']:.2f} m, max {s['drift_end_max_m']:.2f} m")
        if sm:
            lines.append(f"smoothed: largest error per outage RMS {s['drift_max_rms_m_smoothed']:.3f} m, "
                         f"at the end mean {s['drift_end_mean_m_smoothed']:.3f} m")
        return "\n".join(lines)


def outage_windows(t_fixes, every_s: float, length_s: float, start_after_s: float, end_margin_s: float):
    """(start, end) GPS-time windows: the first begins ``start_after_s`` after the first time,
    none ends later than ``end_margin_s`` before the last."""
    t0, t1 = t_fixes[0] + start_after_s, t_fixes[-1] - end_margin_s
    starts = np.arange(t0, t1 - length_s, every_s)
    return [(float(s), float(s + length_s)) for s in starts]


def parse_schedule(spec: str, fixes: GnssFixes, end_margin_s: float = 30.0) -> list:
    """The windows of an outage schedule (see module) for these fixes."""
    p = Path(spec)
    if p.suffix or p.exists():
        if not p.is_file():
            raise ConfigError(f"--outages {spec}: no such file of outage windows")
        wins = []
        for i, line in enumerate(p.read_text(errors="replace").splitlines(), 1):
            s = line.split("#")[0].strip()
            if not s:
                continue
            parts = s.replace(",", " ").split()
            try:
                a, b = float(parts[0]), float(parts[1])
            except (IndexError, ValueError):
                raise format_error(p, i, f"expected 'start end' in GPS seconds, got {line!r}") from None
            if not b > a:
                raise format_error(p, i, f"the window must end after it starts: {a} {b}")
            wins.append((a, b))
        return wins
    try:
        vals = [float(v) for v in spec.split(":")]
    except ValueError:
        vals = []
    if len(vals) == 2:
        from givnav.gins.alignment import course_start

        cs = course_start(fixes, float(fixes.t[0]), float(fixes.t[-1]))
        t_move = fixes.t[cs[0]] if cs is not None else fixes.t[0]
        return outage_windows(fixes.t[fixes.t >= t_move], vals[0], vals[1], 40.0, end_margin_s)
    if len(vals) == 3:
        return outage_windows(fixes.t, vals[1], vals[2], vals[0], end_margin_s)
    raise ConfigError(f"--outages: expected EVERY:LENGTH, START:EVERY:LENGTH (seconds) or a file of windows, got {spec!r}")


def antenna_errors(sol, fixes: GnssFixes, lever_arm_m=(0.0, 0.0, 0.0)):
    """(mask of the fixes inside the solution's span, ENU errors (K,3) [m] of the solution at
    the antenna -- the body position plus C_nb lever -- against those fixes)."""
    ref = fixes.llh[0]
    est_enu = geodesy.ecef_to_enu(geodesy.llh_to_ecef(sol.llh), ref)
    fix_enu = geodesy.ecef_to_enu(geodesy.llh_to_ecef(fixes.llh), ref)
    ant = est_enu + rotations.ned_to_enu(rotations.euler_to_dcm(sol.rpy) @ np.asarray(lever_arm_m, float))
    m = (fixes.t >= sol.t[0]) & (fixes.t <= sol.t[-1])
    est = np.column_stack([np.interp(fixes.t[m], sol.t, ant[:, i]) for i in range(3)])
    return m, est - fix_enu[m]


def _drifts(res_sol, fixes: GnssFixes, win, lever) -> list:
    inside, err = antenna_errors(res_sol, fixes, lever)
    fix_enu = geodesy.ecef_to_enu(geodesy.llh_to_ecef(fixes.llh), fixes.llh[0])
    idx = np.flatnonzero(inside)
    drifts = []
    for a, b in win:
        sel = (fixes.t[idx] > a) & (fixes.t[idx] <= b)
        if not sel.any():
            continue
        m = np.zeros(fixes.t.size, bool)
        m[idx[sel]] = True
        tt = fixes.t[m]
        d = err[sel]
        h = np.hypot(d[:, 0], d[:, 1])
        if fixes.vel_ned is not None:
            speed = float(np.nanmean(np.hypot(fixes.vel_ned[m, 0], fixes.vel_ned[m, 1])))
        else:
            speed = float(np.linalg.norm(fix_enu[m][-1, :2] - fix_enu[m][0, :2]) / max(tt[-1] - tt[0], 1e-9))
        sig = yaw0 = bz0 = float("nan")
        std = getattr(res_sol, "std", None)
        if std is not None and len(std) and std.shape[1] >= 12:
            k_end = int(np.clip(np.searchsorted(res_sol.t, tt[-1]), 0, len(res_sol.t) - 1))
            k0 = int(np.clip(np.searchsorted(res_sol.t, a), 0, len(res_sol.t) - 1))
            sig = float(np.hypot(std[k_end, 0], std[k_end, 1]))
            yaw0 = float(np.degrees(std[k0, 8]))
            bz0 = float(np.degrees(std[k0, 11]) * 3600.0)
        drifts.append(OutageDrift(float(a), float(b - a), speed, float(h[-1]), float(h.max()), float(d[-1, 2]), sig, yaw0, bz0))
    return drifts


def run_with_outages(imu, fixes: GnssFixes, config=None, every_s: float = 60.0, length_s: float = 15.0,
                     alignment=None, schedule: str | None = None, windows: list | None = None,
                     end_margin_s: float = 30.0) -> OutageReport:
    """Runs the filter with the outages cut out of ``fixes`` and scores each outage against
    the withheld fixes (horizontal, at the antenna: the lever arm is applied to the solution).
    The windows: ``windows`` as given, else the ``schedule`` string, else EVERY:LENGTH from
    ``every_s``/``length_s``. With ``config.smooth`` the smoothed drift is scored too."""
    if windows is None:
        schedule = schedule or f"{every_s:g}:{length_s:g}"
        windows = parse_schedule(schedule, fixes, end_margin_s)
    else:
        schedule = schedule or f"{len(windows)} given windows"
    out = np.zeros(fixes.t.size, bool)
    for a, b in windows:
        out |= (fixes.t > a) & (fixes.t <= b)
    res = run(imu, fixes.select(~out), config, alignment=alignment)
    lever = np.asarray(getattr(config, "lever_arm_m", (0.0, 0.0, 0.0)), float)
    drifts = _drifts(res.forward, fixes, windows, lever)
    smoothed = _drifts(res.smoothed, fixes, windows, lever) if res.smoothed is not None else None
    return OutageReport(drifts, res, schedule, smoothed)
