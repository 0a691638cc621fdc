"""Alignment, time alignment, the visual AKF (eq. 12-13), evaluation and the whole pipeline."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest

from conftest import comma_toml, data_path
from givnav import ConfigError, DataError
from givnav.fusion import VisualFusionConfig, align_vo, fuse, interpolate
from givnav.rotations import dcm_to_quat, quat_to_dcm
from givnav.trajectory import Frame, Trajectory

REF = (np.radians(34.75), np.radians(113.65), 110.0)


def _enu_loop(n=300, dt=1.0):
    t = 1.3e9 + np.arange(n) * dt
    th = 2 * np.pi * np.arange(n) / 120.0
    return Trajectory(t, np.column_stack([14 * np.cos(th), 7.5 * np.sin(th), 0.1 * np.sin(3 * th)]), Frame.enu(REF), name="truth")


def test_align_recovers_transform_and_trims_outliers():
    truth = _enu_loop()
    r = quat_to_dcm(np.array([0.8, 0.1, -0.5, 0.3]))
    vo_pos = (truth.pos - [3.0, -2.0, 1.0]) @ r  # vo = R^T (enu - t)
    vo = Trajectory(truth.t, vo_pos, Frame.local("camera"), quat=dcm_to_quat(np.broadcast_to(r.T, (len(truth), 3, 3))))
    ref = Trajectory(truth.t, truth.pos.copy(), Frame.enu(REF), name="gnss")
    ref.pos[::25] += 40.0  # gross outliers among the fixes
    al = align_vo(vo, ref, mode="se3", ref_llh=REF)
    assert np.allclose(al.transform.r, r, atol=1e-9) and np.allclose(al.transform.t, [3, -2, 1], atol=1e-8)
    assert (~al.used).sum() == len(truth.t[::25])
    assert al.rms_m["h"] < 1e-8
    back = al.apply(vo)
    assert np.allclose(back.pos, truth.pos, atol=1e-8)
    with pytest.raises(DataError, match="local frame"):
        align_vo(back, ref)


def test_rotation_from_the_integrated_navigation_translation_from_the_fixes():
    """The default alignment: s R fitted to the smooth GNSS/IMU trajectory, t to the SPP fixes.
    Fixes with 5 m white noise over a 28 x 15 m loop (one lap), a navigation with the right
    shape but a 2 m bias: the rotation comes out better than the fixes alone give it (over 20
    draws), and the translation is the fixes' mean, not the navigation's bias."""
    truth = _enu_loop(n=120)
    yaw = np.radians(30.0)
    r = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    vo = Trajectory(truth.t, (truth.pos - [3.0, -2.0, 0.0]) @ r, Frame.local("camera"))
    nav = Trajectory(truth.t, truth.pos + [2.0, 0.0, 0.0], Frame.enu(REF), name="gnss_imu")
    rng = np.random.default_rng(5)
    err_spp, err_mix, t_mix, t_nav = [], [], [], []
    for _ in range(20):
        spp = Trajectory(truth.t, truth.pos + rng.normal(0, 5.0, truth.pos.shape), Frame.enu(REF), name="spp")
        a = align_vo(vo, spp, ref_llh=REF)
        b = align_vo(vo, spp, ref_llh=REF, rotation_from=nav)
        err_spp.append(abs(a.transform.yaw_rad - yaw))
        err_mix.append(abs(b.transform.yaw_rad - yaw))
        t_mix.append(b.transform.t[:2] - [3.0, -2.0])
        t_nav.append(align_vo(vo, nav, ref_llh=REF).transform.t[:2] - [3.0, -2.0])
    # the navigation's shape is exact here: its rotation is the truth's; the fixes alone tilt
    # the yaw by 1.9 deg on average (5.3 deg at worst): 5 m / (sqrt(120) x 11 m radius) ~ 2 deg
    assert np.max(err_mix) < 1e-9, np.degrees(np.max(err_mix))
    assert np.radians(1.0) < np.mean(err_spp) < np.radians(4.0), np.degrees(np.mean(err_spp))
    # the translation: within 3 sigma of the mean of 120 fixes (5 m / sqrt(120) = 0.46 m) of
    # the truth, where the navigation alone would carry its 2 m bias
    assert np.abs(np.mean(t_mix, axis=0)).max() < 3 * 5.0 / np.sqrt(120) / np.sqrt(20)
    assert np.allclose(np.mean(t_nav, axis=0), [2.0, 0.0], atol=1e-9)
    # a navigation turned by 25 deg (diverged, or a heading error) is refused: its yaw is
    # further from the fixes' own fit than 3 stds of that fit (measured on the 20 demo walks
    # of seeds 1-18 and the quick demo: 0.03-1.27 stds between the two, none refused; here 11)
    from givnav.fusion import align_segments

    c, sn = np.cos(np.radians(25.0)), np.sin(np.radians(25.0))
    turned = Trajectory(truth.t, truth.pos @ np.array([[c, sn, 0], [-sn, c, 0], [0, 0, 1]]), Frame.enu(REF), name="gnss_imu")
    _, fits, _ = align_segments(vo, spp, rotation_from=turned, ref_llh=REF)
    assert fits[0].rotation_refused > 3.0 and not fits[0].rotation_from, fits[0].summary()
    assert abs(fits[0].transform.yaw_rad - yaw) < np.radians(6.0)
    assert "WARNING: rotation fitted to the reference" in fits[0].summary()
    _, fits, _ = align_segments(vo, spp, rotation_from=nav, ref_llh=REF)
    assert fits[0].rotation_from == "gnss_imu" and abs(fits[0].transform.yaw_rad - yaw) < 1e-9
    # a navigation that does not cover the segment leaves the fixes' own fit, not a lost segment
    _, fits, skipped = align_segments(vo, spp, rotation_from=nav.select(np.arange(len(nav)) < 3), ref_llh=REF)
    assert not skipped and not fits[0].rotation_from and not fits[0].rotation_refused


def test_time_alignment_never_crosses_gaps_or_extrapolates():
    t = np.array([0.0, 1.0, 2.0, 10.0, 11.0])
    tr = Trajectory(t, np.column_stack([t, 2 * t, 0 * t]), Frame.local("x"))
    p, _, ok = interpolate(tr, np.array([-0.5, 0.5, 1.5, 5.0, 10.5, 11.5]), max_gap_s=2.0)
    assert ok.tolist() == [False, True, True, False, True, False]
    assert np.allclose(p[ok, 0], [0.5, 1.5, 10.5]) and np.isnan(p[~ok]).all()


def test_visual_akf_on_simulated_walks_and_bad_input():
    from givnav import gins
    from givnav.evaluation import evaluate
    from givnav.gins import GinsConfig
    from givnav.pipeline import stages
    from givnav.pipeline.config import FusionSection
    from givnav.sim.vo import VoErrorModel, simulate_vo
    from givnav.sim.walk import WalkScenario, simulate_walk

    h_gi, h_f, h_spp = [], [], []
    for seed in (3, 4, 5):
        d = simulate_walk(WalkScenario("field", 52.5, 34.0, laps=1.0), seed=seed)
        gi = gins.run(d.imu, d.fixes, GinsConfig(fading_b=0.97)).trajectory(at=d.spp.t)
        ref = tuple(d.truth.pos[0])
        vo = simulate_vo(d.truth.to_enu(ref), VoErrorModel.xtion_open(), seed=seed)
        # the pipeline's own fusion stage with its defaults (alignment to the SPP fixes, ML
        # navigation-error model and VO variance scale)
        out: dict = {}
        stages.run_fusion(FusionSection(filter=VisualFusionConfig()), gi, d.spp, vo, [], out)
        h_gi.append(evaluate(gi, d.truth)["rmse_m"]["h"])
        h_f.append(evaluate(out["fused"], d.truth)["rmse_m"]["h"])
        h_spp.append(evaluate(d.spp, d.truth)["rmse_m"]["h"])
    vo_enu = out["vo"]
    res = fuse(gi, vo_enu, VisualFusionConfig())
    # measured over three walks (VO-level simulator, Table 1 SPP errors): SPP 6.99 / 8.21 /
    # 6.40 m, GNSS/IMU 5.32 / 4.63 / 4.44 m, fused 3.90 / 4.61 / 3.50 m with the VO pinned in
    # mid-segment (3.75 / 4.52 / 3.14 pinned at the start, `align_pins_mean = false`: these
    # three walks are among those it does worse on); 3.91 / 4.37 / 3.12 before the alignment's
    # rotation came from the integrated navigation and the filter had the navigation's
    # constant error; before the VO variance scale was fitted: 4.01 / 5.36 / 3.12, the second
    # worse than GNSS/IMU)
    assert np.mean(h_f) < 0.85 * np.mean(h_spp), (h_f, h_spp)
    assert np.mean(h_f) < 0.9 * np.mean(h_gi), (h_f, h_gi)
    assert all(f < g for f, g in zip(h_f, h_gi)), (h_f, h_gi)
    assert (res.flag == 1).sum() > 0.9 * len(res.flag)
    # eq. (13)'s adaptive R says what it did: with the fitted white noise (0.1 m) the prediction's
    # variance exceeds the nominal R at every update, so the innovations cannot measure R and it
    # stands (measured: adapted 0); a nominal R above H P H^T is adapted; off says so
    assert res.adaptive["adapted"] == 0 and res.adaptive["not_identifiable"] > 0.9 * len(res.flag), res.adaptive
    assert "adapted at 0 update(s)" in res.summary() and "not identifiable" in res.summary()
    wide = fuse(gi, vo_enu, VisualFusionConfig(white_std_m=5.0))
    assert wide.adaptive["adapted"] > 0.5 * len(wide.flag), wide.adaptive
    assert "adaptive R off" in fuse(gi, vo_enu, VisualFusionConfig(adaptive=False)).summary()
    # streams that do not overlap: an error naming both spans
    late = Trajectory(vo_enu.t + 1e5, vo_enu.pos, vo_enu.frame, name="vo")
    with pytest.raises(DataError, match=r"do not overlap in time.*\.\..*\.\."):
        fuse(gi, late)
    with pytest.raises(DataError, match="aligned to ENU"):
        fuse(gi, vo)
    with pytest.raises(Exception, match="fading_b"):
        fuse(gi, vo_enu, VisualFusionConfig(fading_b=2.0))
    with pytest.raises(ConfigError, match="unknown key 'q'"):
        VisualFusionConfig.from_dict({"q": 1})


def test_heading_states_and_mean_pinning_take_effect_or_are_refused():
    """The VO's heading and scale errors as states of the visual AKF (`align_heading`, off by
    default) and the alignment pinning the VO error in mid-segment (`align_pins_mean`, on by
    default; off, it pins the segment start): each changes the result when asked for, the
    heading states help a VO whose heading drifts, and their parameters are refused where they
    would be ignored."""
    from givnav import gins
    from givnav.evaluation import evaluate
    from givnav.gins import GinsConfig
    from givnav.pipeline import stages
    from givnav.pipeline.config import FusionSection
    from givnav.sim.vo import VoErrorModel, simulate_vo
    from givnav.sim.walk import WalkScenario, simulate_walk

    d = simulate_walk(WalkScenario("field", 52.5, 34.0, laps=1.0), seed=3)
    gi = gins.run(d.imu, d.fixes, GinsConfig(fading_b=0.97)).trajectory(at=d.spp.t)
    # the VO-level simulator's VO carries a yaw-rate bias its covariance does not model
    vo = simulate_vo(d.truth.to_enu(tuple(d.truth.pos[0])), VoErrorModel.xtion_open(), seed=3)
    out, notes = {}, {}
    for name, cfg in (("default", VisualFusionConfig()), ("heading", VisualFusionConfig(align_heading=True)),
                      ("pins_start", VisualFusionConfig(align_pins_mean=False))):
        res: dict = {}
        note: list = []
        stages.run_fusion(FusionSection(filter=cfg, smoothed=True), gi, d.spp, vo, note, res)
        out[name] = {k: evaluate(res[k], d.truth)["rmse_m"]["h"] for k in ("fused", "fused_smoothed")}
        notes[name] = note
        if name == "default":
            extra = res["vo"].extra
    # the alignment says where it pins the VO and how well it knows the yaw
    assert {"align_pin_e", "align_pin_n", "align_yaw_std"} <= set(extra)
    assert 0.0 < float(extra["align_yaw_std"][0]) < np.radians(10.0)
    # measured: smoothed 2.77 m with the heading states against 4.10 m without (causal 3.14 /
    # 3.90); pinned at the segment start 3.22 / 3.79 m (causal 3.85 / 3.80)
    assert out["heading"]["fused_smoothed"] < 0.9 * out["default"]["fused_smoothed"], out
    assert out["heading"]["fused"] < 1.05 * out["default"]["fused"], out
    assert out["pins_start"]["fused"] != out["default"]["fused"], out
    assert any("heading walk 0 mrad" in n for n in notes["heading"]), notes["heading"]
    # the report gives the heading and scale corrections estimated per segment, with their stds
    assert any(re.search(r"segment 0: heading [+-]\d+\.\d+ \+- \d+\.\d+ deg, scale", n) for n in notes["heading"]), notes
    assert not any("segment 0: heading" in n for n in notes["default"])
    # the heading walk chosen by likelihood is reported
    res, note = {}, []
    stages.run_fusion(FusionSection(filter=VisualFusionConfig(align_heading=True, yaw_walk_rad_per_sqrt_m=None)),
                      gi, d.spp, vo, note, res)
    assert any("(fitted)" in n and "heading walk" in n for n in note), note
    assert VisualFusionConfig.from_dict({"align_heading": True, "yaw_walk_rad_per_sqrt_m": "fit"}).yaw_walk_rad_per_sqrt_m is None
    for bad in ({"scale_std": 0.02}, {"yaw_walk_rad_per_sqrt_m": 0.003}, {"yaw_walk_rad_per_sqrt_m": "fit"}):
        with pytest.raises(ConfigError, match="align_heading"):
            VisualFusionConfig.from_dict(bad)
    with pytest.raises(Exception, match="yaw_walk"):
        VisualFusionConfig(align_heading=True, yaw_walk_rad_per_sqrt_m=-1.0).to_core()


def test_heading_model_chosen_by_bic_runs_the_model_it_names():
    """`align_heading = "auto"` fits the visual AKF with and without the VO's heading and scale
    states and keeps the one the run's own innovations favour by BIC; the result is exactly that
    model's, the smoothed pass keeps the causal run's choice, the report says which and by how
    much, and a heading measurement (whose innovations would tilt the choice) is refused."""
    from givnav import gins
    from givnav.evaluation import evaluate
    from givnav.gins import GinsConfig
    from givnav.pipeline import stages
    from givnav.pipeline.config import FusionSection
    from givnav.sim.vo import VoErrorModel, simulate_vo
    from givnav.sim.walk import WalkScenario, simulate_walk

    d = simulate_walk(WalkScenario("field", 52.5, 34.0, laps=1.0), seed=3)
    gi = gins.run(d.imu, d.fixes, GinsConfig(fading_b=0.97)).trajectory(at=d.spp.t)
    truth_enu = d.truth.to_enu(tuple(d.truth.pos[0]))
    drift = simulate_vo(truth_enu, VoErrorModel.xtion_open(), seed=3)  # a yaw-rate bias
    still = simulate_vo(truth_enu, VoErrorModel(scale_std=0.0, yaw_rate_rw=0.0, yaw_rate_bias_std=0.0), seed=3)

    def run(vo, **kw):
        res, note = {}, []
        stages.run_fusion(FusionSection(filter=VisualFusionConfig(**kw), smoothed=True), gi, d.spp, vo, note, res)
        return {k: evaluate(res[k], d.truth)["rmse_m"]["h"] for k in ("fused", "fused_smoothed")}, " ".join(note)

    # measured: with a drifting VO heading the heading model gains 1.0 and is kept (smoothed
    # 3.35 m, against 3.80 without it); on a VO whose heading holds it loses 0.4 and the plain
    # model runs (3.60 m; forced on it would give 3.26: the choice is the likelihood's, not the
    # truth's)
    for vo, on, other, gain in ((drift, True, False, 1.0), (still, False, True, 0.4)):
        auto, note = run(vo, align_heading="auto")
        chosen, _ = run(vo, align_heading=on)
        assert auto == chosen, (auto, chosen)
        assert auto != run(vo, align_heading=other)[0]
        word = "chosen" if on else "not chosen"
        m = re.search(rf"VO heading model {word} by BIC \(gain ([+-]\d+\.\d)\)", note)
        assert m and abs(float(m.group(1))) == pytest.approx(gain, abs=0.15), note
    assert run(drift, align_heading="auto")[0]["fused_smoothed"] == pytest.approx(3.35, abs=0.02)
    # the README's caveat: with the heading walk fitted too, the VO whose heading holds keeps the
    # heading model at the grid's largest walk (measured gain +0.8, smoothed 4.47 m against the
    # plain model's 3.60): the walk takes in the navigation's correlated error
    fit, note = run(still, align_heading="auto", yaw_walk_rad_per_sqrt_m=None)
    assert "VO heading walk 10 mrad/sqrt(m); VO heading model chosen by BIC" in note, note
    assert fit["fused_smoothed"] == pytest.approx(4.47, abs=0.02)
    # the heading walk fitted beside it is one parameter more, at ln(n): the gain is the
    # likelihood's less that; bad values are refused
    with pytest.raises(ConfigError, match="heading_measurement"):
        VisualFusionConfig(align_heading="auto", heading_measurement=True)
    with pytest.raises(ConfigError, match="align_heading must be"):
        VisualFusionConfig.from_dict({"align_heading": "yes"})
    assert VisualFusionConfig.from_dict({"align_heading": "auto", "yaw_walk_rad_per_sqrt_m": "fit"}).yaw_walk_rad_per_sqrt_m is None


def test_heading_measurement_is_the_camera_against_the_body_relative_to_the_first_epoch():
    """`heading_measurement`: each epoch's z is the aligned VO camera's heading minus the
    navigation body's, less the segment's first such difference (the camera's mounting
    unknown), or against a given `camera_to_body`; its variance is the navigation's heading
    variance; it is refused without the heading states and changes the fused result."""
    from givnav.fusion import visual as fv
    from givnav.sim.vo import BODY_FROM_CAM

    n = 60
    t = np.arange(n, dtype=float)
    yaw = np.radians(30.0) + 0.02 * t  # the body's true heading [rad], ENU about up
    nav_err = np.radians(3.0) * np.sin(t / 7.0)  # the navigation's heading error
    vo_err = np.radians(-2.0) + 0.003 * t  # the aligned VO camera's heading error
    rz = lambda a: np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    c_nav = np.array([rz(y + e) for y, e in zip(yaw, nav_err)])
    c_vis = np.array([rz(y + e) @ BODY_FROM_CAM for y, e in zip(yaw, vo_err)])
    pos = np.column_stack([np.cumsum(np.cos(yaw)), np.cumsum(np.sin(yaw)), np.zeros(n)])
    ref = (0.6, 2.0, 100.0)
    nav = Trajectory(t, pos + 1.0, Frame.enu(ref), quat=dcm_to_quat(c_nav), extra={"yaw_std_rad": np.full(n, 0.05)})
    vo = Trajectory(t, pos, Frame.enu(ref), quat=dcm_to_quat(c_vis), extra={"segment": np.zeros(n)})
    cfg = VisualFusionConfig(align_heading=True, heading_measurement=True)
    rows, _ = fv.fusion_rows(nav, vo, cfg, ref)
    from givnav import _core

    assert rows.shape[1] == _core.VISUAL_IN_COLS
    want = (vo_err - nav_err) - (vo_err[0] - nav_err[0])
    np.testing.assert_allclose(rows[:, 27], want, atol=1e-9)
    np.testing.assert_allclose(rows[:, 28], 0.05 ** 2)
    # the rate pin: the fit turns a drifting VO back about its centroid, so its start's heading
    # error per unit rate is about minus half the segment's span (a straight-ish path)
    assert 20.0 < rows[0, 29] < 40.0
    # a calibrated mounting: against it, not the first epoch
    known = VisualFusionConfig(align_heading=True, heading_measurement=True, camera_to_body=tuple(map(tuple, BODY_FROM_CAM)))
    np.testing.assert_allclose(fv.fusion_rows(nav, vo, known, ref)[0][:, 27], vo_err - nav_err, atol=1e-9)
    # off: no heading rows, and the option is refused without the heading states
    assert not fv.fusion_rows(nav, vo, VisualFusionConfig(align_heading=True), ref)[0][:, 27:].any()
    with pytest.raises(ConfigError, match="align_heading"):
        VisualFusionConfig.from_dict({"heading_measurement": True})
    a = fuse(nav, vo, VisualFusionConfig(align_heading=True, nav_sigma_h_m=2.0, nav_tau_s=20.0, white_std_m=0.3, vo_cov_scale=1.0))
    b = fuse(nav, vo, VisualFusionConfig(align_heading=True, heading_measurement=True, nav_sigma_h_m=2.0, nav_tau_s=20.0,
                                         white_std_m=0.3, vo_cov_scale=1.0))
    assert not np.allclose(a.fused.pos, b.fused.pos)
    # the report gives the rate it estimated: the VO's heading drifts 0.003 rad/s = 10.3 deg/min
    # against the body's, the navigation's heading error a 3 deg sine over this minute (the
    # filter's dpsi_nav: correlated over the navigation's 20 s). Measured 7.71 +- 3.79 deg/min
    # at the last epoch, from the prior's +-34.4 (0.01 rad/s)
    rate, rate_std = b.heading_rate[0]
    assert abs(rate - np.degrees(0.003) * 60) < 2 * rate_std and rate_std < 0.15 * np.degrees(0.01) * 60, b.heading_rate
    assert not a.heading_rate
    assert re.search(r"VO heading rate \+\d+\.\d+ \+- \d+\.\d+ deg/min", b.summary()), b.summary()
    for bad in ({"camera_to_body": [[1, 0], [0, 1]]}, {"heading_rate_std_rad_s": -1.0}):
        with pytest.raises(ConfigError, match="camera_to_body|heading_rate_std"):
            VisualFusionConfig.from_dict({"align_heading": True, "heading_measurement": True, **bad})


def test_smoothed_fusion_runs_against_the_smoothed_navigation_in_run_and_fuse(tmp_path, capsys):
    """Issue #26 item 3: `[fusion] smoothed = true` runs a GNSS/IMU pass of its own with RTS
    (written as gnss_imu_smoothed, the causal GNSS/IMU unchanged) and fuses the VO against it;
    `givnav fuse --smooth --nav-smoothed FILE` does the same from files and gives the run's
    figure; --nav-smoothed without --smooth is refused."""
    from pathlib import Path

    import givnav.pipeline as gp
    from givnav.cli import main
    from givnav.evaluation import evaluate
    from givnav.io import load, save
    from givnav.pipeline import load_config, parse, stages

    d = tmp_path / "walk"
    assert main(["simulate", "--scenario", "open", "--seed", "3", "--laps", "0.4", "-o", str(d), "--quiet", "--no-frames"]) == 0
    toml = (d / "run.toml").read_text()
    toml = (toml[: toml.index("[vo]")] + '[vo]\nsimulate = "open"\nseed = 3\n\n[fusion]\nmode = "akf"\nsmoothed = true\n\n'
            + toml[toml.index("[truth]"):])
    (d / "run.toml").write_text(toml)
    runs = {}
    for key in ("smoothed", "causal"):
        if key == "causal":
            (d / "run.toml").write_text(toml.replace("smoothed = true", "smoothed = false"))
        assert main(["run", str(d / "run.toml"), "-o", str(d / key)]) == 0
        runs[key] = json.loads((d / key / "metrics.json").read_text())["metrics"]
    out = d / "smoothed"
    # the causal solutions do not depend on whether the smoothed pass ran
    for k in ("gnss_imu", "fused"):
        assert runs["smoothed"][k]["rmse_m"]["h"] == runs["causal"][k]["rmse_m"]["h"], k
    assert "gnss_imu_smoothed" in runs["smoothed"] and "gnss_imu_smoothed" not in runs["causal"]
    assert "RTS-smoothed for the smoothed fusion" in (out / "report.md").read_text()
    cfg, base = load_config(d / "run.toml")
    rc = parse(cfg, Path(base))
    save(stages.run_vo(rc.vo, gp._truth(rc.truth), {}, [], lambda *a, **k: None), tmp_path / "vo.tum")
    common = ["fuse", str(out / "gnss_imu.csv"), str(tmp_path / "vo.tum"), "--fixes", str(out / "spp.csv"), "--smooth"]
    assert main([*common, "-o", str(tmp_path / "against_causal.csv")]) == 0
    assert main([*common, "--nav-smoothed", str(out / "gnss_imu_smoothed.csv"), "-o", str(tmp_path / "against_rts.csv")]) == 0
    truth = load(d / "truth.csv")
    h = {k: evaluate(load(tmp_path / f"{k}.csv"), truth)["rmse_m"]["h"] for k in ("against_causal", "against_rts")}
    # measured: the same figure as the run's to 1e-10 (4.8369 m); against the causal
    # navigation 4.6289 (this 24 s walk is one where the smoothed GNSS/IMU, 5.08 m, is worse
    # than the causal one, 5.01: the accuracy is checked on full walks in test_sim)
    assert h["against_rts"] == pytest.approx(runs["smoothed"]["fused_smoothed"]["rmse_m"]["h"], rel=1e-6)
    assert abs(h["against_rts"] - h["against_causal"]) > 0.05, h
    capsys.readouterr()
    assert main(["fuse", str(out / "gnss_imu.csv"), str(tmp_path / "vo.tum"), "--nav-smoothed", str(out / "gnss_imu_smoothed.csv"),
                 "-o", str(tmp_path / "x.csv")]) == 1
    assert "goes with --smooth" in capsys.readouterr().err
    # --heading: the heading states measured by the VO camera against the gnss_imu.csv's heading
    # (its yaw_std_rad column), the alignment levelled; each flag takes effect or is refused
    plain = ["fuse", str(out / "gnss_imu.csv"), str(tmp_path / "vo.tum"), "--fixes", str(out / "spp.csv")]
    assert "yaw_std_rad" in load(out / "gnss_imu.csv").extra
    for flags, name in (([], "plain"), (["--align-level"], "level"), (["--heading"], "heading")):
        capsys.readouterr()
        assert main([*plain, *flags, "-o", str(tmp_path / f"{name}.csv")]) == 0
        err = capsys.readouterr().err
        assert ("VO heading rate" in err) == (name == "heading"), err
        # this 0.4-lap walk is nearly straight: the report says why it was not levelled
        assert ("not levelled: the VO path spans no plane" in err) == (name != "plain"), err
    pos = {k: load(tmp_path / f"{k}.csv").pos for k in ("plain", "level", "heading")}
    assert np.allclose(pos["plain"], pos["level"]) and not np.allclose(pos["level"], pos["heading"])
    nav = load(out / "gnss_imu.csv")
    nav.extra.pop("yaw_std_rad")
    save(nav, tmp_path / "nav_no_yaw_std.csv")
    assert main(["fuse", str(tmp_path / "nav_no_yaw_std.csv"), str(tmp_path / "vo.tum"), "--heading", "-o", str(tmp_path / "x.csv")]) == 1
    assert "yaw_std_rad" in capsys.readouterr().err
    assert main([*plain, "--align", "yaw", "--align-level", "-o", str(tmp_path / "x.csv")]) == 1
    assert "--align yaw" in capsys.readouterr().err


def test_alignment_levelled_on_the_vo_paths_own_plane():
    """`align_vo(level=True)`: a walk's VO path is level, so its se3 fit is turned to put the
    path's plane horizontal and its heading and translation refitted, instead of the tilt the
    reference's heights give (SPP heights scatter by tens of metres against a path tens of
    metres wide); a path spanning no plane is left as the 3-D fit gives it; [fusion]
    heading_measurement without a level alignment and align_level with align = 'yaw' are refused."""
    from givnav.fusion.align import _path_normal
    from givnav.pipeline.config import parse_fusion_section

    rng = np.random.default_rng(5)
    t = np.arange(0.0, 120.0, 1.0)
    a = 2 * np.pi * t / 60.0
    enu = np.column_stack([15.0 * np.cos(a), 8.0 * np.sin(a), np.zeros_like(t)])  # two laps of an ellipse
    # the VO in a camera start frame (x right, y down, z forward), 2 cm white noise
    cam_from_enu = np.array([[0, -1.0, 0], [0, 0, -1.0], [1.0, 0, 0]]) @ np.array(
        [[np.cos(0.7), np.sin(0.7), 0], [-np.sin(0.7), np.cos(0.7), 0], [0, 0, 1.0]])
    vo = Trajectory(t, enu @ cam_from_enu.T + 0.02 * rng.normal(size=enu.shape), Frame.local("camera"))
    ref_llh = (0.6, 2.0, 100.0)
    # fixes: 1.5 m horizontal, 15 m vertical noise (SPP heights)
    fixes = Trajectory(t, enu + rng.normal(size=enu.shape) * [1.5, 1.5, 15.0], Frame.enu(ref_llh))
    tilt = {}
    for level in (False, True):
        al = align_vo(vo, fixes, ref_llh=ref_llh, weighted=False, level=level)
        assert ("levelled on the VO path's plane" in al.summary()) == level
        up = al.transform.r @ _path_normal(vo.pos)
        tilt[level] = float(np.degrees(np.arccos(min(abs(up[2]), 1.0))))
        herr = al.apply(vo).pos[:, :2] - enu[:, :2]
        tilt[f"h{level}"] = float(np.sqrt(np.mean(np.sum(herr ** 2, axis=1))))
    # measured: the 3-D fit tilted 18.8 deg, levelled 0.0 deg; horizontal error 0.446 against 0.140 m
    assert tilt[False] > 10.0 and tilt[True] < 0.05, tilt
    assert tilt["hTrue"] < 0.4 * tilt["hFalse"], tilt
    # a line (a corridor walk) spans no plane: left alone
    line = Trajectory(t, np.column_stack([t, 0.01 * rng.normal(size=t.size), 0.01 * rng.normal(size=t.size)]), Frame.local("camera"))
    assert _path_normal(line.pos) is None
    with pytest.raises(ConfigError, match="align_level"):
        parse_fusion_section({"align_heading": True, "heading_measurement": True})
    with pytest.raises(ConfigError, match="align_level"):
        parse_fusion_section({"align_level": True, "align": "yaw"})
    assert parse_fusion_section({"align_level": True, "align_heading": True, "heading_measurement": True}).align_level


def test_rtklib_pos_and_kfgins_nav_readers():
    from givnav.io import load

    pos = load(data_path("gins", "rtkx_drive0708", "gnss_1934_sf.pos"))
    assert len(pos) == 2197 and pos.frame.kind == "llh" and set(np.unique(pos.extra["q"])) <= {1.0, 2.0, 5.0}
    assert np.degrees(pos.pos[0, 0]) == pytest.approx(40.0966268) and pos.cov[0, 1, 1] == pytest.approx(0.0098995**2)
    nav = load(data_path("gins", "kfgins_matlab_ds2", "truth.nav"))
    assert len(nav) == 3882 and nav.t[0] == pytest.approx(116454.0)


def test_eval_cli_writes_ate_and_eq14_metrics(tmp_path):
    from givnav.cli import main

    d = data_path("vo", "tum_fr1_xyz_textonly")
    assert main(["eval", "--truth", str(d / "groundtruth.txt"), str(d / "freiburg1_xyz-rgbdslam_estimate.txt"), "-o", str(tmp_path)]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())["estimates"]["freiburg1_xyz-rgbdslam_estimate.txt"]
    assert m["ate_rmse_m"] == pytest.approx(0.01347, abs=5e-6)
    assert {"e", "n", "h"} <= set(m["std_m"]) and {"e", "n", "h"} <= set(m["rmse_m"])


def _comma_config(tmp_path, **drop):
    text = comma_toml()
    for section in drop:
        start = text.index(f"[{section}]")
        end = text.find("\n[", start + 1)
        text = text[:start] + (text[end + 1:] if end >= 0 else "")
    p = tmp_path / "run.toml"
    p.write_text(text)
    return p


def test_pipeline_on_real_comma2k19(tmp_path):
    from givnav.pipeline import load_config, run_chain

    cfg, base = load_config(_comma_config(tmp_path))
    res = run_chain(cfg, base, tmp_path / "out", plots=True)
    m = res.metrics
    assert {"spp", "gnss_imu", "vo", "fused", "fused_vo_velocity"} <= set(m)
    # real IMU + u-blox; VO displacements as velocity updates improve on GNSS/IMU
    # (measured 1.81 m vs 2.11 m RMSE H)
    assert m["fused_vo_velocity"]["rmse_m"]["h"] < 0.95 * m["gnss_imu"]["rmse_m"]["h"]
    out = tmp_path / "out"
    for f in ("report.md", "metrics.json", "trajectories.png", "error_cdf.png", "alignment_deviation.png", "fused.kml", "gnss_imu.csv"):
        assert (out / f).exists(), f
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["metrics"]["spp"]["rmse_m"]["h"] > 0


def test_pipeline_skips_missing_streams_and_names_bad_keys(tmp_path):
    from givnav.pipeline import load_config, run_chain

    cfg, base = load_config(_comma_config(tmp_path, imu=True))
    res = run_chain(cfg, base, tmp_path / "out", plots=False)
    assert "gnss_imu" in res.skipped and "IMU" in res.skipped["gnss_imu"] or "imu" in res.skipped["gnss_imu"]
    assert "fused" in res.metrics  # VO still fused with the SPP solution
    assert "Skipped stages" in (tmp_path / "out" / "report.md").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text('[gins]\nfading = 0.9\n')
    cfg, base = load_config(bad)
    with pytest.raises(ConfigError, match="fading"):
        run_chain(cfg, base, tmp_path / "o2", plots=False)
    bad.write_text('[fusion]\nalign_rotation = "gnss"\n')
    with pytest.raises(ConfigError, match="align_rotation: 'gnss' is not 'integrated' or 'reference'"):
        run_chain(*load_config(bad), tmp_path / "o4", plots=False)
    # a missing input skips its stage with a note naming section, key and path (issue 27), as
    # a missing section does; the stages after it say what they lacked
    bad.write_text('[gnss]\nobs = "nope.obs"\nnav = "x"\n[imu]\nfile = "imu.csv"\n')
    cfg, base = load_config(bad)
    res = run_chain(cfg, base, tmp_path / "o3", plots=False)
    assert re.match(r"\[gnss\] obs .*nope.obs does not exist", res.skipped["spp"])
    assert res.skipped["gnss_imu"].startswith("[imu] file") and not res.trajectories
    assert "nope.obs does not exist" in (tmp_path / "o3" / "report.md").read_text()


def test_gins_and_vo_subcommands(tmp_path):
    from givnav.cli import main
    from givnav.io import load, read_orbslam

    seg = data_path("gins", "comma2k19_ex1")
    assert main(["gins", "--comma2k19", str(seg), "-o", str(tmp_path / "nav.csv"), "--gnss-std", "2", "2", "30"]) == 0
    nav = load(tmp_path / "nav.csv")
    assert len(nav) > 500 and nav.cov is not None
    seq = data_path("vo", "sevenscenes_redkitchen_300")
    assert main(["vo", str(seq), "-o", str(tmp_path / "vo.tum"), "--stop", "40", "--quiet"]) == 0
    vo = read_orbslam(tmp_path / "vo.tum")
    assert len(vo) == 40
    frames = (tmp_path / "vo.tum.frames.csv").read_text().splitlines()
    assert frames[0].startswith("index,t,t_gps,state") and len(frames) == 41
    assert main(["gins", "--imu", str(tmp_path / "missing.csv"), "--gnss", str(tmp_path / "nav.csv"), "-o", str(tmp_path / "x.csv")]) == 1


def _fit_in_child(q):
    from givnav import _core

    rows = _fork_rows()
    q.put(_core.visual_fit(rows, VisualFusionConfig().to_core(), [1.0, 2.0], [10.0], [0.3])[0])


def _fork_rows():
    from givnav.fusion.visual import fusion_rows

    truth = _enu_loop(120)
    nav = Trajectory(truth.t, truth.pos + 0.5, truth.frame, name="nav")
    vo = Trajectory(truth.t, truth.pos.copy(), truth.frame, name="vo")
    return fusion_rows(nav, vo, VisualFusionConfig(), REF)[0]


def test_parallel_core_calls_survive_a_fork():
    """Rust's parallel calls build their thread pool per call: after one in the parent, a
    child forked by multiprocessing (the Linux default, which the demo and batch use) runs
    one too instead of waiting forever on threads that were not forked."""
    import multiprocessing as mp

    from givnav import _core

    rows = _fork_rows()
    parent = _core.visual_fit(rows, VisualFusionConfig().to_core(), [1.0, 2.0], [10.0], [0.3])[0]
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=_fit_in_child, args=(q,))
    p.start()
    p.join(60)
    alive = p.is_alive()
    if alive:
        p.kill()
    assert not alive, "the forked child hung in a parallel Rust call"
    assert q.get(timeout=5) == parent


def _body_x_against_course_deg(tr: Trajectory, min_speed_mps: float) -> np.ndarray:
    """Angle [deg] between the body x axis in ENU (from the quaternion) and the horizontal
    velocity, where the speed is above ``min_speed_mps``."""
    x = quat_to_dcm(tr.quat)[:, :, 0]
    v = tr.vel
    m = np.hypot(v[:, 0], v[:, 1]) > min_speed_mps
    d = np.arctan2(x[m, 0], x[m, 1]) - np.arctan2(v[m, 0], v[m, 1])  # azimuths from north
    return np.degrees(np.abs(np.angle(np.exp(1j * d))))


def test_attitude_is_body_to_enu_in_every_global_trajectory(tmp_path):
    """A global trajectory's quaternion is body-to-ENU (`Trajectory`'s convention), whoever made
    it: the KF-GINS truth of dataset 2 (a real vehicle at ~1.5 m/s, roll/pitch/yaw to NED in the
    file) points its body x axis along its velocity (median 1.28 deg off), as do `givnav
    simulate`'s truth and the filter's output. The reader and the simulator stored C_nb as if
    it were body-to-ENU before: the vehicle's x axis was then a median 93 deg off its course."""
    from givnav.io import kfgins, load, save
    from givnav.navsolution import NavSolution
    from givnav.rotations import ned_euler_from_enu_quat, quat_enu_from_ned_euler
    from givnav.sim import scenario as sc

    nav = kfgins.read_nav(data_path("gins", "kfgins_matlab_ds2", "truth.nav"))
    off = _body_x_against_course_deg(nav, 1.0)
    assert len(off) > 3000 and np.median(off) < 2.0  # it drives forward (sideslip, a mounting of a degree)
    sim = sc.build(sc.SCENARIOS["open"](), seed=3)
    assert np.percentile(_body_x_against_course_deg(sim.truth, 0.5), 95) < 5.0  # the walker faces its way
    save(sim.truth.select(slice(None, None, 50)), tmp_path / "truth.csv")
    back = load(tmp_path / "truth.csv")
    np.testing.assert_allclose(np.abs(np.sum(back.quat * sim.truth.quat[::50], axis=1)), 1.0, atol=1e-9)
    rpy = np.radians([[1.0, -2.0, 90.0], [0.0, 0.0, 180.0]])
    np.testing.assert_allclose(ned_euler_from_enu_quat(quat_enu_from_ned_euler(rpy)), np.angle(np.exp(1j * rpy)), atol=1e-12)
    sol = NavSolution(np.arange(2.0), np.tile(REF, (2, 1)), np.zeros((2, 3)), rpy, np.zeros((2, 21)), np.zeros((2, 12)))
    x = quat_to_dcm(sol.trajectory().quat)[:, :, 0]
    np.testing.assert_allclose(x[0], [1.0, 0.0, 0.0], atol=0.05)  # yaw 90 deg: facing east
    np.testing.assert_allclose(x[1], [0.0, -1.0, 0.0], atol=1e-9)  # yaw 180 deg: facing south


def test_attitude_errors_of_an_estimate_against_its_truth(tmp_path, capsys):
    """`evaluate(..., attitude=True)` and `givnav eval --attitude`: roll, pitch and yaw errors of
    the same body, the yaw wrapped across +-180 deg; refused where either side has no attitude or
    a local frame."""
    from givnav.cli import main
    from givnav.evaluation import evaluate
    from givnav.io import save
    from givnav.rotations import quat_enu_from_ned_euler

    n = 200
    t = 1.3e9 + np.arange(n) * 0.5
    llh = np.column_stack([np.full(n, REF[0]), REF[1] + np.arange(n) * 1e-7, np.full(n, REF[2])])
    rpy = np.column_stack([np.zeros(n), np.zeros(n), np.radians(np.linspace(170.0, 190.0, n))])
    truth = Trajectory(t, llh, Frame.llh(), quat=quat_enu_from_ned_euler(rpy), name="truth")
    err = np.column_stack([np.radians(np.where(np.arange(n) % 2, 1.0, -1.0)), np.full(n, np.radians(0.5)),
                           np.radians(np.r_[np.full(n // 2, 2.0), np.full(n - n // 2, -2.0)])])
    est = Trajectory(t[::2], llh[::2], Frame.llh(), quat=quat_enu_from_ned_euler((rpy + err)[::2]), name="est")
    a = evaluate(est, truth, attitude=True)["attitude"]
    assert a["n"] == n // 2
    assert a["rmse_deg"]["roll"] == pytest.approx(1.0, abs=1e-6) and a["rmse_deg"]["pitch"] == pytest.approx(0.5, abs=1e-6)
    assert a["rmse_deg"]["yaw"] == pytest.approx(2.0, abs=1e-6) and a["max_deg"]["yaw"] == pytest.approx(2.0, abs=1e-6)
    assert "attitude" not in evaluate(est, truth)
    with pytest.raises(DataError, match="attitude"):
        evaluate(Trajectory(t, llh, Frame.llh(), name="spp"), truth, attitude=True)
    save(truth, tmp_path / "truth.csv")
    save(est, tmp_path / "est.csv")
    assert main(["eval", "--truth", str(tmp_path / "truth.csv"), str(tmp_path / "est.csv"), "--attitude", "--plots",
                 "-o", str(tmp_path / "ev")]) == 0
    assert "attitude [deg]" in capsys.readouterr().out
    assert (tmp_path / "ev" / "attitude_error.png").stat().st_size > 10_000
    m = json.loads((tmp_path / "ev" / "metrics.json").read_text())["estimates"]["est.csv"]
    assert m["attitude"]["rmse_deg"]["yaw"] == pytest.approx(2.0, abs=1e-6)
    save(Trajectory(t, llh, Frame.llh(), name="spp"), tmp_path / "spp.csv")
    assert main(["eval", "--truth", str(tmp_path / "truth.csv"), str(tmp_path / "spp.csv"), "--attitude"]) == 1
    assert "carries no attitude" in capsys.readouterr().err
    assert main(["eval", "--truth-llh", "34.75", "113.65", "110", str(tmp_path / "est.csv"), "--attitude"]) == 1
    assert "truth carries no attitude" in capsys.readouterr().err
