"""RGB-D visual odometry (paper §2): ORB features, 3D-2D matching against a local map, PnP with
Gauss-Newton refinement on SE(3) in the Rust core (eq. 1-6), keyframes, relocalisation.

    from givnav.vo import open_sequence, run_vo, load_camera
    res = run_vo(open_sequence("rgbd_dataset_freiburg1_xyz"), load_camera("TUM1.yaml"))
    res.trajectory()          # camera-to-world poses of the tracked frames, local frame
"""
from givnav.vo.camera import SEVEN_SCENES, TUM_FR1, XTION, Camera, load_camera, read_orbslam_yaml
from givnav.vo.odometry import VoResult, run_vo
from givnav.vo.sequence import FrameError, FrameFolder, TumRgbd, open_sequence
from givnav.vo.tracker import STATE_NAMES, TRACK_INIT, TRACK_LOST, TRACK_OK, TRACK_RECOVERED, VoConfig

__all__ = [
    "Camera", "load_camera", "read_orbslam_yaml", "SEVEN_SCENES", "TUM_FR1", "XTION",
    "VoConfig", "VoResult", "run_vo", "open_sequence", "FrameFolder", "TumRgbd", "FrameError",
    "STATE_NAMES", "TRACK_OK", "TRACK_RECOVERED", "TRACK_LOST", "TRACK_INIT",
]
