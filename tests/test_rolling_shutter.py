"""Rolling-shutter compensation of the VO: each frame's rolling-shutter rotation estimated
beside its pose (the default, `VoConfig.rolling_shutter_per_frame`), a given readout
(`rolling_shutter_readout_s`, `givnav vo --rolling-shutter-ms MS`) and the online readout
estimate (`rolling_shutter_estimate`, `--rolling-shutter-ms auto`)."""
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
    with pytest.raises(ConfigError, match="rolling_shutter_estimate must be true or false"):
        VoConfig(rolling_shutter_estimate="yes")
    with pytest.raises(ConfigError, match="rolling_shutter_per_frame must be true, false or unset"):
        VoConfig(rolling_shutter_per_frame="yes")
    with pytest.raises(ConfigError, match="choose one"):
        VoConfig(rolling_shutter_per_frame=True, rolling_shutter_estimate=True)


def test_per_frame_estimate_is_on_where_the_camera_allows_it(tmp_path):
    """On by default for a registered RGB-D camera that may roll (TUM's Kinect); off for 7-Scenes
    (depth not registered to the colour), for rendered frames (global shutter, also through the
    camera.yaml `givnav simulate` writes) and wherever a readout or its estimate is asked for."""
    from givnav.sim.render import XTION_QVGA
    from givnav.vo.camera import SEVEN_SCENES, read_orbslam_yaml
    from givnav.vo.tracker import Tracker

    assert Tracker(TUM_FR1).per_frame
    assert not Tracker(SEVEN_SCENES).per_frame and not Tracker(XTION_QVGA).per_frame
    assert not Tracker(TUM_FR1, VoConfig(rolling_shutter_readout_s=0.02)).per_frame
    assert not Tracker(TUM_FR1, VoConfig(rolling_shutter_estimate=True)).per_frame
    assert not Tracker(TUM_FR1, VoConfig(rolling_shutter_per_frame=False)).per_frame
    assert Tracker(SEVEN_SCENES, VoConfig(rolling_shutter_per_frame=True)).per_frame
    from givnav.sim.render import RenderedSequence

    RenderedSequence.write_camera(type("S", (), {"camera": XTION_QVGA})(), tmp_path)
    assert read_orbslam_yaml(tmp_path / "camera.yaml").global_shutter
    bad = tmp_path / "bad.yaml"
    bad.write_text("Camera.fx: 500\nCamera.fy: 500\nCamera.cx: 320\nCamera.cy: 240\nCamera.globalShutter: 2\n")
    with pytest.raises(Exception, match="Camera.globalShutter must be 0 or 1, got 2"):
        read_orbslam_yaml(bad)


def test_frame_rotation_prior():
    """A known readout: theta = readout x rate. Unknown: anywhere in one frame interval (mean T/2,
    sigma T/sqrt(12) per rad/s). Either way half the rate's last change, and a quarter-pixel floor."""
    rate = np.array([0.0, 1.2, 0.0])
    m, s = rolling_shutter.frame_rotation_prior(rate, 0.0, 0.033, readout_s=0.02)
    assert np.allclose(m, 0.02 * rate) and s == pytest.approx(rolling_shutter.FRAME_ROTATION_FLOOR_RAD)
    m, s = rolling_shutter.frame_rotation_prior(rate, 0.4, 0.033)
    assert np.allclose(m, 0.0165 * rate)
    assert s == pytest.approx(np.sqrt((0.033 / np.sqrt(12) * 1.2) ** 2 + (0.033 * 0.2) ** 2 + 5e-4**2))
    assert rolling_shutter.frame_rotation_prior(np.zeros(3), 0.0, 0.033)[1] == pytest.approx(5e-4)
    m, s = rolling_shutter.frame_rotation_prior(rate, 0.4, 0.033, learnt=(0.022, 0.001))
    assert np.allclose(m, 0.022 * rate) and s == pytest.approx(np.sqrt(0.0012**2 + 0.0044**2 + 5e-4**2))


def test_readout_fit_learns_a_rolling_shutter_and_a_global_one():
    """Frames whose rotations are readout x rate plus a static offset and noise: the slope
    comes out at the readout (20 ms) with the offset ignored; rotations unrelated to the rate
    (a global shutter) give a readout near 0; too few frames give none; a negative slope is 0."""
    rng = np.random.default_rng(7)
    rates = rng.normal(0.0, 1.0, (200, 3))
    fit, flat = rolling_shutter.ReadoutFit(), rolling_shutter.ReadoutFit()
    for w in rates:
        fit.add(w, 0.020 * w + np.array([-0.007, 0.003, 0.0]) + rng.normal(0.0, 0.005, 3))
        flat.add(w, np.array([-0.007, 0.003, 0.0]) + rng.normal(0.0, 0.005, 3))
    r, s = fit.estimate(0.033)
    assert r == pytest.approx(0.020, abs=3 * s) and s < 0.0005
    r0, s0 = flat.estimate(0.033)
    assert r0 < 3 * s0
    few = rolling_shutter.ReadoutFit()
    for w in rates[:rolling_shutter.READOUT_FIT_MIN_FRAMES - 1]:
        few.add(w, 0.02 * w)
    assert few.estimate(0.033) is None
    neg = rolling_shutter.ReadoutFit()
    for w in rates:
        neg.add(w, -0.01 * w)
    assert neg.estimate(0.033)[0] == 0.0


def _turning_scene():
    """300 points seen row by row with a 20 ms readout by a camera turning at [0.4, -0.8, 0.3]
    rad/s: (camera, world points, true T_cw, rate, pixels as exposed, their rows, the pose
    nudged 1 mm / 0.05 deg off)."""
    rng = np.random.default_rng(5)
    cam = TUM_FR1
    n = 300
    pc = np.column_stack([rng.uniform(-1.0, 1.0, n), rng.uniform(-0.7, 0.7, n), rng.uniform(1.0, 4.0, n)])
    pose = np.eye(4)
    pose[:3, :3] = _rot([0.1, -0.2, 0.05])
    pose[:3, 3] = [0.2, -0.1, 0.3]
    pw = (pc - pose[:3, 3]) @ pose[:3, :3]  # world points whose camera coordinates are pc
    rate = np.array([0.4, -0.8, 0.3])
    v = _project(cam, pc)[:, 1].copy()
    for _ in range(5):  # the row a point is exposed in depends on where the turn puts it
        dt = rolling_shutter.row_time_offset_s(v, cam, 0.02)
        seen = np.array([_project(cam, (_rot(rate * d) @ p)[None])[0] for p, d in zip(pc, dt)])
        v = seen[:, 1]
    nudged = np.eye(4)
    nudged[:3, :3] = _rot([0.0, 0.0009, 0.0])
    nudged[:3, 3] = [0.001, 0.0, 0.0]
    return cam, pw, pose, rate, seen, v, nudged @ pose


def test_readout_step_recovers_the_readout_of_a_turning_camera():
    """Points exposed row by row with a 20 ms readout by a camera turning at 1 rad/s, the pose
    known to 1 mm / 0.05 deg: the readout as a seventh PnP parameter, started at 0, reaches
    20 ms in three Gauss-Newton steps with the pose marginalised out."""
    cam, pw, pose, rate, seen, v, nudged = _turning_scene()
    w = np.ones(len(pw))
    ro, pose_est = 0.0, nudged
    for _ in range(3):
        ro, info = rolling_shutter.readout_step(pw, seen, v, w, pose_est, rate, cam, ro)
    assert ro == pytest.approx(0.02, abs=2e-4) and info > 0
    # too few points or points behind the camera: no step
    assert rolling_shutter.readout_step(pw[:5], seen[:5], v[:5], w[:5], pose, rate, cam, 0.0) is None


def test_frame_rotation_recovers_a_turning_cameras_shear():
    """The points of the readout test (20 ms at [0.4, -0.8, 0.3] rad/s), pose 1 mm / 0.05 deg
    off: the frame's rolling-shutter rotation as three PnP parameters beside the pose, from a
    zero prior 50 mrad wide, comes out at readout x rate to 0.1 mrad; a prior 1 urad wide
    keeps it at the prior; too few points give None."""
    cam, pw, pose, rate, seen, v, nudged = _turning_scene()
    n = len(pw)
    theta, pose_est, alone = rolling_shutter.frame_rotation(pw, seen, v, np.ones(n), nudged, cam, np.zeros(3), 0.05)
    assert np.abs(theta - 0.02 * rate).max() < 1e-4, theta
    assert np.abs(pose_est[:3, 3] - pose[:3, 3]).max() < 1e-4
    held, _, alone = rolling_shutter.frame_rotation(pw, seen, v, np.ones(n), nudged, cam, np.zeros(3), 1e-6)
    assert np.abs(held).max() < 1e-5
    # with the prior taken out again, the frame alone still says readout x rate
    assert np.abs(alone - 0.02 * rate).max() < 2e-4, alone
    assert rolling_shutter.frame_rotation(pw[:5], seen[:5], v[:5], np.ones(5), pose, cam, np.zeros(3), 0.05) is None
    # the Rust solver refuses what it cannot use, with an error and not a crash
    from givnav import DataError, _core

    frac = rolling_shutter.row_fraction(v, cam)
    with pytest.raises(DataError, match="row fractions"):
        _core.rs_frame_rotation(pw, seen, frac[:10], np.ones(n), cam.k, pose, [0.0, 0.0, 0.0], 0.05)
    with pytest.raises(DataError, match="sigma > 0"):
        _core.rs_frame_rotation(pw, seen, frac, np.ones(n), cam.k, pose, [0.0, 0.0, 0.0], 0.0)
    with pytest.raises(DataError, match="finite"):
        _core.rs_frame_rotation(pw, seen, frac, np.full(n, np.nan), cam.k, pose, [0.0, 0.0, 0.0], 0.05)


def test_fr1_rpy_by_default_estimates_each_frames_rolling_shutter(tmp_path, capsys):
    """The default on fr1_rpy 0-199 (issue #25's target: <= 2.3 cm, below ORB-SLAM3's best 2.37
    cm; global shutter 4.16 cm): each frame's rolling-shutter rotation estimated beside its pose,
    under a readout learnt from the frames; no readout given and no truth read. Measured 1.247
    cm, readout 24.1 +- 0.5 ms (the ATE of a given readout is lowest at 20-25 ms); the
    rotations are written per frame to the frames CSV. Before the map's first keyframe was
    unrolled too (`Tracker._unroll_first_keyframe`) 1.527 cm and 22.1 ms; the segments 0-99,
    50-149, 100-199 1.455, 1.496, 1.103 cm, now 1.132, 1.520, 2.052 (100-199 is a draw: 1.25-2.05
    cm under the four settings of `benches/vo_ba_segments.py --ensemble`, before 1.10-1.76)."""
    import re

    from givnav.cli import main
    from givnav.evaluation import evaluate
    from givnav.io import read_tum

    seq_dir = data_path("vo", "tum_fr1_rpy_000_199")
    out = tmp_path / "pf.tum"
    assert main(["vo", str(seq_dir), "--intrinsics", str(seq_dir / "TUM1.yaml"), "-o", str(out), "--quiet"]) == 0
    m = re.search(r"rolling shutter estimated per frame: readout ([0-9.]+) \+- ([0-9.]+) ms learnt from the frames, "
                  r"rotation RMS ([0-9.]+) mrad", capsys.readouterr().err)
    assert m and float(m.group(1)) == pytest.approx(24.1, abs=0.2) and float(m.group(2)) < 1.0, m
    assert 20.0 <= float(m.group(3)) <= 35.0, m
    gt = read_tum(seq_dir / "groundtruth.txt")
    ate = evaluate(read_tum(out), gt)["ate_rmse_m"] * 100
    assert ate == pytest.approx(1.25, abs=0.02), ate  # the README's figure
    rows = (tmp_path / "pf.tum.frames.csv").read_text().splitlines()
    assert rows[0].endswith(",rs_theta_x_mrad,rs_theta_y_mrad,rs_theta_z_mrad")
    assert sum(1 for r in rows[1:] if r.split(",")[-1] != "") >= 195
    off = tmp_path / "off.tum"
    assert main(["vo", str(seq_dir), "--intrinsics", str(seq_dir / "TUM1.yaml"), "--rolling-shutter-ms", "off",
                 "-o", str(off), "--quiet"]) == 0
    assert "rolling shutter" not in capsys.readouterr().err
    assert evaluate(read_tum(off), gt)["ate_rmse_m"] * 100 == pytest.approx(4.16, abs=0.02)
    # the README's segments (each tracked on its own, the readout learnt afresh)
    for (a, b), want in {(0, 100): 1.13, (50, 150): 1.52, (100, 200): 2.05}.items():
        seg = tmp_path / f"seg{a}.tum"
        assert main(["vo", str(seq_dir), "--intrinsics", str(seq_dir / "TUM1.yaml"), "--start", str(a), "--stop", str(b),
                     "-o", str(seg), "--quiet"]) == 0
        assert evaluate(read_tum(seg), gt)["ate_rmse_m"] * 100 == pytest.approx(want, abs=0.02), (a, b)


def test_fr1_rpy_with_the_readout_compensated(tmp_path):
    """TUM fr1_rpy frames 0-99 (Kinect v1, fast turns): 3.50 cm ATE as a global shutter, 1.24 cm
    with a 20 ms readout (1.30 before the first keyframe was unrolled too), each frame unrolled
    again at its own tracked rate (1.67 cm with the motion model's rate alone; 15 ms: 1.85). 20 ms is a trial value here, so the figure checks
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
    assert ates[20] == pytest.approx(1.24, abs=0.02), ates


def test_fr1_rpy_readout_estimated_while_tracking(tmp_path, capsys):
    """`--rolling-shutter-ms auto` on fr1_rpy 0-199: the readout estimated online from the
    frames (no truth read), starting from a global shutter. Measured 8.5 +- 0.1 ms and ATE
    2.93 cm against 4.16 cm without compensation (at 0-99 3.14 against 3.50; before the first
    keyframe was unrolled too 7.6 ms and 2.95 cm). The ATE is
    lowest near 20-25 ms, above what the images point to; see the README."""
    import re

    from givnav.cli import main
    from givnav.evaluation import evaluate
    from givnav.io import read_tum

    seq_dir = data_path("vo", "tum_fr1_rpy_000_199")
    out = tmp_path / "auto.tum"
    assert main(["vo", str(seq_dir), "--intrinsics", str(seq_dir / "TUM1.yaml"), "--rolling-shutter-ms", "auto",
                 "-o", str(out), "--quiet"]) == 0
    m = re.search(r"rolling-shutter readout estimated ([0-9.]+) \+- ([0-9.]+) ms", capsys.readouterr().err)
    assert m and float(m.group(1)) == pytest.approx(8.5, abs=0.3) and float(m.group(2)) < 1.0, m
    ate = evaluate(read_tum(out), read_tum(seq_dir / "groundtruth.txt"))["ate_rmse_m"] * 100
    assert ate == pytest.approx(2.93, abs=0.05), ate


def test_readout_option_refuses_what_it_cannot_read(capsys):
    from givnav.cli import main

    with pytest.raises(SystemExit) as e:
        main(["vo", "seq", "--rolling-shutter-ms", "fast", "-o", "x.tum"])
    assert e.value.code == 2
    assert "expected a readout time in ms, 'auto', 'frame' or 'off', got 'fast'" in capsys.readouterr().err



def test_per_frame_estimate_on_a_global_shutter_learns_no_readout():
    """Rendered frames (a global shutter) with the per-frame estimate forced on: the readout
    learnt from their rotations stays near 0 (measured 9.8 +- 4.5 ms over 150 frames of the open
    walk, seed 2), so the rotations stay small and the ATE is no worse than with the estimate
    off (measured 3.07 against 3.33 cm). Before the readout was learnt (the frame-interval
    bound alone) the same frames went to 12.8 against 11.2 cm over 300 frames."""
    from givnav.evaluation.ate import ate
    from givnav.sim import scenario as sc
    from givnav.trajectory import Frame, Trajectory
    from givnav.vo import run_vo

    sim = sc.build(sc.SCENARIOS["open"](), seed=2)
    truth = sim.camera.truth()
    out = {}
    for pf in (False, True):
        res = run_vo(sim.camera, sim.camera.camera, VoConfig(n_features=400, rolling_shutter_per_frame=pf), stop=150)
        tr = res.trajectory()
        m = np.isin(truth.t, tr.t)
        out[pf] = (ate(tr, Trajectory(truth.t[m], truth.pos[m], Frame.local("ground"))).rmse_m, res.frame_rotation)
    readout, sigma, _ = out[True][1]
    assert readout < 0.015 and readout < 3.0 * sigma, out
    assert out[True][0] <= 1.0 * out[False][0], out


def test_the_maps_first_keyframe_is_unrolled_once_a_rate_is_known():
    """The first keyframe of a map is taken as exposed (no rotation rate yet). After the first
    tracked frame its observations are unrolled by the prior's rotation (readout x rate) and
    every point it placed moves onto its unrolled ray at the same depth, so the map no longer
    carries its rolling-shutter warp. On fr1_rpy frame 0 (a 101 deg/s turn) that is 31 mrad
    between the top and bottom rows, up to ~8 px at the image edges. On 7-Scenes (depth not
    registered to the colour: no rolling shutter estimated) nothing moves."""
    from givnav.vo import load_camera, open_sequence
    from givnav.vo.camera import SEVEN_SCENES
    from givnav.vo.tracker import Tracker

    d = data_path("vo", "tum_fr1_rpy_000_199")
    seq, cam = open_sequence(d), load_camera(d / "TUM1.yaml")
    tr = Tracker(cam)
    tr.track(seq.read(0))
    kf = tr.keyframes[0]
    raw_uv, ids = kf.obs_uv.copy(), kf.point_ids.copy()
    raw_pc = tr.map.pos[ids].copy()  # the first camera is the world frame
    assert kf.obs_row_v is not None and len(kf.obs_row_v) == len(ids)
    tr.track(seq.read(1))
    moved_px = np.linalg.norm(kf.obs_uv - raw_uv, axis=1)
    assert 3.0 < moved_px.max() < 15.0 and np.median(moved_px) > 0.5, (moved_px.max(), np.median(moved_px))
    pc = tr.map.pos[ids]
    np.testing.assert_allclose(pc[:, 2], raw_pc[:, 2], rtol=1e-12)  # each depth kept
    np.testing.assert_allclose(cam.project(pc), kf.obs_uv, atol=1e-6)  # on its unrolled ray
    # the disparity row moved with its pixel: bf / z unchanged
    ok = np.isfinite(kf.obs_ur)
    np.testing.assert_allclose((kf.obs_uv[:, 0] - kf.obs_ur)[ok], (cam.fx * 0.08 / pc[:, 2])[ok], rtol=1e-9)
    tr.track(seq.read(2))
    np.testing.assert_array_equal(tr.map.pos[ids], pc)  # once only

    seven = open_sequence(data_path("vo", "sevenscenes_redkitchen_300"))
    t7 = Tracker(SEVEN_SCENES)
    t7.track(seven.read(0))
    before = t7.keyframes[0].obs_uv.copy()
    t7.track(seven.read(1))
    np.testing.assert_array_equal(t7.keyframes[0].obs_uv, before)
