"""The VO map: 3D points (world frame, metres) with descriptors and visibility statistics, and
keyframes that own the observations used for tracking and relocalisation."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Keyframe:
    id: int
    frame_index: int
    t: float
    pose_cw: np.ndarray  # (4,4)
    point_ids: np.ndarray  # map points this keyframe observes
    #: every feature of the keyframe that has a map point, for relocalisation
    desc: np.ndarray = field(repr=False, default=None)
    desc_point_ids: np.ndarray = field(repr=False, default=None)
    #: the observation of each of point_ids: undistorted pixel (n,2) [px], virtual right
    #: coordinate u_r = u - bf/z (n,) [px] (NaN: no usable depth), weight 1/sigma^2 (n,) [px^-2]
    obs_uv: np.ndarray = field(repr=False, default=None)
    obs_ur: np.ndarray = field(repr=False, default=None)
    obs_w: np.ndarray = field(repr=False, default=None)
    #: the image row each observation was detected at (n,) [px] (distorted), for unrolling it later
    obs_row_v: np.ndarray = field(repr=False, default=None)
    #: 6x6 covariance of the keyframe pose in the VO world frame ([rho, phi] of T_wc)
    cov: np.ndarray = field(repr=False, default=None)
    #: sigma [px] of this keyframe's disparities bf/z (`local_ba.disparity_sigma_px`, from its
    #: tracked points' depth residuals); NaN: not measured, the pixel's sigma is used
    disparity_sigma_px: float = float("nan")

    def drop_observations(self, keep: np.ndarray) -> None:
        """Keeps the observations where `keep` (flags over point_ids) is true."""
        self.point_ids = self.point_ids[keep]
        self.obs_uv, self.obs_ur, self.obs_w = self.obs_uv[keep], self.obs_ur[keep], self.obs_w[keep]
        if self.obs_row_v is not None:
            self.obs_row_v = self.obs_row_v[keep]


class PointMap:
    """Growable arrays of map points. Culled points stay in the arrays with alive=False so
    keyframe references remain valid indices."""

    def __init__(self, capacity: int = 4096):
        self.n = 0
        self.pos = np.zeros((capacity, 3))
        self.desc = np.zeros((capacity, 32), np.uint8)
        self.visible = np.zeros(capacity, np.int64)
        self.found = np.zeros(capacity, np.int64)
        self.created_kf = np.zeros(capacity, np.int64)
        self.alive = np.zeros(capacity, bool)
        #: per-axis position variance [m^2] each point carries from the pose of the keyframe that
        #: created it (`VoConfig.point_uncertainty`; 0: the first keyframe's, or not modelled)
        self.sigma2_m2 = np.zeros(capacity)

    def _grow(self, need: int) -> None:
        cap = len(self.pos)
        if need <= cap:
            return
        new = max(need, 2 * cap)
        for name in ("pos", "desc", "visible", "found", "created_kf", "alive", "sigma2_m2"):
            a = getattr(self, name)
            b = np.zeros((new,) + a.shape[1:], a.dtype)
            b[: self.n] = a[: self.n]
            setattr(self, name, b)

    def add(self, pos_w: np.ndarray, desc: np.ndarray, kf_id: int) -> np.ndarray:
        k = len(pos_w)
        self._grow(self.n + k)
        ids = np.arange(self.n, self.n + k)
        self.pos[ids] = pos_w
        self.desc[ids] = desc
        self.visible[ids] = 1
        self.found[ids] = 1
        self.created_kf[ids] = kf_id
        self.alive[ids] = True
        self.sigma2_m2[ids] = 0.0
        self.n += k
        return ids

    def cull(self, current_kf: int, min_found_ratio: float = 0.25, grace_kf: int = 2) -> int:
        """ORB-SLAM2's rule: a point seen where it should be, but found in fewer than a quarter of
        those frames, is dropped once it is a few keyframes old."""
        s = slice(0, self.n)
        old = (current_kf - self.created_kf[s]) >= grace_kf
        bad = self.alive[s] & old & (self.found[s] < min_found_ratio * self.visible[s])
        self.alive[s][bad] = False
        return int(bad.sum())
