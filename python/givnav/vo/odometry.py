"""Running the tracker over a sequence: per-frame results gathered into arrays, bad frames
recorded rather than raised, progress reported."""
from __future__ import annotations

import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from givnav.geometry import inv_pose
from givnav.rotations import dcm_to_quat
from givnav.progress import silent
from givnav.trajectory import Frame, Trajectory
from givnav.vo.camera import Camera
from givnav.vo.sequence import FrameError
from givnav.vo.tracker import STATE_NAMES, TRACK_LOST, Tracker, VoConfig


@dataclass
class VoResult:
    t: np.ndarray  # (F,) [s]
    pose_wc: np.ndarray  # (F,4,4) camera-to-world, world = first camera frame
    state: np.ndarray  # (F,) int8, see STATE_NAMES
    n_inliers: np.ndarray
    n_matches: np.ndarray
    keyframe: np.ndarray  # (F,) bool
    notes: dict = field(default_factory=dict)  # frame index -> why it was lost / flagged
    n_map_points: int = 0
    seconds: float = 0.0
    #: (F,) VO segment of each frame: poses of different segments are in different frames
    segment: np.ndarray | None = None
    #: (F,6,6) pose covariance in the VO frame (left perturbation of T_wc, [rho, phi]), chained
    #: along the keyframes from the Gauss-Newton normal equations; NaN where not tracked
    cov: np.ndarray | None = None
    #: (readout [s], 1-sigma [s]) of the rolling shutter where the tracker estimated it
    readout: tuple | None = None
    #: (F,3) each frame's rolling-shutter rotation [rad] (NaN where not estimated), and (the
    #: readout learnt from them [s], its 1-sigma [s], their RMS [rad]), where the tracker
    #: estimated them per frame (`VoConfig.rolling_shutter_per_frame`)
    rs_theta: np.ndarray | None = None
    frame_rotation: tuple | None = None

    def position_cov(self) -> np.ndarray | None:
        """(F,3,3) covariance of the camera position in the VO frame [m^2]: a left
        perturbation (rho, phi) moves the position p by rho + phi x p."""
        if self.cov is None:
            return None
        p = self.pose_wc[:, :3, 3]
        j = np.zeros((len(p), 3, 6))
        j[:, :, :3] = np.eye(3)
        px = np.zeros((len(p), 3, 3))
        px[:, 0, 1], px[:, 0, 2], px[:, 1, 0] = -p[:, 2], p[:, 1], p[:, 2]
        px[:, 1, 2], px[:, 2, 0], px[:, 2, 1] = -p[:, 0], -p[:, 1], p[:, 0]
        j[:, :, 3:] = -px
        return np.einsum("nij,njk,nlk->nil", j, self.cov, j)

    def __len__(self) -> int:
        return len(self.t)

    @property
    def tracked(self) -> np.ndarray:
        return self.state != TRACK_LOST

    def trajectory(self, include_lost: bool = False, keyframes_only: bool = False) -> Trajectory:
        """Camera poses in the VO frame (the first camera's frame; x right, y down, z forward)."""
        m = np.ones(len(self.t), bool) if include_lost else self.tracked.copy()
        if keyframes_only:
            m &= self.keyframe
        p = self.pose_wc[m]
        pc = self.position_cov()
        cov = pc[m] if pc is not None and np.isfinite(pc[m]).all() else None
        return Trajectory(
            self.t[m], p[:, :3, 3].copy(), Frame.local("camera"), quat=dcm_to_quat(p[:, :3, :3]), cov=cov,
            extra={"state": self.state[m].astype(float), "n_inliers": self.n_inliers[m].astype(float),
                   "keyframe": self.keyframe[m].astype(float),
                   "segment": (self.segment[m] if self.segment is not None else np.zeros(int(m.sum()))).astype(float)},
            name="vo_keyframes" if keyframes_only else "vo",
        )

    def summary(self) -> str:
        counts = {STATE_NAMES[s]: int((self.state == s).sum()) for s in STATE_NAMES}
        fps = len(self.t) / self.seconds if self.seconds > 0 else float("nan")
        inl = self.n_inliers[self.tracked]
        med = float(np.median(inl)) if inl.size else 0.0
        segs = 1 + int(self.segment.max()) if self.segment is not None and len(self.segment) else 1
        return (f"{len(self.t)} frames ({', '.join(f'{k} {v}' for k, v in counts.items() if v)}), {segs} segment(s), "
                f"{int(self.keyframe.sum())} keyframes, {self.n_map_points} map points, "
                f"median inliers {med:.0f}, {fps:.1f} frames/s"
                + (f"; rolling-shutter readout estimated {self.readout[0] * 1e3:.1f} +- {self.readout[1] * 1e3:.1f} ms"
                   if self.readout else "")
                + (f"; rolling shutter estimated per frame: readout {self.frame_rotation[0] * 1e3:.1f} +- "
                   f"{self.frame_rotation[1] * 1e3:.1f} ms learnt from the frames, rotation RMS "
                   f"{self.frame_rotation[2] * 1e3:.1f} mrad" if self.frame_rotation else ""))


def run_vo(sequence, camera: Camera, config: VoConfig | None = None, progress=silent,
           start: int = 0, stop: int | None = None, prefetch: int = 3) -> VoResult:
    """Tracks frames ``start:stop`` of a sequence (``open_sequence``). A frame that cannot be
    read is recorded as lost with its reason; nothing raises mid-run. `prefetch` frames are
    decoded and their ORB features extracted ahead, in a worker thread."""
    from givnav.errors import Damaged

    tracker = Tracker(camera, config)
    stop = len(sequence) if stop is None else min(stop, len(sequence))
    idx = range(start, stop)
    out = []
    bad = Damaged(getattr(sequence, "root", "sequence"), "frame")
    t0 = time.perf_counter()

    def load(k: int):
        # decoding and ORB extraction release the GIL: a worker thread runs them ahead of
        # tracking on a second core (only this thread uses the extractor)
        try:
            frame = sequence.read(k)
        except FrameError as e:
            return k, e, None
        return k, frame, tracker.extract(frame.gray)

    ahead = max(1, prefetch)
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="givnav-vo-decode") as pool:
        pending = deque(pool.submit(load, k) for k in idx[:ahead])
        for j, k in enumerate(idx):
            _, frame, feats = pending.popleft().result()
            if j + ahead < len(idx):
                pending.append(pool.submit(load, idx[j + ahead]))
            if isinstance(frame, FrameError):
                bad.skip(k, str(frame))
                out.append(tracker.skip(k, float(sequence.t[k]), str(frame)))
            else:
                out.append(tracker.track(frame, feats))
            if (j + 1) % 10 == 0 or j + 1 == len(idx):
                progress(j + 1, len(idx), STATE_NAMES[out[-1].state])
    secs = time.perf_counter() - t0
    bad.report()  # "<folder> (frame k): frame k: cannot read colour image <file>; skipped N ..."
    n = len(out)
    pose_cw = np.array([r.pose_cw for r in out]).reshape(n, 4, 4)
    return VoResult(
        t=np.array([r.t for r in out], dtype=np.float64),
        pose_wc=inv_pose(pose_cw),
        state=np.array([r.state for r in out], dtype=np.int8),
        n_inliers=np.array([r.n_inliers for r in out], dtype=np.int64),
        n_matches=np.array([r.n_matches for r in out], dtype=np.int64),
        keyframe=np.array([r.keyframe for r in out], dtype=bool),
        notes={r.index: r.note for r in out if r.note},
        n_map_points=int(tracker.map.alive[: tracker.map.n].sum()),
        seconds=secs,
        segment=np.array([r.segment for r in out], dtype=np.int64),
        cov=np.array([r.cov if r.cov is not None else np.full((6, 6), np.nan) for r in out]).reshape(n, 6, 6),
        readout=tracker.readout_estimate(),
        rs_theta=(np.array([r.rs_theta if r.rs_theta is not None else np.full(3, np.nan) for r in out]).reshape(n, 3)
                  if tracker.per_frame else None),
        frame_rotation=tracker.frame_rotation_summary(),
    )
