"""RGB-D sequence readers: the TUM RGB-D layout (``rgb.txt``, ``depth.txt``, associated by
timestamp) and a folder of frames with 4x4 poses (7-Scenes: ``frame-000000.color.jpg``,
``.depth.png``, ``.pose.txt``).

Frames are read lazily; a frame that cannot be decoded, or whose depth has the wrong type,
raises :class:`FrameError` for that frame alone so a long run can flag it and go on.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import cv2
import numpy as np

from givnav.errors import DataError, format_error
from givnav.rotations import dcm_to_quat
from givnav.timeutil import associate, gps_from_unix
from givnav.trajectory import Frame, Trajectory


class FrameError(DataError):
    """One frame is unusable (missing, undecodable, wrong depth type or scale)."""


@dataclass
class RgbdFrame:
    index: int
    t: float
    gray: np.ndarray  # (H,W) uint8
    depth_raw: np.ndarray  # (H,W) uint16, sensor units (see Camera.depth_factor)


def _read_pair(rgb_path: Path, depth_path: Path, index: int, t: float) -> RgbdFrame:
    gray = cv2.imread(str(rgb_path), cv2.IMREAD_GRAYSCALE)
    if gray is None:
        raise FrameError(f"frame {index}: cannot read colour image {rgb_path}")
    depth = cv2.imread(str(depth_path), cv2.IMREAD_UNCHANGED)
    if depth is None:
        raise FrameError(f"frame {index}: cannot read depth image {depth_path}")
    if depth.dtype != np.uint16 or depth.ndim != 2:
        raise FrameError(f"frame {index}: depth {depth_path} is {depth.dtype} with shape {depth.shape}; expected 16-bit single channel")
    if depth.shape != gray.shape:
        raise FrameError(f"frame {index}: depth is {depth.shape[::-1]} but colour is {gray.shape[::-1]}")
    return RgbdFrame(index, t, gray, depth)


def _pose_to_quat_wxyz(r: np.ndarray) -> np.ndarray:
    """(N,3,3) rotations -> (N,4) [w,x,y,z], after SVD re-orthonormalisation."""
    u, _, vt = np.linalg.svd(r)
    r = u @ vt
    return dcm_to_quat(r)


class FrameFolder:
    """7-Scenes layout: frame-XXXXXX.color.{jpg,png}, frame-XXXXXX.depth.png and optionally
    frame-XXXXXX.pose.txt (4x4 camera-to-world). There are no timestamps: t = t0 + i / fps,
    which is both the sequence's own clock and the time the pipeline uses."""

    clock = "frame index / fps"

    def to_sequence_clock(self, t: np.ndarray) -> np.ndarray:
        return np.asarray(t, float)

    def __init__(self, root, fps: float = 30.0, t0: float = 0.0):
        root = Path(root)
        if (root / "frames").is_dir():
            root = root / "frames"
        self.root = root
        pat = re.compile(r"^frame-(\d+)\.color\.(jpg|png)$")
        found = sorted((int(m.group(1)), p) for p in root.iterdir() if (m := pat.match(p.name)))
        if not found:
            raise format_error(root, None, "no frame-XXXXXX.color.jpg/png files")
        self.ids = [i for i, _ in found]
        self.rgb = [p for _, p in found]
        self.fps = fps
        self.t = t0 + np.array(self.ids, dtype=np.float64) / fps

    def __len__(self) -> int:
        return len(self.rgb)

    def read(self, k: int) -> RgbdFrame:
        depth = self.root / f"frame-{self.ids[k]:06d}.depth.png"
        return _read_pair(self.rgb[k], depth, k, float(self.t[k]))

    def truth(self, clock: str = "gps") -> Optional[Trajectory]:
        """Camera-to-world poses of the frames that have a pose file (either clock: they are
        the same here)."""
        ts, mats = [], []
        for k, i in enumerate(self.ids):
            p = self.root / f"frame-{i:06d}.pose.txt"
            if not p.exists():
                continue
            try:
                m = np.loadtxt(p)
            except ValueError as e:
                raise format_error(p, None, f"expected a 4x4 matrix: {e}") from None
            if m.shape != (4, 4) or not np.all(np.isfinite(m)):
                raise format_error(p, None, f"expected a finite 4x4 matrix, got shape {m.shape}")
            ts.append(self.t[k])
            mats.append(m)
        if not mats:
            return None
        m = np.array(mats)
        return Trajectory(np.array(ts), m[:, :3, 3], Frame.local("truth"), quat=_pose_to_quat_wxyz(m[:, :3, :3]), name="truth")


def _read_list(path: Path) -> tuple:
    """(timestamps, file names) of a TUM list file; damaged lines are skipped and named."""
    from givnav.errors import Damaged, read_lines

    ts, names = [], []
    dmg = Damaged(path)
    for i, line in enumerate(read_lines(path), 1):
        s = line.strip().lstrip("\ufeff")
        if not s or s.startswith("#"):
            continue
        parts = s.split()
        if len(parts) < 2:
            dmg.skip(i, "expected 'timestamp filename'")
            continue
        try:
            t = float(parts[0])
            if not np.isfinite(t) or (ts and not t > ts[-1]):
                raise ValueError
        except ValueError:
            dmg.skip(i, f"bad or non-increasing timestamp {parts[0]!r}")
            continue
        ts.append(t)
        names.append(parts[1])
    dmg.report()
    if not ts:
        raise format_error(path, None, "no 'timestamp filename' lines")
    return np.array(ts), names


class TumRgbd:
    """TUM RGB-D layout: rgb.txt and depth.txt (timestamp filename), groundtruth.txt optional.
    Times are Unix seconds in the files (the sequence's clock, what evo and TUM's tools match
    on) and GPS seconds in ``t`` (what the pipeline fuses on). Colour and depth are paired by
    TUM's ``associate.py`` rule (see :func:`givnav.timeutil.associate`)."""

    clock = "unix"

    def __init__(self, root, max_dt: float = 0.02):
        self.root = Path(root)
        t_rgb, rgb = _read_list(self.root / "rgb.txt")
        t_d, dep = _read_list(self.root / "depth.txt")
        ia, ib = associate(t_rgb, t_d, max_dt)
        if len(ia) == 0:
            raise format_error(self.root, None, f"no rgb/depth pairs within {max_dt} s")
        self.unpaired = len(t_rgb) - len(ia)
        self.t_unix = t_rgb[ia]
        self.t = gps_from_unix(self.t_unix)
        self._gps_minus_unix = float(self.t[0] - self.t_unix[0])
        self.rgb = [self.root / rgb[i] for i in ia]
        self.depth = [self.root / dep[i] for i in ib]

    def to_sequence_clock(self, t_gps: np.ndarray) -> np.ndarray:
        """GPS seconds of this sequence back on its own (Unix) clock."""
        return np.asarray(t_gps, float) - self._gps_minus_unix

    def __len__(self) -> int:
        return len(self.rgb)

    def read(self, k: int) -> RgbdFrame:
        return _read_pair(self.rgb[k], self.depth[k], k, float(self.t[k]))

    def truth(self, clock: str = "gps") -> Optional[Trajectory]:
        """groundtruth.txt on GPS time (``clock="gps"``) or as the file has it (``"sequence"``)."""
        p = self.root / "groundtruth.txt"
        if not p.exists():
            return None
        from givnav.io.tum import read_tum

        tr = read_tum(p, frame=Frame.local("truth"), name="truth")
        if clock == "gps":
            tr.t = tr.t + self._gps_minus_unix
        return tr


def open_sequence(path, fps: float = 30.0):
    """A TUM directory (has rgb.txt) or a 7-Scenes style frame folder."""
    p = Path(path)
    if not p.exists():
        raise format_error(p, None, "sequence directory does not exist")
    if (p / "rgb.txt").exists():
        return TumRgbd(p)
    return FrameFolder(p, fps=fps)
