"""Initial alignment for a phone with no alignment of its own: roll and pitch by static
levelling from the accelerometers, heading from GNSS velocity once moving (or given)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from givnav.errors import DataError
from givnav.gins.imu import ImuLog


@dataclass
class Alignment:
    t0: float
    llh: np.ndarray  # rad, rad, m
    v_ned: np.ndarray
    rpy: np.ndarray  # rad
    method: str
    #: gyro bias [rad/s] (body) measured while standing still, if the log starts at rest
    gyro_bias_rad_s: np.ndarray | None = None

    def as_init(self) -> list:
        return [*map(float, self.llh), *map(float, self.v_ned), *map(float, self.rpy)]


def level(imu: ImuLog, t0: float, window_s: float = 1.0):
    """Roll and pitch [rad] from the mean specific force over [t0 - window, t0] (FRD body:
    at rest f = -g along down)."""
    m = (imu.t > t0 - window_s) & (imu.t <= t0 + 1e-9)
    if m.sum() < 2:
        m = np.arange(imu.t.size) < 2
    f = imu.dvel[m].sum(0)
    roll = np.arctan2(-f[1], -f[2])
    pitch = np.arctan2(f[0], np.hypot(f[1], f[2]))
    return roll, pitch


def align(imu: ImuLog, gnss, min_speed_mps: float = 1.0, yaw_rad: float | None = None,
          static_window_s: float = 1.0) -> Alignment:
    """Chooses the start: the first GNSS fix with velocity faster than ``min_speed_mps``
    (heading from its course), or the first fix when ``yaw_rad`` is given. Roll/pitch level
    from the accelerometers just before that time."""
    t_ok = gnss.t[(gnss.t >= imu.t[0] + 0.5 * static_window_s) & (gnss.t < imu.t[-1])]
    if t_ok.size == 0:
        raise DataError(
            f"GNSS fixes ({gnss.t[0]:.3f}..{gnss.t[-1]:.3f}) and IMU ({imu.t[0]:.3f}..{imu.t[-1]:.3f}) do not overlap in time"
        )
    if yaw_rad is not None:
        t0 = t_ok[0]
        i = int(np.searchsorted(gnss.t, t0))
        v = gnss.vel_ned[i] if gnss.vel_ned is not None else np.zeros(3)
        r, p = level(imu, t0, static_window_s)
        return Alignment(t0, gnss.llh[i].copy(), v, np.array([r, p, yaw_rad]), "given heading")
    vel = gnss.vel_ned if gnss.vel_ned is not None else differenced_velocity(gnss.t, gnss.llh)
    if vel is None:
        raise DataError("heading alignment needs GNSS velocity (Doppler or two fixes at most 2 s apart) or a given yaw")
    gnss = type(gnss)(gnss.t, gnss.llh, gnss.std_ned, vel, gnss.vel_std_ned)
    speed = np.hypot(gnss.vel_ned[:, 0], gnss.vel_ned[:, 1])
    ok = (speed >= min_speed_mps) & (gnss.t >= t_ok[0]) & (gnss.t < imu.t[-1])
    if not ok.any():
        raise DataError(f"never faster than {min_speed_mps} m/s: heading cannot come from GNSS velocity; give a yaw")
    # the first of three consecutive fixes above the speed (one noisy Doppler fix of a
    # pedestrian is not a course), course from their mean velocity
    run3 = ok[:-2] & ok[1:-1] & ok[2:] if ok.size >= 3 else ok
    cand = np.flatnonzero(run3) if run3.any() else np.flatnonzero(ok)
    i = int(cand[0])
    t0 = gnss.t[i]
    v = gnss.vel_ned[i]
    vm = np.nanmean(gnss.vel_ned[i : i + 3], axis=0)
    yaw = np.arctan2(vm[1], vm[0])
    ts = static_end(imu, static_window_s)
    if ts is not None:
        # at rest means the GNSS says so too: a steady turn looks static to the IMU alone
        m = (gnss.t >= imu.t[0]) & (gnss.t <= ts)
        if not m.any() or np.nanmax(speed[m]) > 0.3:
            ts = None
    if ts is not None and ts + 0.5 < t0:
        # level while standing still, carry roll/pitch to the moving start on the gyros:
        # levelling in motion would read accelerations as tilt
        r, p = carried_level(imu, ts, t0, gnss.llh[i], static_window_s)
        # the mean rate at rest is bias plus Earth rate (15 deg/h): a phone-grade bias is far
        # larger, so the mean is the bias estimate the filter starts from
        m = imu.t <= ts
        bias = imu.dtheta[m].sum(0) / (imu.t[m][-1] - imu.t[0] + np.median(np.diff(imu.t)))
        return Alignment(t0, gnss.llh[i].copy(), v.copy(), np.array([r, p, yaw]),
                         "static level + gyro carry + GNSS course", bias)
    r, p = level(imu, t0, static_window_s)
    return Alignment(t0, start_position(gnss, i), v.copy(), np.array([r, p, yaw]), "level + GNSS course")


def start_position(gnss, i: int, n: int = 5) -> np.ndarray:
    """The position at fix ``i`` as the median of fixes i..i+n-1, each carried back to t_i by
    its velocity: one SPP fix can be 10 m off, and the filter is slow to leave a bad start."""
    j = np.arange(i, min(i + n, len(gnss.t)))
    if j.size < 3 or gnss.vel_ned is None or not np.isfinite(gnss.vel_ned[j]).all():
        return gnss.llh[i].copy()
    from givnav import _core

    rm, rn = _core.radii(float(gnss.llh[i, 0]))
    h = gnss.llh[i, 2]
    dt = (gnss.t[j] - gnss.t[i])[:, None]
    back = gnss.llh[j] - dt * gnss.vel_ned[j] / np.array([rm + h, (rn + h) * np.cos(gnss.llh[i, 0]), -1.0])
    return np.median(back, axis=0)


def static_end(imu: ImuLog, window_s: float = 1.0, max_rate_rad_s: float = 0.02, max_force_dev_mps2: float = 0.3):
    """End time of the static period the log starts with (at least ``window_s`` long), or None:
    the last sample before the angular rate or the specific-force magnitude (1 s means) leave
    their at-rest bounds."""
    dt = np.diff(imu.t, prepend=imu.t[0] - np.median(np.diff(imu.t)))
    k = max(1, int(round(window_s / np.median(dt))))
    if imu.t.size < 2 * k:
        return None
    # window means of the vectors, then their norms: vibration averages out, motion does not
    csum = lambda a: np.cumsum(np.vstack([np.zeros((1, a.shape[1])), a]), axis=0)
    span = np.convolve(dt, np.ones(k), mode="valid")
    cth, cdv = csum(imu.dtheta), csum(imu.dvel)
    rate_m = np.linalg.norm(cth[k:] - cth[:-k], axis=1) / span
    force_m = np.linalg.norm(cdv[k:] - cdv[:-k], axis=1) / span
    g = force_m[0]
    # the rate test is against the start, so that a large gyro bias does not read as turning
    rate_dev = np.linalg.norm((cth[k:] - cth[:-k]) / span[:, None] - (cth[k] - cth[0]) / span[0], axis=1)
    moving = (rate_dev > max_rate_rad_s) | (np.abs(force_m - g) > max_force_dev_mps2)
    del rate_m
    if moving[0]:
        return None
    j = int(np.argmax(moving)) if moving.any() else rate_m.size - 1
    end = imu.t[j + k - 1] if j > 0 else None
    return end if end is not None and end - imu.t[0] >= window_s else None


def carried_level(imu: ImuLog, t_static: float, t0: float, llh, window_s: float = 1.0):
    """Roll and pitch at ``t0``: levelled at ``t_static`` and propagated on the gyros (the INS
    from rest; position and velocity are discarded)."""
    from givnav import _core
    from givnav.gins.config import GinsConfig

    r, p = level(imu, t_static, window_s)
    m = (imu.t > t_static) & (imu.t <= t0 + 1e-9)
    if m.sum() < 2:
        return r, p
    rows = np.column_stack([imu.t[m], imu.dtheta[m], imu.dvel[m]])
    init = [float(llh[0]), float(llh[1]), float(llh[2]), 0.0, 0.0, 0.0, r, p, 0.0]
    out = _core.gins_run(np.ascontiguousarray(rows), np.empty((0, 7)), np.empty((0, 7)), float(t_static), init,
                         GinsConfig().to_core(), max(1, int(m.sum())))
    return float(out["nav"][-1, 7]), float(out["nav"][-1, 8])


def differenced_velocity(t, llh, max_dt_s: float = 2.0):
    """NED velocity [m/s] from central differences of consecutive fixes (NaN where fixes are
    further apart than ``max_dt_s``); None with fewer than two fixes. For the heading of the
    alignment only, never as an observation."""
    if len(t) < 2:
        return None
    from givnav import _core

    rm, rn = _core.radii(float(llh[0, 0]))
    d = np.diff(llh, axis=0)
    dt = np.diff(t)
    v = np.column_stack([d[:, 0] * (rm + llh[1:, 2]), d[:, 1] * (rn + llh[1:, 2]) * np.cos(llh[1:, 0]), -d[:, 2]]) / dt[:, None]
    v[dt > max_dt_s] = np.nan
    out = np.full((len(t), 3), np.nan)
    out[1:] = v  # the velocity over the interval ending at each fix
    both = np.isfinite(out[1:-1, 0]) & np.isfinite(v[1:, 0])
    out[1:-1][both] = 0.5 * (v[:-1][both] + v[1:][both])
    return out
