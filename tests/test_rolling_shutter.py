"""Rolling-shutter compensation of the VO (`VoConfig.rolling_shutter_readout_s`,
`givnav vo --rolling-shutter-ms`)."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import data_path
from givnav import ConfigError
from givnav.vo import rolling_shutter
from givnav.vo.camera import TUM_FR1
from givnav.vo.tracker import VoConfig


def _project(cam, x):
    return np.column_stack([cam.fx * x[:, 0] / x[:, 2] + cam.cx, cam.fy * x[:, 1] / x[:, 2] + cam.cy])


def _rot(rvec):
    import cv2

    return cv2.Rodrigues(np.asarray(rvec, float))[0]


def test_unroll_puts_each_row_back_at_mid_frame():
    """A camera turning at 1 rad/s about a skew axis sees each point at its row's time; the
    unrolled pixel is where a global shutter at mid-frame would have put it (exact for rotation)."""
    rng = np.random.default_rng(3)
    cam = TUM_FR1
    x = np.column_stack([rng.uniform(-0.5, 0.5, 200), rng.uniform(-0.4, 0.4, 200), rng.uniform(1.0, 3.0, 200)])
    rate = np.array([0.3, -0.9, 0.3])  # rad/s, camera frame
    mid = _project(cam, x)
    dt = rolling_shutter.row_time_offset_s(mid[:, 1], cam, 0.03)
    seen = np.array([_project(cam, (_rot(rate * d) @ p)[None])[0] for p, d in zip(x, dt)])
    assert np.abs(seen - mid).max() > 5.0  # the skew is several pixels at the edges
    back = rolling_shutter.unroll(seen, dt, cam, rate)
    assert np.abs(back - mid).max() < 1e-9
    assert np.array_equal(rolling_shutter.unroll(seen, dt, cam, np.zeros(3)), seen)


def test_readout_time_is_checked():
    for bad in (-0.001, float("nan"), 0.5, "x"):
        with pytest.raises(ConfigError, match="rolling_shutter_readout_s"):
            VoConfig(rolling_shutter_readout_s=bad)


def test_fr1_rpy_with_the_readout_compensated(tmp_path):
    """TUM fr1_rpy frames 0-99 (Kinect v1, fast turns): 3.50 cm ATE as a global shutter, 1.30 cm
    with a 20 ms readout, each frame unrolled again at its own tracked rate (1.67 cm with the
    motion model's rate alone; 15 ms: 1.84). 20 ms is a trial value here, so the figure checks
    that the option does what it says, not what the camera's readout is."""
    from givnav.cli import main
    from givnav.evaluation import evaluate
    from givnav.io import read_tum

    seq_dir = data_path("vo", "tum_fr1_rpy_000_199")
    gt = read_tum(seq_dir / "groundtruth.txt")
    ates = {}
    for ms in (0, 20):
        out = tmp_path / f"rs{ms}.tum"
        assert main(["vo", str(seq_dir), "--intrinsics", str(seq_dir / "TUM1.yaml"), "--stop", "100",
                     "--rolling-shutter-ms", str(ms), "-o", str(out), "--quiet"]) == 0
        ates[ms] = evaluate(read_tum(out), gt)["ate_rmse_m"] * 100
    assert ates[0] == pytest.approx(3.50, abs=0.02), ates
    assert ates[20] < 1.5, ates

