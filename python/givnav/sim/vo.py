"""VO-level simulation: the pose stream an RGB-D odometry would give along a true trajectory.

Keyframes at irregular intervals (shorter in good light, longer and with losses in dim light),
positions in the camera's own start frame (unknown to the user: it must be aligned), and the
errors odometry accumulates: a scale error, a heading drift (random walk in yaw rate) and a
position random walk. A loss starts a new segment with a fresh start frame, as a VO system
that re-initialises would.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from givnav.rotations import dcm_to_quat, quat_to_dcm
from givnav.trajectory import Frame, Trajectory


#: the camera's axes (right, down, forward) in the body frame (forward, right, down): the
#: camera looks along the body's x axis
BODY_FROM_CAM = np.array([[0, 0, 1.0], [1.0, 0, 0], [0, 1.0, 0]])


@dataclass
class VoErrorModel:
    #: mean and jitter of the interval between keyframes [s]
    keyframe_interval_s: float = 0.5
    keyframe_jitter_s: float = 0.3
    #: chance per keyframe that tracking is lost, and how long it stays lost [s]
    loss_probability: float = 0.0
    loss_duration_s: tuple = (3.0, 8.0)
    #: scale error of the odometry (std of a per-segment constant) [-]
    scale_std: float = 0.02
    #: heading drift: random walk of the yaw rate [rad/s/sqrt(s)] and initial yaw-rate bias [rad/s]
    yaw_rate_rw: float = 2e-4
    yaw_rate_bias_std: float = 1e-3
    #: position random walk per sqrt(metre travelled) [m/sqrt(m)]
    pos_rw_m_per_sqrt_m: float = 0.02
    #: white position noise per keyframe [m]
    noise_m: float = 0.02

    @staticmethod
    def xtion_open() -> "VoErrorModel":
        return VoErrorModel()

    @staticmethod
    def xtion_dim() -> "VoErrorModel":
        """Dim light: fewer features, longer gaps between keyframes, occasional loss."""
        return VoErrorModel(keyframe_interval_s=1.5, keyframe_jitter_s=1.0, loss_probability=0.01,
                            scale_std=0.03, yaw_rate_rw=4e-4, yaw_rate_bias_std=2e-3, pos_rw_m_per_sqrt_m=0.04, noise_m=0.05)


def simulate_vo(truth_enu: Trajectory, model: VoErrorModel | None = None, seed: int = 0) -> Trajectory:
    """VO keyframe positions (local camera frame of each segment's first keyframe: x right,
    y down, z forward) along a dense ENU truth. extra: keyframe (all 1), segment. Where the
    truth carries its attitude (body-to-ENU), each keyframe's quaternion is the camera's
    orientation in that local frame (camera-to-local; the camera looks along the body's x
    axis) with the same heading error as its positions; else the start frame's, constant."""
    m = model or VoErrorModel()
    rng = np.random.default_rng(seed)
    t_all = truth_enu.t
    # keyframe times
    ts, segs = [], []
    t, seg = t_all[0], 0
    while t < t_all[-1]:
        ts.append(t)
        segs.append(seg)
        t += max(0.05, m.keyframe_interval_s + m.keyframe_jitter_s * rng.uniform(-1, 1))
        if rng.uniform() < m.loss_probability:
            t += rng.uniform(*m.loss_duration_s)
            seg += 1
    ts, segs = np.array(ts), np.array(segs)
    p_true = np.column_stack([np.interp(ts, t_all, truth_enu.pos[:, k]) for k in range(3)])
    out = np.zeros_like(p_true)
    quat = np.zeros((len(ts), 4))
    near = np.clip(np.searchsorted(t_all, ts), 0, len(t_all) - 1)
    enu_from_body = quat_to_dcm(truth_enu.quat[near]) if truth_enu.quat is not None else None
    for s in np.unique(segs):
        idx = np.flatnonzero(segs == s)
        d = np.diff(p_true[idx], axis=0)
        dist = np.linalg.norm(d, axis=1)
        dt = np.diff(ts[idx])
        scale = 1.0 + m.scale_std * rng.normal()
        yaw_rate = m.yaw_rate_bias_std * rng.normal() + np.concatenate([[0], np.cumsum(m.yaw_rate_rw * np.sqrt(dt) * rng.normal(size=dt.size))])[:-1]
        yaw = np.concatenate([[0.0], np.cumsum(yaw_rate * dt)])
        # integrate the erroneous odometry increments in ENU, then place in the camera frame
        c, sn = np.cos(yaw[1:]), np.sin(yaw[1:])
        de = scale * np.column_stack([c * d[:, 0] - sn * d[:, 1], sn * d[:, 0] + c * d[:, 1], d[:, 2]])
        de += m.pos_rw_m_per_sqrt_m * np.sqrt(np.maximum(dist, 1e-9))[:, None] * rng.normal(size=d.shape)
        p = np.vstack([np.zeros(3), np.cumsum(de, axis=0)]) + m.noise_m * rng.normal(size=(len(idx), 3))
        # the camera's start frame: an unknown heading, level, camera axes (x right, y down, z forward)
        h = rng.uniform(-np.pi, np.pi)
        r_enu_fwd = np.array([[np.cos(h), -np.sin(h), 0], [np.sin(h), np.cos(h), 0], [0, 0, 1.0]])
        cam_from_level = np.array([[0, -1.0, 0], [0, 0, -1.0], [1.0, 0, 0]])  # fwd-left-up -> right-down-fwd
        r_cam_enu = cam_from_level @ r_enu_fwd.T
        out[idx] = p @ r_cam_enu.T
        if enu_from_body is None:
            quat[idx] = dcm_to_quat(np.broadcast_to(r_cam_enu.T, (len(idx), 3, 3)))
        else:
            # the odometry's heading error turns the camera as it turns the steps
            cy, sy = np.cos(yaw), np.sin(yaw)
            rz = np.zeros((len(idx), 3, 3))
            rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = cy, -sy, sy, cy, 1.0
            quat[idx] = dcm_to_quat(r_cam_enu @ rz @ enu_from_body[idx] @ BODY_FROM_CAM)
    extra = {"keyframe": np.ones(len(ts)), "segment": segs.astype(float)}
    return Trajectory(ts, out, Frame.local("camera"), quat=quat, extra=extra, name="vo")
