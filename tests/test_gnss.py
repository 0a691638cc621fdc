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
    with pytest.raises(givnav.FormatError, match=r"bad.05o:26"):
        read_obs(p)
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
    header = out.read_text().splitlines()[1].split(",")
    for c in ("t_gps", "ecef_x", "ecef_y", "ecef_z", "lat_deg", "lon_deg", "h_m", "n_sat", "pdop", "std_e", "std_n", "std_u"):
        assert c in header, c
    assert len(tr) >= 110 and tr.frame.kind == "ecef"
