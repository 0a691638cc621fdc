"""Batch GNSS/IMU processing: whole arrays into the Rust filter (GIL released), a
`GinsResult` with the trajectory, uncertainties and every update out."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from givnav import _core, geodesy
from givnav.errors import DataError
from givnav.gins.alignment import Alignment, align
from givnav.gins.config import GinsConfig
from givnav.gins.imu import ImuLog
from givnav.trajectory import Frame, Trajectory


@dataclass
class GnssFixes:
    """GNSS positions for the filter: t (M,) GPS s, llh (M,3) rad/rad/m, std_ned (M,3) m,
    optional vel_ned (M,3) m/s and vel_std_ned (M,3) m/s."""

    t: np.ndarray
    llh: np.ndarray
    std_ned: np.ndarray
    vel_ned: np.ndarray | None = None
    vel_std_ned: np.ndarray | None = None

    @staticmethod
    def from_trajectory(tr: Trajectory, default_std_m=(3.0, 3.0, 6.0), default_vel_std_mps=0.3) -> "GnssFixes":
        """From an SPP (or any global) trajectory; its ENU covariance/velocity become NED."""
        llh_tr = tr.to_llh()
        n = len(tr)
        if llh_tr.cov is not None:
            c = llh_tr.cov
            std = np.sqrt(np.column_stack([c[:, 1, 1], c[:, 0, 0], c[:, 2, 2]]))
            std = np.where(np.isfinite(std) & (std > 0), std, np.asarray(default_std_m))
        else:
            std = np.tile(np.asarray(default_std_m, float), (n, 1))
        vel = vstd = None
        if llh_tr.vel is not None:
            v = llh_tr.vel
            vel = np.column_stack([v[:, 1], v[:, 0], -v[:, 2]])
            vstd = np.full((n, 3), float(default_vel_std_mps))
        return GnssFixes(llh_tr.t, llh_tr.pos, std, vel, vstd)

    def select(self, mask) -> "GnssFixes":
        take = lambda a: None if a is None else a[mask]
        return GnssFixes(self.t[mask], self.llh[mask], self.std_ned[mask], take(self.vel_ned), take(self.vel_std_ned))

    def with_outages(self, every_s: float, length_s: float, start_after_s: float = 30.0) -> "GnssFixes":
        """Drops fixes in `length_s` outages every `every_s` seconds (for outage tests)."""
        rel = self.t - self.t[0] - start_after_s
        out = (rel > 0) & (np.mod(rel, every_s) < length_s)
        return self.select(~out)


@dataclass
class GinsResult:
    t: np.ndarray
    llh: np.ndarray  # (N,3) rad, rad, m
    v_ned: np.ndarray
    rpy: np.ndarray  # rad
    std: np.ndarray  # (N,21) error-state std: dr NED m, dv m/s, phi rad, bg, ba, sg, sa
    sensors: np.ndarray  # (N,12) bg rad/s, ba m/s^2, sg, sa
    updates: np.ndarray  # (K,10) t, kind, accepted, nis, innovation xyz, R diag
    alignment: Alignment
    notes: list = field(default_factory=list)
    adaptive_fallbacks: tuple = (0, 0)

    def trajectory(self, at=None) -> Trajectory:
        """The integrated navigation as a `Trajectory` (LLH, ENU velocity and covariance);
        `at` picks epochs (e.g. the 1 Hz GNSS times), interpolated linearly."""
        t, llh, v, std = self.t, self.llh, self.v_ned, self.std
        if at is not None:
            at = np.asarray(at, dtype=float)
            at = at[(at >= t[0]) & (at <= t[-1])]
            f = lambda a: np.column_stack([np.interp(at, t, a[:, i]) for i in range(a.shape[1])])
            llh, v, std, t = f(llh), f(v), f(std[:, :9]), at
        cov = np.zeros((t.size, 3, 3))
        cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2] = std[:, 1] ** 2, std[:, 0] ** 2, std[:, 2] ** 2
        vel_enu = np.column_stack([v[:, 1], v[:, 0], -v[:, 2]])
        return Trajectory(t, llh, Frame.llh(), vel=vel_enu, cov=cov, name="gnss_imu")

    @property
    def accepted_fraction(self) -> float:
        pos = self.updates[self.updates[:, 1] == 0]
        return float(pos[:, 2].mean()) if pos.size else 0.0

    def summary(self) -> str:
        pos = self.updates[self.updates[:, 1] == 0]
        vel = self.updates[self.updates[:, 1] == 1]
        s = (f"{self.t.size} epochs {self.t[0]:.1f}..{self.t[-1]:.1f}; position updates {int(pos[:, 2].sum())}/{len(pos)} accepted"
             f", velocity {int(vel[:, 2].sum())}/{len(vel)}; alignment: {self.alignment.method}")
        if any(self.adaptive_fallbacks):
            s += f"; adaptive R fell back to nominal {self.adaptive_fallbacks[0]}+{self.adaptive_fallbacks[1]} times"
        return s


def _gnss_arrays(g: GnssFixes, config: GinsConfig):
    pos = np.ascontiguousarray(np.column_stack([g.t, g.llh, g.std_ned]))
    if g.vel_ned is not None and config.use_velocity:
        ok = np.isfinite(g.vel_ned).all(axis=1)
        vel = np.ascontiguousarray(np.column_stack([g.t, g.vel_ned, g.vel_std_ned])[ok])
    else:
        vel = np.empty((0, 7))
    return pos, vel


def _prepare(imu: ImuLog, gnss: GnssFixes, config: GinsConfig | None, alignment: Alignment | None,
             velocity_updates: np.ndarray | None):
    cfg = config or GinsConfig()
    notes = imu.check()
    c_bs = geodesy.euler_to_dcm(np.radians([cfg.mounting_rpy_deg]))[0]
    body = imu.rotated(c_bs) if np.any(cfg.mounting_rpy_deg) else imu
    if len(gnss.t) == 0:
        raise DataError("no GNSS fixes")
    al = alignment or align(body, gnss)
    if al.gyro_bias_rad_s is not None and not np.any(cfg.init_gyro_bias_deg_per_h):
        cfg = cfg.with_(init_gyro_bias_deg_per_h=tuple(float(v) for v in np.degrees(al.gyro_bias_rad_s) * 3600.0))
    pos, vel = _gnss_arrays(gnss, cfg)
    if velocity_updates is not None and len(velocity_updates):
        extra = np.asarray(velocity_updates, dtype=np.float64).reshape(-1, 7)
        vel = np.vstack([vel, extra]) if len(vel) else extra
        vel = vel[np.argsort(vel[:, 0], kind="stable")]
        vel = np.ascontiguousarray(vel[np.concatenate([[True], np.diff(vel[:, 0]) > 0])])
    return body.as_array(), pos, vel, al, cfg.to_core(), notes


def _result(out: dict, al: Alignment, notes: list) -> GinsResult:
    if out["gaps"]:
        notes.append(f"propagated through {out['gaps']} IMU gap(s)")
    nav = out["nav"]
    return GinsResult(nav[:, 0], nav[:, 1:4], nav[:, 4:7], nav[:, 7:10], out["std"], out["sensors"], out["updates"],
                      al, notes, (out["fallbacks_pos"], out["fallbacks_vel"]))


def run(imu: ImuLog, gnss: GnssFixes, config: GinsConfig | None = None, alignment: Alignment | None = None,
        output_stride: int = 1, velocity_updates: np.ndarray | None = None) -> GinsResult:
    """Runs the GNSS/IMU filter over whole logs. ``imu`` is in the sensor frame; the config's
    mounting rotation takes it to body FRD. ``velocity_updates`` (K,7) [t, vN, vE, vD, std N,
    E, D] are extra NED velocity observations (e.g. VO displacements, fusion mode 2), merged
    with any GNSS Doppler velocities by time."""
    body, pos, vel, al, core_cfg, notes = _prepare(imu, gnss, config, alignment, velocity_updates)
    out = _core.gins_run(body, pos, vel, float(al.t0), al.as_init(), core_cfg, int(output_stride))
    return _result(out, al, notes)


def run_many(jobs, output_stride: int = 1, threads: int | None = None) -> list:
    """Many independent filters in one Rust call across cores (GIL released): ``jobs`` is a
    list of (imu, gnss, config) -- one per log, or the same log under a grid of configs for a
    parameter sweep. Returns the GinsResults in order."""
    prepared = [_prepare(imu, gnss, cfg, None, None) for imu, gnss, cfg in jobs]
    outs = _core.gins_run_many([p[0] for p in prepared], [p[1] for p in prepared], [p[2] for p in prepared],
                               [float(p[3].t0) for p in prepared], [p[3].as_init() for p in prepared],
                               [p[4] for p in prepared], int(output_stride), threads)
    return [_result(o, p[3], p[5]) for o, p in zip(outs, prepared)]
