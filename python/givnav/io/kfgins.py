"""The KF-GINS file formats, so its users can switch without converting anything:

- IMU text: ``sow dtheta_x dtheta_y dtheta_z [rad] dvel_x dvel_y dvel_z [m/s]`` per line, body
  forward-right-down, increments over the interval ending at sow (more columns are ignored,
  as KF-GINS's ``imudatalen`` allows);
- GNSS text: ``sow lat lon [deg] h [m] std_N std_E std_D [m]``, or the 13-column
  KF-GINS-Matlab variant that adds ``vN vE vD [m/s] std_vN std_vE std_vD``;
- navigation results and references (``.nav``): 11 columns
  ``week sow lat lon [deg] h [m] vN vE vD [m/s] roll pitch yaw [deg]``. Week 0 (as KF-GINS
  writes when it does not know it) keeps the seconds of week as the time.

The YAML configuration becomes a filter configuration in `givnav.gins.kfgins_config`."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from givnav import _core
from givnav.errors import ConfigError, format_error
from givnav.rotations import quat_enu_from_ned_euler
from givnav.io.textrows import increasing, read_rows
from givnav.trajectory import Frame, Trajectory

NAV_DECIMALS = [-1, 6, 10, 10, 4, 4, 4, 4, 6, 6, 6]


def read_nav(path) -> Trajectory:
    path = Path(path)
    a, lines = read_rows(path, 11, "week sow lat lon h vN vE vD roll pitch yaw", with_lines=True)
    a = np.column_stack([a[:, 0] * 604800.0 + a[:, 1], a])
    a, _ = increasing(path, a, lines)
    t, a = a[:, 0], a[:, 1:]
    llh = np.column_stack([np.radians(a[:, 2]), np.radians(a[:, 3]), a[:, 4]])
    vel_enu = np.column_stack([a[:, 6], a[:, 5], -a[:, 7]])
    # the file's roll, pitch, yaw (body to NED) as the body-to-ENU quaternion of a trajectory
    # in a global frame, as givnav's own GNSS/IMU output carries it
    quat = quat_enu_from_ned_euler(np.radians(a[:, 8:11]))
    return Trajectory(t, llh, Frame.llh(), vel=vel_enu, quat=quat, extra={"week": a[:, 0]}, name=path.stem)


def nav_bytes(t_sow, llh_rad, v_ned, rpy_rad, week: int = 0) -> bytes:
    """KF-GINS `.nav` rows as text (yaw in [0, 360) as KF-GINS prints it)."""
    n = len(t_sow)
    yaw = np.mod(np.degrees(rpy_rad[:, 2]), 360.0)
    rows = np.column_stack([np.full(n, float(week)), t_sow, np.degrees(llh_rad[:, 0]), np.degrees(llh_rad[:, 1]), llh_rad[:, 2],
                            v_ned, np.degrees(rpy_rad[:, 0]), np.degrees(rpy_rad[:, 1]), yaw])
    return _core.format_table(np.ascontiguousarray(rows), NAV_DECIMALS)


def write_nav(path, t_sow, llh_rad, v_ned, rpy_rad, week: int = 0):
    """Writes KF-GINS `.nav` rows (whole or not at all)."""
    from givnav.io.atomic import write_bytes

    write_bytes(path, nav_bytes(t_sow, llh_rad, v_ned, rpy_rad, week))


def read_imu(path, columns: int = 7, notes: list | None = None, repair: str = "drop"):
    """An IMU increment file as an `ImuLog` (times in seconds of week); ``repair`` as in
    `givnav.io.imu.read_imu`."""
    from givnav.imulog import ImuLog

    path = Path(path)
    if columns < 7:
        raise ConfigError(f"imudatalen: KF-GINS IMU files have at least 7 columns, got {columns}")
    a, lines = read_rows(path, 7, "sow dtheta_x dtheta_y dtheta_z dvel_x dvel_y dvel_z", notes=notes, with_lines=True,
                         finite_cols=1 if repair == "interpolate" else None)
    a, lines = increasing(path, a, lines, notes=notes)
    if len(a) < 2:
        raise format_error(path, None, "fewer than two IMU samples with increasing times")
    from givnav.errors import Damaged
    from givnav.imulog import plausible

    dt = np.diff(a[:, 0], prepend=a[0, 0] - np.median(np.diff(a[:, 0])))[:, None]
    ok = plausible(a[:, 1:4] / dt, a[:, 4:7] / dt) | (repair == "interpolate")
    if not ok.all():
        if lines is None:
            lines = np.arange(1, len(a) + 1)
        dmg = Damaged(path)
        for k in np.flatnonzero(~ok):
            dmg.skip(int(lines[k]), "an increment no IMU measures")
        dmg.report(notes)
        a, lines = a[ok], lines[ok]
        if len(a) < 2:
            raise format_error(path, None, "fewer than two plausible IMU samples")
    imu = ImuLog(a[:, 0], a[:, 1:4], a[:, 4:7], name=path.stem)
    return imu.interpolated(path, lines, notes) if repair == "interpolate" else imu


def read_gnss(path):
    """A KF-GINS GNSS file (7 columns, or 13 with velocity) as `GnssFixes`. Fixes out of range
    (latitude/longitude not in degrees, standard deviations <= 0) or not increasing in time
    are skipped with one warning."""
    from givnav.errors import Damaged
    from givnav.fixes import GnssFixes

    path = Path(path)
    with_vel = _column_count(path) >= 13
    n = 13 if with_vel else 7
    layout = "sow lat lon h std_N std_E std_D" + (" vN vE vD std_vN std_vE std_vD" if with_vel else "")
    a, lines = read_rows(path, n, layout, with_lines=True)
    if lines is None or len(lines) != len(a):
        from givnav.io.textrows import data_line_numbers

        lines = data_line_numbers(path)
        lines = lines if len(lines) == len(a) else np.arange(1, len(a) + 1)
    dmg = Damaged(path)
    ok = np.ones(len(a), bool)
    for k in np.flatnonzero((np.abs(a[:, 1]) > 90) | (np.abs(a[:, 2]) > 360)):
        ok[k] = False
        dmg.skip(int(lines[k]), f"latitude/longitude {a[k, 1]!r} {a[k, 2]!r} out of range (KF-GINS gives degrees)")
    std_cols = [4, 5, 6] + ([10, 11, 12] if with_vel else [])
    for k in np.flatnonzero(ok & (a[:, std_cols] <= 0).any(axis=1)):
        ok[k] = False
        dmg.skip(int(lines[k]), "standard deviations must be > 0")
    if not ok.any():
        raise format_error(path, None, "no usable GNSS fix: " + dmg.message())
    dmg.report()
    a, _ = increasing(path, a[ok], lines[ok])
    llh = np.column_stack([np.radians(a[:, 1]), np.radians(a[:, 2]), a[:, 3]])
    if with_vel:
        return GnssFixes(a[:, 0], llh, a[:, 4:7].copy(), a[:, 7:10].copy(), a[:, 10:13].copy())
    return GnssFixes(a[:, 0], llh, a[:, 4:7].copy())


def _column_count(path: Path) -> int:
    with open(path, errors="replace") as f:
        for line in f:
            s = line.strip()
            if s and s[0] not in "#%":
                return len(s.split())
    return 0
