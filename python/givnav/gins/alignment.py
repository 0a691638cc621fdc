"""Initial alignment for an IMU with no alignment of its own (a phone, a MEMS board).

* A log that starts at rest is used from its first sample: roll and pitch by levelling, the
  gyro bias from the mean rate, the at-rest noise and vibration measured (the filter then
  runs ZUPT/ZARU there). The heading is set from the GNSS course once the vehicle moves.
* The heading is the GNSS course when the body x axis points along the motion (a vehicle, a
  phone held forward). Where the mounting is unknown or wrong, the course says nothing about
  the body's heading; velocity matching does: the INS run from rest with yaw 0 gives its
  velocity in a frame turned by the unknown yaw, and the 2-D rotation that best maps it onto
  the GNSS velocity is that yaw. When the two disagree, matching wins and the note says so.
* A log that starts moving is levelled at the first moving fix (or carried on the gyros from
  an earlier standstill)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from givnav import _core
from givnav.errors import DataError
from givnav.fixes import differenced_velocity
from givnav.imulog import ImuLog
from givnav.units import DEG, G0


@dataclass
class StaticStart:
    """The standstill a log starts with."""

    t_start: float
    t_end: float
    roll: float  # rad, body
    pitch: float
    gyro_bias_rad_s: np.ndarray
    #: median spread of the specific force over detector windows [m/s^2] (vibration at rest)
    accel_spread_mps2: float
    #: white-noise densities measured at rest (Allan deviation at the GNSS interval)
    gyro_noise_dps_per_sqrt_hz: float | None
    accel_noise_ug_per_sqrt_hz: float | None
    #: magnitude of the mean specific force [m/s^2] (vs normal gravity: accelerometer scale/bias)
    gravity_mps2: float

    @property
    def duration_s(self) -> float:
        return self.t_end - self.t_start


@dataclass
class Alignment:
    t0: float
    llh: np.ndarray  # rad, rad, m
    v_ned: np.ndarray
    rpy: np.ndarray  # rad
    method: str
    #: gyro bias [rad/s] (body) measured while standing still, if the log starts at rest
    gyro_bias_rad_s: np.ndarray | None = None
    #: (t, yaw rad, std rad): the heading set from the GNSS course once moving
    heading_reset: tuple | None = None
    static: StaticStart | None = None
    #: the heading's own uncertainty at t0 [rad] (None: the configuration's)
    yaw_std_rad: float | None = None
    notes: list = field(default_factory=list)

    def as_init(self) -> list:
        return [*map(float, self.llh), *map(float, self.v_ned), *map(float, self.rpy)]


def level(imu: ImuLog, t0: float, window_s: float = 1.0):
    """Roll and pitch [rad] from the mean specific force over [t0 - window, t0] (FRD body:
    at rest f = -g along down)."""
    m = (imu.t > t0 - window_s) & (imu.t <= t0 + 1e-9)
    if m.sum() < 2:
        m = np.arange(imu.t.size) < 2
    return level_from_force(imu.dvel[m].sum(0))


def level_from_force(f) -> tuple:
    f = np.asarray(f, float)
    return float(np.arctan2(-f[1], -f[2])), float(np.arctan2(f[0], np.hypot(f[1], f[2])))


def _window_sums(imu: ImuLog, k: int):
    csum = lambda a: np.cumsum(np.vstack([np.zeros((1, a.shape[1])), a]), axis=0)
    return csum(imu.dtheta), csum(imu.dvel)


def static_end(imu: ImuLog, window_s: float = 1.0, max_rate_rad_s: float = 0.02, max_force_dev_mps2: float = 0.3):
    """End time of the static period the log starts with (at least ``window_s`` long), or None:
    the last sample before the angular rate or the specific-force magnitude (1 s means) leave
    their at-rest bounds."""
    if imu.t.size < 4:
        return None
    dt = np.diff(imu.t, prepend=imu.t[0] - np.median(np.diff(imu.t)))
    k = max(1, int(round(window_s / np.median(dt))))
    if imu.t.size < 2 * k:
        return None
    # window means of the vectors, then their norms: vibration averages out, motion does not
    cth, cdv = _window_sums(imu, k)
    span = np.convolve(dt, np.ones(k), mode="valid")
    force_m = np.linalg.norm(cdv[k:] - cdv[:-k], axis=1) / span
    g = force_m[0]
    # the rate test is against the start, so that a large gyro bias does not read as turning
    rate_dev = np.linalg.norm((cth[k:] - cth[:-k]) / span[:, None] - (cth[k] - cth[0]) / span[0], axis=1)
    moving = (rate_dev > max_rate_rad_s) | (np.abs(force_m - g) > max_force_dev_mps2)
    if moving[0]:
        return None
    j = int(np.argmax(moving)) if moving.any() else force_m.size - 1
    end = imu.t[j + k - 1] if j > 0 else None
    return end if end is not None and end - imu.t[0] >= window_s else None


def allan_density(x: np.ndarray, dt: float, tau_s: float) -> float | None:
    """White-noise density sigma_A(tau) sqrt(tau) of a rate series (N,3) sampled every `dt`,
    RMS over the axes; None with fewer than 8 windows."""
    k = max(1, int(round(tau_s / dt)))
    m = x.shape[0] // k
    if m < 8:
        return None
    means = x[: m * k].reshape(m, k, x.shape[1]).mean(axis=1)
    avar = 0.5 * np.mean(np.diff(means, axis=0) ** 2, axis=0)
    return float(np.sqrt(np.mean(avar)) * np.sqrt(k * dt))


def static_start(imu: ImuLog, gnss, window_s: float = 1.0, detector_window_s: float = 0.5,
                 min_duration_s: float = 2.0) -> StaticStart | None:
    """The standstill the log starts with, confirmed by the GNSS (a steady turn looks static
    to the IMU alone), or None."""
    ts = static_end(imu, window_s)
    if ts is None or ts - imu.t[0] < min_duration_s:
        return None
    vel = gnss.vel_ned if gnss.vel_ned is not None else differenced_velocity(gnss.t, gnss.llh)
    m = (gnss.t >= imu.t[0]) & (gnss.t <= ts)
    if vel is not None and m.any():
        sp = np.hypot(vel[m, 0], vel[m, 1])
        if np.nanmax(sp) > 0.3:
            return None
    s = imu.t <= ts
    dt = float(np.median(np.diff(imu.t)))
    span = float(imu.t[s][-1] - imu.t[0] + dt)
    w = imu.dtheta[s] / dt
    f = imu.dvel[s] / dt
    roll, pitch = level_from_force(imu.dvel[s].sum(0))
    # the mean rate at rest is bias plus Earth rate (15 deg/h): a MEMS bias is far larger
    bias = imu.dtheta[s].sum(0) / span
    k = max(2, int(round(detector_window_s / dt)))
    nwin = f.shape[0] // k
    spread = float(np.median(np.sqrt(f[: nwin * k].reshape(nwin, k, 3).var(axis=1).sum(axis=1)))) if nwin else 0.0
    tau = 1.0
    if gnss.t.size > 2:
        tau = float(np.clip(np.median(np.diff(gnss.t)), 0.1, 1.0))
    gn = allan_density(w, dt, tau)
    an = allan_density(f, dt, tau)
    return StaticStart(
        float(imu.t[0]), float(ts), roll, pitch, bias, spread,
        None if gn is None else gn / DEG,
        None if an is None else an / (G0 * 1e-6),
        float(np.linalg.norm(f.mean(axis=0))),
    )


def course_start(gnss, t_from: float, t_to: float, min_speed_mps: float = 1.0):
    """(index, yaw rad, yaw std rad) of the first of three consecutive fixes faster than
    `min_speed_mps` in [t_from, t_to), the course from their mean velocity; None if never."""
    vel = gnss.vel_ned if gnss.vel_ned is not None else differenced_velocity(gnss.t, gnss.llh)
    if vel is None:
        return None
    speed = np.hypot(vel[:, 0], vel[:, 1])
    ok = (speed >= min_speed_mps) & (gnss.t >= t_from) & (gnss.t < t_to)
    if not ok.any():
        return None
    # one noisy Doppler fix of a pedestrian is not a course: three in a row
    run3 = ok[:-2] & ok[1:-1] & ok[2:] if ok.size >= 3 else ok
    cand = np.flatnonzero(run3) if run3.any() else np.flatnonzero(ok)
    i = int(cand[0])
    vm = np.nanmean(vel[i : i + 3], axis=0)
    sp = float(np.hypot(vm[0], vm[1]))
    vstd = float(np.nanmean(gnss.vel_std_ned[i : i + 3, :2])) if gnss.vel_std_ned is not None else 0.3
    yaw_std = float(np.clip(np.arctan2(vstd, sp), 1.0 * DEG, 30.0 * DEG))
    return i, float(np.arctan2(vm[1], vm[0])), yaw_std


def match_heading(imu: ImuLog, gnss, t_rest: float, llh, roll: float, pitch: float, gyro_bias, span_s: float = 8.0):
    """The body's yaw [rad] at `t_rest` by velocity matching (see module), its residual [m/s]
    and the speed range it saw, or None where the GNSS velocity does not change enough."""
    from givnav.gins.config import GinsConfig

    vel = gnss.vel_ned if gnss.vel_ned is not None else differenced_velocity(gnss.t, gnss.llh)
    if vel is None:
        return None
    m = (imu.t > t_rest) & (imu.t <= t_rest + span_s)
    g = (gnss.t > t_rest) & (gnss.t <= t_rest + span_s) & np.isfinite(vel[:, 0])
    if m.sum() < 10 or g.sum() < 3:
        return None
    dtheta = imu.dtheta[m] - np.asarray(gyro_bias, float) * np.diff(imu.t, prepend=t_rest)[m][:, None]
    rows = np.column_stack([imu.t[m], dtheta, imu.dvel[m]])
    init = [float(llh[0]), float(llh[1]), float(llh[2]), 0.0, 0.0, 0.0, roll, pitch, 0.0]
    out = _core.gins_run(np.ascontiguousarray(rows), np.empty((0, 7)), np.empty((0, 7)), float(t_rest), init,
                         GinsConfig(zupt=False, nis_reset=0.0).to_core(), 1)
    nav = out.nav
    vi = np.column_stack([np.interp(gnss.t[g], nav[:, 0], nav[:, 4]), np.interp(gnss.t[g], nav[:, 0], nav[:, 5])])
    vg = vel[g, :2]
    if np.max(np.hypot(vg[:, 0], vg[:, 1])) < 1.0:
        return None
    a = np.sum(vi[:, 0] * vg[:, 1] - vi[:, 1] * vg[:, 0])
    b = np.sum(vi[:, 0] * vg[:, 0] + vi[:, 1] * vg[:, 1])
    yaw = float(np.arctan2(a, b))
    c, s = np.cos(yaw), np.sin(yaw)
    rot = vi @ np.array([[c, s], [-s, c]])
    resid = float(np.sqrt(np.mean(np.sum((rot - vg) ** 2, axis=1))))
    return yaw, resid, float(np.max(np.hypot(vg[:, 0], vg[:, 1])))


def start_position(gnss, i: int, n: int = 5) -> np.ndarray:
    """The position at fix ``i`` as the median of fixes i..i+n-1, each carried back to t_i by
    its velocity: one SPP fix can be 10 m off, and the filter is slow to leave a bad start."""
    j = np.arange(i, min(i + n, len(gnss.t)))
    if j.size < 3 or gnss.vel_ned is None or not np.isfinite(gnss.vel_ned[j]).all():
        return gnss.llh[i].copy()
    rm, rn = _core.radii(float(gnss.llh[i, 0]))
    h = gnss.llh[i, 2]
    dt = (gnss.t[j] - gnss.t[i])[:, None]
    back = gnss.llh[j] - dt * gnss.vel_ned[j] / np.array([rm + h, (rn + h) * np.cos(gnss.llh[i, 0]), -1.0])
    return np.median(back, axis=0)


def _wrap(a: float) -> float:
    return float(np.angle(np.exp(1j * a)))


def align(imu: ImuLog, gnss, min_speed_mps: float = 1.0, yaw_rad: float | None = None,
          static_window_s: float = 1.0, use_static_start: bool = True, trust_mounting: bool = True) -> Alignment:
    """The filter's start (see module). ``yaw_rad`` gives the heading (no GNSS course needed:
    a static log runs). ``trust_mounting`` False takes the heading from velocity matching even
    where the course agrees with it."""
    t_ok = gnss.t[(gnss.t >= imu.t[0]) & (gnss.t < imu.t[-1])]
    if t_ok.size == 0:
        raise DataError(
            f"GNSS fixes ({gnss.t[0]:.3f}..{gnss.t[-1]:.3f}) and IMU ({imu.t[0]:.3f}..{imu.t[-1]:.3f}) do not overlap in time"
        )
    notes = []
    st = static_start(imu, gnss, static_window_s) if use_static_start else None
    if yaw_rad is not None:
        t0 = float(imu.t[0]) if st is not None else float(t_ok[0])
        i = int(np.searchsorted(gnss.t, t_ok[0]))
        v = np.zeros(3) if st is not None or gnss.vel_ned is None else gnss.vel_ned[i]
        r, p = (st.roll, st.pitch) if st is not None else level(imu, t0, static_window_s)
        return Alignment(t0, gnss.llh[i].copy(), v, np.array([r, p, yaw_rad]), "given heading",
                         st.gyro_bias_rad_s if st is not None else None, None, st)
    if gnss.vel_ned is None and differenced_velocity(gnss.t, gnss.llh) is None:
        raise DataError("heading alignment needs GNSS velocity (Doppler or two fixes at most 2 s apart) or a given yaw")
    cs = course_start(gnss, float(t_ok[0]), float(imu.t[-1]), min_speed_mps)
    if cs is None:
        raise DataError(
            f"never faster than {min_speed_mps} m/s: the heading cannot come from the GNSS; give a yaw "
            "(--yaw DEG, or [gins] yaw_deg) to navigate a static log"
        )
    i, yaw_c, yaw_std = cs
    t_c = float(gnss.t[i])
    vel = gnss.vel_ned if gnss.vel_ned is not None else differenced_velocity(gnss.t, gnss.llh)
    if st is not None:
        # velocity matching from the end of the standstill checks the course heading
        vm = match_heading(imu, gnss, st.t_end, gnss.llh[max(0, i - 1)], st.roll, st.pitch, st.gyro_bias_rad_s)
        yaw = yaw_c
        if vm is not None:
            yaw_m, resid, vmax = vm
            diff = _wrap(yaw_m - yaw_c)
            if abs(diff) > 20.0 * DEG or not trust_mounting:
                notes.append(f"heading: the GNSS course ({np.degrees(yaw_c):.1f} deg) and velocity matching "
                             f"({np.degrees(yaw_m):.1f} deg, residual {resid:.2f} m/s) differ by {np.degrees(diff):.1f} deg: "
                             "the body x axis does not point along the motion (mounting yaw); using velocity matching")
                yaw = yaw_m
                yaw_std = max(yaw_std, float(np.clip(np.arctan2(max(resid, 0.05), vmax), 1.0 * DEG, 30.0 * DEG)))
        in_static = (gnss.t >= st.t_start) & (gnss.t <= st.t_end)
        llh0 = np.median(gnss.llh[in_static], axis=0) if in_static.any() else gnss.llh[i].copy()
        t0 = float(imu.t[0])
        al = Alignment(t0, llh0, np.zeros(3), np.array([st.roll, st.pitch, yaw]),
                       "static start (level, gyro bias, ZUPT) + heading from the GNSS course once moving",
                       st.gyro_bias_rad_s, (t_c, yaw, yaw_std), st, yaw_std_rad=30.0 * DEG, notes=notes)
        return al
    v = vel[i].copy()
    ts = static_end(imu, static_window_s)
    if ts is not None:
        m = (gnss.t >= imu.t[0]) & (gnss.t <= ts)
        sp = np.hypot(vel[:, 0], vel[:, 1])
        if not m.any() or np.nanmax(sp[m]) > 0.3:
            ts = None
    if ts is not None and ts + 0.5 < t_c:
        # level while standing still, carry roll/pitch to the moving start on the gyros:
        # levelling in motion would read accelerations as tilt
        r, p = carried_level(imu, ts, t_c, gnss.llh[i], static_window_s)
        m = imu.t <= ts
        bias = imu.dtheta[m].sum(0) / (imu.t[m][-1] - imu.t[0] + np.median(np.diff(imu.t)))
        return Alignment(t_c, gnss.llh[i].copy(), v, np.array([r, p, yaw_c]),
                         "static level + gyro carry + GNSS course", bias, yaw_std_rad=yaw_std, notes=notes)
    r, p = level(imu, t_c, static_window_s)
    return Alignment(t_c, start_position(gnss, i), v, np.array([r, p, yaw_c]), "level + GNSS course",
                     yaw_std_rad=yaw_std, notes=notes)


def carried_level(imu: ImuLog, t_static: float, t0: float, llh, window_s: float = 1.0):
    """Roll and pitch at ``t0``: levelled at ``t_static`` and propagated on the gyros (the INS
    from rest; position and velocity are discarded)."""
    from givnav.gins.config import GinsConfig

    r, p = level(imu, t_static, window_s)
    m = (imu.t > t_static) & (imu.t <= t0 + 1e-9)
    if m.sum() < 2:
        return r, p
    rows = np.column_stack([imu.t[m], imu.dtheta[m], imu.dvel[m]])
    init = [float(llh[0]), float(llh[1]), float(llh[2]), 0.0, 0.0, 0.0, r, p, 0.0]
    out = _core.gins_run(np.ascontiguousarray(rows), np.empty((0, 7)), np.empty((0, 7)), float(t_static), init,
                         GinsConfig(zupt=False, nis_reset=0.0).to_core(), max(1, int(m.sum())))
    return float(out.nav[-1, 7]), float(out.nav[-1, 8])
