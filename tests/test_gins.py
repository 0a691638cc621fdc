"""GNSS/IMU filter: bindings' error handling, real phone-grade data (comma2k19), outages."""
from __future__ import annotations

import numpy as np
import pytest

import givnav
from givnav import _core, gins
from givnav.gins import GinsConfig, GnssFixes, ImuLog
from givnav.gins.config import BMI260
from tests.conftest import data_path


def _comma():
    from givnav.io import comma2k19 as cm

    seg = data_path("gins", "comma2k19_ex1")
    t, g, a = cm.read_imu(seg)
    ub = cm.read_ublox(seg)
    return ImuLog.from_rates(t, g, a), ub, cm.read_truth(seg)


def _h_rmse(tr, truth):
    ref = truth.to_llh().pos[0]
    te, e = truth.to_enu(ref), tr.to_enu(ref)
    m = (e.t >= te.t[0]) & (e.t <= te.t[-1])
    tru = np.column_stack([np.interp(e.t[m], te.t, te.pos[:, i]) for i in range(3)])
    d = e.pos[m] - tru
    return float(np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2)))


def test_bmi260_preset_units():
    core = GinsConfig(imu=BMI260).to_core().as_dict()
    # 0.008 dps/sqrt(Hz) = 1.396e-4 rad/sqrt(s); 160 ug/sqrt(Hz) = 1.569e-3 m/s/sqrt(s)
    assert core["arw_rad_per_sqrt_s"] == pytest.approx(np.radians(0.008), rel=1e-9)
    assert core["vrw_mps_per_sqrt_s"] == pytest.approx(160e-6 * 9.80665, rel=1e-9)
    assert core["accel_bias_std_mps2"] == pytest.approx(0.020 * 9.80665)
    assert core["gyro_scale_std"] == pytest.approx(0.004)


def test_comma2k19_filter_no_worse_than_ublox():
    imu, ub, truth = _comma()
    fixes = GnssFixes.from_trajectory(ub, default_std_m=(2.0, 2.0, 30.0), default_vel_std_mps=0.2)
    base = _h_rmse(ub, truth)
    ekf = gins.run(imu, fixes, GinsConfig(adaptive=False))
    akf = gins.run(imu, fixes, GinsConfig(adaptive=True))
    assert ekf.accepted_fraction > 0.95
    h_ekf = _h_rmse(ekf.trajectory(at=ub.t), truth)
    h_akf = _h_rmse(akf.trajectory(at=ub.t), truth)
    # measured here: u-blox 2.09 m (a ~2 m north offset to the camera reference dominates),
    # EKF 2.02 m, AKF 1.84 m (its position R kept above 0.1x the stated variance)
    assert h_ekf <= base
    assert h_akf <= base
    assert np.isfinite(akf.llh).all() and np.all(akf.std[:, :9] > 0)


def test_comma2k19_outage_bridging():
    imu, ub, truth = _comma()
    fixes = GnssFixes.from_trajectory(ub, default_std_m=(2.0, 2.0, 30.0), default_vel_std_mps=0.2)
    cut = fixes.with_outages(every_s=30.0, length_s=10.0, start_after_s=15.0)
    assert len(cut.t) < len(fixes.t) - 150
    r = gins.run(imu, cut, GinsConfig(adaptive=False))
    # 10 s of phone-grade coasting every 30 s at highway speed: measured 1.97 m horizontal RMSE
    # over the whole track (u-blox with no outage: 2.09 m); 3 m leaves room for platform noise
    assert _h_rmse(r.trajectory(), truth) < 3.0


def _tiny_inputs():
    t = np.arange(0, 2, 0.01) + 1e9
    imu = np.zeros((t.size, 7))
    imu[:, 0] = t
    imu[:, 6] = -9.8 * 0.01
    gnss = np.array([[t[50], 0.6, 1.0, 10.0, 1.0, 1.0, 2.0]])
    return imu, gnss, np.empty((0, 7)), t[1], [0.6, 1.0, 10.0, 0, 0, 0, 0, 0, 0]


@pytest.mark.parametrize("defect", ["nan", "backwards", "columns", "badstd"])
def test_bad_input_raises_givnav_errors(defect):
    imu, gnss, vel, t0, init = _tiny_inputs()
    if defect == "nan":
        imu[10, 3] = np.nan
    elif defect == "backwards":
        imu[20, 0] = imu[19, 0]
    elif defect == "columns":
        imu = np.ascontiguousarray(imu[:, :6])
    elif defect == "badstd":
        gnss[0, 4] = 0.0
    with pytest.raises(givnav.DataError):
        _core.gins_run(imu, gnss, vel, t0, init, GinsConfig().to_core())


def test_bad_config_raises_config_error():
    si = GinsConfig().to_core().as_dict()
    noise = {k: si[k] for k in ("arw_rad_per_sqrt_s", "vrw_mps_per_sqrt_s", "gyro_bias_std_rad_s", "accel_bias_std_mps2",
                                "gyro_scale_std", "accel_scale_std")}
    with pytest.raises(givnav.ConfigError, match="fading factor"):
        _core.GinsCoreConfig(**noise, fading_b=1.5)
    with pytest.raises(givnav.ConfigError, match="corr_time"):
        _core.GinsCoreConfig(**noise, corr_time_s=-1.0)
    with pytest.raises(givnav.ConfigError, match="adaptive"):
        _core.GinsCoreConfig(**noise, adaptive="sage-husa")
    with pytest.raises(givnav.ConfigError, match="unknown.*'fading'.*did you mean 'fading_b'"):
        GinsConfig.from_dict({"fading": 0.9})


def test_wrong_accel_units_are_caught():
    imu, *_ = _tiny_inputs()
    log = ImuLog(imu[:, 0], imu[:, 1:4], imu[:, 4:7] / 9.8)  # in g, not m/s^2
    with pytest.raises(givnav.DataError, match="far from g"):
        log.check()


def _static_log(lat=0.6, lon=1.0, h=10.0):
    """A level, north-facing IMU at rest for 60 s at 100 Hz with 1 Hz fixes at the same point:
    (ImuLog, fixes, the alignment given)."""
    dt = 0.01
    t = 1e9 + np.arange(0, 60, dt)
    g = _core.normal_gravity(lat, h)
    we = 7.2921151467e-5
    imu = np.zeros((t.size, 7))
    imu[:, 0] = t
    imu[:, 1] = we * np.cos(lat) * dt
    imu[:, 3] = -we * np.sin(lat) * dt
    imu[:, 6] = -g * dt
    fixes = GnssFixes(t[100::100], np.tile([lat, lon, h], (t[100::100].size, 1)), np.tile([1.0, 1.0, 2.0], (t[100::100].size, 1)))
    al = gins.Alignment(t[0], np.array([lat, lon, h]), np.zeros(3), np.zeros(3), "given")
    return ImuLog(t, imu[:, 1:4], imu[:, 4:7]), fixes, al


def test_static_filter_stays_put_and_estimates_stay_finite():
    # at rest with fixes at the same point: no drift, no NaN
    lat, lon, h = 0.6, 1.0, 10.0
    imu, fixes, al = _static_log(lat, lon, h)
    r = gins.run(imu, fixes, GinsConfig(), alignment=al)
    d_n = (r.llh[-1, 0] - lat) * 6.37e6
    d_e = (r.llh[-1, 1] - lon) * 6.37e6 * np.cos(lat)
    assert abs(d_n) < 0.05 and abs(d_e) < 0.05 and abs(r.llh[-1, 2] - h) < 0.05
    assert np.isfinite(r.std).all()


def test_noise_free_synthesis_navigates_back_300s_200hz():
    """Issue 4: noise-free IMU synthesised from a known trajectory must navigate back to it,
    < 1 mm position drift over 300 s at 200 Hz (pure INS, no GNSS)."""
    from givnav import geodesy
    from givnav.gins.config import ImuSpec
    from givnav.sim.walk import WalkScenario, simulate_walk

    zero = ImuSpec("noise-free", 0, 0, 0, 0, 0, 0)
    d = simulate_walk(WalkScenario(imu=zero, laps=6.0, imu_rate_hz=200.0), seed=0)
    tr = d.truth
    v = tr.vel[0]
    init = [*tr.pos[0], v[1], v[0], -v[2], 0.0, 0.0, np.pi / 2 - np.arctan2(v[1], v[0])]
    out = _core.gins_run(d.imu.as_array(), np.empty((0, 7)), np.empty((0, 7)), tr.t[0], init, GinsConfig(zupt=False).to_core(), 1)
    nav = out.nav
    assert nav[-1, 0] - tr.t[0] >= 300.0
    ref = tr.pos[0]
    est = geodesy.ecef_to_enu(geodesy.llh_to_ecef(nav[:, 1:4]), ref)
    true = geodesy.ecef_to_enu(geodesy.llh_to_ecef(tr.pos), ref)
    true_i = np.column_stack([np.interp(nav[:, 0], tr.t, true[:, i]) for i in range(3)])
    assert np.max(np.linalg.norm(est - true_i, axis=1)) < 1e-3


def test_streaming_in_chunks_matches_the_batch_run():
    """Issue 4: the streaming API (push IMU/GNSS, pull state) is the batch filter fed in
    pieces; on the comma2k19 log, chunks of 37 IMU samples give the batch trajectory to
    rounding (the same arithmetic in the same order), with the covariance once per 20 ms (the
    default) and at every sample. The stream's state() brings the covariance to its time;
    the batch's last output row carries it as of its last 20 ms block (measured 1.2 % apart in
    std), so the std is the same to rounding at every sample only."""
    imu, ub, _ = _comma()
    fixes = GnssFixes.from_trajectory(ub, default_std_m=(2.0, 2.0, 30.0), default_vel_std_mps=0.2)
    # the stream takes the IMU spec's priors as given (refining them needs the whole log)
    base = GinsConfig(sensor_priors_from_data=False)
    # r_floor_rel_vel "auto": the stream resolves it on its first fixes as the batch run does
    assert fixes.vel_std_assumed
    for cfg in (base, base.with_(cov_interval_s=0.0), base.with_(r_floor_rel_vel="auto")):
        batch = gins.run(imu, fixes, cfg)
        al = batch.alignment
        s = gins.GinsStream(al, cfg, nominal_dt_s=float(np.median(np.diff(imu.t))))
        s.push_fixes(fixes.select(fixes.t > al.t0))
        rows = []
        for i in range(0, imu.t.size, 37):
            sl = slice(i, i + 37)
            rows.append(s.push_imu(gins.ImuLog(imu.t[sl], imu.dtheta[sl], imu.dvel[sl])))
        nav = np.vstack(rows)
        assert nav.shape[0] == batch.t.size
        assert np.max(np.abs(nav[:, 1:3] - batch.llh[:, :2])) * 6.4e6 < 1e-6  # metres
        st = s.state()
        assert st.t == batch.t[-1]
        if cfg.cov_interval_s == 0.0:
            assert np.allclose(st.std, batch.std[-1], rtol=1e-9)
        else:
            assert np.allclose(st.std, batch.std[-1], rtol=0.02)
        assert np.allclose(st.cov, st.cov.T) and np.all(np.linalg.eigvalsh(st.cov) > -1e-12)
        ups = s.take_updates()
        assert ups.shape == batch.updates.shape and s.counters["late"] == 0
        assert np.array_equal(ups[:, :4], batch.updates[:, :4])  # t, kind, status, NIS
        # a fix for a time already passed is counted, not applied
        s.push_fixes(fixes.select(np.arange(fixes.t.size) == 3))
        assert s.counters["late"] == 2  # the position fix and its velocity


def _drive_errors(d, r):
    from givnav import geodesy

    ref = d.llh[0]
    est = geodesy.ecef_to_enu(geodesy.llh_to_ecef(r.llh), ref)
    tru = geodesy.ecef_to_enu(geodesy.llh_to_ecef(d.llh), ref)
    return est - np.column_stack([np.interp(r.t, d.t, tru[:, i]) for i in range(3)])


def test_noise_free_vehicle_drive_navigates_back():
    """The 6-DoF synthesis (turns, hills, roll/pitch, 10-22 m/s) against the mechanization:
    pure INS over 300 s at 200 Hz stays within 1 mm (measured 0.04 mm)."""
    from givnav.gins.config import ImuSpec
    from givnav.sim.drive import DriveScenario, simulate_drive

    d = simulate_drive(DriveScenario(duration_s=300.0, imu=ImuSpec("noise-free", 0, 0, 0, 0, 0, 0)), seed=1)
    al = gins.Alignment(d.t[0], d.llh[0], d.v_ned[0], d.rpy[0], "given")
    no_fixes = GnssFixes(np.array([d.t[-1] + 1.0]), d.llh[-1:], np.ones((1, 3)))
    r = gins.run(d.imu, no_fixes, GinsConfig(), alignment=al)
    assert r.t[-1] - r.t[0] >= 299.0
    assert np.abs(_drive_errors(d, r)).max() < 1e-3


def test_tactical_drive_with_rtk_reaches_centimetres():
    """Issue 4 accuracy: tactical-grade IMU (1 deg/h, 0.1 mg), 1 Hz RTK fixes with 1 cm noise,
    lever arm 1.2 m, the plain EKF as KF-GINS runs it: measured 1.05 cm horizontal RMSE over
    10 minutes (the fixes' own noise is 1.4 cm horizontal). 2 cm allows other seeds."""
    from givnav.gins.config import TACTICAL
    from givnav.sim.drive import DriveScenario, simulate_drive

    d = simulate_drive(DriveScenario(duration_s=600.0), seed=1)
    al = gins.Alignment(d.t[0], d.llh[0], d.v_ned[0], d.rpy[0], "given")
    cfg = GinsConfig(imu=TACTICAL, adaptive=False, gate_chi2=0.0, lever_arm_m=d.scenario.lever_arm_m,
                     init_pos_std_m=(0.05, 0.05, 0.1), init_vel_std_mps=(0.05,) * 3, init_att_std_deg=(0.1, 0.1, 0.5))
    r = gins.run(d.imu, d.fixes, cfg, alignment=al)
    err = _drive_errors(d, r)
    h_rms = np.sqrt(np.mean(err[:, 0] ** 2 + err[:, 1] ** 2))
    assert h_rms < 0.02
    assert np.sqrt(np.mean(err[:, 2] ** 2)) < 0.03
    # issue 14: the covariance propagated once per 50 ms (mechanization at every 5 ms sample)
    # keeps the accuracy within 3 % (measured identical to 0.1 mm over 30 min, two seeds)
    fast = gins.run(d.imu, d.fixes, cfg.with_(cov_interval_s=0.05), alignment=al)
    e2 = _drive_errors(d, fast)
    assert abs(np.sqrt(np.mean(e2[:, 0] ** 2 + e2[:, 1] ** 2)) - h_rms) <= 0.03 * h_rms


def test_kfgins_yaml_runs_as_is_and_writes_nav(tmp_path):
    """Issue 4: `givnav gins --kfgins CONFIG.yaml` on a KF-GINS-format data set (a simulated
    10-minute tactical drive written as KF-GINS files): every IMU epoch in the .nav, centimetre
    accuracy against the truth .nav (measured 1.0 cm horizontal on the full 56-minute run)."""
    from givnav import geodesy
    from givnav.cli import main
    from givnav.gins.kfgins_run import write_dataset
    from givnav.io.kfgins import read_nav
    from givnav.sim.drive import DriveScenario, simulate_drive

    d = simulate_drive(DriveScenario(duration_s=600.0), seed=2)
    yaml_path = write_dataset(d, tmp_path)
    out = tmp_path / "out.nav"
    assert main(["gins", "--kfgins", str(yaml_path), "-o", str(out)]) == 0
    est, tru = read_nav(out), read_nav(tmp_path / "drive_truth.nav")
    assert len(est) == d.imu.t.size  # every IMU epoch after the start
    assert np.all(est.extra["week"] == 0)
    ref = tru.pos[0]
    e = geodesy.ecef_to_enu(geodesy.llh_to_ecef(est.pos), ref)
    t = geodesy.ecef_to_enu(geodesy.llh_to_ecef(tru.pos), ref)
    err = np.column_stack([np.interp(tru.t, est.t, e[:, i]) for i in range(3)]) - t
    assert np.sqrt(np.mean(err[:, 0] ** 2 + err[:, 1] ** 2)) < 0.02
    # the same files through --imu/--gnss with a TOML config give the same filter
    toml = tmp_path / "g.toml"
    toml.write_text('[gins]\nimu = "tactical"\nadaptive = false\ngate_chi2 = 0.0\nlever_arm_m = [0.2, -0.1, -1.2]\n')
    out2 = tmp_path / "out2.csv"
    assert main(["gins", "--imu", str(tmp_path / "drive_imu.txt"), "--gnss", str(tmp_path / "drive_gnss.txt"),
                 "--config", str(toml), "--every-imu-epoch", "-o", str(out2)]) == 0
    from givnav.io import load

    e2 = geodesy.ecef_to_enu(load(out2).to_ecef().pos, ref)  # at the GNSS epochs, course-aligned start
    err2 = np.column_stack([np.interp(tru.t, load(out2).t, e2[:, i]) for i in range(3)]) - t
    late = tru.t > tru.t[0] + 60.0
    assert np.sqrt(np.mean(err2[late, 0] ** 2 + err2[late, 1] ** 2)) < 0.05


def test_kfgins_readers_on_kfgins_matlab_dataset2():
    """The 13-column KF-GINS-Matlab GNSS file (positions in degrees despite its README) and the
    truth .nav of dataset 2: 203 fixes on whole seconds (with gaps), 3,882 truth rows, fixes
    within a metre of the truth."""
    from givnav import geodesy
    from givnav.io import kfgins

    root = data_path("gins", "kfgins_matlab_ds2")
    g = kfgins.read_gnss(root / "GNSS-POSVEL.txt")
    tru = kfgins.read_nav(root / "truth.nav")
    assert len(g.t) == 203 and g.vel_ned is not None and len(tru) == 3882
    assert np.all(np.diff(g.t) >= 1.0) and np.allclose(g.t, np.round(g.t))
    ref = tru.pos[0]
    e = geodesy.ecef_to_enu(geodesy.llh_to_ecef(g.llh), ref)
    t = geodesy.ecef_to_enu(geodesy.llh_to_ecef(tru.pos), ref)
    m = (g.t >= tru.t[0]) & (g.t <= tru.t[-1])
    d = e[m] - np.column_stack([np.interp(g.t[m], tru.t, t[:, i]) for i in range(3)])
    assert np.median(np.hypot(d[:, 0], d[:, 1])) < 1.0


def test_kfgins_config_errors_name_the_key(tmp_path):
    from givnav.gins import kfgins_config as kfgins

    p = tmp_path / "bad.yaml"
    p.write_text('imupath: "a.txt"\ngnsspath: "b.txt"\ninitpos: [30, 114]\n')
    with pytest.raises(givnav.GivnavError, match="imunoise"):
        kfgins.read_config(p)
    p.write_text("imupath: [unclosed\n")
    with pytest.raises(givnav.GivnavError, match="bad.yaml"):
        kfgins.read_config(p)


RTKX_MOUNTING = ("-179.364", "6.760", "-174.612")  # the author's rotation in givnav's convention (PROVENANCE)


def _rtkx():
    from givnav.io import load
    from givnav.io.imu import read_imu

    root = data_path("gins", "rtkx_drive0708")
    return root, read_imu(root / "imu_1934.csv"), GnssFixes.from_trajectory(load(root / "gnss_1934_sf.pos"))


def _rtkx_config(**kw) -> GinsConfig:
    from givnav.gins.config import ICM45686

    return GinsConfig(imu=ICM45686, mounting_rpy_deg=tuple(map(float, RTKX_MOUNTING)), lever_arm_m=(0.0, -0.05, 0.0), **kw)


def test_rtkx_real_consumer_imu_takes_the_rtk_fixes_and_follows_them():
    """Issue 19: the real MEMS IMU of rtkx_drive0708 with its RTK fixes (author's mounting,
    lever arm and -0.125 s logging delay). Before: 20 of 2037 fixes accepted, 20 m RMS off
    them. Measured now: 100 % accepted, 2.3 cm horizontal RMS at the antenna; targets 98 % and
    5 cm. The adaptive R adapts only where the measurement dominates the innovation, so on
    these 1 cm fixes it mostly keeps the nominal R and never falls back."""
    from givnav.gins.outages import antenna_errors

    _, imu, fixes = _rtkx()
    r = gins.run(imu, fixes, _rtkx_config())
    assert r.accepted_fraction >= 0.98
    _, d = antenna_errors(r.forward, fixes, (0.0, -0.05, 0.0))
    assert np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2)) <= 0.05
    assert r.counters["fallbacks_pos"] == 0 and r.counters["zupt"] > 100
    assert r.alignment.static is not None and r.alignment.static.duration_s > 30.0


def test_rtkx_outage_drift_causal_ekf_and_smoothed(tmp_path):
    """Issue 19/14 targets on the 8 outages of 15 s every 60 s (`--outages 60:15`) with ZUPT +
    NHC: causal mean drift at the end <= 5.5 m (GNSS_IMU on the same windows 5.55 m with ZUPT +
    NHC, givnav before 6.5 m); measured 1.34 m with the IMU clock and the sensor priors from
    the log (1.89 m on the time tags and priors as given). The plain EKF within 2x: measured
    1.39 m. With the RTS smoother the error at the end of an outage <= 0.02 m: measured 0.0135 m
    mean (0.024 on the time tags as given, 0.034 before the epoch just ahead of the first fix
    was smoothed through the transition up to that fix; the largest error inside an outage
    0.35 m RMS)."""
    from givnav.cli import main

    root = data_path("gins", "rtkx_drive0708")
    args = ["gins", "--imu", str(root / "imu_1934.csv"), "--gnss", str(root / "gnss_1934_sf.pos"), "--preset", "icm45686",
            "--mounting", *RTKX_MOUNTING, "--lever", "0", "-0.05", "0", "--nhc", "--outages", "60:15"]

    def drift(extra, name):
        out = tmp_path / f"{name}.csv"
        assert main(args + extra + ["-o", str(out)]) == 0
        rows = [l for l in out.with_suffix(".outages.md").read_text().splitlines() if l.startswith("| ") and l[2].isdigit()]
        assert len(rows) == 8
        return np.array([[float(v) for v in r.split("|")[5:8]] for r in rows])  # drift at end, max, up

    causal = drift([], "akf")
    assert np.all(np.isfinite(causal)) and causal[:, 0].mean() <= 5.5
    ekf = drift(["--ekf"], "ekf")
    assert ekf[:, 0].mean() <= 2 * 5.5
    from givnav.gins.outages import run_with_outages

    _, imu, fixes = _rtkx()
    rep = run_with_outages(imu, fixes, _rtkx_config(nhc=True, smooth=True), schedule="60:15")
    s = rep.summary()
    assert s["drift_end_mean_m_smoothed"] <= 0.02
    assert s["drift_max_rms_m_smoothed"] < s["drift_max_rms_m"] / 3


def test_accuracy_matrix_scores_the_smoother_inside_the_outages():
    """The smoothed solution's error at an outage's end is pinned by the next fix (1.3 cm,
    ICM-45686 with NHC, `60:15`); the matrix's smoothed rows also carry ``drift_max_rms``, the
    RMS over the outages of each one's largest error: measured 0.35 m there with the IMU clock
    and the sensor priors estimated from the log (the default; 0.50 m on the time tags as
    given with the preset's priors)."""
    from givnav.bench import accuracy as acc

    data_path("gins", "rtkx_drive0708")  # skips without the data
    rows = {(r.case, r.metric): r.value for r in acc.rtkx_rows(schedules=("60:15",))}
    for preset in ("icm45686", "bmi260"):
        for nhc in ("nhc", "no_nhc"):
            case = f"rtkx.{preset}.{nhc}.smoothed.60:15"
            assert rows[(case, "drift_max_rms")] >= rows[(case, "drift_end_mean")], case
            assert (f"rtkx.{preset}.{nhc}.causal.60:15", "drift_max_rms") not in rows
    assert 0.31 < rows[("rtkx.icm45686.nhc.smoothed.60:15", "drift_max_rms")] < 0.39


def test_rtkx_peer_schedule_beats_gnss_imu():
    """rtklibexplorer's own schedule (11 outages of 15 s, the first 40 s after the first fix,
    one every 45 s): GNSS_IMU causal with ZUPT + NHC 4.81 m mean drift at the end (PROVENANCE,
    same data, same windows). Measured 2.91 m with ZUPT + NHC."""
    from givnav.gins.outages import run_with_outages

    _, imu, fixes = _rtkx()
    rep = run_with_outages(imu, fixes, _rtkx_config(nhc=True), schedule="40:45:15")
    assert len(rep.outages) == 11
    assert rep.summary()["drift_end_mean_m"] <= 4.81
    # without NHC the former test's bounds (median < 10 m, max < 25 m at the outage end) hold on
    # this schedule: measured mean 7.13, max 12.6 m. (On `--outages 60:15` without NHC the
    # 7th outage drifts 35.8 m -- before this round 9.5 m on the same window; see the note.)
    plain = run_with_outages(imu, fixes, _rtkx_config(), schedule="40:45:15")
    drift = np.array([o.drift_end_m for o in plain.outages])
    assert np.all(np.isfinite(drift)) and np.median(drift) < 10.0 and drift.max() < 25.0


def test_rtkx_mounting_is_checked_and_not_needed():
    """The test's former mounting (179.71 -6.6 185.35) is 13.4 deg off in pitch: the run says
    so twice (tilt at rest, direction of travel). Without any mounting the sensor's x axis
    points backwards: velocity matching finds the heading and the filter still navigates."""
    from givnav.gins.outages import antenna_errors

    _, imu, fixes = _rtkx()
    wrong = gins.run(imu, fixes, _rtkx_config().with_(mounting_rpy_deg=(179.71, -6.6, 185.35)))
    warned = [n for n in wrong.notes if n.startswith("WARNING") and "pitch" in n]
    assert len(warned) == 2 and abs(wrong.counters["travel_pitch_in_body_deg"] - 13.4) < 1.0
    none = gins.run(imu, fixes, _rtkx_config().with_(mounting_rpy_deg=(0.0, 0.0, 0.0), lever_arm_m=(0.0, 0.0, 0.0)))
    assert any("velocity matching" in n for n in none.notes)
    assert none.accepted_fraction >= 0.98
    _, d = antenna_errors(none.forward, fixes)
    assert np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2)) <= 0.1


def test_stream_bad_input_raises_and_keeps_the_filter():
    """Streaming bad input: NaN samples and times that go backwards raise DataError naming
    the time; the stream stays usable for the next good sample."""
    t = 1e9 + np.arange(0, 2, 0.01)
    imu = ImuLog(t, np.zeros((t.size, 3)), np.tile([0.0, 0.0, -9.8 * 0.01], (t.size, 1)))
    al = gins.Alignment(t[0], np.array([0.5, 1.0, 10.0]), np.zeros(3), np.zeros(3), "given")
    s = gins.GinsStream(al, GinsConfig(), nominal_dt_s=0.01)
    s.push_imu(ImuLog(t[:50], imu.dtheta[:50], imu.dvel[:50]))
    bad = imu.dvel[50:51].copy()
    bad[0, 1] = np.nan
    with pytest.raises(givnav.DataError, match="non-finite"):
        s.push_imu(ImuLog(t[50:51], imu.dtheta[50:51], bad))
    with pytest.raises(givnav.DataError, match="increase"):
        s.push_imu(ImuLog(t[10:11], imu.dtheta[10:11], imu.dvel[10:11]))
    rows = s.push_imu(ImuLog(t[50:60], imu.dtheta[50:60], imu.dvel[50:60]))
    assert rows.shape == (10, 10) and np.isfinite(rows).all()


def test_rtkx_imu_clock_offset_of_40_ms_is_found():
    """Issue 14: a further 40 ms added to the real IMU's time tags (on top of the author's
    -0.125 s logging delay) is found by the innovation search to within 5 ms, and the
    horizontal RMS at the antenna returns within 2x of the run on the true clock. Measured:
    the estimate moves from -78.5 to -118.4 ms (+-1.5 ms), RMS 4.5 cm -> 1.7 cm (true clock
    without estimation 3.0 cm). On the simulated tactical drive the offset is not observable
    (its motion is too smooth for 40 ms to change the innovations), so real data it is."""
    from givnav.gins.outages import antenna_errors

    _, imu, fixes = _rtkx()

    def rms(r):
        _, d = antenna_errors(r.forward, fixes, (0.0, -0.05, 0.0))
        return float(np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2)))

    cfg = _rtkx_config(nhc=True, estimate_time_offset=True)
    ref = gins.run(imu, fixes, cfg)
    late = gins.run(imu.shifted(0.04), fixes, cfg)
    true_clock = gins.run(imu, fixes, _rtkx_config(nhc=True))
    shift = late.time_offset.estimate_s - ref.time_offset.estimate_s
    assert abs(shift + 0.04) <= 0.005, shift
    assert late.time_offset.std_s < 0.005
    assert rms(late) <= 2.0 * rms(true_clock)


def test_smoother_bridges_60_s_outages_on_the_kfgins_style_drive():
    """Issue 14: 60 s GNSS outages every 180 s on the simulated KF-GINS-style drive (tactical
    IMU, 1 Hz RTK, 20 min): the RTS smoother's drift (RMS over outages of each outage's largest
    horizontal error) against the forward filter's, and the whole run's horizontal RMS.
    Measured: forward 2.06 m, smoothed 0.095 m (22x); the issue's 0.09 m is about the IMU's
    own limit here -- the angle random walk over a 30 s half-gap alone tilts the solution by
    ~1e-4 rad, ~0.1 m. With the NHC the 56-minute replica gives forward 0.59 m, smoothed 0.10 m."""
    from givnav.gins.config import TACTICAL
    from givnav.gins.outages import run_with_outages
    from givnav.sim.drive import DriveScenario, simulate_drive

    d = simulate_drive(DriveScenario(duration_s=1200.0), seed=2)
    al = gins.Alignment(d.t[0], d.llh[0], d.v_ned[0], d.rpy[0], "given")
    cfg = GinsConfig(imu=TACTICAL, adaptive=False, gate_chi2=0.0, lever_arm_m=d.scenario.lever_arm_m, smooth=True,
                     init_pos_std_m=(0.05, 0.05, 0.1), init_vel_std_mps=(0.05,) * 3, init_att_std_deg=(0.1, 0.1, 0.5))
    rep = run_with_outages(d.imu, d.fixes, cfg, schedule="180:180:60", alignment=al)
    s = rep.summary()
    assert s["outages"] == 6
    assert s["drift_max_rms_m_smoothed"] <= 0.12 and s["drift_max_rms_m_smoothed"] < s["drift_max_rms_m"] / 10
    h = lambda sol: float(np.sqrt(np.mean((_drive_errors(d, sol)[:, :2] ** 2).sum(1))))
    assert h(rep.result.smoothed) < h(rep.result.forward)


def test_a_static_log_levels_and_needs_a_heading():
    """Issue 15: the first 30 s of rtkx_drive0708 (the car standing): without a heading the
    run stops with a message that says how to give one; with `yaw_deg` it levels, takes every
    fix and stays on the RTK position (measured 0.54 cm horizontal RMS at the antenna)."""
    from givnav.gins.outages import antenna_errors
    from givnav.imulog import ImuLog

    _, imu, fixes = _rtkx()
    t_end = fixes.t[0] + 30.0
    m = imu.t < t_end
    still = ImuLog(imu.t[m], imu.dtheta[m], imu.dvel[m])
    fx = fixes.select(fixes.t < t_end)
    with pytest.raises(givnav.DataError, match=r"give a yaw \(--yaw DEG, or \[gins\] yaw_deg\)"):
        gins.run(still, fx, _rtkx_config())
    r = gins.run(still, fx, _rtkx_config(yaw_deg=30.0))
    assert r.accepted_fraction == 1.0 and r.counters["zupt"] > 100
    _, d = antenna_errors(r.forward, fx, (0.0, -0.05, 0.0))
    assert np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2)) < 0.05


def test_rtkx_bias_wander_from_standstills_makes_the_preset_a_prior():
    """Issue 24 item 3: the datasheet's zero-rate offset (BMI260 0.5 deg/s, ICM-45686 0.1 deg/s)
    is a turn-on spread; taken as the Gauss-Markov sigma of the bias it made the result hinge on
    the preset typed (NHC, `60:15`: 3.07 m with the default BMI260, 2.03 m with the chip's).
    The drive's three standstills bound the wander (<= 3.8 deg/h/sqrt(s), the y gyro): with that
    both presets gave 1.92 / 1.89 m mean drift on the time tags as given. With the IMU clock
    estimated (the default) they part again, 1.61 against 1.33 m, on the accelerometer scale
    and bias priors; the sensor priors refined by the log (the default: one EM step on the
    smoothed start, the scale factors the log does not determine held) bring them to 1.40 /
    1.34 m: each <= 2.5 m, within 10 % of each other (4 %)."""
    from givnav.gins.noise import bias_wander
    from givnav.gins.outages import run_with_outages

    _, imu, fixes = _rtkx()
    bw = bias_wander(imu, fixes)
    assert bw is not None and len(bw.stops) == 3
    assert 2.0 < bw.k_deg_h_per_sqrt_s < 6.0
    drift = {}
    for preset in ("bmi260", "icm45686"):
        cfg = _rtkx_config(nhc=True).with_(imu=preset)
        rep = run_with_outages(imu, fixes, cfg, schedule="60:15")
        assert any("standstills" in n for n in rep.result.notes)
        drift[preset] = rep.summary()["drift_end_mean_m"]
    assert max(drift.values()) <= 2.5, drift
    assert max(drift.values()) <= 1.10 * min(drift.values()), drift
    assert any("sensor priors from the log" in n for n in rep.result.notes)
    # the clock estimated with the preset's priors as they are: the presets part (1.21x)
    given = {p: run_with_outages(imu, fixes, _rtkx_config(nhc=True, sensor_priors_from_data=False).with_(imu=p),
                                 schedule="60:15").summary()["drift_end_mean_m"] for p in ("bmi260", "icm45686")}
    assert given["bmi260"] > 1.15 * given["icm45686"], given
    # without the estimate the presets part again (the former behaviour, kept as an option)
    off = run_with_outages(imu, fixes, _rtkx_config(nhc=True, bias_from_standstills=False).with_(imu="bmi260"), schedule="60:15")
    assert off.summary()["drift_end_mean_m"] > 1.3 * drift["bmi260"]


def test_bias_wander_needs_two_standstills():
    """A log that never stops twice (a walk, a drive without stops) keeps the preset."""
    from givnav.gins.noise import bias_wander

    _, imu, fixes = _rtkx()
    first = fixes.t < fixes.t[0] + 150.0  # only the static start
    m = imu.t < fixes.t[0] + 150.0
    assert bias_wander(ImuLog(imu.t[m], imu.dtheta[m], imu.dvel[m]), fixes.select(first)) is None


def test_rtkx_imu_clock_offset_and_rate_estimated_from_the_fixes():
    """Issue #24 item 4: the rtkx IMU clock drifts against GNSS time. Beyond the reader's
    -0.125 s logging delay, the best offset per 69 s window of the log goes from about 0 to
    -145 ms (a line: -331 ppm); with the clock's offset and rate estimated from the position
    innovations (`estimate_time_offset=True`, no truth read: the fixes the run has), the antenna
    RMS falls from 2.43 to 1.59 cm and the free-inertial drift without NHC over `--outages
    60:15` from mean 8.81 / max 32.66 m to 3.72 / 9.99 m (median 3.81; 3.68 / 10.05 with the
    preset's priors), inside the issue's targets (GNSS_IMU with ZUPT: 8.49 / 24.19 m; aim <= 5
    m). The old no-NHC bounds on this schedule (median < 10, max < 25 m) are kept, tightened to
    the measured figures."""
    from givnav.gins.outages import antenna_errors, run_with_outages

    _, imu, fixes = _rtkx()
    r = gins.run(imu, fixes, _rtkx_config(estimate_time_offset=True))
    o = r.time_offset
    assert o.applied == "offset, rate"
    # the std counts the fixes' correlation in time (integrated autocorrelation ~12 fixes):
    # 1.6 ms from the curvature alone, 5.6 ms with it
    assert o.estimate_s == pytest.approx(0.0176, abs=0.001) and 0.004 < o.std_s < 0.0065
    assert o.rate_ppm == pytest.approx(-331.0, abs=5.0) and o.rate_std_ppm < 20.0
    assert any("rate -332 +- 11 ppm" in n for n in r.notes)
    _, d = antenna_errors(r.forward, fixes, (0.0, -0.05, 0.0))
    assert r.accepted_fraction >= 0.98
    assert np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2)) < 0.0165
    rep = run_with_outages(imu, fixes, _rtkx_config(estimate_time_offset=True), schedule="60:15")
    drift = np.array([x.drift_end_m for x in rep.outages])
    assert len(drift) == 8
    assert drift.mean() < 3.9 and np.median(drift) < 4.1 and drift.max() < 10.6, drift
    # with NHC (the README's figures): chip's preset 1.34 / 3.52 m, the default BMI260 1.40 /
    # 3.55 m (1.33 / 3.54 and 1.61 / 4.63 with the preset's priors)
    nhc = {p: run_with_outages(imu, fixes, _rtkx_config(nhc=True, estimate_time_offset=True).with_(imu=p), schedule="60:15").summary()
           for p in ("icm45686", "bmi260")}
    assert nhc["icm45686"]["drift_end_mean_m"] < 1.45 and nhc["icm45686"]["drift_end_max_m"] < 3.75, nhc
    assert nhc["bmi260"]["drift_end_mean_m"] < 1.50 and nhc["bmi260"]["drift_end_max_m"] < 3.75, nhc


def test_clock_auto_applies_only_what_the_log_determines():
    """`estimate_time_offset="auto"` on a smooth simulated drive on the true clock: the search
    finds -43 +- 26 ms and a rate +-500 ppm, neither beyond 3 sigma, so nothing is applied and
    the run equals the one on the time tags as given; the note says what was found."""
    from givnav.gins.config import TACTICAL
    from givnav.sim.drive import DriveScenario, simulate_drive

    d = simulate_drive(DriveScenario(duration_s=300.0), seed=3)
    al = gins.Alignment(d.t[0], d.llh[0], d.v_ned[0], d.rpy[0], "given")
    cfg = GinsConfig(imu=TACTICAL, lever_arm_m=d.scenario.lever_arm_m)
    auto = gins.run(d.imu, d.fixes, cfg.with_(estimate_time_offset="auto"), alignment=al)
    assert auto.time_offset.applied == "nothing"
    assert abs(auto.time_offset.found[0]) < 3.0 * auto.time_offset.std_s
    assert np.array_equal(auto.forward.llh, gins.run(d.imu, d.fixes, cfg, alignment=al).forward.llh)
    assert any("applied: nothing" in n for n in auto.notes)


def test_clock_auto_needs_the_cost_to_fall_not_only_a_steep_minimum():
    """A 50 s walk at 1.2 m/s cannot see its IMU clock: the cost curve over +-0.3 s is flat to
    0.1 of its 24.8, yet its jitter (which IMU samples fall before each fix) gives the parabola
    at the grid's edge (-290 ms) a curvature std of 18 ms. "auto" applies an offset only where
    the cost also falls by 9 (3 sigma, J = -2 log L) per the innovations' correlation time below
    the time tags as given, so it applies nothing here; on a static log, whose windows give a
    rate beyond +-10000 ppm, it neither applies nor raises."""
    from givnav.sim.walk import WalkScenario, simulate_walk

    d = simulate_walk(WalkScenario("court", 14.0, 7.5, laps=1.0), seed=3)
    auto = gins.run(d.imu, d.fixes, GinsConfig(fading_b=0.99, estimate_time_offset="auto"))
    o = auto.time_offset
    assert o.found[0] == pytest.approx(-0.29, abs=0.01) and o.applied == "nothing"
    assert np.array_equal(auto.forward.llh, gins.run(d.imu, d.fixes, GinsConfig(fading_b=0.99)).forward.llh)
    imu, fixes, al = _static_log()
    still = gins.run(imu, fixes, GinsConfig(estimate_time_offset="auto"), alignment=al)
    assert still.time_offset.applied == "nothing" and still.time_offset.rate_ppm == 0.0


def test_no_fixes_is_a_data_error_with_the_self_calibration_on():
    """The clock search and the priors' smoothed pass (on by default) need fixes; without any,
    neither runs and the run says there are none, instead of an IndexError from the search."""
    imu, fixes, al = _static_log()
    none = fixes.select(np.zeros(len(fixes.t), bool))
    for mode in ("auto", True):
        with pytest.raises(givnav.DataError, match="no GNSS fixes"):
            gins.run(imu, none, GinsConfig(estimate_time_offset=mode, sensor_priors_from_data=mode), alignment=al)


def test_imu_clock_settings_are_checked_and_taken_everywhere(tmp_path):
    """The clock (offset at the first sample, rate) moves the time tags the same way in a run,
    a stream and a streamed KF-GINS run; a bad value is refused; a stream cannot estimate it."""
    imu = ImuLog(np.array([10.0, 10.5, 11.0]), np.zeros((3, 3)), np.zeros((3, 3)))
    moved = imu.retimed(0.02, -300e-6, 10.0)
    assert np.allclose(moved.t, [10.02, 10.52 - 150e-6, 11.02 - 300e-6])
    assert imu.retimed(0.02, 0.0, 10.0).t.tolist() == imu.shifted(0.02).t.tolist()
    for bad in ("yes", 1, None):
        with pytest.raises(givnav.ConfigError, match="estimate_time_offset: expected true, false or"):
            GinsConfig(estimate_time_offset=bad)
    with pytest.raises(givnav.ConfigError, match="imu_clock_rate_ppm"):
        GinsConfig(imu_clock_rate_ppm=5e4).validate()
    al = gins.Alignment(0.0, np.array([0.5, 0.1, 10.0]), np.zeros(3), np.zeros(3), "given")
    with pytest.raises(givnav.ConfigError, match="a stream cannot estimate the IMU clock"):
        gins.GinsStream(al, GinsConfig(estimate_time_offset=True))
    with pytest.raises(givnav.ConfigError, match="smooth: a stream is the causal filter"):
        gins.GinsStream(al, GinsConfig(smooth=True))
    with pytest.raises(givnav.ConfigError, match="a stream cannot refine the sensor priors"):
        gins.GinsStream(al, GinsConfig(sensor_priors_from_data=True))
    from givnav.gins.kfgins_run import run_config, write_dataset
    from givnav.sim.drive import DriveScenario, simulate_drive

    d = simulate_drive(DriveScenario(duration_s=120.0), seed=4)
    yaml_path = write_dataset(d, tmp_path)
    given = {"estimate_time_offset": False, "sensor_priors_from_data": False}  # what a stream can do
    clock = {"imu_time_offset_s": 0.03, "imu_clock_rate_ppm": -200.0}
    streamed = run_config(yaml_path, output=tmp_path / "s.nav", overrides={**clock, **given})
    # in memory ("auto" holds the log; on this smooth drive it applies nothing, see above)
    in_memory = run_config(yaml_path, output=tmp_path / "m.nav", overrides={**clock, **given, "estimate_time_offset": "auto"})
    assert streamed.result is None and in_memory.result.time_offset.applied == "nothing"
    # a KF-GINS configuration runs as is (time tags and priors as given): streamed
    assert run_config(yaml_path, output=tmp_path / "d.nav").result is None
    run_config(yaml_path, output=tmp_path / "p.nav", overrides=given)
    a, b, c = (np.loadtxt(tmp_path / n)[:, 2:4] for n in ("s.nav", "m.nav", "p.nav"))
    assert np.abs(a - b).max() < 1e-8  # deg: the stream moves the time tags as the batch run does
    assert np.abs(a - c).max() > 1e-6  # and they took effect (before, a stream ignored them)


def test_a_heading_that_drifted_past_ninety_degrees_is_realigned_at_the_first_stop():
    """Simulated walk field-obstructed seed 5 with the stated Doppler std (0.05 m/s instead of
    the assumed 0.3): the velocity fixes hold the filter so tightly that the correlated SPP
    position errors push its vertical gyro bias the wrong way (+4000 deg/h against the true
    -965), and the heading drifts 1.5 deg/s while the filter states 15-20 deg. At the walker's
    first stop, 106 s in, it is 130 deg off: the small-angle update turned it further, to 180,
    and the filter then stated 2 deg (GNSS/IMU 4.94 m, heading RMSE 119 deg). The heading
    check re-aligns it there on the velocity increments (`heading_check.rs`): measured 4.05 m
    (SPP 9.80 m). The same walk with the assumed std never triggers it (the default walks of
    the accuracy matrix are bit-identical with and without the check)."""
    from givnav.bench.accuracy import _simulated_run

    spp = {"doppler_sigma_from_data": True}
    on = _simulated_run("field-obstructed", 5, {}, None, spp)
    off = _simulated_run("field-obstructed", 5, {"heading_check": False}, None, spp)
    assert on["gnss_imu"] == pytest.approx(4.053, rel=0.01), on
    assert off["gnss_imu"] == pytest.approx(4.942, rel=0.01), off
    assert on["gnss_imu_yaw_rmse_deg"] < 0.5 * off["gnss_imu_yaw_rmse_deg"], (on, off)
    plain_on = _simulated_run("field-obstructed", 5, {}, None, {})
    plain_off = _simulated_run("field-obstructed", 5, {"heading_check": False}, None, {})
    assert plain_on["gnss_imu"] == plain_off["gnss_imu"]


def test_velocity_floor_relative_to_an_assumed_std_is_opt_in():
    """Issue #24 item 2: the adaptive velocity R is floored at r_floor_rel_vel x the fixes'
    stated variance; where the SPP states no velocity std the variance is the assumed 0.3 m/s,
    and the floor (0.095 m/s) binds above what the simulated Doppler velocity has (~0.05 m/s).
    `r_floor_rel_vel = "auto"` floors an assumed std from the data instead: half the faded
    innovation variance (`r_floor_innov_vel`). Measured on simulated walk field-open seed 7:
    2.221 m with the default, 1.346 m with "auto", 1.291 m with no relative floor at all
    (r_floor_rel_vel = 0; the code before the regression, ba2d124, 1.484 m). Where the std is
    stated, "auto" is the default floor."""
    from givnav.bench.accuracy import _simulated_run
    from givnav.sim.walk import WalkScenario, simulate_walk

    default = _simulated_run("field-open", 7, {}, None, {})
    auto = _simulated_run("field-open", 7, {"r_floor_rel_vel": "auto"}, None, {})
    none = _simulated_run("field-open", 7, {"r_floor_rel_vel": 0.0}, None, {})
    assert default["gnss_imu"] == pytest.approx(2.221, rel=0.01), default
    assert auto["gnss_imu"] == pytest.approx(1.346, rel=0.01), auto
    assert none["gnss_imu"] == pytest.approx(1.291, rel=0.01), none
    d = simulate_walk(WalkScenario("court", 14.0, 7.5, laps=1.0), seed=3)
    assert not d.fixes.vel_std_assumed and GnssFixes.from_trajectory(d.spp).vel_std_assumed
    stated = gins.run(d.imu, d.fixes, GinsConfig(r_floor_rel_vel="auto"))
    assert np.array_equal(stated.llh, gins.run(d.imu, d.fixes, GinsConfig()).llh)
    assert stated.config.r_floor_rel_vel == 0.1 and stated.config.r_floor_innov_vel == 0.0
    assumed = gins.run(d.imu, GnssFixes.from_trajectory(d.spp), GinsConfig(r_floor_rel_vel="auto"))
    assert assumed.config.r_floor_rel_vel == 0.0 and assumed.config.r_floor_innov_vel == 0.5
    assert any("assumed" in n and "innovations" in n for n in assumed.notes), assumed.notes
    # an explicit data floor is taken as given, "auto" or not
    given = GinsConfig(r_floor_rel_vel="auto", r_floor_innov_vel=0.3)
    assert gins.run(d.imu, GnssFixes.from_trajectory(d.spp), given).config.r_floor_innov_vel == 0.3
    for bad in ("yes", 1.5, -0.1, True):
        with pytest.raises(givnav.errors.ConfigError, match="r_floor_rel_vel"):
            GinsConfig(r_floor_rel_vel=bad)
    for bad in ("yes", 1.0, -0.1, True):
        with pytest.raises(givnav.errors.ConfigError, match="r_floor_innov_vel"):
            GinsConfig(r_floor_innov_vel=bad)


def test_the_data_floor_on_an_assumed_velocity_std_holds_the_heading():
    """Simulated walk field-obstructed seed 8. With no floor under the adaptive velocity R the
    printed eq. (10) subtracts the filter's H P- H^T from the innovations and leaves R below
    the fixes' own noise; velocity innovations of 2 sigma then turn the weakly observable
    heading by several degrees each, and it runs off (yaw RMSE 43.2 deg, largest 118 deg, 2.200 m).
    "auto" keeps R at or above half the faded innovation variance -- the data's own figure,
    no assumption -- and the heading holds: yaw RMSE 5.70 deg (the default's 7.2), 2.283 m."""
    from givnav.bench.accuracy import _simulated_run

    auto = _simulated_run("field-obstructed", 8, {"r_floor_rel_vel": "auto"}, None, {})
    none = _simulated_run("field-obstructed", 8, {"r_floor_rel_vel": 0.0}, None, {})
    assert auto["gnss_imu"] == pytest.approx(2.283, rel=0.01), auto
    assert auto["gnss_imu_yaw_rmse_deg"] == pytest.approx(5.70, abs=0.3), auto
    assert none["gnss_imu_yaw_rmse_deg"] == pytest.approx(43.2, abs=1.0), none


def test_the_heading_check_weighs_assumed_velocity_stds_by_the_adaptive_r():
    """Simulated walk field-obstructed seed 8 with no relative velocity floor
    (`r_floor_rel_vel = 0`, what "auto" did before it floored from the data): held that tightly
    the heading drifts 118 deg off before the walker's first stop (106 s). The fixes' nominal R
    there is the assumed 0.3 m/s, against which the stop's velocity increments are below the
    check's SNR, so the check never fired and the heading ran on to 180 deg (yaw RMSE 114 deg,
    GNSS/IMU 2.470 m). Where the std is assumed the check takes the adaptive R the filter
    learnt (~0.03 m/s): it re-aligns at the stop, yaw RMSE 43 deg (the error before the stop
    stays), 2.200 m. A stated std keeps the statement (`rust/filter/gins.rs`, the test
    an_assumed_velocity_std_is_replaced_by_the_adaptive_r_in_the_check)."""
    from givnav.bench.accuracy import _simulated_run

    on = _simulated_run("field-obstructed", 8, {"r_floor_rel_vel": 0.0}, None, {})
    off = _simulated_run("field-obstructed", 8, {"r_floor_rel_vel": 0.0, "heading_check": False}, None, {})
    assert on["gnss_imu"] == pytest.approx(2.200, rel=0.01), on
    assert off["gnss_imu"] == pytest.approx(2.470, rel=0.01), off
    assert on["gnss_imu_yaw_rmse_deg"] < 0.45 * off["gnss_imu_yaw_rmse_deg"], (on, off)


def test_the_walk_bench_replays_a_filter_as_the_pipeline_ran_it(tmp_path):
    """`benches/walks_against_ref.py` against this very package: the reference side re-runs the
    captured inputs (IMU, fixes, the [gins] table) in a subprocess, so every ratio is exactly 1
    and both yaw RMSEs agree -- a capture that dropped or changed an input would not be; a draw
    of perturbed fixes (`--draws`) reaches both filters alike."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    # the reference checkout is the package under test (installed or in-tree, with its _core)
    (tmp_path / "python").mkdir()
    (tmp_path / "python" / "givnav").symlink_to(Path(givnav.__file__).parent, target_is_directory=True)
    cmd = [sys.executable, str(root / "benches" / "walks_against_ref.py"), "--ref", str(tmp_path), "--seeds", "1",
           "--scenarios", "open,field-open", "--workers", "1", "--json", "--draws", "1"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    rows = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    assert [r["walk"] for r in rows] == ["field-open.s1", "open.s1"]
    for r in rows:
        assert r["ratio"] == 1.0 and r["reference_yaw_rmse_deg"] == r["candidate_yaw_rmse_deg"], r
        # a draw perturbs both filters' fixes alike (0.3 m per fix): the same figure on both
        # sides, and not the exact inputs' figure (the perturbation reached the filter)
        assert r["reference_draws_rmse_h"] == r["candidate_draws_rmse_h"] and r["median_ratio"] == 1.0, r
        assert r["candidate_draws_rmse_h"][0] != r["candidate_rmse_h"], r
        assert abs(r["candidate_draws_rmse_h"][0] / r["candidate_rmse_h"] - 1.0) < 0.1, r
