"""IMU logs as the filter takes them: increments over each interval, in the body FRD frame."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from givnav.errors import DataError


#: beyond these no IMU measures: 1000 rad/s (57,000 deg/s) and 1000 g -- a reader treats such
#: a sample as damaged, not as motion
MAX_RATE_RAD_S = 1.0e3
MAX_FORCE_MPS2 = 1.0e4


def plausible(gyro_rad_s: np.ndarray, accel_mps2: np.ndarray) -> np.ndarray:
    """Rows whose rates are finite and within what any IMU can measure."""
    with np.errstate(invalid="ignore", over="ignore"):
        return (np.isfinite(gyro_rad_s).all(axis=1) & np.isfinite(accel_mps2).all(axis=1)
                & (np.abs(gyro_rad_s) <= MAX_RATE_RAD_S).all(axis=1) & (np.abs(accel_mps2) <= MAX_FORCE_MPS2).all(axis=1))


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

    def __len__(self) -> int:
        return int(self.t.size)

    def between(self, t0: float, t1: float) -> "ImuLog":
        """The samples with t0 < t <= t1 (chunks of a log for the streaming filter)."""
        m = (self.t > t0) & (self.t <= t1)
        return ImuLog(self.t[m], self.dtheta[m], self.dvel[m], self.name)

    def shifted(self, offset_s: float) -> "ImuLog":
        """The same samples with `offset_s` added to their time tags (an IMU-GNSS clock offset)."""
        return ImuLog(self.t + float(offset_s), self.dtheta, self.dvel, self.name)

    def retimed(self, offset_s: float, rate: float, t_ref: float) -> "ImuLog":
        """The same samples on another clock: t + offset + rate (t - t_ref) (an IMU clock that
        is off by `offset_s` at `t_ref` and runs `rate` [s/s] fast against GNSS time)."""
        if rate == 0.0:
            return self.shifted(offset_s)
        return ImuLog(self.t + float(offset_s) + float(rate) * (self.t - float(t_ref)), self.dtheta, self.dvel, self.name)

    def rotated(self, c_body_sensor: np.ndarray) -> "ImuLog":
        """Increments re-expressed in the body frame: x_b = C_bs x_s."""
        return ImuLog(self.t, self.dtheta @ c_body_sensor.T, self.dvel @ c_body_sensor.T, self.name)

    def as_array(self) -> np.ndarray:
        return np.ascontiguousarray(np.column_stack([self.t, self.dtheta, self.dvel]))

    @property
    def rate_hz(self) -> float:
        return float(1.0 / np.median(np.diff(self.t)))

    def interpolated(self, path=None, lines=None, notes: list | None = None) -> "ImuLog":
        """Non-finite increments replaced by the rate interpolated in time from the finite
        samples around them (the `repair="interpolate"` of the readers); says how many, and
        names the first file:line when given."""
        bad = ~(np.isfinite(self.dtheta).all(axis=1) & np.isfinite(self.dvel).all(axis=1))
        if not bad.any():
            return self
        good = ~bad
        if good.sum() < 2:
            raise DataError(f"{path or self.name}: fewer than two finite IMU samples to interpolate from")
        dt = np.diff(self.t, prepend=self.t[0] - np.median(np.diff(self.t)))
        out = []
        for inc in (self.dtheta, self.dvel):
            rate = inc / dt[:, None]
            fixed = rate.copy()
            for k in range(3):
                fixed[bad, k] = np.interp(self.t[bad], self.t[good], rate[good, k])
            out.append(fixed * dt[:, None])
        first = int(np.flatnonzero(bad)[0])
        where = f"{path}:{int(lines[first])}" if path is not None and lines is not None else f"{self.name} sample {first}"
        msg = f"{where}: {int(bad.sum())} IMU sample(s) with non-finite values interpolated from their neighbours"
        import warnings

        from givnav.errors import DataWarning

        warnings.warn(msg, DataWarning, stacklevel=3)
        if notes is not None:
            notes.append(msg)
        return ImuLog(self.t, out[0], out[1], self.name)

    def saturation(self) -> list:
        """Axes that sit at their extreme value in several samples (a sensor at the end of its
        range: the motion beyond it is lost): notes naming them."""
        notes = []
        dt = np.median(np.diff(self.t)) if self.t.size > 1 else 1.0
        for name, inc, unit in (("gyro", self.dtheta, "rad/s"), ("accel", self.dvel, "m/s^2")):
            rate = np.abs(inc) / dt
            for k, ax in enumerate("xyz"):
                top = rate[:, k].max(initial=0.0)
                if top <= 0:
                    continue
                at = int(np.count_nonzero(rate[:, k] >= top * (1 - 1e-9)))
                if at >= 3 and at >= 1e-4 * rate.shape[0]:
                    notes.append(f"{at} {name}-{ax} sample(s) at +-{top:.4g} {unit}: the sensor's range, saturated "
                                 "(the motion beyond it is lost)")
        return notes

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
        notes += self.saturation()
        m = self.t <= self.t[0] + static_window_s
        f = np.linalg.norm(self.dvel[m].sum(0)) / max(dt[m[1:]].sum(), med)
        if not 6.0 < f < 14.0:
            raise DataError(
                f"mean specific force over the first {static_window_s} s is {f:.3f} m/s^2, far from g: "
                "accelerometer units are probably not m/s^2 (g? mg?) or the increments are not per interval"
            )
        return notes
