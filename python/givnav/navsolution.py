"""`NavSolution`: an inertial navigation solution as the GNSS/IMU filter gives it -- position,
velocity and attitude with the 21 error-state standard deviations and the sensor-error
estimates -- and its conversion to a `Trajectory` that keeps attitude and covariance."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from givnav import rotations
from givnav.trajectory import Frame, Trajectory


@dataclass
class NavSolution:
    """t (N,) GPS s; llh (N,3) rad, rad, m; v_ned (N,3) m/s; rpy (N,3) rad (body FRD to NED);
    std (N,21) error-state std (dr NED m, dv NED m/s, phi rad, bg rad/s, ba m/s^2, sg, sa);
    sensors (N,12) bg rad/s, ba m/s^2, sg, sa."""

    t: np.ndarray
    llh: np.ndarray
    v_ned: np.ndarray
    rpy: np.ndarray
    std: np.ndarray
    sensors: np.ndarray
    name: str = "gnss_imu"

    @staticmethod
    def from_core(nav: np.ndarray, std: np.ndarray, sensors: np.ndarray, name: str = "gnss_imu") -> "NavSolution":
        """From the Rust core's arrays (columns `_core.NAV_COLUMNS`, `STD_COLUMNS`, `SENSOR_COLUMNS`)."""
        return NavSolution(nav[:, 0], nav[:, 1:4], nav[:, 4:7], nav[:, 7:10], std, sensors, name)

    def __len__(self) -> int:
        return int(self.t.size)

    def select(self, mask) -> "NavSolution":
        return NavSolution(self.t[mask], self.llh[mask], self.v_ned[mask], self.rpy[mask], self.std[mask], self.sensors[mask], self.name)

    def interpolated(self, at) -> "NavSolution":
        """The solution at times `at` inside its span (linear; angles unwrapped first)."""
        at = np.asarray(at, dtype=float)
        at = at[(at >= self.t[0]) & (at <= self.t[-1])]
        f = lambda a: np.column_stack([np.interp(at, self.t, a[:, i]) for i in range(a.shape[1])])
        rpy = np.unwrap(self.rpy, axis=0)
        out = NavSolution(at, f(self.llh), f(self.v_ned), f(rpy), f(self.std), f(self.sensors), self.name)
        out.rpy = np.angle(np.exp(1j * out.rpy))
        return out

    def trajectory(self, at=None) -> Trajectory:
        """As a `Trajectory` in LLH: ENU velocity, body(FRD)-to-ENU attitude, ENU position
        covariance; `at` picks epochs (e.g. the 1 Hz GNSS times), interpolated linearly."""
        s = self.interpolated(at) if at is not None else self
        cov = np.zeros((len(s), 3, 3))
        cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2] = s.std[:, 1] ** 2, s.std[:, 0] ** 2, s.std[:, 2] ** 2
        quat = rotations.quat_enu_from_ned_euler(s.rpy)
        # the heading's own std (the down-axis attitude error), for a heading check of the VO
        extra = {"yaw_std_rad": s.std[:, 8].copy()}
        return Trajectory(s.t, s.llh, Frame.llh(), vel=rotations.ned_to_enu(s.v_ned), quat=quat, cov=cov, extra=extra,
                          name=s.name)
