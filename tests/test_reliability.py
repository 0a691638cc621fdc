"""Issue 15: damaged input keeps what it can, every error names its place.

Three damages real files have -- cut off mid-record, one record garbled in the middle, a
half-written last line -- must cost no intact record. Then the fuzz campaign of
`givnav.bench.fuzz` in small: every reader, mutated copies of real files, and nothing but a
`GivnavError` may escape (`benches/fuzz.py` runs the long campaign)."""
from __future__ import annotations

import random
import warnings

import numpy as np
import pytest

from conftest import DATA, data_path
from givnav import DataWarning, GivnavError


def _count(value) -> int:
    """Records read: ephemerides, epochs, samples, rows (1 for a settings file)."""
    if hasattr(value, "tables"):  # NavData
        return sum(len(t) for t in value.tables.values())
    if hasattr(value, "t"):  # ObsData, PreciseOrbits, ImuLog, Trajectory
        return int(np.size(value.t))
    return 1


def _readers():
    from givnav.bench.fuzz import readers

    return {r.name: r for r in readers(DATA if DATA.exists() else None)}


READERS = _readers()
#: readers whose records are whole lines or blocks a damage can cut (not compressed files, not
#: a TOML configuration: damaged, it is unusable as a whole and raises naming file and line)
LINE_READERS = [n for n in READERS if not n.endswith("gz") and n != "run TOML"]


def _sample(name, tmp_path):
    r = READERS[name]
    p = r.make(tmp_path)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        full = r.read(p)
    assert not [x for x in w if "damaged" in str(x.message)], name  # the intact sample reads clean
    return r, p.read_bytes(), _count(full)


def _read(r, data, tmp_path):
    p = tmp_path / f"damaged{r.suffix}"
    p.write_bytes(data)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        value = r.read(p)
    return value, [x for x in w if issubclass(x.category, DataWarning)]


@pytest.mark.parametrize("name", LINE_READERS)
def test_a_garbled_record_in_the_middle_costs_only_itself(name, tmp_path):
    r, data, n = _sample(name, tmp_path)
    lines = data.split(b"\n")
    body = [i for i, l in enumerate(lines) if l.strip() and not l.startswith((b"#", b"%", b">"))]
    body = [i for i in body if b"END OF HEADER" not in lines[i] and b"Raw," not in lines[i][:2]] or body
    k = body[len(body) * 2 // 3]
    lines[k] = b"@@" + lines[k][2:].replace(b"0", b"#").replace(b"1", b"x")
    value, warned = _read(r, b"\n".join(lines), tmp_path)
    # one record touched: at most that record (or, for records of several lines, the epoch
    # or ephemeris it belongs to) is lost, and the reader says so
    assert _count(value) >= n - 1, (name, _count(value), n)
    if _count(value) < n:
        assert warned and ("damaged" in str(warned[0].message)), name


@pytest.mark.parametrize("name", LINE_READERS)
def test_a_file_cut_off_mid_record_keeps_every_record_before_the_cut(name, tmp_path):
    r, data, n = _sample(name, tmp_path)
    rng = random.Random(name)
    for _ in range(3):
        cut = rng.randrange(len(data) * 3 // 4, len(data) - 2)
        part = data[:cut]
        full_before = _count(r.read(_write(tmp_path, r, part[: part.rfind(b"\n") + 1]))) if b"\n" in part else 0
        value, _ = _read(r, part, tmp_path)
        # everything before the cut line survives (a cut record of several lines is lost)
        assert _count(value) >= full_before - 1, (name, cut, _count(value), full_before)


@pytest.mark.parametrize("name", LINE_READERS)
def test_a_half_written_last_line_is_skipped_not_fatal(name, tmp_path):
    r, data, n = _sample(name, tmp_path)
    body = data.rstrip(b"\n")
    last = body.rfind(b"\n")
    half = body[: last + 1 + (len(body) - last - 1) // 2]
    value, _ = _read(r, half, tmp_path)
    assert _count(value) >= n - 1, (name, _count(value), n)


def _write(tmp_path, r, data):
    p = tmp_path / f"intact{r.suffix}"
    p.write_bytes(data)
    return p


@pytest.mark.parametrize("name", list(READERS))
def test_fuzzed_copies_raise_only_givnav_errors(name, tmp_path):
    """The campaign in small (hypothesis picks the mutations): a value with finite times and
    positions, or a GivnavError -- no other exception, no hang."""
    hypothesis = pytest.importorskip("hypothesis")
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from givnav.bench.fuzz import MUTATIONS, check_case, mutate

    r = READERS[name]
    data = r.make(tmp_path).read_bytes()

    @settings(max_examples=12, deadline=None, database=None, suppress_health_check=list(HealthCheck))
    @given(seed=st.integers(0, 2**32 - 1), kinds=st.lists(st.sampled_from(MUTATIONS), min_size=1, max_size=3))
    def case(seed, kinds):
        bad, names = mutate(data, random.Random(seed), tuple(kinds), n=len(kinds))
        status, detail = check_case(r, bad, tmp_path, limit_s=20.0)
        assert status != "finding", (names, detail)

    case()
    assert hypothesis is not None


def test_errors_name_their_place(tmp_path):
    """A navigation file with a header and no records: the SPP error names both files; a
    KF-GINS IMU file with a NaN sample: a warning with the file's own line number."""
    from givnav.gnss.rinex_nav import read_nav
    from givnav.gnss.rinex_obs import read_obs
    from givnav.gnss.spp import solve_spp
    from givnav.io import kfgins

    g = data_path("gnss", "geonet_0759_2005092")
    head = g.joinpath("07590920.05n").read_bytes().split(b"END OF HEADER")[0] + b"END OF HEADER\n"
    nav_p = tmp_path / "empty.05n"
    nav_p.write_bytes(head)
    with pytest.raises(GivnavError, match=r"empty\.05n.*holds no ephemeris"):
        solve_spp(read_obs(g / "07590920.05o"), read_nav(nav_p))
    rows = np.column_stack([1e5 + np.arange(40) * 0.005, np.full((40, 3), 1e-5), np.tile([0, 0, -0.049], (40, 1))])
    imu_p = tmp_path / "imu.txt"
    text = "# comment line\n" + "\n".join(" ".join(f"{v:.9f}" for v in r) for r in rows) + "\n"
    lines = text.splitlines()
    lines[31] = lines[31].replace(lines[31].split()[3], "nan")
    imu_p.write_text("\n".join(lines) + "\n")
    with pytest.warns(DataWarning, match=r"imu\.txt:32: "):
        imu = kfgins.read_imu(imu_p)
    assert len(imu) == 39


def test_rinex4_navigation_reads_as_its_rinex3_twin(tmp_path):
    """Issue 15: RINEX 4 LNAV/INAV/D1/FDMA records give the ephemerides of the same RINEX 3
    file, its ION record the Klobuchar terms; the CNAV and STO records are named once."""
    from givnav.bench.fuzz import write_rinex4_nav
    from givnav.gnss.rinex_nav import read_nav

    src = data_path("gnss", "esbc00dnk_2020177", "ESBC00DNK_R_20201770000_01D_MN.rnx.gz")
    v3 = read_nav(src)
    with pytest.warns(DataWarning, match="not used"):
        v4 = read_nav(write_rinex4_nav(src, tmp_path / "v4.rnx"))
    assert set(v4.tables) == set(v3.tables) == {"G", "R", "E", "C", "J"}
    for s, t in v3.tables.items():
        assert np.array_equal(t.prn, v4.tables[s].prn) and np.array_equal(t.toc, v4.tables[s].toc)
        for k in t.cols:
            assert np.allclose(t.cols[k], v4.tables[s].cols[k], equal_nan=True), (s, k)
    assert v4.iono_gps is not None and v4.iono_gps[4] == pytest.approx(88064.0)
    assert v4.extras["unused_messages"] == {"EPH G CNAV": 1, "STO": 1}


def test_imu_samples_with_nan_are_dropped_or_interpolated_and_said(tmp_path):
    """Issue 15 "numbers in, numbers out": a NaN in an IMU CSV is dropped (named file:line)
    or, with repair="interpolate", filled from its neighbours -- and said; no NaN comes out.
    A clipped axis is reported as saturated."""
    from givnav.imulog import ImuLog
    from givnav.io.imu import read_imu, write_imu_csv

    t = 1e5 + np.arange(200) * 0.01
    w = np.column_stack([0.1 * np.sin(t), 0.05 * np.cos(t), np.full(200, 0.02)])
    f = np.tile([0.0, 0.0, -9.8], (200, 1))
    p = tmp_path / "imu.csv"
    write_imu_csv(p, ImuLog.from_rates(t, w, f))
    lines = p.read_text().splitlines()
    lines[51] = lines[51].rsplit(",", 1)[0] + ",nan"
    p.write_text("\n".join(lines) + "\n")
    with pytest.warns(DataWarning, match=r"imu\.csv:52: non-finite value; skipped 1"):
        dropped = read_imu(p)
    assert len(dropped) == 199
    with pytest.warns(DataWarning, match=r"imu\.csv:52: 1 IMU sample\(s\) with non-finite values interpolated"):
        fixed = read_imu(p, repair="interpolate")
    assert len(fixed) == 200 and np.isfinite(fixed.dvel).all()
    assert fixed.dvel[50, 2] / 0.01 == pytest.approx(-9.8, abs=1e-6)
    clipped = ImuLog(t, np.clip(fixed.dtheta, -0.0006, 0.0006), fixed.dvel)
    assert any("saturated" in n for n in clipped.saturation())


def _adversarial_2d(cols: int):
    """Arrays a careless caller passes where (N, cols) float64 is expected."""
    good = np.column_stack([1e5 + np.arange(50) * 0.01] + [np.full(50, 0.01)] * (cols - 1))
    yield "empty", np.empty((0, cols))
    yield "one row", good[:1].copy()
    yield "nan", np.full((50, cols), np.nan)
    yield "inf", np.where(np.arange(cols) == 1, np.inf, good)
    yield "huge", good * 1e300
    yield "wrong columns", np.zeros((50, cols + 1))
    yield "non-contiguous", np.repeat(good, 2, axis=1)[:, ::2]
    yield "fortran", np.asfortranarray(good)
    yield "reversed times", good[::-1].copy()


def test_the_rust_boundary_takes_any_array_without_a_panic():
    """Issue 15: adversarial arrays (empty, one sample, NaN, Inf, huge, wrong shape,
    non-contiguous) into every array-taking core function: a GivnavError (or the argument
    conversion's TypeError), never a panic across pyo3, never a crash."""
    from givnav import _core
    from givnav.fusion import VisualFusionConfig
    from givnav.gins import GinsConfig

    cfg = GinsConfig().to_core()
    init = [0.6, 1.9, 20.0, 0, 0, 0, 0, 0, 0]
    vcfg = VisualFusionConfig().to_core()
    k = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    still = np.column_stack([1e5 + np.arange(50) * 0.01, np.zeros((50, 5)), np.full(50, -0.098)])  # level, at rest
    none = np.empty((0, 7))
    calls = {
        "gins_run imu": lambda a: _core.gins_run(a, none, none, 1e5, init, cfg),
        "gins_run gnss": lambda a: _core.gins_run(still, a, none, 1e5, init, cfg),
        "gins_run aided_vel": lambda a: _core.gins_run(still, none, none, 1e5, init, cfg, aided_vel=a),
        "visual_run": lambda a: _core.visual_run(a, vcfg),
        "visual_fit": lambda a: _core.visual_fit(a, vcfg, [1.0], [10.0], [0.3]),
        "llh_to_ecef": lambda a: _core.llh_to_ecef(a),
        "ecef_to_llh": lambda a: _core.ecef_to_llh(a),
        "format_table": lambda a: _core.format_table(a, [3] * a.shape[1] if a.ndim == 2 else [3]),
        "pnp_refine": lambda a: _core.pnp_refine(a, a[:, :2].copy() if a.ndim == 2 and a.shape[1] >= 2 else a, k, np.eye(4)),
    }
    cols = {"gins_run imu": 7, "gins_run gnss": 7, "gins_run aided_vel": 7, "visual_run": _core.VISUAL_IN_COLS,
            "visual_fit": _core.VISUAL_IN_COLS, "llh_to_ecef": 3, "ecef_to_llh": 3, "format_table": 4, "pnp_refine": 3}
    tried = 0
    for name, call in calls.items():
        for what, a in _adversarial_2d(cols[name]):
            try:
                call(a)
            except (GivnavError, TypeError):
                pass
            except BaseException as e:  # pyo3's PanicException derives from BaseException
                pytest.fail(f"{name} with {what}: {type(e).__name__}: {e}")
            tried += 1
    assert tried == len(calls) * 9
