"""The simulator (issue 7): trajectories and IMU consistent with the mechanization, raw GNSS
written as RINEX and calibrated against the paper's SPP figures, rendered RGB-D frames the
real VO tracks, `givnav simulate` data sets that `givnav run` processes, the quick demo."""
from __future__ import annotations

import json

import numpy as np
import pytest

from givnav import gins, geodesy
from givnav.gins import GinsConfig, GnssFixes


def _spp_h_rmse(key, seed, tmp_path):
    from givnav.evaluation import evaluate
    from givnav.gnss import SppConfig, read_nav, read_obs, solve_spp
    from givnav.sim import scenario as sc

    sim = sc.build(sc.SCENARIOS[key](), seed=seed)
    d = tmp_path / f"{key}{seed}"
    sc.write(sim, d, frames=False)
    # G+C: the constellations the noise model was calibrated with (Galileo is in the files)
    sol = solve_spp(read_obs(d / "obs.rnx"), read_nav(d / "nav.rnx"), SppConfig.smartphone(systems="GC"))
    m = evaluate(sol.to_trajectory(), sim.truth)["rmse_m"]
    return m["h"], m["u"], sol.solved.mean()


def test_noise_free_pedestrian_imu_navigates_back():
    """Hand-held phone walk (bounce, roll/pitch/yaw sway, stops) at 100 Hz: the synthesised
    increments invert the mechanization, so pure INS stays within 1 mm of the walk over 300 s
    (measured 0.02 mm; the physical integrals alone drift 20 cm through coning truncation)."""
    from givnav.sim.imu_synth import kinematics, synthesize
    from givnav.sim.pedestrian import WalkPath

    ref = (np.radians(34.75), np.radians(113.65), 110.0)
    p = WalkPath(laps=2.0)
    t = np.arange(0, 300.0 + 1e-9, 0.01)
    imu = synthesize(p.motion, t, ref)
    llh, v, rpy, _, _ = kinematics(p.motion, t, ref)
    al = gins.Alignment(t[0], llh[0], v[0], rpy[0], "given")
    # pure INS: the synthesis against the mechanization (no zero-velocity updates at the stops)
    r = gins.run(imu, GnssFixes(np.array([t[-1] + 5]), llh[-1:], np.ones((1, 3))), GinsConfig(zupt=False), alignment=al)
    err = geodesy.ecef_to_enu(geodesy.llh_to_ecef(r.llh), llh[0]) - geodesy.ecef_to_enu(geodesy.llh_to_ecef(llh[1:]), llh[0])
    assert np.abs(err).max() < 1e-3
    m = p.motion(t)
    speed = np.hypot(m.neu_dot[:, 0], m.neu_dot[:, 1])
    assert speed.min() < 0.01 and 1.2 < np.median(speed) < 1.45  # stops and a walking pace


def test_constellation_and_rinex_round_trip(tmp_path):
    """Broadcast records written as RINEX 3 and read back put every satellite where the
    simulator did (< 1 mm); BeiDou GEOs stay put; observations survive to the millimetre."""
    from givnav.gnss import ephemeris, read_nav, read_obs
    from givnav.gnss.rinex_write import write_nav3, write_obs3
    from givnav.sim.constellation import ephemerides, nominal_satellites
    from givnav.sim.gnss_raw import IONO_GPS

    t0 = 2400 * 604800.0 + 7200.0
    tabs = ephemerides(nominal_satellites("GEC"), t0, np.random.default_rng(0))
    assert {s: len(v) for s, v in tabs.items()} == {"C": 32, "E": 24, "G": 24}
    write_nav3(tmp_path / "nav.rnx", tabs, IONO_GPS)
    nav = read_nav(tmp_path / "nav.rnx")
    assert np.allclose(nav.iono_gps, IONO_GPS, rtol=1e-4)
    for s, tab in tabs.items():
        idx = np.arange(len(tab))
        tq = np.full(idx.size, t0 + 900.0)
        p0, c0 = ephemeris.sat_state(tab, idx, tq, tab.prn)
        j, back = ephemeris.select(nav.tables[s], tab.prn, tq)
        p1, c1 = ephemeris.sat_state(back, j, tq, tab.prn)
        assert np.abs(p1 - p0).max() < 1e-3 and np.abs(c1 - c0).max() * 3e8 < 1e-3
    geo = tabs["C"]
    p_a, _ = ephemeris.sat_state(geo, np.arange(5), np.full(5, t0), geo.prn[:5])
    p_b, _ = ephemeris.sat_state(geo, np.arange(5), np.full(5, t0 + 6 * 3600.0), geo.prn[:5])
    la, lb = geodesy.ecef_to_llh(p_a), geodesy.ecef_to_llh(p_b)
    assert np.degrees(np.abs(la[:, :2] - lb[:, :2])).max() < 0.1  # geostationary over 6 h
    vals = np.array([[21000000.123, -1234.567, 41.25], [22000000.456, 987.654, 33.0]])
    write_obs3(tmp_path / "obs.rnx", np.array([t0 + 0.4299102, t0 + 1.4299102]),
               {"G": (["C1C", "D1C", "S1C"], np.array([0, 1]), np.array([5, 7]), vals)})
    o = read_obs(tmp_path / "obs.rnx")
    assert np.allclose(o.t - t0, [0.4299102, 1.4299102], atol=1e-7)
    assert np.allclose(o.blocks["G"].values, vals, atol=1e-3)


def test_spp_on_simulated_rinex_matches_the_paper_figures(tmp_path):
    """Calibration of the sensors, checked on the outcome: SPP from the simulated RINEX gives
    the paper's satellite-positioning figures within +-20 % (Table 3 averages: 5.81 m open,
    10.68 m obstructed), vertical far worse. Measured over seeds 1-6: open 5.68 m (court) /
    5.86 m (field), obstructed 9.39 / 10.19 m; vertical 10.6 / 26 m. Three court seeds here."""
    open_ = [_spp_h_rmse("open", s, tmp_path) for s in (1, 2, 3)]
    obst = [_spp_h_rmse("obstructed", s, tmp_path) for s in (1, 2, 3)]
    h_open, h_obst = np.mean([r[0] for r in open_]), np.mean([r[0] for r in obst])
    assert 0.8 * 5.81 <= h_open <= 1.2 * 5.81, h_open
    assert 0.8 * 10.68 <= h_obst <= 1.2 * 10.68, h_obst
    assert np.mean([r[1] for r in open_]) > 1.5 * h_open and np.mean([r[1] for r in obst]) > 1.5 * h_obst
    assert min(r[2] for r in open_ + obst) >= 0.97


def test_rendered_frames_feed_the_real_vo():
    """The VO front end on rendered daylight and dim frames: all tracked (dim: drops only),
    ATE a few centimetres over 20 s; dim light yields fewer ORB corners."""
    import cv2

    from givnav.evaluation.ate import ate
    from givnav.sim import scenario as sc
    from givnav.trajectory import Frame, Trajectory
    from givnav.vo import VoConfig, run_vo

    corners = {}
    for key in ("open", "obstructed"):
        sim = sc.build(sc.SCENARIOS[key](), seed=2)
        res = run_vo(sim.camera, sim.camera.camera, VoConfig(n_features=400), stop=150)
        # frames the dim camera drops are not in the sequence (their time is a gap)
        assert res.tracked.sum() >= 150 - 1
        tr = res.trajectory()
        truth = sim.camera.truth()
        m = np.isin(truth.t, tr.t)
        assert ate(tr, Trajectory(truth.t[m], truth.pos[m], Frame.local("ground"))).rmse_m < 0.10
        frame = sim.camera.read(0)
        assert frame.depth_raw.dtype == np.uint16 and 0.5 <= frame.depth_raw[frame.depth_raw > 0].min() / 1000.0
        corners[key] = len(cv2.FastFeatureDetector_create(20).detect(frame.gray))
    assert corners["obstructed"] < 0.8 * corners["open"], corners


def test_simulate_writes_a_data_set_that_givnav_run_processes(tmp_path):
    from givnav.cli import main

    d = tmp_path / "sim"
    assert main(["simulate", "--scenario", "obstructed", "--seed", "3", "--laps", "0.4", "-o", str(d), "--quiet"]) == 0
    for f in ("obs.rnx", "nav.rnx", "imu.csv", "truth.csv", "run.toml", "rgbd/associations.txt", "rgbd/camera.yaml"):
        assert (d / f).exists(), f
    assert len(list((d / "rgbd" / "depth").glob("*.png"))) > 100
    out = tmp_path / "out"
    assert main(["run", str(d / "run.toml"), "-o", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert {"spp", "gnss_imu", "fused"} <= set(m["metrics"])
    assert m["metrics"]["gnss_imu"]["rmse_m"]["h"] < m["metrics"]["spp"]["rmse_m"]["h"]
    assert main(["simulate", "--scenario", "drive", "--duration", "60", "-o", str(tmp_path / "drive")]) == 0
    assert main(["gins", "--kfgins", str(tmp_path / "drive" / "drive.yaml"), "-o", str(tmp_path / "drive.nav")]) == 0


def test_quick_demo_writes_tables_and_metrics(tmp_path):
    """`givnav demo --quick`: two one-lap walks (open, obstructed) through every stage; the
    metrics.json schema of issue 7 and the Table 2/3 layout. The full six-run demo is the
    README's main job (numbers in the closing notes)."""
    from givnav.cli import main

    assert main(["demo", "--quick", "--no-plots", "-o", str(tmp_path)]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert len(m["runs"]) == 2 and set(m["groups"]) == {"open", "obstructed"}
    for r in m["runs"]:
        assert {"name", "group", "spp", "gnss_imu", "fused", "improvement_pct"} <= set(r)
        assert {"rmse_vs_spp", "rmse_vs_gnss_imu", "std_vs_spp", "std_vs_gnss_imu"} <= set(r["improvement_pct"])
        for sol in ("spp", "gnss_imu", "fused"):
            for k in ("std_m", "rmse_m"):
                assert {"e", "n", "h"} <= set(r[sol][k])
        assert r["vo"]["tracked"] >= 0.9 * r["vo"]["frames"]
        # the integrated solution must beat the raw fixes (measured, not assumed)
        assert r["gnss_imu"]["rmse_m"]["h"] < r["spp"]["rmse_m"]["h"]
        # one lap is a short, noisy alignment: the fusion must still not fall more than 5 %
        # below GNSS/IMU (measured: First 3.32 vs 4.28 m, Fourth 3.22 vs 3.19 m; Fourth was
        # 4.07 m, 28 % worse, while the yaw was fitted to the fixes alone)
        assert r["fused"]["rmse_m"]["h"] <= 1.05 * r["gnss_imu"]["rmse_m"]["h"], (r["name"], r["fused"]["rmse_m"])
    assert (tmp_path / "tables.md").read_text().count("Average") == 4
    assert (tmp_path / "first" / "obs.rnx").exists()
    # one orchestrator: `givnav simulate` + `givnav run` give that demo run's figures
    sim = tmp_path / "sim_first"
    assert main(["simulate", "--scenario", "open", "--seed", "1", "--laps", "1", "-o", str(sim), "--quiet"]) == 0
    assert main(["run", str(sim / "run.toml"), "-o", str(tmp_path / "run_first"), "--no-plots"]) == 0
    alone = json.loads((tmp_path / "run_first" / "metrics.json").read_text())["metrics"]
    first = next(r for r in m["runs"] if r["name"] == "First")
    for sol in ("spp", "gnss_imu", "fused", "fused_vo_velocity"):
        assert alone[sol]["rmse_m"]["h"] == pytest.approx(first[sol]["rmse_m"]["h"], rel=1e-9, abs=1e-9), sol
    # --vo-set reaches the run's tracker (here the opt-in ORB pyramid correction), and a key
    # the tracker does not have is refused before any work
    from givnav.pipeline.demo import simulate_and_process

    r = simulate_and_process(("First", "open", 1, str(tmp_path / "vo_set"), 0.97, False, 1.0, False, False,
                              {"orb_pyramid_correction": True}))
    assert r["gnss_imu"]["rmse_m"]["h"] == pytest.approx(first["gnss_imu"]["rmse_m"]["h"], rel=1e-12)
    assert r["fused"]["rmse_m"]["h"] != pytest.approx(first["fused"]["rmse_m"]["h"], rel=1e-6)
    assert main(["demo", "--quick", "--vo-set", "no_such_key=1", "-o", str(tmp_path / "bad")]) != 0
    assert not (tmp_path / "bad" / "first").exists()


def test_a_poor_camera_does_not_pull_the_fusion_below_gnss_imu(tmp_path):
    """The worse-camera scenario (soft optics, blur, twice the depth noise, dropped frames:
    `Lighting.poor_camera`) through the demo's pipeline: the VO loses track and is no better
    than GNSS/IMU, and the fused result must stay within 5 % of GNSS/IMU. Measured on one lap,
    seeds 1-4: fused / GNSS/IMU = 0.80, 0.99, 0.88, 0.88 (0.92, 0.99, 0.73, 0.83 before the
    alignment took its rotation from the integrated navigation and the filter a constant
    navigation error; before re-alignment to the integrated navigation after a loss, three
    full-length runs were 40 %, -14 % and 18 % worse)."""
    from givnav.pipeline.demo import simulate_and_process

    r = simulate_and_process(("Poor", "poor-camera", 1, str(tmp_path), 0.97, False, 1.0))
    assert r["vo"]["tracked"] < r["vo"]["frames"]  # the camera does lose track
    assert r["fused"]["rmse_m"]["h"] <= 1.05 * r["gnss_imu"]["rmse_m"]["h"], (r["fused"]["rmse_m"], r["gnss_imu"]["rmse_m"])


def test_fused_beats_gnss_imu_on_full_walks_through_the_pipeline(tmp_path):
    """The paper's claim (Table 3), through the demo's own pipeline on two of its full-length
    runs (First: open court, seed 1; Fourth: obstructed court, seed 4), both at once on two
    processes. Measured: fused 1.44 vs GNSS/IMU 2.02 m, and 2.88 vs 3.46 m (1.53 and 3.26
    before the alignment pinned the VO in mid-segment, issue #26; 1.52 and 3.31 before the
    alignment's rotation from the integrated navigation and the constant navigation error in
    the filter). Asserted 10 % below GNSS/IMU (measured 29 % and 17 %).

    The smoothed fusion (issue #26 item 3) runs against the RTS-smoothed GNSS/IMU: measured
    1.58 m against the better input's 1.78 (aligned VO), and 2.97 against 3.01 (aligned VO)
    (1.52 and 3.00 with the Cholesky RTS gain that jumped with rounding, `visual.rs`);
    against the causal GNSS/IMU it gave 1.46 and 2.95 m, but lost on average over the demo's
    18 walks and the accuracy matrix's 120 (see `stages.run_fusion`)."""
    from concurrent.futures import ProcessPoolExecutor

    from givnav.pipeline.demo import simulate_and_process

    jobs = [("First", "open", 1, str(tmp_path), 0.97, False, None, True),
            ("Fourth", "obstructed", 4, str(tmp_path), 0.97, False, None, True)]
    with ProcessPoolExecutor(max_workers=2) as pool:
        recs = list(pool.map(simulate_and_process, jobs))
    for r in recs:
        h = {k: r[k]["rmse_m"]["h"] for k in ("fused", "gnss_imu", "spp", "vo", "fused_smoothed")}
        assert h["fused"] < 0.9 * h["gnss_imu"] and h["gnss_imu"] < h["spp"], (r["name"], h)
        assert h["fused_smoothed"] <= min(h["vo"], h["gnss_imu"]), (r["name"], h)
    first = {k: recs[0][k]["rmse_m"]["h"] for k in ("vo", "gnss_imu", "fused_smoothed")}
    assert first["fused_smoothed"] < 0.9 * min(first["vo"], first["gnss_imu"]), first


def test_a_simulated_phone_log_runs_the_chain_like_its_rinex_twin(tmp_path):
    """`givnav simulate --phone-log` writes GNSS and IMU as one GnssLogger log (Raw lines
    inverting the reader's clock arithmetic; UncalAccel/UncalGyro with boot-clock stamps,
    jitter and an asynchronous accelerometer). Through [phone] log it gives the RINEX + CSV
    twin's figures: SPP to 1e-3 (measured 9.0677 vs 9.0674 m), GNSS/IMU within 10 % (6.94 vs
    7.04 m: the phone's stamp jitter)."""
    from givnav.cli import main

    out = {}
    for key, extra in (("rinex", []), ("phone", ["--phone-log"])):
        d = tmp_path / key
        assert main(["simulate", "--scenario", "obstructed", "--seed", "3", "--laps", "0.4", "-o", str(d), "--quiet",
                     "--no-frames", *extra]) == 0
        toml = (d / "run.toml").read_text()
        toml = toml[: toml.index("[vo]")] + toml[toml.index("[fusion]"):]  # no frames written: GNSS/IMU only
        (d / "run.toml").write_text(toml)
        assert main(["run", str(d / "run.toml"), "-o", str(d / "out")]) == 0
        out[key] = json.loads((d / "out" / "metrics.json").read_text())["metrics"]
    assert "[phone]" in (tmp_path / "phone" / "run.toml").read_text()
    a, b = out["rinex"], out["phone"]
    assert b["spp"]["rmse_m"]["h"] == pytest.approx(a["spp"]["rmse_m"]["h"], rel=1e-3)
    assert b["gnss_imu"]["rmse_m"]["h"] == pytest.approx(a["gnss_imu"]["rmse_m"]["h"], rel=0.10)


def test_simulated_vo_turns_its_camera_with_its_heading_error():
    """The VO-level simulator's keyframe orientations carry the heading error its positions
    carry: the rotation taking a keyframe's true camera attitude to its VO one is the rotation
    taking the true step into it to the VO's step (no scale, walk or noise here), and it turns
    by the simulated yaw-rate bias over the walk (a VO heading measurement needs this; before,
    every keyframe had its start frame's orientation)."""
    from givnav.rotations import quat_to_dcm
    from givnav.sim import scenario as sc
    from givnav.sim.vo import BODY_FROM_CAM, VoErrorModel, simulate_vo

    d = sc.build(sc.SCENARIOS["field-open"](), seed=3)
    truth = d.truth.to_enu(tuple(d.truth.pos[0]))
    model = VoErrorModel(keyframe_jitter_s=0.0, scale_std=0.0, yaw_rate_rw=0.0, yaw_rate_bias_std=1e-3,
                         pos_rw_m_per_sqrt_m=0.0, noise_m=0.0)
    vo = simulate_vo(truth, model, seed=5)
    near = np.clip(np.searchsorted(truth.t, vo.t), 0, len(truth) - 1)
    true_cam = quat_to_dcm(truth.quat[near]) @ BODY_FROM_CAM
    turn = quat_to_dcm(vo.quat) @ np.transpose(true_cam, (0, 2, 1))  # true ENU -> VO local, per keyframe
    p_true = np.column_stack([np.interp(vo.t, truth.t, truth.pos[:, k]) for k in range(3)])
    step_vo = np.einsum("nij,nj->ni", turn[1:], np.diff(p_true, axis=0))
    assert np.allclose(step_vo, np.diff(vo.pos, axis=0), atol=1e-9)
    # the heading error about the vertical, growing at one constant rate (the first keyframe's
    # turn is the start frame's: no heading error there yet)
    rz = np.transpose(turn[0]) @ turn  # ENU -> ENU: the heading error at each keyframe
    assert np.allclose(rz[:, 2, 2], 1.0, atol=1e-9)
    yaw = np.unwrap(np.arctan2(rz[:, 1, 0], rz[:, 0, 0]))
    rate = np.polyfit(vo.t - vo.t[0], yaw, 1)[0]
    assert abs(rate) > 1e-5 and np.allclose(yaw, rate * (vo.t - vo.t[0]), atol=1e-9)
