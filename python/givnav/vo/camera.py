"""RGB-D camera model: pinhole intrinsics with Brown-Conrady distortion, the depth encoding
(raw units per metre, as ORB-SLAM2's ``DepthMapFactor``) and the depth range the sensor trusts.

Intrinsics load from an ORB-SLAM2 settings YAML (``Camera.fx`` ... ``DepthMapFactor``, as the
paper's ``ASUS.yaml``) or a 3x3 matrix text file (7-Scenes ``camera-intrinsics.txt``).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from givnav.errors import ConfigError, format_error


@dataclass(frozen=True)
class Camera:
    fx: float
    fy: float
    cx: float
    cy: float
    width: int = 640
    height: int = 480
    #: k1, k2, p1, p2, k3 (OpenCV order)
    dist: tuple = (0.0, 0.0, 0.0, 0.0, 0.0)
    #: raw depth units per metre (1000 for millimetre PNGs, 5000 for TUM)
    depth_factor: float = 1000.0
    depth_min_m: float = 0.3
    depth_max_m: float = 4.0
    #: the depth image is registered to the colour image (the OpenNI driver's registration as
    #: in TUM RGB-D, rendered frames); 7-Scenes' is not
    depth_registered: bool = True
    #: the colour camera is known to expose all its rows at once (rendered frames); False:
    #: a rolling shutter is possible and the tracker estimates it (`VoConfig`)
    global_shutter: bool = False

    @property
    def k(self) -> list:
        return [self.fx, self.fy, self.cx, self.cy]

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distorted(self) -> bool:
        return any(abs(d) > 0 for d in self.dist)

    def undistort(self, uv: np.ndarray) -> np.ndarray:
        """Distorted pixels (N,2) -> ideal pinhole pixels (N,2)."""
        if not self.distorted or len(uv) == 0:
            return np.asarray(uv, dtype=np.float64)
        out = cv2.undistortPoints(np.asarray(uv, np.float64).reshape(-1, 1, 2), self.matrix, np.array(self.dist), P=self.matrix)
        return out.reshape(-1, 2)

    def project(self, pc: np.ndarray) -> np.ndarray:
        """Camera-frame points (N,3) [m] -> ideal pinhole pixels (N,2)."""
        return np.column_stack([self.fx * pc[:, 0] / pc[:, 2] + self.cx, self.fy * pc[:, 1] / pc[:, 2] + self.cy])

    def backproject(self, uv: np.ndarray, z_m: np.ndarray) -> np.ndarray:
        """Ideal pixels (N,2) with depth [m] -> camera-frame points (N,3) [m]."""
        x = (uv[:, 0] - self.cx) / self.fx * z_m
        y = (uv[:, 1] - self.cy) / self.fy * z_m
        return np.column_stack([x, y, z_m])

    def with_(self, **kw) -> "Camera":
        return replace(self, **kw)


#: 7-Scenes (the dataset's camera-intrinsics.txt). Colour and depth are not registered; with the
#: depth looked up at the colour pixel, these depth-camera intrinsics give the right metric scale
#: (Sim(3) scale 0.999 on redkitchen) where fx=525 inflates the trajectory by 8%.
SEVEN_SCENES = Camera(585.0, 585.0, 320.0, 240.0, depth_factor=1000.0, depth_min_m=0.3, depth_max_m=4.0, depth_registered=False)
#: TUM RGB-D freiburg1 (ORB-SLAM2 TUM1.yaml)
TUM_FR1 = Camera(517.306408, 516.469215, 318.643040, 255.313989,
                 dist=(0.262383, -0.953104, -0.005358, 0.002628, 1.163314), depth_factor=5000.0)
#: ASUS Xtion / PrimeSense defaults, as the paper's camera before calibration
XTION = Camera(570.3422, 570.3422, 319.5, 239.5, depth_factor=1000.0, depth_min_m=0.5, depth_max_m=4.0)

_YAML_KEYS = {
    "Camera.fx": "fx", "Camera.fy": "fy", "Camera.cx": "cx", "Camera.cy": "cy",
    "Camera.k1": "k1", "Camera.k2": "k2", "Camera.p1": "p1", "Camera.p2": "p2", "Camera.k3": "k3",
    "Camera.width": "width", "Camera.height": "height", "DepthMapFactor": "depth_factor",
    # givnav's own key (ORB-SLAM ignores it): 1 for a camera known to expose all rows at once
    "Camera.globalShutter": "global_shutter",
}


def read_orbslam_yaml(path) -> Camera:
    """An ORB-SLAM2 settings file (OpenCV YAML). Needs Camera.fx/fy/cx/cy; distortion,
    size, DepthMapFactor and givnav's Camera.globalShutter are optional (zero distortion,
    640x480, 1000 per metre, a rolling shutter possible). The depth is taken as registered to
    the colour, as ORB-SLAM2's RGB-D mode takes it."""
    from givnav.errors import Damaged, read_lines

    path = Path(path)
    lines = read_lines(path)
    vals = {}
    dmg = Damaged(path)
    for i, line in enumerate(lines, 1):
        s = line.split("#", 1)[0].strip().lstrip("\ufeff")
        m = re.match(r"^([A-Za-z][\w.]*)\s*:\s*(\S.*)?$", s)
        if not m or m.group(1) not in _YAML_KEYS:
            continue
        try:
            v = float(m.group(2))
            if not np.isfinite(v):
                raise ValueError
            vals[_YAML_KEYS[m.group(1)]] = v
        except (TypeError, ValueError):
            dmg.skip(i, f"{m.group(1)}: expected a number, got {m.group(2)!r}")
    dmg.report()
    missing = [k for k in ("Camera.fx", "Camera.fy", "Camera.cx", "Camera.cy") if _YAML_KEYS[k] not in vals]
    if missing:
        why = f" ({dmg.message()})" if len(dmg) else ""
        raise format_error(path, None, f"not an ORB-SLAM2 camera file: missing {', '.join(missing)}{why}")
    if vals["fx"] <= 0 or vals["fy"] <= 0:
        raise format_error(path, None, "Camera.fx and Camera.fy must be positive")
    for key, lo, hi in (("width", 1, 100000), ("height", 1, 100000)):
        if key in vals and not lo <= vals[key] <= hi:
            raise format_error(path, None, f"Camera.{key} {vals[key]!r} is not an image size")
    if vals.get("global_shutter", 0.0) not in (0.0, 1.0):
        raise format_error(path, None, f"Camera.globalShutter must be 0 or 1, got {vals['global_shutter']:g}")
    factor = vals.get("depth_factor", 1000.0)
    if factor <= 0:
        raise format_error(path, None, f"DepthMapFactor must be positive, got {factor}")
    return Camera(
        vals["fx"], vals["fy"], vals["cx"], vals["cy"],
        width=int(vals.get("width", 640)), height=int(vals.get("height", 480)),
        dist=tuple(vals.get(k, 0.0) for k in ("k1", "k2", "p1", "p2", "k3")), depth_factor=factor,
        global_shutter=vals.get("global_shutter", 0.0) == 1.0,
    )


def read_matrix_file(path, base: Camera = SEVEN_SCENES) -> Camera:
    """A 3x3 intrinsic matrix as text (whitespace separated); other fields from ``base``."""
    path = Path(path)
    try:
        m = np.loadtxt(path)
    except (OSError, ValueError) as e:
        raise format_error(path, None, f"expected a 3x3 intrinsic matrix: {e}") from None
    if m.shape != (3, 3) or m[0, 0] <= 0 or m[1, 1] <= 0:
        raise format_error(path, None, f"expected a 3x3 intrinsic matrix with positive focal lengths, got shape {m.shape}")
    return base.with_(fx=float(m[0, 0]), fy=float(m[1, 1]), cx=float(m[0, 2]), cy=float(m[1, 2]))


def load_camera(path) -> Camera:
    """ORB-SLAM2 YAML (``.yaml``/``.yml``) or a 3x3 matrix file."""
    p = Path(path)
    if p.suffix.lower() in (".yaml", ".yml"):
        return read_orbslam_yaml(p)
    return read_matrix_file(p)


def default_camera(seq_dir, seq) -> "Camera":
    """The intrinsics beside a sequence (camera-intrinsics.txt as 7-Scenes has it, or the
    ORB-SLAM2 camera.yaml `givnav simulate` writes), or TUM freiburg1's."""
    from givnav.vo.sequence import TumRgbd

    seq_dir = Path(seq_dir)
    for name in ("camera-intrinsics.txt", "camera.yaml"):
        for d in (seq_dir, seq_dir / "frames", seq_dir.parent):
            if (d / name).exists():
                return load_camera(d / name)
    if isinstance(seq, TumRgbd) and "freiburg1" in seq_dir.name:
        return TUM_FR1
    raise ConfigError(f"{seq_dir}: no camera-intrinsics.txt or camera.yaml and not a known TUM freiburg1 sequence; "
                      "pass --intrinsics FILE")
