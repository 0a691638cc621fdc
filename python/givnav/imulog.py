"""IMU logs as the filter takes them: increments over each interval, in the body FRD frame."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from givnav.errors import DataError


@dataclass
class ImuLog:
    """t (N,) GPS seconds at the end of each interval; dtheta (N,3) [rad]; dvel (N,3) [m/s]."""

    t: np.ndarray
    dtheta: np.ndarray
    dvel: np.ndarray
    name: str = ""

    def __post_init__(self):
        self.t = np.ascontiguousarray(self.t, dtype=float).reshape(-1)
        self.dtheta = np.ascontiguousarray(self.dtheta, dtype=float).reshape(-1, 3)
        self.dvel = np.ascontiguousarray(self.dvel, dtype=float).reshape(-1, 3)
        if not (self.t.size == self.dtheta.shape[0] == self.dvel.shape[0]):
            raise DataError(f"ImuLog: {self.t.size} times but {self.dtheta.shape[0]} / {self.dvel.shape[0]} samples")

    @staticmethod
    def from_rates(t, gyro_rad_s, accel_mps2, name: str = "") -> "ImuLog":
        """From rate samples (as phones log them): each sample is held over the interval that
        ends at it, so increment_k = rate_k * (t_k - t_{k-1}); the first sample's interval is
        the median one."""
        t = np.asarray(t, dtype=float)
        if t.size < 2:
            raise DataError("ImuLog.from_rates: need at least two samples")
        dt = np.diff(t, prepend=t[0] - np.median(np.diff(t)))
        return ImuLog(t, np.asarray(gyro_rad_s) * dt[:, None], np.asarray(accel_mps2) * dt[:, None], name)

    def shifted(self, offset_s: float) -> "ImuLog":
        """The same samples with `offset_s` added to their time tags (an IMU-GNSS clock offset)."""
        return ImuLog(self.t + float(offset_s), self.dtheta, self.dvel, self.name)

    def rotated(self, c_body_sensor: np.ndarray) -> "ImuLog":
        """Increments re-expressed in the body frame: x_b = C_bs x_s."""
        return ImuLog(self.t, self.dtheta @ c_body_sensor.T, self.dvel @ c_body_sensor.T, self.name)

    def as_array(self) -> np.ndarray:
        return np.ascontiguousarray(np.column_stack([self.t, self.dtheta, self.dvel]))

    @property
    def rate_hz(self) -> float:
        return float(1.0 / np.median(np.diff(self.t)))

    def check(self, static_window_s: float = 1.0) -> list:
        """Problems worth telling the user about (not fatal): gaps, implausible units."""
        notes = []
        dt = np.diff(self.t)
        if np.any(dt <= 0):
            i = int(np.flatnonzero(dt <= 0)[0]) + 1
            raise DataError(f"IMU times must increase strictly: sample {i} at t={self.t[i]:.6f} after {self.t[i-1]:.6f}")
        med = np.median(dt)
        gaps = np.flatnonzero(dt > 5 * med)
        if gaps.size:
            notes.append(f"{gaps.size} IMU gap(s) longer than 5x the {med * 1e3:.1f} ms sample interval (largest {dt.max():.3f} s)")
        m = self.t <= self.t[0] + static_window_s
        f = np.linalg.norm(self.dvel[m].sum(0)) / max(dt[m[1:]].sum(), med)
        if not 6.0 < f < 14.0:
            raise DataError(
                f"mean specific force over the first {static_window_s} s is {f:.3f} m/s^2, far from g: "
                "accelerometer units are probably not m/s^2 (g? mg?) or the increments are not per interval"
            )
        return notes
