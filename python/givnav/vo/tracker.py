"""RGB-D tracking in the spirit of ORB-SLAM2's Tracking thread (paper §2):

* motion-model prediction of the pose (constant velocity on SE(3));
* tracking against a local map (points of the recent keyframes), matched by projection,
  refined by Gauss-Newton PnP in Rust (eq. 1-6), then a second, tighter projection pass;
* when the motion model fails: matching against the reference keyframe and a RANSAC seed;
* when the frame is lost: relocalisation against recent keyframes;
* keyframe insertion when tracking weakens, creating new points from depth.

* after each keyframe, a windowed local bundle adjustment (`local_ba`, in Rust) refines the
  recent keyframes and their points, as ORB-SLAM2's local mapping does.

There is no loop closing: this is odometry, which the fusion filter anchors to GNSS. Poses are ``T_cw`` internally; results are reported as ``T_wc``.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from givnav.geometry import inv_pose, se3_adjoint
from givnav.vo import local_ba, pnp, rolling_shutter
from givnav.vo.camera import Camera
from givnav.vo.features import Features, OrbExtractor, match_bruteforce, match_projected
from givnav.vo.map import Keyframe, PointMap
from givnav.vo.sequence import FrameError, RgbdFrame

#: per-frame tracking states
TRACK_OK, TRACK_RECOVERED, TRACK_LOST, TRACK_INIT = 0, 1, 2, 3
STATE_NAMES = {TRACK_OK: "ok", TRACK_RECOVERED: "recovered", TRACK_LOST: "lost", TRACK_INIT: "init"}


@dataclass
class VoConfig:
    n_features: int = 1000
    #: guided-matching radius around the predicted projection [px] (doubled on a retry)
    search_radius_px: float = 15.0
    #: radius of the second projection pass, after the first refinement [px]
    refine_radius_px: float = 4.0
    max_hamming: int = 50
    ratio: float = 0.9
    #: fewer PnP inliers than this: the frame is not tracked
    min_inliers: int = 30
    #: keyframes whose points form the local map
    local_keyframes: int = 10
    #: a keyframe at least this often [frames]
    kf_max_frames: int = 30
    #: a keyframe when inliers drop below this fraction of the reference keyframe's points
    kf_tracked_ratio: float = 0.75
    #: or below this count
    kf_min_tracked: int = 100
    #: keyframes tried when relocalising
    reloc_keyframes: int = 8
    #: reject depth where the 5x5 neighbourhood spans more than this fraction of the depth
    #: (object edges; and colour/depth misregistration as in 7-Scenes)
    depth_edge_ratio: float = 0.04
    chi2_outlier: float = 5.991
    #: after this many frames lost in a row, start a new map (a new VO segment, with its own
    #: start frame); 0 never gives up on relocalising
    reinit_after_lost: int = 5
    #: windowed bundle adjustment after each keyframe insertion (monocular rows where the
    #: depth is not registered to the colour). Off by default: it is still worse than none on
    #: TUM fr1_rpy 0-199 (1.31 against 1.25 cm; better on 0-99, 50-149 and 100-199, and on
    #: average over 18 stretches x 4 settings, `benches/vo_ba_segments.py --ensemble`, but not
    #: on every one) and on 7-Scenes 0-99 (0.81 against 0.73 cm; better on 0-299, 2.00 against
    #: 2.38) (#25)
    local_ba: bool = False
    #: each map point carries the pose error of the keyframe that created it (that keyframe's
    #: PnP covariance, eq. 5-6, under the weights it was tracked with -- so a keyframe placed
    #: from uncertain points passes their uncertainty on -- as a per-axis position variance,
    #: `point_pose_variance_m2`), and tracking adds (fx / z)^2 of it to each match's pixel
    #: variance, which also widens that match's outlier gate: the points of a
    #: blurred, weakly tracked keyframe -- whose error every later frame would otherwise
    #: inherit in full -- count for less. Off by default. On TUM fr1_rpy (18 segments x 4
    #: settings, `benches/vo_ba_segments.py --ensemble`) it raises tracking's mean ATE 1.226 ->
    #: 1.272 cm and lowers its 90th percentile 1.711 -> 1.582 (with `local_ba` 1.159 -> 1.235;
    #: before the map's first keyframe was unrolled it lowered the mean, 1.366 -> 1.297: part
    #: of what it caught was that keyframe's warp); on the demo's rendered walks the aligned
    #: VO is better in 6 of 6 runs; but on 7-Scenes 0-99 it is 0.730 -> 0.738 cm, and the
    #: demo's fused result is worse in 4 of 6 (obstructed gain 29.2 -> 28.3 %) (#25)
    point_uncertainty: bool = False
    #: each ORB keypoint at the image position of the pyramid-level pixel it was found at
    #: (`OrbExtractor.true_position`): OpenCV reports a level-L keypoint as its level coordinate
    #: times 1.2^L, up to 1.5 px off at the image centre and more at the edges, a different
    #: systematic error at every level (ORB-SLAM2's extractor does the same). Where the camera
    #: model is exact (the simulator's rendered walks) that error is most of what is left: it
    #: shrinks the VO's scale by 0.1-0.3 % and makes `local_ba` worse than tracking alone on a
    #: third of the segments (`benches/vo_ba_segments.py --simulate open:3`: tracking 1.152 ->
    #: 0.791 cm, local BA 1.098 -> 0.588, BA below tracking 8 -> 9 of 12 segments, worst ratio
    #: 1.62 -> 1.08). Off by default: on the real sequences the change is inside the spread of
    #: their figures and moves them both ways (TUM fr1_rpy 18 segments x 4 settings: tracking
    #: 1.226 -> 1.225 cm, local BA 1.159 -> 1.169, 0-199 1.247 -> 1.515; 7-Scenes 0-99
    #: 0.730 -> 0.739, 0-299 2.382 -> 2.464: its depth is not registered to the colour, and read
    #: at the true position it scores worse) (#25)
    orb_pyramid_correction: bool = False
    #: keyframes refined by it (older ones that see their points are held fixed)
    ba_window: int = 10
    #: at most this many fixed keyframes
    ba_max_fixed: int = 10
    #: LM iterations of each of its two rounds (ORB-SLAM2 runs 5 + 10)
    ba_iterations: int = 5
    #: virtual stereo baseline of the RGB-D observation u_r = u - fx b / z [m]: ORB-SLAM2's
    #: RGB-D settings use Camera.bf = 40 at fx = 517 px (7.7 cm, the Kinect's projector
    #: baseline)
    ba_baseline_m: float = 0.08
    #: depth beyond this counts as a monocular observation [m] (ORB-SLAM2's ThDepth: 40 baselines)
    ba_stereo_max_depth_m: float = 3.2
    #: rolling-shutter readout time of the colour camera, top row to bottom [s]: features are
    #: carried to mid-frame by the motion model's rotation rate, then once more by the frame's
    #: own tracked rate (`vo.rolling_shutter`). 0: a global shutter (no compensation). A
    #: property of the sensor: its datasheet, a calibration, or `rolling_shutter_estimate`
    rolling_shutter_readout_s: float = 0.0
    #: estimate the readout online from the tracked frames (`rolling_shutter.readout_step`),
    #: starting at `rolling_shutter_readout_s`; never beyond the frame interval
    rolling_shutter_estimate: bool = False
    #: estimate each frame's rolling-shutter rotation from the frame itself, beside its pose
    #: (`rolling_shutter.frame_rotation`; the prior: the readout given, else one learnt from
    #: the frames, `ReadoutFit`). None (default): where the camera is not known to be global
    #: shutter, its depth is registered to the colour (an unregistered depth's misfit is what
    #: the three extra parameters would fit: 7-Scenes 0-99 0.73 -> 1.0 cm), and neither
    #: `rolling_shutter_readout_s` nor `rolling_shutter_estimate` is set
    rolling_shutter_per_frame: bool | None = None

    def __post_init__(self):
        from givnav.errors import ConfigError

        v = self.rolling_shutter_readout_s
        if not (isinstance(v, (int, float)) and np.isfinite(v) and 0.0 <= v < 0.2):
            raise ConfigError(f"vo: rolling_shutter_readout_s must be in [0, 0.2) s, got {v!r}")
        if not isinstance(self.rolling_shutter_estimate, bool):
            raise ConfigError(f"vo: rolling_shutter_estimate must be true or false, got {self.rolling_shutter_estimate!r}")
        if not isinstance(self.orb_pyramid_correction, bool):
            raise ConfigError(f"vo: orb_pyramid_correction must be true or false, got {self.orb_pyramid_correction!r}")
        if self.rolling_shutter_per_frame not in (None, True, False):
            raise ConfigError(f"vo: rolling_shutter_per_frame must be true, false or unset, got {self.rolling_shutter_per_frame!r}")
        if self.rolling_shutter_per_frame and self.rolling_shutter_estimate:
            raise ConfigError("vo: rolling_shutter_per_frame and rolling_shutter_estimate are two ways to estimate the "
                              "rolling shutter; choose one")

    @classmethod
    def from_dict(cls, d: dict) -> "VoConfig":
        from givnav.errors import ConfigError

        known = set(cls.__dataclass_fields__)
        bad = set(d) - known
        if bad:
            raise ConfigError(f"vo: unknown keys {sorted(bad)}; expected some of {sorted(known)}")
        return cls(**d)


@dataclass
class FrameResult:
    index: int
    t: float
    state: int
    pose_cw: np.ndarray
    n_matches: int = 0
    n_inliers: int = 0
    keyframe: bool = False
    note: str = ""
    #: the map (VO segment) the pose belongs to: 0, then +1 at every re-initialisation
    segment: int = 0
    #: 6x6 covariance of the camera pose in the VO world frame (left perturbation of T_wc,
    #: ordering [rho, phi]): the local map's own uncertainty plus this frame's PnP
    cov: np.ndarray | None = None
    #: (3,) this frame's rolling-shutter rotation [rad] where it was estimated
    rs_theta: np.ndarray | None = None


@dataclass
class _Track:
    pose_cw: np.ndarray
    point_ids: np.ndarray  # inlier map points
    feat_ids: np.ndarray  # their features
    n_matches: int
    #: the PnP solution's information and residual RMS (for the pose covariance)
    information: np.ndarray | None = None
    rms_px: float = 1.0
    #: the features as finally used (re-unrolled at this frame's own rotation rate)
    feats: Features | None = None
    #: where the solve's weights carried the map points' uncertainty
    #: (`VoConfig.point_uncertainty`), the information under the pixels' own weights
    pixel_information: np.ndarray | None = None


def pnp_covariance(tr: _Track, pixels_only: bool = False) -> np.ndarray | None:
    """Covariance of the left perturbation xi = [rho, phi] of a tracked T_cw from its own
    Gauss-Newton normal equations (eq. 5-6), scaled by the per-coordinate residual variance
    rms^2 / 2 (`pixels_only`: under the pixels' weights alone, where the solve's also carried
    the map points' uncertainty); None without them."""
    info = tr.pixel_information if pixels_only and tr.pixel_information is not None else tr.information
    if info is None:
        return None
    try:
        return np.linalg.inv(info) * max(tr.rms_px, 0.3) ** 2 / 2.0
    except np.linalg.LinAlgError:
        return None


def point_pose_variance_m2(c_xi: np.ndarray, points_c_m: np.ndarray) -> np.ndarray:
    """(N,) per-axis variance [m^2] a camera's pose error (covariance `c_xi` of [rho, phi], 6x6)
    gives the points it places at camera-frame positions `points_c_m` (N,3): rho's and phi's
    own variances, the rotation's growing with the depth (its lever arm), averaged over the
    three axes. Their cross-covariance is left out: with it (the full [I, -[p]x] propagation,
    which cancels the error near the points' centroid as seen from that camera) tracking on
    TUM fr1_rpy was worse, 43 segments' mean ATE 1.396 against 1.321 cm (one setting)."""
    return (np.trace(c_xi[:3, :3]) + np.trace(c_xi[3:, 3:]) * points_c_m[:, 2] ** 2) / 3.0


def pose_covariance(tr: _Track, map_cov: np.ndarray) -> np.ndarray | None:
    """World-frame covariance of a tracked camera: the map's own (the reference keyframe's
    error, carried by every point it created) plus this frame's Gauss-Newton covariance
    (eq. 5-6 normal equations, scaled by the per-coordinate residual variance rms^2 / 2).
    T_cw' = exp(xi) T_cw means
    T_wc' = T_wc exp(-xi): in the world frame the perturbation is -Ad(T_wc) xi."""
    c_xi = pnp_covariance(tr, pixels_only=True)
    if c_xi is None:
        return None
    ad = se3_adjoint(inv_pose(tr.pose_cw))
    c = map_cov + ad @ c_xi @ ad.T
    return 0.5 * (c + c.T)


class Tracker:
    def __init__(self, camera: Camera, config: VoConfig | None = None):
        self.camera = camera
        self.cfg = config or VoConfig()
        self.extract = OrbExtractor(camera, self.cfg.n_features, pyramid_correction=self.cfg.orb_pyramid_correction)
        self.map = PointMap()
        self.keyframes: list[Keyframe] = []
        self.last_pose: np.ndarray | None = None
        self.velocity: np.ndarray | None = None
        #: the time the motion model `velocity` spans [s], and the last tracked frame's time
        self.velocity_dt_s = 0.0
        self.last_t: float | None = None
        #: the frame being tracked, its time [s] and its features before any unrolling
        self._frame_t: float | None = None
        self._raw_feats: Features | None = None
        #: the readout in use [s], and the information-weighted sums of its per-frame estimates
        self.readout_s = self.cfg.rolling_shutter_readout_s
        self._readout_info = 0.0
        self._readout_sum = 0.0
        pf = self.cfg.rolling_shutter_per_frame
        if pf is None:
            pf = (camera.depth_registered and not camera.global_shutter and self.readout_s == 0.0
                  and not self.cfg.rolling_shutter_estimate)
        #: each frame's rolling-shutter rotation estimated (`rolling_shutter.frame_rotation`)
        self.per_frame = bool(pf)
        #: the last frame's rolling-shutter rotation [rad] and the rate it went with [rad/s],
        #: the readout learnt from the frames so far, and the sum of |theta|^2 over the frames
        self._theta = np.zeros(3)
        self._theta_rate: np.ndarray | None = None
        self._readout_fit = rolling_shutter.ReadoutFit()
        self._theta_ss = 0.0
        self._theta_n = 0
        self._frame_theta: np.ndarray | None = None
        self.last_state = TRACK_LOST
        #: the map's first keyframe is still as exposed (no rotation rate yet to unroll it by)
        self._first_kf_exposed = False
        self.frames_since_kf = 0
        #: inliers of the first frame tracked after the newest keyframe: what "tracking well" means now
        self.ref_tracked: int | None = None
        self.edge_kernel = np.ones((5, 5), np.uint8)
        self.segment = 0
        self.lost_run = 0
        #: covariance of the current map (of the newest keyframe's pose), world frame
        self.map_cov = np.zeros((6, 6))
        #: (chained PnP covariance, BA marginal covariance) of each adjusted keyframe
        self.ba_stats: list = []

    # -- public ------------------------------------------------------------------------------
    def track(self, frame: RgbdFrame, feats: Features | None = None) -> FrameResult:
        """Tracks one frame; `feats` are its ORB features when already extracted."""
        res = self._track(frame, feats)
        self.lost_run = self.lost_run + 1 if res.state == TRACK_LOST else 0
        if self.cfg.reinit_after_lost and self.lost_run >= self.cfg.reinit_after_lost and self.keyframes:
            # relocalisation keeps failing (the camera has moved on): a fresh map and segment
            self.keyframes.clear()
            self.map = PointMap()
            self.last_pose, self.velocity, self.ref_tracked = None, None, None
            self.segment += 1
            self.lost_run = 0
            self.map_cov = np.zeros((6, 6))
        res.segment = self.segment
        return res

    def _track(self, frame: RgbdFrame, feats: Features | None = None) -> FrameResult:
        if feats is None:
            feats = self.extract(frame.gray)
        self._frame_t, self._raw_feats = frame.t, feats
        self._frame_theta = None
        feats = self._unroll(feats)
        if not self.keyframes:
            return self._initialize(frame, feats)
        pred = self.last_pose if self.velocity is None else self.velocity @ self.last_pose
        state = TRACK_OK
        tr = None
        if self.last_state in (TRACK_OK, TRACK_RECOVERED, TRACK_INIT):
            tr = self._track_local_map(feats, pred, self.cfg.search_radius_px)
            if tr is None:
                tr = self._track_local_map(feats, pred, 2 * self.cfg.search_radius_px)
        if tr is None:
            tr = self._relocalise(feats)
            state = TRACK_RECOVERED if self.last_state == TRACK_LOST else TRACK_OK
        if tr is None:
            self.last_state = TRACK_LOST
            self.velocity = None
            return FrameResult(frame.index, frame.t, TRACK_LOST, pred, note="tracking and relocalisation failed")
        feats = tr.feats if tr.feats is not None else feats
        if self.last_state != TRACK_LOST and self.last_pose is not None and self.last_t is not None:
            self.velocity = tr.pose_cw @ inv_pose(self.last_pose)
            self.velocity_dt_s = frame.t - self.last_t
        else:
            self.velocity = None
        if self._first_kf_exposed and self.velocity is not None:
            self._unroll_first_keyframe()
        self.last_pose = tr.pose_cw
        self.last_t = frame.t
        self.last_state = state
        self.frames_since_kf += 1
        res = FrameResult(frame.index, frame.t, state, tr.pose_cw, tr.n_matches, len(tr.point_ids),
                          cov=pose_covariance(tr, self.map_cov), rs_theta=self._frame_theta)
        if self._need_keyframe(len(tr.point_ids)):
            try:
                self._insert_keyframe(frame, feats, tr)
                res.keyframe = True
                self.keyframes[-1].cov = res.cov
                if self.cfg.local_ba:
                    self._local_ba(res)
                if res.cov is not None:
                    # the new points carry this keyframe's error: the map's from now on
                    self.map_cov = res.cov
            except FrameError as e:
                res.note = str(e)
        return res

    def _local_ba(self, res: FrameResult) -> None:
        win = local_ba.build_window(self.keyframes, self.map, self.cfg.ba_window, self.cfg.ba_max_fixed)
        if win is None:
            return
        out = local_ba.solve(win, self.camera.k, self.camera.fx * self.cfg.ba_baseline_m, self.cfg.ba_iterations)
        local_ba.apply(win, out, self.map)
        newest = self.keyframes[-1]
        anchors = [kf.cov for kf, fx in zip(win.keyframes, win.fixed) if fx and kf.cov is not None]
        cov = local_ba.world_covariance(out, newest.pose_cw, anchors[-1] if anchors else None)
        self.ba_stats.append((res.cov, cov))
        if cov is not None:
            newest.cov = res.cov = cov
        # the current frame is the keyframe: track on from its refined pose
        if self.velocity is not None and self.last_pose is not None:
            self.velocity = newest.pose_cw @ inv_pose(self.last_pose) @ self.velocity
        self.last_pose = res.pose_cw = newest.pose_cw.copy()

    def _unroll_first_keyframe(self) -> None:
        """The map's first keyframe unrolled once the first tracked frame gives a rotation rate.
        It was taken as exposed -- there was no rate yet -- so under a turn every point it
        placed lay on a ray up to half the frame's rolling-shutter rotation off (TUM fr1_rpy:
        15-20 mrad at the top and bottom rows in its turns), a warp the map kept and bundle
        adjustment held fixed as the gauge. Its rotation is what the rate says: the prior's mean
        (`rolling_shutter.frame_rotation_prior`) when estimating per frame, readout x rate with a
        given readout; each point keeps its depth on its unrolled ray."""
        self._first_kf_exposed = False
        if len(self.keyframes) != 1 or self.keyframes[0].obs_row_v is None:
            return
        if not (self.per_frame or self.readout_s > 0.0):
            return
        learnt = self._readout_fit.estimate(self.velocity_dt_s) if self.per_frame else None
        theta, _ = rolling_shutter.frame_rotation_prior(self._rate(self.velocity, self.velocity_dt_s), 0.0,
                                                        self.velocity_dt_s, self.readout_s, learnt)
        kf = self.keyframes[0]
        uv = rolling_shutter.turned_back(kf.obs_uv, kf.obs_row_v, self.camera, theta)
        z = self.map.pos[kf.point_ids] @ kf.pose_cw[2, :3] + kf.pose_cw[2, 3]
        twc = inv_pose(kf.pose_cw)
        self.map.pos[kf.point_ids] = self.camera.backproject(uv, z) @ twc[:3, :3].T + twc[:3, 3]
        # u_r keeps the depth's disparity bf / z
        kf.obs_ur = uv[:, 0] - (kf.obs_uv[:, 0] - kf.obs_ur)
        kf.obs_uv = uv

    def skip(self, index: int, t: float, reason: str) -> FrameResult:
        """Records an unusable frame (unreadable, bad depth): the motion model is dropped."""
        self.velocity = None
        pose = self.last_pose if self.last_pose is not None else np.eye(4)
        self.lost_run += 1
        return FrameResult(index, t, TRACK_LOST, pose, note=reason, segment=self.segment)

    # -- steps -------------------------------------------------------------------------------
    def _initialize(self, frame: RgbdFrame, feats: Features) -> FrameResult:
        pose = np.eye(4)
        tr = _Track(pose, np.zeros(0, int), np.zeros(0, int), 0)
        try:
            n = self._insert_keyframe(frame, feats, tr)
        except FrameError as e:
            return FrameResult(frame.index, frame.t, TRACK_LOST, pose, note=str(e))
        if n < self.cfg.min_inliers * 3:
            self.keyframes.clear()
            self.map = PointMap()
            return FrameResult(frame.index, frame.t, TRACK_LOST, pose, note=f"initialisation: only {n} features with valid depth")
        self.last_pose = pose
        self.last_t = frame.t
        self.last_state = TRACK_INIT
        self._first_kf_exposed = True
        self.map_cov = np.zeros((6, 6))  # the first camera defines the VO frame
        return FrameResult(frame.index, frame.t, TRACK_INIT, pose, keyframe=True, n_inliers=n, cov=np.zeros((6, 6)))

    def _unroll(self, feats: Features) -> Features:
        """The features as a global shutter would have seen them at mid-frame
        (`rolling_shutter_readout_s`), by the motion model's rotation rate; estimating each
        frame's rotation, by the last frame's."""
        if self.per_frame:
            return feats if self.velocity is None else self._turned_back(feats, self._theta)
        if self.readout_s <= 0.0 or self.velocity is None or not self.velocity_dt_s > 0.0:
            return feats
        return self._unrolled(feats, self.velocity, self.velocity_dt_s)

    def _octave_weights(self, octave: np.ndarray) -> np.ndarray:
        """Inverse pixel variances (1/sigma^2) of features detected at pyramid levels `octave`."""
        return self.extract.inv_sigma2[np.minimum(octave, len(self.extract.inv_sigma2) - 1)]

    @staticmethod
    def _rate(motion: np.ndarray, dt_s: float) -> np.ndarray:
        """Rotation rate [rad/s] (rotation vector per second, camera frame) of a T_cw change over `dt_s`."""
        rvec, _ = cv2.Rodrigues(motion[:3, :3])
        return rvec.ravel() / dt_s

    def _unrolled(self, feats: Features, motion: np.ndarray, dt_s: float) -> Features:
        """`feats` carried to mid-frame by the rotation rate of `motion` (T_cw change over `dt_s`)."""
        dt = rolling_shutter.row_time_offset_s(feats.kp_uv[:, 1], self.camera, self.readout_s)
        return replace(feats, uv=rolling_shutter.unroll(feats.uv, dt, self.camera, self._rate(motion, dt_s)))

    def _own_motion(self, pose_cw: np.ndarray):
        """(T_cw change, its time span [s]) from the last tracked pose to `pose_cw`, or None."""
        if self._raw_feats is None or self.last_pose is None or self.last_t is None or self.last_state == TRACK_LOST:
            return None
        dt_s = self._frame_t - self.last_t
        return (pose_cw @ inv_pose(self.last_pose), dt_s) if dt_s > 0.0 else None

    def _reunroll(self, pose_cw: np.ndarray) -> Features | None:
        """The frame's features unrolled at its own rotation rate (last pose -> `pose_cw`), or
        None when there is nothing to correct: the motion model's rate is a frame older, and
        under a fast turn its error in the unrolling feeds back into the next pose."""
        motion = self._own_motion(pose_cw) if self.readout_s > 0.0 else None
        return None if motion is None else self._unrolled(self._raw_feats, *motion)

    def _per_frame_unrolled(self, sol, point_ids: np.ndarray, feat_ids: np.ndarray) -> Features | None:
        """The frame's features unrolled by its own rolling-shutter rotation, estimated from
        its inliers beside the pose, or None when there is no rate to put a prior on it."""
        motion = self._own_motion(sol.pose_cw)
        if motion is None:
            return None
        rate = self._rate(*motion)
        change = 0.0 if self._theta_rate is None else float(np.linalg.norm(rate - self._theta_rate))
        learnt = self._readout_fit.estimate(motion[1])
        prior, sigma = rolling_shutter.frame_rotation_prior(rate, change, motion[1], self.readout_s, learnt)
        raw = self._raw_feats
        w = self._octave_weights(raw.octave[feat_ids])
        found = rolling_shutter.frame_rotation(self.map.pos[point_ids], raw.uv[feat_ids], raw.kp_uv[feat_ids, 1], w,
                                               sol.pose_cw, self.camera, prior, sigma)
        if found is None:
            return None
        self._theta, self._theta_rate = found[0], rate
        self._frame_theta = found[0].copy()
        if found[2] is not None:
            self._readout_fit.add(rate, found[2])
        self._theta_ss += float(found[0] @ found[0])
        self._theta_n += 1
        return self._turned_back(raw, self._theta)

    def _turned_back(self, feats: Features, theta_rad: np.ndarray) -> Features:
        """`feats` carried to mid-frame by a rolling-shutter rotation `theta_rad` (top to bottom row)."""
        return replace(feats, uv=rolling_shutter.turned_back(feats.uv, feats.kp_uv[:, 1], self.camera, theta_rad))

    def frame_rotation_summary(self) -> tuple | None:
        """(readout learnt from the frames [s], its 1-sigma [s], the rotations' RMS [rad]) over
        the run, or None when not estimating per frame or before enough frames."""
        learnt = self._readout_fit.estimate(0.2) if self.per_frame else None
        if learnt is None:
            return None
        return learnt[0], learnt[1], float(np.sqrt(self._theta_ss / max(self._theta_n, 1)))

    def _update_readout(self, sol, point_ids: np.ndarray, feat_ids: np.ndarray) -> None:
        """Adds this frame's readout estimate to the running one (information-weighted mean)."""
        motion = self._own_motion(sol.pose_cw)
        if motion is None:
            return
        raw = self._raw_feats
        w = self._octave_weights(raw.octave[feat_ids])
        step = rolling_shutter.readout_step(self.map.pos[point_ids], raw.uv[feat_ids], raw.kp_uv[feat_ids, 1], w, sol.pose_cw,
                                            self._rate(*motion), self.camera, self.readout_s)
        if step is None:
            return
        self._readout_info += step[1]
        self._readout_sum += step[1] * step[0]
        # a sensor cannot take longer to read out than the frame interval (nor VoConfig allow 0.2 s)
        self.readout_s = float(np.clip(self._readout_sum / self._readout_info, 0.0, min(motion[1], 0.199)))

    def readout_estimate(self) -> tuple | None:
        """(readout [s], its 1-sigma [s]) estimated so far, or None when not estimating."""
        if not self.cfg.rolling_shutter_estimate or self._readout_info <= 0.0:
            return None
        return self.readout_s, float(1.0 / np.sqrt(self._readout_info))

    def _local_ids(self) -> np.ndarray:
        ids = np.unique(np.concatenate([kf.point_ids for kf in self.keyframes[-self.cfg.local_keyframes:]]))
        return ids[self.map.alive[ids]]

    def _project(self, pose_cw: np.ndarray, ids: np.ndarray):
        p = self.map.pos[ids]
        pc = p @ pose_cw[:3, :3].T + pose_cw[:3, 3]
        z = pc[:, 2]
        front = z > 0.1
        zs = np.where(front, z, 1.0)
        uv = self.camera.project(np.column_stack([pc[:, :2], zs]))
        inside = front & (uv[:, 0] >= 0) & (uv[:, 0] < self.camera.width) & (uv[:, 1] >= 0) & (uv[:, 1] < self.camera.height)
        return ids[inside], uv[inside]

    def _refine(self, pose_cw, point_ids, feats: Features, feat_ids):
        w = self._octave_weights(feats.octave[feat_ids])
        if self.cfg.point_uncertainty:
            z = self.map.pos[point_ids] @ pose_cw[2, :3] + pose_cw[2, 3]
            w = 1.0 / (1.0 / w + self.map.sigma2_m2[point_ids] * (self.camera.fx / np.maximum(z, 0.1)) ** 2)
        sol = pnp.refine(self.map.pos[point_ids], feats.uv[feat_ids], self.camera.k, pose_cw, weights=w,
                         chi2_outlier=self.cfg.chi2_outlier, min_inliers=self.cfg.min_inliers)
        if not sol.ok or sol.n_inliers < self.cfg.min_inliers:
            return None
        return sol

    def _track_local_map(self, feats: Features, pred: np.ndarray, radius: float):
        ids = self._local_ids()
        vis, uv = self._project(pred, ids)
        mi, fi, _ = match_projected(uv, self.map.desc[vis], feats, radius, self.cfg.max_hamming, self.cfg.ratio)
        if len(mi) < self.cfg.min_inliers:
            return None
        sol = self._refine(pred, vis[mi], feats, fi)
        if sol is None:
            return None
        return self._second_pass(feats, sol.pose_cw, ids)

    def _second_pass(self, feats: Features, pose_cw: np.ndarray, ids: np.ndarray):
        found = self._match_and_refine(feats, pose_cw, ids)
        if found is None:
            return None
        sol, vis, mi, fi = found
        if self.per_frame:
            again = self._per_frame_unrolled(sol, vis[mi][sol.inliers], fi[sol.inliers])
        else:
            again = self._reunroll(sol.pose_cw)
        if again is not None:
            redo = self._match_and_refine(again, sol.pose_cw, ids)
            if redo is not None:
                feats, (sol, vis, mi, fi) = again, redo
        if self.cfg.rolling_shutter_estimate:
            self._update_readout(sol, vis[mi][sol.inliers], fi[sol.inliers])
        # visibility statistics for culling (ORB-SLAM2's IncreaseVisible / IncreaseFound)
        self.map.visible[vis] += 1
        inl = sol.inliers
        self.map.found[vis[mi][inl]] += 1
        pixel_info = None
        if self.cfg.point_uncertainty and sol.information is not None:
            # the map's share of the error is in map_cov already: the frame's own is the pixels'
            pixel_info = pnp.information(self.map.pos[vis[mi][inl]], self.camera.k, sol.pose_cw,
                                         self._octave_weights(feats.octave[fi[inl]]))
        return _Track(sol.pose_cw, vis[mi][inl], fi[inl], len(mi), sol.information, sol.rms_px, feats, pixel_info)

    def _match_and_refine(self, feats: Features, pose_cw: np.ndarray, ids: np.ndarray):
        vis, uv = self._project(pose_cw, ids)
        mi, fi, _ = match_projected(uv, self.map.desc[vis], feats, self.cfg.refine_radius_px, self.cfg.max_hamming, self.cfg.ratio)
        if len(mi) < self.cfg.min_inliers:
            return None
        sol = self._refine(pose_cw, vis[mi], feats, fi)
        if sol is None:
            return None
        return sol, vis, mi, fi

    def _relocalise(self, feats: Features):
        for kf in reversed(self.keyframes[-self.cfg.reloc_keyframes:]):
            alive = self.map.alive[kf.desc_point_ids]
            if alive.sum() < self.cfg.min_inliers:
                continue
            kdesc, kids = kf.desc[alive], kf.desc_point_ids[alive]
            ia, ib = match_bruteforce(feats.desc, kdesc)
            if len(ia) < self.cfg.min_inliers // 2:
                continue
            seed, mask = pnp.ransac_seed(self.map.pos[kids[ib]], feats.uv[ia], self.camera.k)
            if seed is None or mask.sum() < 10:
                continue
            sol = self._refine(seed, kids[ib], feats, ia)
            if sol is None:
                continue
            tr = self._second_pass(feats, sol.pose_cw, self._local_ids())
            if tr is not None:
                return tr
        return None

    def _need_keyframe(self, n_inliers: int) -> bool:
        if self.ref_tracked is None:
            self.ref_tracked = n_inliers
            return False
        return (
            self.frames_since_kf >= self.cfg.kf_max_frames
            or n_inliers < self.cfg.kf_tracked_ratio * self.ref_tracked
            or n_inliers < self.cfg.kf_min_tracked
        )

    def _depth_at(self, frame: RgbdFrame, feats: Features) -> np.ndarray:
        """Depth [m] at each feature, NaN where invalid, out of range or on a depth edge."""
        d = frame.depth_raw
        hi = cv2.dilate(d, self.edge_kernel)
        lo = cv2.erode(d, self.edge_kernel)
        h, w = d.shape
        u = np.clip(np.rint(feats.kp_uv[:, 0]).astype(int), 0, w - 1)
        v = np.clip(np.rint(feats.kp_uv[:, 1]).astype(int), 0, h - 1)
        f = self.camera.depth_factor
        z = d[v, u] / f
        span = (hi[v, u].astype(np.float64) - lo[v, u]) / f
        ok = (lo[v, u] > 0) & (z >= self.camera.depth_min_m) & (z <= self.camera.depth_max_m) & (span <= self.cfg.depth_edge_ratio * z)
        valid = d[d > 0]
        if valid.size > 1000:
            med = float(np.median(valid[:: max(1, valid.size // 5000)])) / f
            if not 0.05 <= med <= 50.0:
                raise FrameError(f"frame {frame.index}: median depth {med:.3g} m with DepthMapFactor {f:g}: wrong depth scale?")
        return np.where(ok, z, np.nan)

    def _insert_keyframe(self, frame: RgbdFrame, feats: Features, tr: _Track) -> int:
        z = self._depth_at(frame, feats)
        matched = np.zeros(len(feats), bool)
        matched[tr.feat_ids] = True
        new = np.flatnonzero(~matched & np.isfinite(z))
        pc = self.camera.backproject(feats.uv[new], z[new])
        twc = inv_pose(tr.pose_cw)
        pw = pc @ twc[:3, :3].T + twc[:3, 3]
        kf_id = len(self.keyframes)
        new_ids = self.map.add(pw, feats.desc[new], kf_id)
        c_xi = pnp_covariance(tr) if self.cfg.point_uncertainty else None
        if c_xi is not None:
            self.map.sigma2_m2[new_ids] = point_pose_variance_m2(c_xi, pc)
        ids = np.concatenate([tr.point_ids, new_ids])
        fids = np.concatenate([tr.feat_ids, new])
        uv = feats.uv[fids]
        zf = z[fids]
        bf = self.camera.fx * self.cfg.ba_baseline_m
        # a depth not registered to the colour image belongs to another ray than the feature's:
        # it places the new point (as the tracker must) but is no measurement of it for BA
        stereo = np.isfinite(zf) & (zf <= self.cfg.ba_stereo_max_depth_m) & self.camera.depth_registered
        ur = np.where(stereo, uv[:, 0] - bf / np.where(stereo, zf, 1.0), np.nan)
        w = self._octave_weights(feats.octave[fids])
        sigma_d = float("nan")
        if self.cfg.local_ba and self.camera.depth_registered:
            pc_z = (self.map.pos[tr.point_ids] @ tr.pose_cw[2, :3]) + tr.pose_cw[2, 3]
            sigma_d = local_ba.disparity_sigma_px(z[tr.feat_ids], pc_z, bf)
        self.keyframes.append(Keyframe(kf_id, frame.index, frame.t, tr.pose_cw.copy(), ids, feats.desc[fids], ids,
                                       obs_uv=uv, obs_ur=ur, obs_w=w, obs_row_v=feats.kp_uv[fids, 1].copy(),
                                       disparity_sigma_px=sigma_d))
        self.frames_since_kf = 0
        self.ref_tracked = None
        self.map.cull(kf_id)
        return len(ids)
