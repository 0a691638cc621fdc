"""RGB-D visual odometry: Gauss-Newton PnP (Rust), camera files, sequences, tracking on 7-Scenes."""
from __future__ import annotations

import os

import cv2
import numpy as np
import pytest

from conftest import data_path
from givnav import DataError, FormatError, _core
from givnav.evaluation.ate import ate
from givnav.vo import SEVEN_SCENES, STATE_NAMES, TRACK_LOST, open_sequence, read_orbslam_yaml, run_vo
from givnav.vo import pnp

K = [525.0, 525.0, 320.0, 240.0]


def _scene(rng, n=200, noise=1.0, outliers=0.0):
    pc = np.column_stack([rng.uniform(-1.5, 1.5, n), rng.uniform(-1, 1, n), rng.uniform(1, 4, n)])
    r = cv2.Rodrigues(rng.normal(0, 0.2, 3))[0]
    t = rng.normal(0, 0.3, 3)
    pw = (pc - t) @ r
    uv = np.column_stack([K[0] * pc[:, 0] / pc[:, 2] + K[2], K[1] * pc[:, 1] / pc[:, 2] + K[3]]) + rng.normal(0, noise, (n, 2))
    k = int(outliers * n)
    uv[:k] += rng.uniform(20, 80, (k, 2)) * rng.choice([-1, 1], (k, 2))
    tr = np.eye(4)
    tr[:3, :3], tr[:3, 3] = r, t
    return pw, uv, tr


def _perturb(rng, tr, rot=0.02, trans=0.03):
    out = tr.copy()
    out[:3, :3] = cv2.Rodrigues(rng.normal(0, rot, 3))[0] @ tr[:3, :3]
    out[:3, 3] += rng.normal(0, trans, 3)
    return out


def _pose_err(a, b):
    return np.degrees(np.linalg.norm(cv2.Rodrigues(a[:3, :3] @ b[:3, :3].T)[0])), np.linalg.norm(a[:3, 3] - b[:3, 3])


def test_pnp_matches_opencv_lm_without_outliers_and_beats_it_with_them():
    rng = np.random.default_rng(3)
    for frac in (0.0, 0.1):
        ours, lm = [], []
        for _ in range(60):
            pw, uv, tr = _scene(rng, outliers=frac)
            seed = _perturb(rng, tr)
            s = pnp.refine(pw, uv, K, seed)
            assert s.ok
            rv, tv = cv2.solvePnPRefineLM(pw, uv, np.array([[K[0], 0, K[2]], [0, K[1], K[3]], [0, 0, 1.0]]), None,
                                          cv2.Rodrigues(seed[:3, :3])[0], seed[:3, 3].reshape(3, 1).copy())
            t_lm = np.eye(4)
            t_lm[:3, :3], t_lm[:3, 3] = cv2.Rodrigues(rv)[0], tv.ravel()
            ours.append(_pose_err(s.pose_cw, tr))
            lm.append(_pose_err(t_lm, tr))
            if frac:
                k = int(frac * len(pw))
                assert not s.inliers[:k].any(), "gross outliers must be flagged"
        ours, lm = np.median(ours, axis=0), np.median(lm, axis=0)
        if frac == 0.0:
            # same least-squares problem: medians within 20% of each other (60 trials)
            assert ours[0] < 1.2 * lm[0] and ours[1] < 1.2 * lm[1], (ours, lm)
            assert ours[0] < 0.05 and ours[1] < 2e-3
        else:
            # LM has no robust kernel; ours stays at the outlier-free accuracy
            assert ours[0] < 0.05 and ours[1] < 2e-3 and lm[1] > 5 * ours[1], (ours, lm)


def test_pnp_batch_equals_single_calls():
    rng = np.random.default_rng(5)
    frames = [_scene(rng, n=50 + 30 * i) for i in range(6)]
    seeds = np.array([_perturb(rng, f[2]) for f in frames])
    pts = np.vstack([f[0] for f in frames])
    uvs = np.vstack([f[1] for f in frames])
    off = np.concatenate([[0], np.cumsum([len(f[0]) for f in frames])])
    b = pnp.refine_batch(pts, uvs, off, K, seeds)
    for i, f in enumerate(frames):
        s = pnp.refine(f[0], f[1], K, seeds[i])
        assert np.allclose(b.poses[i], s.pose_cw, atol=1e-12)
        assert b.n_inliers[i] == s.n_inliers
    assert b.inliers.shape == (len(pts),)


def test_pnp_bad_input_raises_or_flags_never_nan():
    rng = np.random.default_rng(1)
    pw, uv, tr = _scene(rng, n=20)
    with pytest.raises(DataError, match="rows"):
        pnp.refine(pw, uv[:10], K, tr)
    bad = pw.copy()
    bad[3, 1] = np.nan
    with pytest.raises(DataError, match="non-finite"):
        pnp.refine(bad, uv, K, tr)
    with pytest.raises(DataError, match="fx"):
        pnp.refine(pw, uv, [0, 1, 2, 3], tr)
    with pytest.raises(DataError, match="4x4"):
        _core.pnp_refine(pw, uv, K, np.eye(3))
    # collinear points: rank-deficient normal equations -> reported, pose stays finite
    line = np.column_stack([np.linspace(-1, 1, 20), np.zeros(20), np.full(20, 2.0)])
    s = pnp.refine(line, uv, K, np.eye(4))
    assert not s.ok and np.all(np.isfinite(s.pose_cw))
    # fewer points than the minimum
    s = pnp.refine(pw[:4], uv[:4], K, tr)
    assert s.status == pnp.TOO_FEW_INLIERS and np.all(np.isfinite(s.pose_cw))


def test_orbslam_yaml_and_errors(tmp_path):
    p = tmp_path / "TUM1.yaml"
    p.write_text("%YAML:1.0\nCamera.fx: 517.306408\nCamera.fy: 516.469215\nCamera.cx: 318.643040\n"
                 "Camera.cy: 255.313989\nCamera.k1: 0.262383\nCamera.k2: -0.953104\nCamera.p1: -0.005358\n"
                 "Camera.p2: 0.002628\nCamera.k3: 1.163314\nCamera.width: 640\nCamera.height: 480\n"
                 "Camera.fps: 30.0\nDepthMapFactor: 5000.0\n")
    cam = read_orbslam_yaml(p)
    assert cam.fx == pytest.approx(517.306408) and cam.depth_factor == 5000.0 and cam.dist[4] == pytest.approx(1.163314)
    # distortion is honoured: a distorted corner pixel moves inward
    u = cam.undistort(np.array([[10.0, 10.0]]))
    assert np.linalg.norm(u - [10, 10]) > 1.0
    (tmp_path / "bad.yaml").write_text("Camera.fx: 500\nCamera.fy: abc\n")
    with pytest.raises(FormatError, match=r"bad.yaml:2: Camera.fy"):
        read_orbslam_yaml(tmp_path / "bad.yaml")
    (tmp_path / "short.yaml").write_text("Camera.fx: 500\n")
    with pytest.raises(FormatError, match="missing Camera.fy"):
        read_orbslam_yaml(tmp_path / "short.yaml")


def test_sevenscenes_vo_accuracy_and_speed():
    seq = open_sequence(data_path("vo", "sevenscenes_redkitchen_300"))
    truth = seq.truth()
    res = run_vo(seq, SEVEN_SCENES)
    assert (res.state != TRACK_LOST).all()
    tr = res.trajectory()
    a100 = ate(tr.between(-1, 99 / 30 + 1e-6), truth).rmse_m
    a300 = ate(tr, truth).rmse_m
    # issue #25's no-regression targets (0.73 / 2.38 cm); measured 0.730 and 2.382 cm (frame-to-frame
    # ORB+RANSAC: 1.02 / 4.96). The depth is not registered to the colour, so the tracker leaves the
    # rolling shutter alone here (`VoConfig.rolling_shutter_per_frame`)
    assert a100 <= 0.0074, a100
    assert a300 <= 0.0240, a300
    # 29-40 frames/s on one core here including decoding (this VM wanders); only a floor
    assert len(res) / res.seconds > 10


def test_bad_frames_are_reported_and_the_run_goes_on(tmp_path):
    src = data_path("vo", "sevenscenes_redkitchen_300", "frames")
    for i in range(40):
        for kind in ("color.jpg", "depth.png"):
            os.symlink(src / f"frame-{i:06d}.{kind}", tmp_path / f"frame-{i:06d}.{kind}")
    (tmp_path / "frame-000012.depth.png").unlink()
    (tmp_path / "frame-000020.depth.png").unlink()
    d8 = (cv2.imread(str(src / "frame-000020.depth.png"), cv2.IMREAD_UNCHANGED) // 256).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "frame-000020.depth.png"), d8)
    (tmp_path / "frame-000030.color.jpg").unlink()
    (tmp_path / "frame-000030.color.jpg").write_bytes(b"not a jpeg")
    from givnav import DataWarning

    with pytest.warns(DataWarning, match=r"frame 12: cannot read depth image .*frame-000012\.depth\.png; skipped 3 damaged frame"):
        res = run_vo(open_sequence(tmp_path), SEVEN_SCENES)
    assert STATE_NAMES[res.state[12]] == "lost" and "cannot read depth" in res.notes[12]
    assert "expected 16-bit" in res.notes[20]
    assert "cannot read colour" in res.notes[30]
    ok = np.ones(40, bool)
    ok[[12, 20, 30]] = False
    assert (res.state[ok] != TRACK_LOST).all(), res.state
    assert np.all(np.isfinite(res.pose_wc))


def test_tum_ate_agrees_with_evo():
    d = data_path("vo", "tum_fr1_xyz_textonly")
    from givnav.io.tum import read_tum

    gt, est = read_tum(d / "groundtruth.txt"), read_tum(d / "freiburg1_xyz-rgbdslam_estimate.txt")
    a = ate(est, gt, max_diff=0.01)
    assert a.n_pairs == 785
    assert a.rmse_m == pytest.approx(0.01347, abs=5e-6)  # evo_ape -a: 0.01347 m
    assert ate(est, gt, align="sim3").rmse_m == pytest.approx(0.01339, abs=5e-6)


def test_local_ba_on_a_real_window_lowers_the_cost_and_the_dense_peer_agrees(monkeypatch):
    """A 7-Scenes local window as the tracker meets it (10 free + 10 fixed keyframes, ~2200
    points, mono + RGB-D 'stereo' observations as (u, v, disparity)): LM with the Schur
    complement lowers the robust cost (measured 1150.5 -> 1058.0 on GTSAM's objective, -8.0 %,
    the same final cost as GTSAM's LM on the same model to 5e-10, `givnav bench --only ba`),
    and the dense full normal equations take the same steps."""
    monkeypatch.setenv("GIVNAV_SHARED", str(data_path("vo").parents[1]))
    from givnav.bench.suites import ba_window, cut_window
    from givnav.vo.local_ba import solve

    win, bf = ba_window(120)
    out = solve(win, SEVEN_SCENES.k, bf, iterations=20, rounds=1)
    assert out.robust_cost < 0.95 * out.initial_cost, (out.initial_cost, out.robust_cost)
    assert out.inliers.all()  # one robust round flags nothing
    c = out.covariance
    assert c is not None and np.all(np.linalg.eigvalsh(c) > 0)
    small = cut_window(win, 150)
    a = solve(small, SEVEN_SCENES.k, bf, iterations=10, rounds=1)
    b = solve(small, SEVEN_SCENES.k, bf, iterations=10, rounds=1, dense=True)
    assert a.robust_cost == pytest.approx(b.robust_cost, rel=1e-9)
    assert np.abs(a.poses - b.poses).max() < 1e-8
    # the ORB-SLAM2 schedule (robust round, outliers flagged, plain round): the observations
    # are tracking inliers already and none is flagged; 2 % spoiled by 40 px all are
    assert solve(win, SEVEN_SCENES.k, bf).inliers.all()
    bad = np.arange(0, len(win.obs), 50)
    win.obs[bad, 0] += 40.0
    full = solve(win, SEVEN_SCENES.k, bf)
    # a point seen once fits its one (spoiled) observation exactly: only re-observed points
    # can expose an outlier
    seen = np.bincount(win.obs_index[:, 1])[win.obs_index[bad, 1]]
    assert not full.inliers[bad[seen >= 2]].any()
    assert full.inliers.sum() >= len(full.inliers) - len(bad) - 0.01 * len(full.inliers)


def test_bundle_adjust_rejects_bad_input():
    poses = np.stack([np.eye(4), np.eye(4)])
    pts = np.array([[0.0, 0.0, 2.0]])
    obs = np.array([[320.0, 240.0, np.nan], [320.0, 240.0, np.nan]])
    idx = np.array([[0, 0], [1, 5]], dtype=np.int64)  # point 5 does not exist
    with pytest.raises(DataError, match="observation 1"):
        _core.bundle_adjust(poses, np.array([True, False]), pts, idx, obs, np.ones(2), [500.0, 500.0, 320.0, 240.0])
    with pytest.raises(DataError, match="fixed"):
        _core.bundle_adjust(poses, np.array([True]), pts, idx[:1], obs[:1], np.ones(1), [500.0, 500.0, 320.0, 240.0])
    ok = np.array([[0, 0], [1, 0]], dtype=np.int64)
    with pytest.raises(DataError, match="disparity weight"):
        _core.bundle_adjust(poses, np.array([True, False]), pts, ok, obs, np.ones(2), [500.0, 500.0, 320.0, 240.0],
                            inv_sigma2_d=np.array([1.0, -2.0]))
    with pytest.raises(DataError, match="disparity weights"):
        _core.bundle_adjust(poses, np.array([True, False]), pts, ok, obs, np.ones(2), [500.0, 500.0, 320.0, 240.0],
                            inv_sigma2_d=np.ones(3))


def test_vo_with_local_ba_keeps_tracking_and_reports_its_covariance():
    """BA on (opt-in): 7-Scenes 0-99 stays tracked; ATE measured 0.81 cm (0.73 without BA; 0.86
    with its unregistered depth as BA rows); each adjusted keyframe gets the window's marginal
    covariance. 7-Scenes' depth is not registered to the colour, so its BA rows are monocular
    (0-299: 2.00 cm against 2.38 without BA and 2.99 with the depth rows)."""
    from givnav.vo.tracker import Tracker, VoConfig

    seq = open_sequence(data_path("vo", "sevenscenes_redkitchen_300"))
    res = run_vo(seq, SEVEN_SCENES, VoConfig(local_ba=True), stop=100)
    assert (res.state != TRACK_LOST).all()
    assert ate(res.trajectory(), seq.truth()).rmse_m <= 0.0085
    kf_cov = res.cov[res.keyframe][1:]
    assert np.isfinite(kf_cov).all() and all(np.linalg.eigvalsh(c).min() > 0 for c in kf_cov)
    tr = Tracker(SEVEN_SCENES, VoConfig(local_ba=True))
    for i in range(100):
        tr.track(seq.read(i))
    pairs = [(p, b) for p, b in tr.ba_stats if p is not None and b is not None]
    assert len(pairs) >= 5
    assert all(np.isnan(kf.obs_ur).all() for kf in tr.keyframes)
    whole = run_vo(seq, SEVEN_SCENES, VoConfig(local_ba=True))
    assert ate(whole.trajectory(), seq.truth()).rmse_m == pytest.approx(0.0200, abs=4e-4)


def test_local_ba_on_a_calibrated_camera_beats_tracking_alone_where_its_keyframes_are_sharp():
    """Issue #25, TUM fr1_rpy (calibrated, registered): each keyframe's disparity rows weigh by
    the keyframe's own disparity sigma, measured from the depth it read at its tracked points
    (`local_ba.disparity_sigma_px`: 0.2-0.3 px at rest, up to 1 px in a fast turn, against the
    1 px of the ORB octave they had). `--local-ba` gives ATE 1.08 cm on frames 0-99 and 1.33 cm
    on 50-149, below tracking alone (1.13, 1.52), and 1.63 cm on 100-199, below tracking alone
    (2.05) too. Before the map's first keyframe was unrolled (`Tracker._unroll_first_keyframe`)
    1.24, 1.36 and 1.58 cm against tracking's 1.45, 1.50 and 1.10: on 100-199 the BA-refined map
    tracked the motion-blurred frame 114 (41 points, a 64 mrad rolling-shutter turn) 67 mm off
    where tracking alone had it 10 mm off. Either way one setting's figure on one stretch is a
    draw: `benches/vo_ba_segments.py --ensemble` is what tells a loss from a draw."""
    from givnav.vo import load_camera
    from givnav.vo.tracker import VoConfig

    d = data_path("vo", "tum_fr1_rpy_000_199")
    seq, cam = open_sequence(d), load_camera(d / "TUM1.yaml")
    for (a, b), measured in (((0, 100), 0.01076), ((50, 150), 0.01332), ((100, 200), 0.01631)):
        res = run_vo(seq, cam, VoConfig(local_ba=True), start=a, stop=b)
        assert ate(res.trajectory(), seq.truth()).rmse_m == pytest.approx(measured, abs=3e-4), (a, b)


def test_point_uncertainty_weighs_a_weak_keyframes_points_less_and_keeps_the_pixel_covariance():
    """Issue #25, `VoConfig.point_uncertainty` (opt-in): each map point carries the pose error
    of the keyframe that placed it, and tracking adds it to the match's pixel variance. On TUM
    fr1_rpy 0-199 ATE 1.261 cm against 1.247 without (before the first keyframe was unrolled
    too: 1.476 against 1.527). The reported covariance stays the
    map's plus the frame's pixel-only PnP covariance: the map's share is in map_cov already."""
    from givnav.vo import load_camera
    from givnav.vo.tracker import VoConfig, point_pose_variance_m2

    d = data_path("vo", "tum_fr1_rpy_000_199")
    seq, cam = open_sequence(d), load_camera(d / "TUM1.yaml")
    res = run_vo(seq, cam, VoConfig(point_uncertainty=True))
    assert ate(res.trajectory(), seq.truth()).rmse_m == pytest.approx(0.01261, abs=3e-4)
    # the position std stays the default run's (measured 4.68 against 4.71 mm over frames
    # 10-59); with the inflated solve's information it would be 5.48 mm, the map counted twice
    base = run_vo(seq, cam, VoConfig(), stop=60)
    mine = run_vo(seq, cam, VoConfig(point_uncertainty=True), stop=60)
    s_base = np.sqrt(np.nanmedian(np.diagonal(base.cov, axis1=1, axis2=2)[10:, :3]))
    s_mine = np.sqrt(np.nanmedian(np.diagonal(mine.cov, axis1=1, axis2=2)[10:, :3]))
    assert s_mine == pytest.approx(s_base, rel=0.05), (s_mine, s_base)
    # a camera's pose error places its points by rho, and by phi with the depth as lever arm
    c = np.diag([1e-6, 4e-6, 1e-6, 1e-6, 1e-6, 1e-6])
    v = point_pose_variance_m2(c, np.array([[0.0, 0.0, 1.0], [0.3, -0.2, 3.0]]))
    assert v == pytest.approx([(6e-6 + 3e-6) / 3, (6e-6 + 3e-6 * 9) / 3])


def test_pnp_information_is_the_solvers_and_refuses_bad_input():
    """`pnp.information` at a refined pose equals the information the refinement ended on
    (a plain last round), scales with the weights, and bad input is a DataError."""
    from givnav.errors import DataError
    from givnav.vo import pnp

    rng = np.random.default_rng(3)
    k = [525.0, 525.0, 320.0, 240.0]
    pc = np.column_stack([rng.uniform(-1, 1, 150), rng.uniform(-0.7, 0.7, 150), rng.uniform(1, 4, 150)])
    uv = np.column_stack([k[0] * pc[:, 0] / pc[:, 2] + k[2], k[1] * pc[:, 1] / pc[:, 2] + k[3]]) + rng.normal(0, 0.5, (150, 2))
    w = rng.uniform(0.3, 1.0, 150)
    sol = pnp.refine(pc, uv, k, np.eye(4), weights=w, rounds=1)
    info = pnp.information(pc, k, sol.pose_cw, w)
    assert np.abs(info - sol.information).max() <= 1e-4 * np.abs(info).max()
    assert np.allclose(pnp.information(pc, k, sol.pose_cw, 2 * w), 2 * info)
    with pytest.raises(DataError, match="weights"):
        pnp.information(pc, k, sol.pose_cw, np.zeros(150))
    with pytest.raises(DataError):
        pnp.information(pc, k, sol.pose_cw, w[:10])
    with pytest.raises(DataError):
        pnp.information(pc[:, :2], k, sol.pose_cw)


def test_a_keyframes_disparity_sigma_comes_from_its_own_depth_residuals():
    """The robust spread of bf (1/z_read - 1/z_map) over the tracked points: a Kinect-like
    depth with a 0.4 px disparity noise at every range (sigma_z growing with z^2) gives
    0.4 px back (2000 points: within 5 %); a tenth of the points 20 cm off moves it < 15 %;
    too few points give NaN (the pixel's sigma)."""
    from givnav.vo.local_ba import disparity_sigma_px

    rng = np.random.default_rng(4)
    bf = 41.4
    z = rng.uniform(0.6, 3.5, 2000)
    z_read = bf / (bf / z + rng.normal(0.0, 0.4, z.size))
    assert disparity_sigma_px(z_read, z, bf) == pytest.approx(0.4, rel=0.05)
    spoiled = z_read.copy()
    spoiled[::10] += 0.2
    assert disparity_sigma_px(spoiled, z, bf) == pytest.approx(0.4, rel=0.15)
    z_read[5] = np.nan
    assert np.isnan(disparity_sigma_px(z_read[:20], z[:20], bf))



def _orb_offsets(ex, img: np.ndarray, corrected: bool) -> dict:
    """{level: (median x, median y) of (keypoint + its mirror image's keypoint - (size - 1)) / 2}:
    zero where keypoints sit at their true image position (mirroring maps pixel x to W-1-x)."""
    h, w = img.shape

    def detect(im):
        kps = ex.orb.detect(im, None)
        uv, octave = np.array([k.pt for k in kps]), np.array([k.octave for k in kps])
        return (ex.true_position(uv, octave, im.shape) if corrected else uv), octave

    a, oa = detect(img)
    out = {}
    for axis, flip, n in ((0, 1, w), (1, 0, h)):
        b, ob = detect(cv2.flip(img, flip))
        b = b.copy()
        b[:, axis] = n - 1 - b[:, axis]
        for level in range(ex.n_levels):
            pa, pb = a[oa == level], b[ob == level]
            if len(pa) < 20 or len(pb) < 20:
                continue
            d = np.linalg.norm(pa[:, None] - pb[None], axis=2)
            j = d.argmin(axis=1)
            ok = d[np.arange(len(pa)), j] < 2.0 + 0.5 * 1.2 ** level
            mirror = pb[j[ok], axis]
            mirror = n - 1 - mirror  # back to the flipped image's own coordinate
            out.setdefault(level, [np.nan, np.nan])[axis] = float(np.median((pa[ok, axis] + mirror - (n - 1)) / 2))
    return out


def test_orb_pyramid_correction_puts_keypoints_where_their_pixels_are():
    """Issue #25: OpenCV's ORB reports a keypoint found on pyramid level L at its level
    coordinate x 1.2^L, but each level is resized from the one below to round(size / 1.2^L)
    pixels with pixel centres aligned, so the reported position is off by a different amount at
    every level. A keypoint and its mirror image's must sit symmetrically about the centre:
    measured as reported, level 1 is -0.30 / -0.10 px off (x / y, 640 x 480) and level 6
    -1.49 / -0.62 px; `OrbExtractor.true_position` takes every level to 0 within 0.02 px, on
    three image sizes (its level sizes are OpenCV's)."""
    from givnav.vo.features import OrbExtractor

    rng = np.random.default_rng(7)
    base = cv2.GaussianBlur((rng.random((480, 752)) * 255).astype(np.uint8), (0, 0), 2.0)
    base = cv2.normalize(base, None, 0, 255, cv2.NORM_MINMAX)
    ex = OrbExtractor(SEVEN_SCENES, pyramid_correction=True)
    ex.orb.setMaxFeatures(4000)
    ex.orb.setFastThreshold(10)
    for w, h in ((640, 480), (320, 240), (752, 480)):
        img = np.ascontiguousarray(base[:h, :w])
        raw = _orb_offsets(ex, img, corrected=False)
        fixed = _orb_offsets(ex, img, corrected=True)
        assert len(fixed) >= 6
        assert max(abs(x) for v in fixed.values() for x in v if np.isfinite(x)) < 0.02, (w, h, fixed)
        assert max(abs(x) for v in raw.values() for x in v if np.isfinite(x)) > 0.3, (w, h, raw)
        if (w, h) == (640, 480):
            assert raw[1] == pytest.approx([-0.30, -0.10], abs=0.01)
            assert raw[6] == pytest.approx([-1.493, -0.621], abs=0.01)
    assert OrbExtractor(SEVEN_SCENES).pyramid_correction is False  # off unless asked for


def test_orb_pyramid_correction_on_exact_frames_removes_the_scale_error_that_made_local_ba_worse():
    """Issue #25, item 2, where the camera model is exact (the simulator's rendered frames of
    the open walk, seed 3, frames 900-999): with the keypoints as OpenCV reports them
    `local_ba` scores ATE 1.329 cm against tracking alone 0.819 -- the VO is 0.24 % short (Sim3
    scale 1.0024), a scale error SE(3) alignment cannot take out; with each keypoint at its
    pyramid pixel's position BA gives 0.492 cm (tracking 0.842) and the scale error is 0.05 %.
    A consistency check on simulated frames (`benches/vo_ba_segments.py --simulate open:3`)."""
    from givnav.sim import scenario as sc
    from givnav.vo.tracker import VoConfig

    seq = sc.build(sc.SCENARIOS["open"](), seed=3).camera
    truth = seq.truth()
    got = {}
    for fix in (False, True):
        res = run_vo(seq, seq.camera, VoConfig(local_ba=True, orb_pyramid_correction=fix), start=900, stop=1000)
        got[fix] = (ate(res.trajectory(), truth).rmse_m, ate(res.trajectory(), truth, align="sim3").alignment.s)
    assert got[False][0] == pytest.approx(0.01329, abs=3e-4)
    assert got[True][0] == pytest.approx(0.00492, abs=3e-4)
    assert abs(got[False][1] - 1.0) > 0.002 and abs(got[True][1] - 1.0) < 0.0008, got


def test_vo_command_takes_the_orb_pyramid_correction(tmp_path):
    """`givnav vo --orb-pyramid-correction` reaches the tracker: the poses move (TUM fr1_rpy
    frames 0-39), every frame tracked either way."""
    from givnav.cli import main
    from givnav.io.tum import read_tum

    d = data_path("vo", "tum_fr1_rpy_000_199")
    runs = {}
    for flag in ([], ["--orb-pyramid-correction"]):
        out = tmp_path / f"vo{len(flag)}.tum"
        assert main(["vo", str(d), "--intrinsics", str(d / "TUM1.yaml"), "--stop", "40", "-o", str(out), "--quiet", *flag]) == 0
        runs[len(flag)] = read_tum(out)
    assert len(runs[0]) == len(runs[1]) == 40
    moved_mm = np.linalg.norm(runs[0].pos - runs[1].pos, axis=1).max() * 1e3
    assert moved_mm > 0.5, moved_mm


def test_the_segment_bench_scores_each_stretch_as_a_direct_run_and_adds_the_rpe(capsys, monkeypatch):
    """`benches/vo_ba_segments.py --rpe` on two stretches of TUM fr1_rpy: each per-segment ATE
    is what a direct run of the tracker gives, the RPE lines carry BA's and tracking's means,
    and a gap the stretches cannot hold is refused."""
    import importlib.util
    import re
    import sys
    from pathlib import Path

    from givnav.vo import load_camera
    from givnav.vo.tracker import VoConfig

    d = data_path("vo", "tum_fr1_rpy_000_199")
    path = Path(__file__).resolve().parents[1] / "benches" / "vo_ba_segments.py"
    spec = importlib.util.spec_from_file_location("vo_ba_segments", path)
    bench = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "vo_ba_segments", bench)  # its worker pool pickles by module name
    spec.loader.exec_module(bench)
    assert bench.main([str(d), "--lengths", "50", "--step", "150", "--rpe", "1,15", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    row = re.search(r"^\s*0-49\s+([0-9.]+)\s+([0-9.]+)", out, re.M)
    seq, cam = open_sequence(d), load_camera(d / "TUM1.yaml")
    for col, ba in ((1, False), (2, True)):
        direct = ate(run_vo(seq, cam, VoConfig(local_ba=ba), start=0, stop=50).trajectory(), seq.truth()).rmse_m * 100
        assert float(row.group(col)) == pytest.approx(direct, abs=5e-4), (ba, out)
    lines = re.findall(r"RPE at (\d+) frames: .* translation ([0-9.]+) -> ([0-9.]+) cm, rotation ([0-9.]+) -> ([0-9.]+) deg", out)
    assert [g[0] for g in lines] == ["1", "15"] and all(0.0 < float(x) < 5.0 for g in lines for x in g[1:]), out
    assert bench.main([str(d), "--lengths", "50", "--rpe", "50"]) == 2
    assert "expected frame gaps from 1 to below the shortest length (50)" in capsys.readouterr().err
