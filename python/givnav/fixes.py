"""`GnssFixes`: GNSS positions (and velocities) as the GNSS/IMU filter takes them, in NED with
their standard deviations, and the checks a filter needs of them."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from givnav import _core, rotations
from givnav.trajectory import Trajectory


@dataclass
class GnssFixes:
    """GNSS positions for the filter: t (M,) GPS s, llh (M,3) rad/rad/m, std_ned (M,3) m,
    optional vel_ned (M,3) m/s and vel_std_ned (M,3) m/s; ``vel_std_assumed``: the velocity
    std is an assumed default for every fix, not one the source stated or the data measured
    (the heading check then weighs the fixes by the filter's adaptive R instead, and
    `GinsConfig.r_floor_rel_vel` = "auto" floors that R from the innovations, not relative to
    the assumption)."""

    t: np.ndarray
    llh: np.ndarray
    std_ned: np.ndarray
    vel_ned: np.ndarray | None = None
    vel_std_ned: np.ndarray | None = None
    vel_std_assumed: bool = False

    def __len__(self) -> int:
        return int(np.asarray(self.t).size)

    @staticmethod
    def from_trajectory(tr: Trajectory, default_std_m=(3.0, 3.0, 6.0), default_vel_std_mps=0.3) -> "GnssFixes":
        """From an SPP (or any global) trajectory; its ENU covariance/velocity become NED, the
        velocity std comes from `extra` columns vel_std_e/n/u where the file gave them, else it
        is `default_vel_std_mps`, marked as assumed where no fix has a stated one."""
        llh_tr = tr.to_llh()
        n = len(tr)
        if llh_tr.cov is not None:
            c = llh_tr.cov
            std = np.sqrt(np.column_stack([c[:, 1, 1], c[:, 0, 0], c[:, 2, 2]]))
            std = np.where(np.isfinite(std) & (std > 0), std, np.asarray(default_std_m))
        else:
            std = np.tile(np.asarray(default_std_m, float), (n, 1))
        vel = vstd = None
        assumed = False
        if llh_tr.vel is not None:
            vel = rotations.enu_to_ned(llh_tr.vel)
            vstd = np.full((n, 3), float(default_vel_std_mps))
            ex = llh_tr.extra
            stated = np.zeros((n, 3), bool)
            if all(k in ex for k in ("vel_std_e", "vel_std_n", "vel_std_u")):
                given = np.column_stack([ex["vel_std_n"], ex["vel_std_e"], ex["vel_std_u"]])
                stated = np.isfinite(given) & (given > 0)
                vstd = np.where(stated, given, vstd)
            assumed = not stated.any()
        return GnssFixes(llh_tr.t, llh_tr.pos, std, vel, vstd, assumed)

    def velocity_consistency(self, max_dt_s: float = 1.0):
        """(RMS [m/s] per NED axis of the velocity fixes minus the velocity of the position fixes
        differenced over neighbours at most `max_dt_s` apart, with the differencing's own noise
        taken out; the median stated velocity std per axis), or None without velocities."""
        if self.vel_ned is None or len(self) < 5:
            return None
        vd = differenced_velocity(self.t, self.llh, max_dt_s)
        d = self.vel_ned - vd
        ok = np.isfinite(d).all(axis=1)
        if ok.sum() < 5:
            return None
        dt = np.median(np.diff(self.t))
        # a central difference over 2 dt of fixes with std s has std s / (sqrt(2) dt)
        diff_var = (np.median(self.std_ned, axis=0) / (np.sqrt(2.0) * dt)) ** 2
        rms = np.sqrt(np.maximum(np.mean(d[ok] ** 2, axis=0) - diff_var, 0.0))
        stated = np.median(self.vel_std_ned, axis=0) if self.vel_std_ned is not None else np.full(3, np.nan)
        return rms, stated

    def with_consistent_velocity_std(self, notes: list | None = None) -> "GnssFixes":
        """The fixes with velocity stds no smaller than the velocities' disagreement with the
        positions they come with (`velocity_consistency`): RTK and Doppler velocities often
        state a std several times below what their own positions say."""
        c = self.velocity_consistency()
        if c is None:
            return self
        rms, stated = c
        if not np.any(rms > 1.5 * stated):
            return self
        if notes is not None:
            notes.append(f"GNSS velocities disagree with the differenced positions by {np.round(rms, 3).tolist()} m/s RMS (N, E, D) "
                         f"against a stated {np.round(stated, 3).tolist()}: their std is raised to that")
        # the raised std is the data's own measure, no longer an assumption
        return GnssFixes(self.t, self.llh, self.std_ned, self.vel_ned, np.maximum(self.vel_std_ned, rms[None, :]), False)

    def core_arrays(self, use_velocity: bool = True) -> tuple:
        """(position rows (M,7) [t, lat, lon, h, std N E D], velocity rows (K,7) [t, vN, vE,
        vD, std N E D]) as the Rust filter takes them; velocities with a NaN are left out."""
        pos = np.ascontiguousarray(np.column_stack([self.t, self.llh, self.std_ned]))
        if self.vel_ned is not None and use_velocity:
            ok = np.isfinite(self.vel_ned).all(axis=1)
            vel = np.ascontiguousarray(np.column_stack([self.t, self.vel_ned, self.vel_std_ned])[ok])
        else:
            vel = np.empty((0, 7))
        return pos, vel

    def select(self, mask) -> "GnssFixes":
        take = lambda a: None if a is None else a[mask]
        return GnssFixes(self.t[mask], self.llh[mask], self.std_ned[mask], take(self.vel_ned), take(self.vel_std_ned), self.vel_std_assumed)

    def with_outages(self, every_s: float, length_s: float, start_after_s: float = 30.0) -> "GnssFixes":
        """Drops fixes in `length_s` outages every `every_s` seconds (for outage tests)."""
        rel = self.t - self.t[0] - start_after_s
        out = (rel > 0) & (np.mod(rel, every_s) < length_s)
        return self.select(~out)


def differenced_velocity(t, llh, max_dt_s: float = 2.0):
    """NED velocity [m/s] from central differences of consecutive fixes (NaN where fixes are
    further apart than ``max_dt_s``); None with fewer than two fixes. For the heading of the
    alignment only, never as an observation."""
    if len(t) < 2:
        return None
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
