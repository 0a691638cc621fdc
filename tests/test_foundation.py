"""The foundation: core module, error mapping, geodesy vs pymap3d, rotations, IO, time, CLI."""
from __future__ import annotations

import datetime as dt
import subprocess
import sys

import numpy as np
import pymap3d
import pytest

import givnav
from givnav import geodesy, rotations, timeutil
from givnav.io import read_csv, read_tum, write_csv, write_tum, write_kml, write_gpx
from givnav.trajectory import Frame, Trajectory


def test_core_module_and_version():
    assert givnav._core.__version__ == givnav.__version__
    assert issubclass(givnav.DataError, givnav.GivnavError)
    assert issubclass(givnav.FormatError, givnav.GivnavError)
    assert givnav.DataError.__module__ == "givnav"


@pytest.mark.parametrize(
    "bad",
    [np.array([[np.nan, 0.0, 0.0]]), np.array([[0.0, np.inf, 0.0]]), np.zeros((4, 2)), np.zeros((3, 4))],
)
def test_rust_errors_become_givnav_errors(bad):
    with pytest.raises(givnav.DataError):
        givnav._core.llh_to_ecef(bad)


def test_non_contiguous_is_an_error_not_a_crash():
    a = np.zeros((10, 6))[:, ::2]
    with pytest.raises(givnav.DataError, match="contiguous"):
        givnav._core.ecef_to_llh(a)
    # the Python wrapper makes it contiguous instead
    assert geodesy.ecef_to_llh(np.ascontiguousarray(a) + [6378137.0, 0, 0]).shape == (10, 3)


def test_geodesy_matches_pymap3d():
    rng = np.random.default_rng(1)
    n = 2000
    llh = np.column_stack([rng.uniform(-1.55, 1.55, n), rng.uniform(-np.pi, np.pi, n), rng.uniform(-500, 20000, n)])
    ours = geodesy.llh_to_ecef(llh)
    ref = np.column_stack(pymap3d.geodetic2ecef(llh[:, 0], llh[:, 1], llh[:, 2], deg=False))
    assert np.max(np.abs(ours - ref)) < 1e-3  # 1 mm
    back = geodesy.ecef_to_llh(ours)
    lat, lon, h = pymap3d.ecef2geodetic(ours[:, 0], ours[:, 1], ours[:, 2], deg=False)
    assert np.max(np.abs(back[:, 0] - lat)) < 1e-9
    assert np.max(np.abs(np.angle(np.exp(1j * (back[:, 1] - lon))))) < 1e-9
    assert np.max(np.abs(back[:, 2] - h)) < 1e-3
    assert np.max(np.abs(back - llh)) < 1e-8  # our own round trip


def test_enu_matches_pymap3d():
    ref = (np.radians(55.49), np.radians(8.45), 60.0)
    ecef = geodesy.llh_to_ecef([[ref[0] + 1e-4, ref[1] - 2e-4, 80.0]])
    ours = geodesy.ecef_to_enu(ecef, ref)[0]
    e, n, u = pymap3d.ecef2enu(*ecef[0], *ref, deg=False)
    assert np.allclose(ours, [e, n, u], atol=1e-6)
    assert np.allclose(geodesy.enu_to_ecef(ours[None], ref), ecef, atol=1e-6)


def test_gravity_and_radii():
    # Somigliana at 45 deg, sea level: 9.80619920 m/s^2 (WGS84 normal gravity tables)
    assert givnav._core.normal_gravity(np.radians(45.0), 0.0) == pytest.approx(9.806199, abs=2e-5)
    m, n = givnav._core.radii(0.0)
    assert n == pytest.approx(6378137.0, abs=1e-6)
    assert m == pytest.approx(6335439.327, abs=1e-3)


def test_rotations_round_trip_and_agree():
    rng = np.random.default_rng(2)
    rpy = np.column_stack([rng.uniform(-3, 3, 500), rng.uniform(-1.5, 1.5, 500), rng.uniform(-3, 3, 500)])
    c = rotations.euler_to_dcm(rpy)
    assert np.max(np.abs(np.einsum("nji,njk->nik", c, c) - np.eye(3))) < 1e-12
    assert np.max(np.abs(rotations.dcm_to_euler(c) - rpy)) < 1e-9
    phi = rng.normal(0, 1, (500, 3))
    r = rotations.so3_exp(phi)
    small = np.linalg.norm(phi, axis=1)[:, None] < 3.1
    expect = phi * np.where(np.linalg.norm(phi, axis=1) > np.pi, np.nan, 1)[:, None]
    assert np.max(np.abs(rotations.so3_log(r) - expect), initial=0, where=small) < 1e-9
    q = rotations.dcm_to_quat(c)
    assert np.max(np.abs(rotations.quat_to_dcm(q) - c)) < 1e-12


def _sample_traj(frame: Frame, n: int = 50) -> Trajectory:
    rng = np.random.default_rng(3)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    a = rng.normal(size=(n, 3, 3))
    pos = rng.normal(0, 100, (n, 3)) + (np.array([3582104.7, 532590.1, 5232755.1]) if frame.kind == "ecef" else 0)
    return Trajectory(
        np.cumsum(rng.uniform(0.01, 1, n)) + 1.3e9, pos, frame, vel=rng.normal(size=(n, 3)), quat=q,
        cov=np.einsum("nij,nkj->nik", a, a), extra={"n_sat": rng.integers(4, 30, n).astype(float)},
    )


@pytest.mark.parametrize("frame", [Frame.ecef(), Frame.enu((0.9, 0.15, 60.0)), Frame.local("camera")])
def test_csv_round_trip_is_exact(tmp_path, frame):
    tr = _sample_traj(frame)
    back = read_csv(write_csv(tr, tmp_path / "a.csv"))
    assert back.frame == tr.frame
    for k in ("t", "pos", "vel", "quat", "cov"):
        assert np.array_equal(getattr(back, k), getattr(tr, k)), k
    assert np.array_equal(back.extra["n_sat"], tr.extra["n_sat"])


def test_tum_round_trip_is_exact(tmp_path):
    tr = _sample_traj(Frame.local("camera"))
    back = read_tum(write_tum(tr, tmp_path / "a.tum"))
    assert np.array_equal(back.t, tr.t) and np.array_equal(back.pos, tr.pos) and np.array_equal(back.quat, tr.quat)


def test_tum_bad_line_names_file_and_line(tmp_path):
    # issue 15: the damaged line is skipped with a warning naming file:line, the rest is kept;
    # a file with no usable line raises, naming the file
    p = tmp_path / "bad.txt"
    p.write_text("# c\n1 2 3 4 0 0 0 1\n2 3 4 5 0 0 1\n")
    with pytest.warns(givnav.DataWarning, match=r"bad.txt:3: expected 8 columns.*skipped 1"):
        tr = read_tum(p)
    assert len(tr) == 1 and tr.t[0] == 1.0
    p.write_text("2 3 4 5 0 0 1\n")
    with pytest.raises(givnav.FormatError, match=r"bad.txt: no usable data lines"):
        read_tum(p)


def test_ecef_csv_has_map_columns_and_kml(tmp_path):
    tr = _sample_traj(Frame.ecef())
    p = write_csv(tr, tmp_path / "e.csv")
    header = p.read_text().splitlines()[1].split(",")
    for c in ("t_gps", "ecef_x", "lat_deg", "lon_deg", "h_m", "std_e", "std_n", "std_u", "vel_e", "n_sat"):
        assert c in header
    assert "<coordinates>" in write_kml(tr, tmp_path / "a.kml").read_text()
    assert write_gpx(tr, tmp_path / "a.gpx").read_text().count("<trkpt") == len(tr)


def test_frame_conversions_preserve_positions():
    tr = _sample_traj(Frame.ecef())
    enu = tr.to_enu()
    back = enu.to_ecef()
    assert np.max(np.abs(back.pos - tr.pos)) < 1e-6
    assert np.max(np.abs(back.vel - tr.vel)) < 1e-12
    assert np.max(np.abs(back.cov - tr.cov)) < 1e-9


def test_time_helpers():
    # comma2k19: GPS week 2012, TOW 404106.397 is 2018-08-02 16:14:48.397 UTC (18 leap seconds)
    t = timeutil.gps_from_week_tow(2012, 404106.397)
    assert t == pytest.approx(timeutil.gps_from_utc(dt.datetime(2018, 8, 2, 16, 14, 48, 397000)), abs=1e-6)
    assert timeutil.leap_seconds(dt.datetime(2005, 4, 2)) == 13
    week, tow = timeutil.week_tow_from_gps(t)
    assert week == 2012 and tow == pytest.approx(404106.397)
    assert timeutil.unix_from_gps(timeutil.gps_from_unix(1.6e9)) == pytest.approx(1.6e9)


def test_cli_version_and_unbuilt_command():
    out = subprocess.run([sys.executable, "-m", "givnav", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and givnav.__version__ in out.stdout


def test_bench_json_lines():
    out = subprocess.run([sys.executable, "-m", "givnav", "bench", "--json", "--quick", "--only", "geodesy"],
                         capture_output=True, text=True, check=True)
    import json

    recs = [json.loads(l) for l in out.stdout.splitlines()]
    rec = recs[-1]
    for k in ("name", "n", "seconds", "rate", "peer", "ratio"):
        assert k in rec
    assert rec["ratio"] > 0


def test_rpe_splits_a_known_error_into_translation_and_rotation():
    """`evaluation.rpe` (evo_rpe over `delta` poses): an estimate whose every step carries one
    extra turn of 0.5 deg about z and an extra 1 cm along its own x has, at delta 1, a rotation
    RPE of 0.5 deg and a translation RPE of 1 cm; at delta 2 the angle of the two extra turns
    composed through the step between them, s^T E s E."""
    from givnav.evaluation import rpe

    n = 40
    rng = np.random.default_rng(3)
    steps = [rotations.euler_to_dcm(rng.normal(0, 0.2, 3)) for _ in range(n - 1)]
    moves = rng.normal(0, 0.05, (n - 1, 3))
    extra = rotations.euler_to_dcm(np.array([0.0, 0.0, np.radians(0.5)]))
    dx = np.array([0.01, 0.0, 0.0])

    def chain(turn, shift):
        r, p = [np.eye(3)], [np.zeros(3)]
        for s, m in zip(steps, moves):
            p.append(p[-1] + r[-1] @ (m + shift))
            r.append(r[-1] @ s @ turn)
        return np.array(r), np.array(p)

    rr, pr = chain(np.eye(3), np.zeros(3))
    re_, pe = chain(extra, dx)
    t = np.arange(n) * 0.1
    ref = Trajectory(t, pr, Frame.local("truth"), quat=rotations.dcm_to_quat(rr))
    est = Trajectory(t, pe, Frame.local("camera"), quat=rotations.dcm_to_quat(re_))
    one = rpe(est, ref, delta=1)
    assert one["rpe_rot_rmse_deg"] == pytest.approx(0.5, abs=1e-6)
    assert one["rpe_rmse_m"] == pytest.approx(0.01, abs=1e-9) and one["n_pairs"] == n - 1
    two = rpe(est, ref, delta=2)
    ang = [np.degrees(np.arccos((np.trace(s.T @ extra @ s @ extra) - 1) / 2)) for s in steps[1:]]
    assert two["rpe_rot_rmse_deg"] == pytest.approx(np.sqrt(np.mean(np.square(ang))), abs=1e-6)
    assert 0.9 < two["rpe_rot_rmse_deg"] <= 1.0
    assert rpe(ref, ref, delta=3)["rpe_rot_rmse_deg"] == pytest.approx(0.0, abs=1e-5)
