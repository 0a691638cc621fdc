"""TUM trajectory files (`t x y z qx qy qz qw`, as TUM RGB-D, ORB-SLAM2 and evo write them).

The quaternion in the file is Hamilton with w last; in a `Trajectory` it is [w, x, y, z].
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from givnav.io.textrows import increasing, read_rows
from givnav.trajectory import Frame, Trajectory


def read_tum(path, frame: Frame | None = None, name: str | None = None) -> Trajectory:
    """Reads a TUM file; ``frame`` defaults to a local frame (the file does not say)."""
    path = Path(path)
    a, lines = read_rows(path, 8, "t x y z qx qy qz qw", comments="#", exact=True, sep_comma=True, with_lines=True)
    a, _ = increasing(path, a, lines)
    quat = a[:, [7, 4, 5, 6]]
    return Trajectory(a[:, 0], a[:, 1:4], frame or Frame.local("tum"), quat=quat, name=name or path.stem)


def read_orbslam(path) -> Trajectory:
    """ORB-SLAM2's `CameraTrajectory.txt` / `KeyFrameTrajectory.txt` (TUM layout, camera-to-world
    poses of the first camera frame) as a VO trajectory in a local camera frame."""
    return read_tum(path, frame=Frame.local("camera"), name="orbslam2")


def write_tum(traj: Trajectory, path) -> Path:
    """Writes positions and attitude (identity when unknown) with full float64 precision."""
    path = Path(path)
    q = traj.quat if traj.quat is not None else np.tile([1.0, 0, 0, 0], (len(traj), 1))
    a = np.column_stack([traj.t, traj.pos, q[:, 1], q[:, 2], q[:, 3], q[:, 0]])
    with open(path, "w") as f:
        f.write(f"# timestamp tx ty tz qx qy qz qw  frame={traj.frame.describe()}\n")
        np.savetxt(f, a, fmt="%.17g")
    return path
