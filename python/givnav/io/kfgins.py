"""KF-GINS navigation results and reference files (``.nav``): 11 columns
``week sow lat[deg] lon[deg] h[m] vN vE vD[m/s] roll pitch yaw[deg]``. Week 0 (as KF-GINS
writes when it does not know it) keeps the seconds of week as the time."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from givnav.io.textrows import read_rows
from givnav.geodesy import euler_to_dcm
from givnav.geometry import rot_to_quat
from givnav.trajectory import Frame, Trajectory


def read_nav(path) -> Trajectory:
    path = Path(path)
    a = read_rows(path, 11, "week sow lat lon h vN vE vD roll pitch yaw")
    t = a[:, 0] * 604800.0 + a[:, 1]
    llh = np.column_stack([np.radians(a[:, 2]), np.radians(a[:, 3]), a[:, 4]])
    vel_enu = np.column_stack([a[:, 6], a[:, 5], -a[:, 7]])
    # attitude C_nb (NED) as a quaternion: the body-to-navigation rotation
    quat = rot_to_quat(euler_to_dcm(np.radians(a[:, 8:11])))
    tr = Trajectory(t, llh, Frame.llh(), vel=vel_enu, quat=quat, extra={"week": a[:, 0]}, name=path.stem)
    return tr.select(np.argsort(t, kind="stable"))
