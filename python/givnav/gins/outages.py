"""Simulated GNSS outages: drop the fixes in windows of a given length at a given period, run
the filter, and measure how far the coasting solution drifts from the withheld reference
fixes -- the standard way to judge an INS where the only reference is the GNSS itself."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from givnav import geodesy
from givnav.gins.engine import GinsResult, GnssFixes, run


@dataclass
class OutageDrift:
    start: float  # GPS s
    length_s: float
    speed_mps: float  # mean reference speed during the outage
    drift_end_m: float  # horizontal error at the last withheld fix
    drift_max_m: float  # largest horizontal error during the outage
    drift_up_end_m: float


@dataclass
class OutageReport:
    outages: list
    result: GinsResult
    every_s: float
    length_s: float

    def summary(self) -> dict:
        end = np.array([o.drift_end_m for o in self.outages])
        mx = np.array([o.drift_max_m for o in self.outages])
        return {"outages": len(self.outages), "length_s": self.length_s, "every_s": self.every_s,
                "drift_end_mean_m": float(end.mean()), "drift_end_median_m": float(np.median(end)),
                "drift_end_max_m": float(end.max()), "drift_max_m": float(mx.max())}

    def table_markdown(self) -> str:
        lines = ["| # | start [s] | speed [m/s] | drift at end H [m] | max H [m] | end U [m] |", "|---|---|---|---|---|---|"]
        t0 = self.result.t[0]
        for i, o in enumerate(self.outages, 1):
            lines.append(f"| {i} | {o.start - t0:.1f} | {o.speed_mps:.1f} | {o.drift_end_m:.2f} | {o.drift_max_m:.2f} | {o.drift_up_end_m:+.2f} |")
        s = self.summary()
        lines.append(f"\n{s['outages']} outages of {self.length_s:g} s every {self.every_s:g} s: drift at the end "
                     f"mean {s['drift_end_mean_m']:.2f} m, median {s['drift_end_median_m']:.2f} m, max {s['drift_end_max_m']:.2f} m")
        return "\n".join(lines)


def outage_windows(t_fixes, every_s: float, length_s: float, start_after_s: float, end_margin_s: float):
    """(start, end) GPS-time windows: the first begins ``start_after_s`` after the first time,
    none ends later than ``end_margin_s`` before the last."""
    t0, t1 = t_fixes[0] + start_after_s, t_fixes[-1] - end_margin_s
    starts = np.arange(t0, t1 - length_s, every_s)
    return [(s, s + length_s) for s in starts]


def run_with_outages(imu, fixes: GnssFixes, config=None, every_s: float = 60.0, length_s: float = 15.0,
                     start_after_s: float = 40.0, end_margin_s: float = 30.0, alignment=None) -> OutageReport:
    """Runs the filter with the outages cut out of ``fixes`` and scores each outage against
    the withheld fixes (horizontal, at the antenna: the lever arm is applied to the solution).
    Outages begin ``start_after_s`` after the filter starts (its alignment time)."""
    from givnav.gins.alignment import align

    if alignment is None:
        from givnav import geodesy as _g
        from givnav.gins.config import GinsConfig

        cfg = config or GinsConfig()
        body = imu.rotated(_g.euler_to_dcm(np.radians([cfg.mounting_rpy_deg]))[0]) if np.any(cfg.mounting_rpy_deg) else imu
        alignment = align(body, fixes)
    # outages start counting once the filter runs (it starts when the vehicle first moves)
    later = fixes.t >= alignment.t0
    win = outage_windows(fixes.t[later], every_s, length_s, start_after_s, end_margin_s)
    out = np.zeros(fixes.t.size, bool)
    for a, b in win:
        out |= (fixes.t > a) & (fixes.t <= b)
    res = run(imu, fixes.select(~out), config, alignment=alignment)
    ref = fixes.llh[0]
    est_enu = geodesy.ecef_to_enu(geodesy.llh_to_ecef(res.llh), ref)
    fix_enu = geodesy.ecef_to_enu(geodesy.llh_to_ecef(fixes.llh), ref)
    lever = np.asarray(getattr(config, "lever_arm_m", (0.0, 0.0, 0.0)), float)
    c_nb = geodesy.euler_to_dcm(res.rpy)
    lev_ned = c_nb @ lever
    ant = est_enu + np.column_stack([lev_ned[:, 1], lev_ned[:, 0], -lev_ned[:, 2]])
    drifts = []
    for a, b in win:
        m = (fixes.t > a) & (fixes.t <= b) & (fixes.t >= res.t[0]) & (fixes.t <= res.t[-1])
        if not m.any():
            continue
        tt = fixes.t[m]
        est = np.column_stack([np.interp(tt, res.t, ant[:, i]) for i in range(3)])
        d = est - fix_enu[m]
        h = np.hypot(d[:, 0], d[:, 1])
        if fixes.vel_ned is not None:
            speed = float(np.nanmean(np.hypot(fixes.vel_ned[m, 0], fixes.vel_ned[m, 1])))
        else:
            speed = float(np.linalg.norm(fix_enu[m][-1, :2] - fix_enu[m][0, :2]) / max(tt[-1] - tt[0], 1e-9))
        drifts.append(OutageDrift(float(a), length_s, speed, float(h[-1]), float(h.max()), float(d[-1, 2])))
    return OutageReport(drifts, res, every_s, length_s)
