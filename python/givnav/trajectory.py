"""`Trajectory`: times, positions in a named frame, and whatever else an estimator knows.

Positions are never frame-less. ``Frame.ecef()`` and ``Frame.llh()`` (radians, metres) are
global; ``Frame.enu(ref_llh)`` is local-level about an explicit reference; ``Frame.local(name)``
is a relative frame such as a camera's first pose, which only alignment can place.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Optional

import numpy as np

from givnav.errors import DataError


@dataclass(frozen=True)
class Frame:
    """The frame positions are expressed in. ``kind`` is 'ecef', 'llh', 'enu' or 'local'."""

    kind: str
    ref_llh: Optional[tuple] = None  # (lat rad, lon rad, h m) for 'enu'
    name: str = ""

    def __post_init__(self):
        if self.kind not in ("ecef", "llh", "enu", "local"):
            raise DataError(f"unknown frame kind {self.kind!r}; expected ecef, llh, enu or local")
        if self.kind == "enu" and (self.ref_llh is None or len(self.ref_llh) != 3):
            raise DataError("an ENU frame needs ref_llh = (lat_rad, lon_rad, h_m)")

    @staticmethod
    def ecef() -> "Frame":
        return Frame("ecef")

    @staticmethod
    def llh() -> "Frame":
        return Frame("llh")

    @staticmethod
    def enu(ref_llh) -> "Frame":
        return Frame("enu", tuple(float(v) for v in ref_llh))

    @staticmethod
    def local(name: str = "camera") -> "Frame":
        return Frame("local", None, name)

    def describe(self) -> str:
        if self.kind == "enu":
            lat, lon, h = self.ref_llh
            return f"enu@{lat!r},{lon!r},{h!r} (lat_rad,lon_rad,h_m; {np.degrees(lat):.7f} {np.degrees(lon):.7f} deg)"
        if self.kind == "local":
            return f"local:{self.name}"
        return self.kind

    @staticmethod
    def parse(text: str) -> "Frame":
        text = text.strip()
        if text.startswith("enu@"):
            lat, lon, h = (float(v) for v in text[4:].split()[0].split(","))
            return Frame.enu((lat, lon, h))
        if text.startswith("local"):
            return Frame.local(text.partition(":")[2] or "camera")
        return Frame(text)


def _as_rows(name: str, a, n: int, k: int) -> Optional[np.ndarray]:
    if a is None:
        return None
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.shape[:2] != (n, k) and not (a.ndim == 3 and a.shape[0] == n):
        raise DataError(f"Trajectory.{name}: expected {n} rows of {k}, got shape {a.shape}")
    return a


@dataclass
class Trajectory:
    """A time series of positions with optional velocity, attitude and covariance.

    Attributes
    ----------
    t : (N,) float64 GPS seconds, increasing.
    pos : (N,3) float64 positions in ``frame`` (ECEF m, LLH rad/rad/m, ENU m, local m).
    frame : Frame.
    vel : (N,3) velocity [m/s] - ENU for 'llh'/'enu' frames, ECEF for 'ecef', local otherwise.
    quat : (N,4) attitude quaternion [w,x,y,z] (body/camera to frame; ENU for global frames).
    cov : (N,3,3) position covariance [m^2] in the frame's axes (ENU for 'llh').
    extra : named per-epoch columns (n_sat, pdop, inliers, state, ...), each (N,).
    epochs_given : how many epochs the estimator was given (solved or not), where it says;
        availability is the share of those it solved.
    """

    t: np.ndarray
    pos: np.ndarray
    frame: Frame
    vel: Optional[np.ndarray] = None
    quat: Optional[np.ndarray] = None
    cov: Optional[np.ndarray] = None
    extra: dict = field(default_factory=dict)
    name: str = ""
    epochs_given: Optional[int] = None

    def __post_init__(self):
        self.t = np.ascontiguousarray(self.t, dtype=np.float64).reshape(-1)
        n = self.t.size
        self.pos = _as_rows("pos", self.pos, n, 3)
        self.vel = _as_rows("vel", self.vel, n, 3)
        self.quat = _as_rows("quat", self.quat, n, 4)
        if self.cov is not None:
            self.cov = np.ascontiguousarray(self.cov, dtype=np.float64)
            if self.cov.shape != (n, 3, 3):
                raise DataError(f"Trajectory.cov: expected shape ({n}, 3, 3), got {self.cov.shape}")
        for k, v in list(self.extra.items()):
            v = np.asarray(v)
            if v.shape[0] != n:
                raise DataError(f"Trajectory.extra[{k!r}]: expected {n} rows, got {v.shape}")
            self.extra[k] = v

    def __len__(self) -> int:
        return int(self.t.size)

    def __repr__(self) -> str:
        span = f"{self.t[0]:.3f}..{self.t[-1]:.3f}" if len(self) else "empty"
        return f"Trajectory({self.name or 'unnamed'}, {len(self)} epochs, t={span}, frame={self.frame.describe()})"

    # -- selection -------------------------------------------------------------------------
    def select(self, mask) -> "Trajectory":
        """The epochs where ``mask`` (bool array or index array) holds."""
        take = lambda a: None if a is None else a[mask]
        return replace(
            self,
            t=self.t[mask],
            pos=self.pos[mask],
            vel=take(self.vel),
            quat=take(self.quat),
            cov=take(self.cov),
            extra={k: v[mask] for k, v in self.extra.items()},
        )

    def between(self, t0: float, t1: float) -> "Trajectory":
        return self.select((self.t >= t0) & (self.t <= t1))

    # -- frames ------------------------------------------------------------------------------
    def to_ecef(self) -> "Trajectory":
        from givnav import geodesy

        if self.frame.kind == "ecef":
            return self
        if self.frame.kind == "llh":
            ecef = geodesy.llh_to_ecef(self.pos)
            return self._reframed(ecef, Frame.ecef(), geodesy.enu_rotation(self.pos), inverse=True)
        if self.frame.kind == "enu":
            ecef = geodesy.enu_to_ecef(self.pos, self.frame.ref_llh)
            r = np.broadcast_to(geodesy.enu_rotation(np.array([self.frame.ref_llh])), (len(self), 3, 3))
            return self._reframed(ecef, Frame.ecef(), r, inverse=True)
        raise DataError("a trajectory in a local frame must be aligned before it can be placed on Earth")

    def to_llh(self) -> "Trajectory":
        from givnav import geodesy

        if self.frame.kind == "llh":
            return self
        e = self.to_ecef()
        llh = geodesy.ecef_to_llh(e.pos)
        return e._reframed(llh, Frame.llh(), geodesy.enu_rotation(llh), inverse=False)

    def to_enu(self, ref_llh=None) -> "Trajectory":
        """Positions in ENU about ``ref_llh`` (default: the first epoch's position)."""
        from givnav import geodesy

        if self.frame.kind == "enu" and (ref_llh is None or np.allclose(ref_llh, self.frame.ref_llh)):
            return self
        e = self.to_ecef()
        if ref_llh is None:
            ref_llh = tuple(geodesy.ecef_to_llh(e.pos[:1])[0])
        enu = geodesy.ecef_to_enu(e.pos, ref_llh)
        r = np.broadcast_to(geodesy.enu_rotation(np.array([ref_llh])), (len(self), 3, 3))
        return e._reframed(enu, Frame.enu(ref_llh), r, inverse=False)

    def _reframed(self, pos, frame, r_enu_ecef, inverse: bool) -> "Trajectory":
        """Same epochs with positions replaced; velocity/covariance rotated between ECEF and
        the local ENU axes ``r_enu_ecef`` (inverse=True: ENU -> ECEF)."""
        r = np.transpose(r_enu_ecef, (0, 2, 1)) if inverse else r_enu_ecef
        vel = None if self.vel is None else np.einsum("nij,nj->ni", r, self.vel)
        cov = None if self.cov is None else np.einsum("nij,njk,nlk->nil", r, self.cov, r)
        quat = self.quat
        if quat is not None and not (
            {self.frame.kind, frame.kind} <= {"llh", "enu"}
        ):
            from givnav import rotations

            quat = rotations.rotate_quat(r, quat)
        return replace(self, pos=pos, frame=frame, vel=vel, cov=cov, quat=quat)

    def horizontal_std(self) -> Optional[np.ndarray]:
        """(N,2) east/north standard deviation [m] from the covariance, if known."""
        if self.cov is None:
            return None
        c = self.cov if self.frame.kind in ("enu", "llh") else self.to_enu().cov
        return np.sqrt(np.stack([c[:, 0, 0], c[:, 1, 1]], axis=1))
