"""The GNSS/IMU filter fed as data arrives: push IMU chunks and GNSS fixes, pull the state.
The Rust core runs the same sequencing as the batch `run`, so a log pushed in pieces gives
the same trajectory as the whole log at once."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from givnav import _core, rotations
from givnav.gins.alignment import Alignment
from givnav.gins.config import GinsConfig
from givnav.fixes import GnssFixes
from givnav.imulog import ImuLog


@dataclass
class StreamState:
    """The filter's current estimate: t [s], llh (rad, rad, m), v_ned [m/s], rpy [rad],
    std (21,) of the error states (dr NED m, dv m/s, phi rad, bg, ba, sg, sa),
    sensors (12,) bg rad/s, ba m/s^2, sg, sa, cov (21,21)."""

    t: float
    llh: np.ndarray
    v_ned: np.ndarray
    rpy: np.ndarray
    std: np.ndarray
    sensors: np.ndarray
    cov: np.ndarray


class GinsStream:
    """Streaming GNSS/IMU filter. Push GNSS fixes before the IMU data that passes their time
    (a fix for a time already passed is counted as late, see `counters`, and not applied).

    >>> s = GinsStream(alignment, GinsConfig())
    >>> s.push_fixes(fixes_for_next_second)
    >>> nav = s.push_imu(imu_chunk)      # (K,10) rows t, lat, lon, h, vN, vE, vD, roll, pitch, yaw
    >>> s.state().llh
    """

    def __init__(self, alignment: Alignment, config: GinsConfig | None = None, nominal_dt_s: float | None = None):
        """A stream takes the IMU clock as given (`imu_time_offset_s`, `imu_clock_rate_ppm`):
        estimating it needs the whole log, so `estimate_time_offset` = True is refused and
        "auto" (the default) does nothing here; so do `sensor_priors_from_data` (the preset's
        priors as given) and `smooth` = True (refused). Whether the fixes' velocity std is
        stated or assumed (`GnssFixes.vel_std_assumed`: `r_floor_rel_vel` = "auto", the
        heading check's R) is taken from the first fixes pushed, as `run` takes it; IMU data
        pushed before any fix runs as for a stated std."""
        self.config = config or GinsConfig()
        from givnav.errors import ConfigError

        if self.config.estimate_time_offset is True:
            raise ConfigError("estimate_time_offset: a stream cannot estimate the IMU clock (it needs the whole log); "
                              "give imu_time_offset_s / imu_clock_rate_ppm, or run givnav.gins.run")
        if self.config.sensor_priors_from_data is True:
            raise ConfigError("sensor_priors_from_data: a stream cannot refine the sensor priors (it needs the whole log); "
                              "give the IMU spec, or run givnav.gins.run")
        if self.config.smooth:
            raise ConfigError("smooth: a stream is the causal filter (the RTS pass needs the whole log); "
                              "run givnav.gins.run with smooth = true")
        self._t_ref: float | None = None
        self._c_bs = (rotations.euler_to_dcm(np.radians([self.config.mounting_rpy_deg]))[0]
                      if np.any(self.config.mounting_rpy_deg) else None)
        self.alignment = alignment
        self._nominal_dt_s = nominal_dt_s
        self._core_stream = None

    def _started(self, fixes: GnssFixes | None = None):
        """The Rust stream, made on first use with the velocity floor these fixes call for."""
        if self._core_stream is None:
            cfg, assumed = self.config.for_velocity_fixes(fixes) if fixes is not None else (self.config, False)
            al = self.alignment
            self._core_stream = _core.GinsStream(float(al.t0), al.as_init(), cfg.to_core(vel_std_assumed=assumed), self._nominal_dt_s)
        return self._core_stream

    def push_imu(self, imu: ImuLog) -> np.ndarray:
        """Processes IMU increments (sensor frame; the config's mounting takes them to body)
        and returns the navigation rows of the samples after the start time."""
        c = self.config
        if c.imu_time_offset_s or c.imu_clock_rate_ppm:
            if self._t_ref is None:
                self._t_ref = float(imu.t[0])
            imu = imu.retimed(c.imu_time_offset_s, c.imu_clock_rate_ppm * 1e-6, self._t_ref)
        body = imu.rotated(self._c_bs) if self._c_bs is not None else imu
        return self._started().push_imu(body.as_array())

    def push_fixes(self, fixes: GnssFixes):
        """Queues position fixes and, where present and enabled, their velocities."""
        pos, vel = fixes.core_arrays(self.config.use_velocity)
        core = self._started(fixes)
        core.push_gnss(pos)
        if len(vel):
            core.push_gnss_vel(vel)

    def push_velocity(self, rows: np.ndarray):
        """NED velocity observations (K,7) [t, vN, vE, vD, std N, E, D] from another sensor
        (e.g. VO): their own R, kept apart from the GNSS adaptive R."""
        self._started().push_aided_vel(np.ascontiguousarray(np.asarray(rows, dtype=float).reshape(-1, 7)))

    def state(self) -> StreamState:
        d = self._started().state()
        return StreamState(d["t"], np.array(d["llh"]), np.array(d["v_ned"]), np.array(d["rpy"]), np.array(d["std"]),
                           np.array(d["sensors"]), d["cov"])

    def take_updates(self) -> np.ndarray:
        """Update records since the last call (K, len(_core.UPDATE_COLUMNS)): t, kind (index
        into _core.UPDATE_KINDS), status (into _core.UPDATE_STATUS), NIS, innovation, R diagonal."""
        return self._started().take_updates()

    @property
    def counters(self) -> dict:
        """imu_used, gaps, late, pending_gnss, pending_vel and the run counters."""
        return self._started().counters()
