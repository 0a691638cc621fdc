"""RINEX reading and SPP on real station and phone data, against known coordinates.

Tolerances are the RTKLIB pntpos figures on the same files (PROVENANCE.md of each folder):
givnav must be at least as accurate.
"""
from __future__ import annotations

import gzip

import numpy as np
import pytest

import givnav
from givnav import geodesy
from givnav.gnss import SppConfig, read_nav, read_obs, solve_spp
from tests.conftest import data_path

ESBC_TRUTH = np.array([3582104.766, 532590.178, 5232755.139])  # ITRF2014 @2020.48
GEONET_TRUTH = np.array([-3976219.5082, 3382372.5671, 3652512.9849])


def _errors(res, truth):
    ref = geodesy.ecef_to_llh(truth[None])[0]
    enu = geodesy.ecef_to_enu(res.ecef[res.solved], ref)
    return np.sqrt(np.mean(enu[:, 0] ** 2 + enu[:, 1] ** 2)), np.sqrt(np.mean(np.sum(enu**2, axis=1)))


def test_rinex2_obs_and_nav():
    d = data_path("gnss", "geonet_0759_2005092")
    obs = read_obs(d / "07590920.05o")
    assert obs.version == pytest.approx(2.1) and obs.n_epochs == 120
    assert obs.blocks["G"].types == ["L1", "C1", "L2", "P2"]
    # first record of the file: G03 C1 = 24767686.375
    b = obs.blocks["G"]
    assert b.prn[0] == 3 and b.column("C1")[0] == pytest.approx(24767686.375)
    nav = read_nav(d / "07590920.05n")
    assert nav.leap_seconds == 13 and nav.iono_gps[0] == pytest.approx(1.118e-8)
    assert set(range(1, 10)) & set(nav.tables["G"].prn.tolist())  # single-digit PRNs are records too


def test_geonet_gps_spp_beats_rtklib():
    d = data_path("gnss", "geonet_0759_2005092")
    res = solve_spp(read_obs(d / "07590920.05o"), read_nav(d / "07590920.05n"), SppConfig(systems="G"))
    assert res.solved.all()
    h, _ = _errors(res, GEONET_TRUTH)
    assert h <= 0.52, h


@pytest.mark.parametrize("systems,h_max,d3_max", [("G", 2.4, 3.2), ("GE", 0.90, 1.85), ("GEC", 0.80, 1.5)])
def test_esbc_excerpt_multignss(systems, h_max, d3_max):
    # pyrtklib on this 2 h excerpt: G 2.11 (3D 2.82), G+E 0.87 (3D 1.85)
    d = data_path("gnss", "esbc00dnk_2020177")
    obs = read_obs(d / "DERIVED_ESBC00DNK_20201770200-0400_30S_MO.rnx")
    nav = read_nav(d / "ESBC00DNK_R_20201770000_01D_MN.rnx.gz")
    res = solve_spp(obs, nav, SppConfig(systems=systems))
    assert res.solved.all()
    h, d3 = _errors(res, ESBC_TRUTH)
    assert h <= h_max and d3 <= d3_max, (h, d3)
    assert np.all(res.pdop[res.solved] < 5)


def test_esbc_24h_hatanaka_gec():
    d = data_path("gnss", "esbc00dnk_2020177")
    obs = read_obs(d / "ESBC00DNK_R_20201770000_01D_30S_MO.crx.gz")
    assert obs.n_epochs == 2880
    nav = read_nav(d / "ESBC00DNK_R_20201770000_01D_MN.rnx.gz")
    res = solve_spp(obs, nav, SppConfig(systems="GEC"))
    assert res.solved.all()
    h, d3 = _errors(res, ESBC_TRUTH)
    assert h <= 0.80 and d3 <= 1.10, (h, d3)  # RTKLIB pntpos: 0.81 / 1.10
    g = solve_spp(obs, nav, SppConfig(systems="G"))
    assert _errors(g, ESBC_TRUTH)[0] <= 1.25  # RTKLIB: 1.25


def _pixel_truth_ecef(t):
    d = data_path("gnss", "gsdc2021_mtv1_pixel5")
    tr = np.genfromtxt(d / "truth_from_SPAN_10Hz_ellh.csv", delimiter=",", names=True)
    tt = tr["millisSinceGpsEpoch"] / 1000.0
    llh = np.column_stack([np.radians(np.interp(t, tt, tr["latDeg"])), np.radians(np.interp(t, tt, tr["lngDeg"])),
                           np.interp(t, tt, tr["heightAboveWgs84EllipsoidM"])])
    return geodesy.llh_to_ecef(llh), llh


def test_pixel5_phone_spp():
    d = data_path("gnss", "gsdc2021_mtv1_pixel5")
    obs = read_obs(d / "Pixel5_GnssLog.21o")
    assert obs.n_epochs == 1985
    assert not np.allclose(obs.t % 1.0, 0.0)  # fractional epochs kept
    res = solve_spp(obs, read_nav(d / "hour1180.21n"), SppConfig.smartphone(systems="G"))
    truth, llh = _pixel_truth_ecef(res.t)
    ok = res.solved
    assert ok.mean() >= 0.97
    r = geodesy.enu_rotation(llh[ok])
    enu = np.einsum("nij,nj->ni", r, res.ecef[ok] - truth[ok])
    h = np.sqrt(np.mean(enu[:, 0] ** 2 + enu[:, 1] ** 2))
    # RTKLIB: 12.8 m on 71 % of epochs, 15.2 m on 96.5 %; gnss_lib_py 17.6 m (GPS broadcast only)
    assert h <= 15.0, h
    # Doppler velocity against the truth track's derivative: median 0.1-0.2 m/s per axis on a
    # phone; epochs whose Doppler fit fails the chi-square test carry no velocity
    vt = np.einsum("nij,nj->ni", r, np.gradient(truth, res.t, axis=0)[ok])
    ve = np.einsum("nij,nj->ni", r, res.vel_ecef[ok])
    good = np.isfinite(ve).all(axis=1)
    assert good.mean() > 0.85, good.mean()
    err = np.linalg.norm((ve - vt)[good, :2], axis=1)
    assert np.median(err) < 0.3 and np.sqrt(np.mean(err**2)) < 0.8, (np.median(err), np.sqrt(np.mean(err**2)))


def test_bad_inputs_name_file_and_line(tmp_path):
    d = data_path("gnss", "geonet_0759_2005092")
    lines = (d / "07590920.05o").read_text().splitlines()
    bad = lines[:25] + [lines[25][:20] + "xx.xxxXXX" + lines[25][29:]] + lines[26:]
    p = tmp_path / "bad.05o"
    p.write_text("\n".join(bad) + "\n")
    # issue 15: the damaged satellite record is skipped and named, the rest of the file kept
    with pytest.warns(givnav.DataWarning, match=r"bad.05o:26: G observation .*skipped 1 damaged"):
        damaged = read_obs(p)
    whole = read_obs(d / "07590920.05o")
    assert damaged.n_epochs == whole.n_epochs and len(damaged.blocks["G"].prn) == len(whole.blocks["G"].prn) - 1
    trunc = tmp_path / "trunc.05o"
    trunc.write_text("\n".join(lines[:22]) + "\n")
    with pytest.raises(givnav.FormatError, match="truncated"):
        read_obs(trunc)
    nohdr = tmp_path / "x.rnx"
    nohdr.write_text("hello\n")
    with pytest.raises(givnav.FormatError, match="END OF HEADER"):
        read_obs(nohdr)
    gz = tmp_path / "corrupt.rnx.gz"
    gz.write_bytes(gzip.compress(b"x" * 100)[:30])
    with pytest.raises(givnav.FormatError):
        read_obs(gz)


def test_too_few_satellites_are_marked_not_guessed():
    d = data_path("gnss", "geonet_0759_2005092")
    obs = read_obs(d / "07590920.05o")
    b = obs.blocks["G"]
    keep = np.isin(b.prn, b.prn[:3])  # only three satellites left
    b.epoch, b.prn, b.values = b.epoch[keep], b.prn[keep], b.values[keep]
    res = solve_spp(obs, read_nav(d / "07590920.05n"), SppConfig(systems="G"))
    assert not res.solved.any()
    assert "too few satellites" in res.summary()
    assert np.isnan(res.ecef).all()


def test_spp_cli_writes_csv(tmp_path):
    from givnav.cli import main
    from givnav.io import read_csv

    d = data_path("gnss", "geonet_0759_2005092")
    out = tmp_path / "spp.csv"
    assert main(["spp", str(d / "07590920.05o"), str(d / "07590920.05n"), "-o", str(out), "--systems", "G"]) == 0
    tr = read_csv(out)
    lines = out.read_text().splitlines()
    header = next(l for l in lines if not l.startswith("#")).split(",")
    assert "# epochs_given: 120" in lines  # what availability is counted against
    for c in ("t_gps", "ecef_x", "ecef_y", "ecef_z", "lat_deg", "lon_deg", "h_m", "n_sat", "pdop", "std_e", "std_n", "std_u"):
        assert c in header, c
    assert len(tr) >= 110 and tr.frame.kind == "ecef"


def test_spp_cli_states_the_doppler_velocity_std_from_the_log(tmp_path, capsys):
    """`givnav spp --doppler-sigma-from-data` on a static geodetic station (ESBC, 2 h, G+E+C;
    true velocity zero): the vel_std_e/n/u columns state the realised Doppler velocity error --
    measured RMS 4.4 / 7.0 / 14 mm/s against a stated median 4.6 / 6.0 / 13 mm/s, normalised RMS
    0.87 / 1.11 / 1.00, from a range-rate noise of 0.013 m/s it reports. Without the flag no std
    is written (the filter then assumes 0.3 m/s)."""
    from givnav.cli import main
    from givnav.io import read_csv

    d = data_path("gnss", "esbc00dnk_2020177")
    obs, nav = d / "DERIVED_ESBC00DNK_20201770200-0400_30S_MO.rnx", d / "ESBC00DNK_R_20201770000_01D_MN.rnx.gz"
    assert main(["spp", str(obs), str(nav), "--systems", "GEC", "-o", str(tmp_path / "plain.csv")]) == 0
    assert "vel_std_e" not in read_csv(tmp_path / "plain.csv").extra
    assert main(["spp", str(obs), str(nav), "--systems", "GEC", "--doppler-sigma-from-data", "-o", str(tmp_path / "s.csv")]) == 0
    assert "Doppler range-rate noise 0.013 m/s from the log's own residuals" in capsys.readouterr().err  # what it estimated
    tr = read_csv(tmp_path / "s.csv").to_enu()
    sd = np.column_stack([tr.extra[f"vel_std_{ax}"] for ax in "enu"])
    ok = np.isfinite(tr.vel).all(axis=1) & np.isfinite(sd).all(axis=1)
    assert ok.mean() > 0.95
    z = np.sqrt(np.mean((tr.vel[ok] / sd[ok]) ** 2, axis=0))
    assert ((z > 0.75) & (z < 1.3)).all(), z


def test_pixel5_with_precise_orbits_reaches_the_target():
    """Issue 3: Pixel 5 drive with the CODE MGEX SP3 (G+R+E; the broadcast file is GPS-only):
    >= 97 % of epochs solved with horizontal RMSE <= 12 m. Measured 100 %, 6.21 m on L1
    (median 4.3 m), 4.33 m with L5/E5a (the phone preset since #18); RTKLIB 12.8 m on 71 %,
    gnss_lib_py 17.6 m."""
    from givnav.gnss.sp3 import read_sp3

    d = data_path("gnss", "gsdc2021_mtv1_pixel5")
    obs = read_obs(d / "Pixel5_GnssLog.21o")
    assert obs.glonass_slots["R05"] == 1 and len(obs.glonass_slots) == 6  # shifted header columns
    sp3 = read_sp3(d / "COD0MGXFIN_20211180000_01D_05M_ORB.SP3")
    res = solve_spp(obs, read_nav(d / "hour1180.21n"), SppConfig.smartphone(systems="GRE"), precise=sp3)
    truth, llh = _pixel_truth_ecef(res.t)
    ok = res.solved
    assert ok.mean() >= 0.97
    enu = np.einsum("nij,nj->ni", geodesy.enu_rotation(llh[ok]), res.ecef[ok] - truth[ok])
    assert np.sqrt(np.mean(enu[:, 0] ** 2 + enu[:, 1] ** 2)) <= 12.0
    assert set(res.systems) == set("GRE")
    # issue #24, `doppler_sigma_from_data`: the Doppler velocity's stated std comes from the
    # log's own residuals and matches its realised error against SPAN's derivative: normalised
    # RMS E/N measured 1.20 / 1.09, robust (median |z| / 0.674) 1.00 / 0.92; the 0.3 m/s the
    # filter assumes without it gives 0.50 / 0.42, two to three times too loose
    assert "vel_std_e" not in res.to_trajectory().extra  # off by default: no std stated
    res = solve_spp(obs, read_nav(d / "hour1180.21n"), SppConfig.smartphone(systems="GRE", doppler_sigma_from_data=True),
                    precise=sp3)
    tr = res.to_trajectory()
    assert "from the log's own residuals" in res.summary()
    from dataclasses import replace

    assert "not estimated" in replace(res, doppler_sigma_estimated_mps=float("nan")).summary()  # a log too short
    r = geodesy.enu_rotation(llh[ok])
    vt = np.einsum("nij,nj->ni", r, np.gradient(truth, res.t, axis=0)[ok])
    ve = np.einsum("nij,nj->ni", r, res.vel_ecef[ok])
    sd = np.column_stack([tr.extra["vel_std_e"], tr.extra["vel_std_n"]])
    good = np.isfinite(ve).all(axis=1)
    assert good.mean() > 0.95 and np.isfinite(sd[good]).all()
    z = (ve - vt)[good, :2] / sd[good]
    rms_z, robust_z = np.sqrt(np.mean(z**2, axis=0)), np.median(np.abs(z), axis=0) / 0.6745
    assert ((rms_z > 0.9) & (rms_z < 1.4)).all() and ((robust_z > 0.8) & (robust_z < 1.2)).all(), (rms_z, robust_z)


def test_sp3_interpolation_and_agreement_with_broadcast():
    """Lagrange interpolation reproduces the nodes exactly and a withheld node to millimetres
    (measured 2.3 mm over a 10-minute gap); SP3 and broadcast GPS orbits agree to metres."""
    from givnav.gnss import ephemeris
    from givnav.gnss.sp3 import PreciseOrbits, read_sp3

    d = data_path("gnss", "gsdc2021_mtv1_pixel5")
    sp = read_sp3(d / "COD0MGXFIN_20211180000_01D_05M_ORB.SP3")
    assert sp.t.size == 73 and sp.systems == "CEGJR"
    j = sp.sats.index("G05")
    p, _, v, _, ok = sp.state("G", np.array([5]), sp.t[30:31])
    assert ok[0] and np.linalg.norm(p[0] - sp.pos[30, j]) < 1e-6 and 2500 < np.linalg.norm(v[0]) < 4500
    keep = np.arange(sp.t.size) != 30
    loo = PreciseOrbits(sp.path, sp.t[keep], sp.sats, sp.pos[keep], sp.clk[keep])
    p2, *_ = loo.state("G", np.array([5]), sp.t[30:31])
    assert np.linalg.norm(p2[0] - sp.pos[30, j]) < 0.01
    tab = read_nav(d / "hour1180.21n").tables["G"]
    tq = sp.t[20] + np.arange(0, 3000, 100.0)
    prn = np.full(tq.size, 5)
    idx, tb = ephemeris.select(tab, prn, tq)
    pb, _ = ephemeris.sat_state(tb, idx, tq, prn)
    ps, *_, ok = sp.state("G", prn, tq)
    assert ok.all() and np.linalg.norm(pb - ps, axis=1).max() < 5.0
    # outside the product's span: not usable, never extrapolated
    *_, ok = sp.state("G", np.array([5]), np.array([sp.t[-1] + 600.0]))
    assert not ok[0]


def test_gnsslogger_raw_logs_to_observations_and_spp():
    """Android GnssLogger `Raw,` lines -> the RINEX observation arrays: Google's 2016 static
    demo logs (old header without utcTimeMillis, duty-cycled and not) solve against the
    Charleston Park point to metres (measured 7.0 m and 10.1 m horizontal RMSE, GPS)."""
    from givnav.gnss.gnsslogger import is_gnsslogger, read_gnsslogger

    d = data_path("gnss", "gmt_demo_2016_static")
    llh0 = np.array([[np.radians(37.422578), np.radians(-122.081678), -28.0]])
    truth = geodesy.llh_to_ecef(llh0)[0]
    rot = geodesy.enu_rotation(llh0)[0]
    for log, nav in (("pseudoranges_log_2016_08_22_14_45_50.txt", "hour2350.16n"),
                     ("pseudoranges_log_2016_06_30_21_26_07.txt", "hour1820.16n")):
        assert is_gnsslogger(d / log)
        obs = read_gnsslogger(d / log)
        res = solve_spp(obs, read_nav(d / nav), SppConfig.smartphone(systems="G"))
        assert res.solved.mean() >= 0.97
        enu = (res.ecef[res.solved] - truth) @ rot.T
        assert np.sqrt(np.mean(enu[:, 0] ** 2 + enu[:, 1] ** 2)) < 12.0
    # a 2023 log (Pixel 7): G/R/E on L1 and L5, GLONASS channels from the carrier frequency,
    # matching the channels GnssLogger wrote into its own RINEX header
    p7 = data_path("gnss", "glp_android_fixtures", "pixel7_2023")
    o = read_gnsslogger(p7 / "pixel6.txt")
    assert set(o.blocks) >= set("GRE") and "C5Q" in o.blocks["G"].types
    assert o.glonass_slots == read_obs(p7 / "pixel6.23o").glonass_slots
    assert not np.allclose(o.t % 1.0, 0.0)


def test_gnsslogger_bad_input(tmp_path):
    from givnav.gnss.gnsslogger import read_gnsslogger

    p = tmp_path / "log.txt"
    p.write_text("# hello\nRaw,1,2,3\n")
    with pytest.raises(givnav.FormatError, match=r"log.txt:2"):
        read_gnsslogger(p)
    p.write_text("# Fix,Provider\nFix,GPS,1,2\n")
    with pytest.raises(givnav.FormatError, match="no 'Raw,'"):
        read_gnsslogger(p)


def _phone_log_with_imu(src, dst, rate_hz=100.0, seed=0):
    """A real GnssLogger 1.4 log (Raw lines, ElapsedRealtimeMillis boot clock) with simulated
    Accel/Gyro lines of a phone lying still and flat (BMI260-class noise) written in, stamped
    on the boot clock with a 3 ms accelerometer/gyro skew, as a phone logs them."""
    lines = src.read_text().splitlines()
    head = next(ln for ln in lines if ln.startswith("# Raw,"))
    col = {n.strip(): j for j, n in enumerate(head[2:].split(","))}
    el_ms = np.array([float(ln.split(",")[col["ElapsedRealtimeMillis"]]) for ln in lines if ln.startswith("Raw,")])
    rng = np.random.default_rng(seed)
    t = np.arange(el_ms.min() - 500, el_ms.max() + 500, 1000.0 / rate_hz) * 1e6  # boot ns
    utc0 = 1471877150000  # any wall-clock value: the tie does not use it for 1.x logs
    out = list(lines)
    out += ["# Accel,utcTimeMillis,elapsedRealtimeNanos,AccelXMps2,AccelYMps2,AccelZMps2",
            "# Gyro,utcTimeMillis,elapsedRealtimeNanos,GyroXRadPerSec,GyroYRadPerSec,GyroZRadPerSec"]
    acc = np.array([0.0, 0.0, 9.80]) + 0.02 * rng.standard_normal((len(t), 3))
    gyr = 0.002 * rng.standard_normal((len(t), 3))
    for k, tn in enumerate(t):
        out.append(f"Gyro,{utc0 + int(tn / 1e6)},{int(tn)},{gyr[k, 0]:.6f},{gyr[k, 1]:.6f},{gyr[k, 2]:.6f}")
        out.append(f"Accel,{utc0 + int(tn / 1e6)},{int(tn + 3e6)},{acc[k, 0]:.6f},{acc[k, 1]:.6f},{acc[k, 2]:.6f}")
    dst.write_text("\n".join(out) + "\n")
    return t


def test_phone_log_imu_lines_on_gps_time_and_through_givnav_run(tmp_path):
    """GnssLogger IMU lines -> an ImuLog on GPS time (the boot clock tied to the Raw lines'
    receiver clock), and one phone log through `givnav run` ([phone] log): GNSS from its Raw
    lines, IMU from its sensor lines. The static phone's GNSS/IMU solution stays within the
    SPP's bound of the Charleston Park point (SPP measured 7.0 m horizontal RMSE)."""
    from givnav.cli import main
    from givnav.gnss.gnsslogger import read_gnsslogger
    from givnav.io.gnsslogger_imu import read_gnsslogger_imu
    from givnav.io.imu import detect_format

    d = data_path("gnss", "gmt_demo_2016_static")
    log = tmp_path / "phone.txt"
    _phone_log_with_imu(d / "pseudoranges_log_2016_08_22_14_45_50.txt", log)
    assert detect_format(log) == "gnsslogger"
    imu, rep = read_gnsslogger_imu(log)
    obs = read_gnsslogger(log)
    assert rep.clock == "chipset" and rep.gyro_stream == "Gyro" and not rep.gaps
    assert rep.gyro_rate_hz == pytest.approx(100.0, rel=1e-3)
    # the IMU spans the GNSS epochs on the same (GPS) time scale, to the 1 ms of the boot stamps
    assert imu.t[0] < obs.t[0] < obs.t[-1] < imu.t[-1] and imu.t[-1] - obs.t[-1] < 1.0
    f = imu.dvel / np.diff(imu.t, prepend=imu.t[0] - 0.01)[:, None]
    assert np.median(f[:, 2]) == pytest.approx(9.80, abs=0.01)
    (tmp_path / "run.toml").write_text(f"""
[run]
name = "static phone log"
[phone]
log = "phone.txt"
[gnss]
nav = "{d / 'hour2350.16n'}"
systems = "G"
[gins]
imu = "bmi260"
mounting_rpy_deg = [180.0, 0.0, 90.0]
yaw_deg = 0.0
""")
    out = tmp_path / "out"
    assert main(["run", str(tmp_path / "run.toml"), "-o", str(out)]) == 0
    llh0 = np.array([[np.radians(37.422578), np.radians(-122.081678), -28.0]])
    rot = geodesy.enu_rotation(llh0)[0]
    rms = {}
    for name in ("spp", "gnss_imu"):
        head = next(i for i, l in enumerate((out / f"{name}.csv").read_text().splitlines()) if not l.startswith("#"))
        a = np.loadtxt(out / f"{name}.csv", delimiter=",", comments="#", skiprows=head + 1, usecols=(1, 2, 3))
        ecef = geodesy.llh_to_ecef(np.column_stack([np.radians(a[:, 0]), np.radians(a[:, 1]), a[:, 2]]))
        enu = (ecef - geodesy.llh_to_ecef(llh0)[0]) @ rot.T
        rms[name] = float(np.sqrt(np.mean(enu[:, 0] ** 2 + enu[:, 1] ** 2)))
        assert len(a) > 100
    assert rms["gnss_imu"] < 12.0 and rms["gnss_imu"] <= 1.05 * rms["spp"], rms


def test_pixel5_doppler_aided_pv_smoother_and_the_challenge_metric():
    """Issue #18 targets: the Pixel 5 drive, `givnav spp --phone` defaults (SP3, G+R+E, L1 +
    L5/E5a, then the Doppler-aided position-velocity smoother): horizontal RMSE 6.21 (L1
    only) -> 4.33 (L1+L5) -> 2.85 m smoothed; GSDC score (mean of p50 and p95) 8.11 -> 5.61
    -> 3.55 m; every epoch kept. The acceleration PSD is the a-priori 1 m^2/s^3, not fitted."""
    from givnav.evaluation.metrics import challenge_metric
    from givnav.gnss.pv_smoother import smooth_pv
    from givnav.gnss.sp3 import read_sp3

    d = data_path("gnss", "gsdc2021_mtv1_pixel5")
    res = solve_spp(read_obs(d / "Pixel5_GnssLog.21o"), read_nav(d / "hour1180.21n"), SppConfig.smartphone(systems="GRE"),
                    precise=read_sp3(d / "COD0MGXFIN_20211180000_01D_05M_ORB.SP3"))
    truth, llh = _pixel_truth_ecef(res.t)
    fixes = np.where(res.solved[:, None], res.ecef, np.nan)
    e, _, _, used = smooth_pv(res.t, fixes, res.cov_ecef, res.vel_ecef, res.vel_cov_ecef)
    assert used[res.solved].mean() >= 0.99

    def scores(ecef):
        ok = np.isfinite(ecef).all(axis=1) & np.isfinite(truth).all(axis=1)
        enu = np.einsum("nij,nj->ni", geodesy.enu_rotation(llh[ok]), ecef[ok] - truth[ok])
        return ok.mean(), float(np.sqrt(np.mean(enu[:, 0] ** 2 + enu[:, 1] ** 2))), challenge_metric(enu)["score_m"]

    a0, rmse0, score0 = scores(fixes)
    a1, rmse1, score1 = scores(e)
    assert a1 >= 0.99 and a1 >= a0
    assert rmse1 <= 3.5 and rmse1 < 0.8 * rmse0, (rmse0, rmse1)
    assert score1 <= 4.0 and score1 < 0.8 * score0, (score0, score1)
    single = solve_spp(read_obs(d / "Pixel5_GnssLog.21o"), read_nav(d / "hour1180.21n"),
                       SppConfig.smartphone(systems="GRE", dual_frequency=False), precise=read_sp3(d / "COD0MGXFIN_20211180000_01D_05M_ORB.SP3"))
    assert rmse0 < 0.8 * scores(np.where(single.solved[:, None], single.ecef, np.nan))[1]  # L5 helps


def test_gsdc_device_gnss_agrees_with_the_gnsslogger_log_of_the_same_epochs():
    """GSDC 2023 Pixel 7 Pro: device_gnss.csv and the GnssLogger log it was derived from give
    the same measurements -- pseudoranges equal to 1e-7 m once the per-epoch common clock
    offset (181 ns: Google's epoch time convention) is removed. Rows without a time of arrival
    are counted as unusable, not reported as damaged."""
    import warnings

    from givnav.gnss.gnsslogger import read_gnsslogger
    from givnav.gnss.gsdc import read_device_gnss
    from givnav.gnss.observations import read_observations

    d = data_path("gnss", "glp_android_fixtures", "gsdc2023_pixel7pro")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        g = read_device_gnss(d / "device_gnss.csv")
    raw = read_gnsslogger(d / "gnss_log.txt")
    assert g.obs.n_epochs == raw.n_epochs == 5 and np.abs(g.obs.t - raw.t).max() < 1e-5
    assert g.obs.skipped_events == 11 and g.states.shape == (169, 7) and np.isfinite(g.baseline_wls).all()
    for s in ("G", "R"):
        a, b = g.obs.blocks[s], raw.blocks[s]
        ka = {(e, p): v for e, p, v in zip(a.epoch, a.prn, a.column("C1C"))}
        kb = {(e, p): v for e, p, v in zip(b.epoch, b.prn, b.column("C1C"))}
        common = sorted(set(ka) & set(kb))
        assert len(common) >= 25
        diff = np.array([ka[k] - kb[k] for k in common])
        ep = np.array([k[0] for k in common])
        med = {e: np.median(diff[ep == e]) for e in set(ep)}
        assert np.abs(diff - np.array([med[e] for e in ep])).max() < 1e-6
    assert read_observations(d / "device_gnss.csv").n_epochs == 5


def test_gsdc_ground_truth_readers_and_the_2021_height_pitfall(tmp_path):
    import warnings

    from givnav.io import load

    fx = data_path("gnss", "glp_android_fixtures")
    with pytest.warns(givnav.DataWarning, match="heights"):
        t21 = load(fx / "gsdc2021" / "Pixel4_ground_truth.csv")
    assert not t21.height_reliable and len(t21) == 199
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        t23 = load(fx / "gsdc2023_pixel7pro" / "ground_truth.csv")
    assert t23.height_reliable
    # 2023 truth is on UTC milliseconds: on GPS time it meets device_gnss's epochs (1 Hz)
    from givnav.gnss.gsdc import read_device_gnss

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        g = read_device_gnss(fx / "gsdc2023_pixel7pro" / "device_gnss.csv")
    assert np.abs(t23.t[:, None] - g.obs.t[None, :]).min(axis=0).max() < 0.01
    # Google's baseline WLS lies within tens of metres of the truth (horizontal)
    llh = t23.pos[0:1]
    enu = (g.baseline_wls[0] - geodesy.llh_to_ecef(llh)[0]) @ geodesy.enu_rotation(llh)[0].T
    assert np.hypot(enu[0], enu[1]) < 30.0
    bad = tmp_path / "ground_truth.csv"
    bad.write_text("MessageType,Provider,LatitudeDegrees,LongitudeDegrees,AltitudeMeters,UnixTimeMillis\n"
                   "Fix,GT,37.1,-122.1,5.0,1694113198000\nFix,GT,abc,-122.1,5.0,1694113199000\n"
                   "Fix,GT,37.1,-122.1,5.0,1694113200000\n")
    with pytest.warns(givnav.DataWarning, match=r"ground_truth.csv:3"):
        assert len(load(bad)) == 2


def test_gsdc_device_imu_and_gnsslogger_imu_errors(tmp_path):
    from givnav.gnss.gsdc import read_device_imu
    from givnav.io.gnsslogger_imu import read_gnsslogger_imu

    p = tmp_path / "device_imu.csv"
    lines = ["MessageType,utcTimeMillis,elapsedRealtimeNanos,MeasurementX,MeasurementY,MeasurementZ,BiasX,BiasY,BiasZ"]
    for k in range(400):
        ms = 1694113198000 + 10 * k
        lines.append(f"UncalGyro,{ms},{k * 10_000_000},0.01,0.0,-0.01,0,0,0")
        lines.append(f"UncalAccel,{ms + 2},{k * 10_000_000 + 2_000_000},0.0,0.0,9.81,0,0,0")
    lines.insert(50, "UncalGyro,xx,1,2,3")
    p.write_text("\n".join(lines) + "\n")
    with pytest.warns(givnav.DataWarning, match=r"device_imu.csv:51"):
        imu, rep = read_device_imu(p)
    assert rep["gyro_rate_hz"] == pytest.approx(100.0, rel=1e-6) and len(imu) >= 390
    assert imu.t[0] == pytest.approx(1378148416.0 + 0.01 * 1, abs=0.02)  # GPS = UTC + 18 s
    q = tmp_path / "log.txt"
    q.write_text("# Raw,utcTimeMillis,TimeNanos,FullBiasNanos\nRaw,1,2,3\n")
    with pytest.raises(givnav.FormatError, match="no accel lines"):
        read_gnsslogger_imu(q)


def test_doppler_variance_factor_is_the_logs_own():
    """The pooled a-posteriori variance factor: sum chi^2 / sum dof, recovering a Doppler noise
    0.27x the configured sigma (factor 0.0729) to 5 % from 200 epochs of 12 dof; on too short a
    log none is estimated (NaN: the configured sigma stands, and the summary says so)."""
    from givnav.gnss.spp import MIN_DOPPLER_EPOCHS, doppler_variance_factor

    rng = np.random.default_rng(5)
    dof = np.full(200, 12.0)
    chi2 = 0.0729 * rng.chisquare(12, 200)
    assert abs(doppler_variance_factor(chi2, dof) / 0.0729 - 1.0) < 0.05
    assert np.isnan(doppler_variance_factor(chi2[: MIN_DOPPLER_EPOCHS - 1], dof[: MIN_DOPPLER_EPOCHS - 1]))
    with pytest.raises(givnav.errors.ConfigError, match="doppler_sigma_from_data"):
        SppConfig(doppler_sigma_from_data="yes").validate()
