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


def align(imu: ImuLog, gnss, min_speed_mps: float = 2.0, yaw_rad: float | None = None,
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
    i = int(np.flatnonzero(ok)[0])
    t0 = gnss.t[i]
    r, p = level(imu, t0, static_window_s)
    v = gnss.vel_ned[i]
    yaw = np.arctan2(v[1], v[0])
    return Alignment(t0, gnss.llh[i].copy(), v.copy(), np.array([r, p, yaw]), "level + GNSS course")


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
