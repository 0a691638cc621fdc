"""IMU error figures from the log itself, the preset being the prior.

The datasheet's "zero-rate offset" of a consumer gyro (BMI260 0.5 deg/s, ICM-45686 0.1 deg/s)
is a turn-on spread, not how fast the bias wanders while running; a filter that takes it as
the Gauss-Markov sigma of the bias lets the bias wander ~40 (resp. ~8) deg/h in every second
and drifts accordingly when GNSS is lost. A log that stands still more than once measures the
wander directly: at each standstill (GNSS speed below 5 cm/s for at least 3 s) the mean rate is
the bias (plus the Earth rate, whose vertical part does not change), so the change between two
standstills, beyond the noise of the two means, is the wander over the time between them.

For a bias that random-walks with rate K, E[(b_j - b_i)^2] = K^2 (t_j - t_i) + se_i^2 + se_j^2.
The bound used is K^2 <= sum(max(d^2, se_i^2 + se_j^2)) / sum(dt) over consecutive standstills
(a difference below its own noise counts as that noise: the estimate can only err high). The
filter has one bias figure for the three gyros: the best-measured axis gives it. It replaces the
preset's only where it is smaller, as the Gauss-Markov sigma K sqrt(tau / 2) over the preset's
correlation time tau."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MIN_STOP_S = 3.0
STILL_SPEED_MPS = 0.05
BLOCK_S = 1.0


@dataclass
class Standstill:
    t0: float
    t1: float
    mean_rate_rad_s: np.ndarray  # (3,) gyro mean over the standstill
    se_rad_s: np.ndarray  # (3,) its standard error (from 1 s block means)


@dataclass
class BiasWander:
    stops: list
    k_rad_s_per_sqrt_s: np.ndarray  # (3,) upper bound of the random-walk rate per axis
    axis: int  # the axis with the largest bound (the one figure must hold for all three)
    span_s: float

    @property
    def k_deg_h_per_sqrt_s(self) -> float:
        return float(np.degrees(self.k_rad_s_per_sqrt_s[self.axis]) * 3600.0)

    def gm_sigma_deg_per_h(self, corr_time_s: float) -> float:
        return self.k_deg_h_per_sqrt_s * float(np.sqrt(corr_time_s / 2.0))


def standstills(imu, fixes, min_s: float = MIN_STOP_S, speed_mps: float = STILL_SPEED_MPS) -> list:
    """The standstills of a log: runs of GNSS velocity fixes slower than `speed_mps` lasting at
    least `min_s` (half a second trimmed at each end), with the gyro mean rate over each."""
    if fixes.vel_ned is None or len(fixes.t) < 2:
        return []
    slow = np.hypot(fixes.vel_ned[:, 0], fixes.vel_ned[:, 1]) < speed_mps
    slow &= np.isfinite(fixes.vel_ned[:, :2]).all(axis=1)
    edges = np.flatnonzero(np.diff(np.r_[0, slow.astype(int), 0]))
    dt = np.diff(imu.t, prepend=imu.t[0] - np.median(np.diff(imu.t)))
    out = []
    for a, b in zip(edges[::2], edges[1::2] - 1):
        t0, t1 = fixes.t[a] + 0.5, fixes.t[b] - 0.5
        if t1 - t0 < min_s:
            continue
        m = (imu.t > t0) & (imu.t <= t1)
        if m.sum() < 10:
            continue
        rate = imu.dtheta[m] / dt[m][:, None]
        blocks = np.floor((imu.t[m] - t0) / BLOCK_S).astype(int)
        nb = int(blocks.max()) + 1
        if nb < 3:
            continue
        means = np.array([rate[blocks == k].mean(axis=0) for k in range(nb) if np.any(blocks == k)])
        out.append(Standstill(float(t0), float(t1), means.mean(axis=0), means.std(axis=0, ddof=1) / np.sqrt(len(means))))
    return out


def bias_wander(imu, fixes, min_span_s: float = 120.0) -> BiasWander | None:
    """The gyro-bias wander bound from the log's standstills, or None when it has fewer than
    two standstills `min_span_s` apart."""
    stops = standstills(imu, fixes)
    if len(stops) < 2 or stops[-1].t0 - stops[0].t1 < min_span_s:
        return None
    num = np.zeros(3)
    den = 0.0
    for s0, s1 in zip(stops[:-1], stops[1:]):
        d2 = (s1.mean_rate_rad_s - s0.mean_rate_rad_s) ** 2
        noise = s0.se_rad_s ** 2 + s1.se_rad_s ** 2
        num += np.maximum(d2, noise)
        den += 0.5 * (s1.t0 + s1.t1) - 0.5 * (s0.t0 + s0.t1)
    k = np.sqrt(num / den)
    return BiasWander(stops, k, int(np.argmax(k)), float(stops[-1].t1 - stops[0].t0))
