"""comma2k19 segments (processed_log + global_pose `.npy` files without extension):
phone-class IMU (forward-right-down), u-blox fixes, and the fused reference pose as truth.

Times become GPS seconds: boot time + the segment's constant boot->GPS offset (from
global_pose/frame_gps_times); a u-blox fix is stamped with its own UTC time, not its log time
(the two differ by about 0.126 s).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from givnav.errors import format_error
from givnav.timeutil import gps_from_unix, gps_from_week_tow
from givnav.trajectory import Frame, Trajectory


def _load(p: Path):
    try:
        return np.load(p, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise format_error(p, None, f"not a readable .npy array: {e}") from None


def boot_to_gps_offset(seg: Path) -> float:
    ft = _load(seg / "global_pose" / "frame_times")
    fg = _load(seg / "global_pose" / "frame_gps_times")
    return float(np.median(gps_from_week_tow(fg[:, 0], fg[:, 1]) - ft))


def read_imu(seg) -> tuple:
    """(t GPS s, gyro rad/s (N,3), accel m/s^2 (N,3)) in the sensor's forward-right-down axes."""
    seg = Path(seg)
    off = boot_to_gps_offset(seg)
    ta = _load(seg / "processed_log/IMU/accelerometer/t")
    a = _load(seg / "processed_log/IMU/accelerometer/value")
    tg = _load(seg / "processed_log/IMU/gyro/t")
    g = _load(seg / "processed_log/IMU/gyro/value")
    if ta.shape == tg.shape and np.allclose(ta, tg):
        t = ta
    else:  # resample the gyro onto the accelerometer clock
        t = ta
        g = np.column_stack([np.interp(ta, tg, g[:, i]) for i in range(3)])
    return t + off, g, a


def read_ublox(seg) -> Trajectory:
    """u-blox fixes as an LLH trajectory with ENU velocity from speed and bearing. The file
    carries no accuracy; altitude is left as logged (it may be above MSL, not the ellipsoid)."""
    seg = Path(seg)
    v = _load(seg / "processed_log/GNSS/live_gnss_ublox/value")
    t = gps_from_unix(v[:, 3] / 1000.0)
    order = np.argsort(t)
    v, t = v[order], t[order]
    keep = np.concatenate([[True], np.diff(t) > 0])
    v, t = v[keep], t[keep]
    brg = np.radians(v[:, 5])
    vel = np.column_stack([v[:, 2] * np.sin(brg), v[:, 2] * np.cos(brg), np.zeros(len(t))])
    llh = np.column_stack([np.radians(v[:, 0]), np.radians(v[:, 1]), v[:, 4]])
    return Trajectory(t, llh, Frame.llh(), vel=vel, name="ublox")


def read_truth(seg) -> Trajectory:
    """The fused reference pose (camera position, ECEF) as truth."""
    seg = Path(seg)
    off = boot_to_gps_offset(seg)
    t = _load(seg / "global_pose/frame_times") + off
    pos = _load(seg / "global_pose/frame_positions")
    vel = _load(seg / "global_pose/frame_velocities")
    return Trajectory(t, pos, Frame.ecef(), vel=vel, name="comma_global_pose")
