"""A new user's path (issue 27) and the interop defects of issues 24/25: what the README
promises of the command line and the API, on bad input too."""
from __future__ import annotations

import json
import pickle
import re

import numpy as np
import pytest

from conftest import data_path


def test_a_planted_cache_file_is_never_unpickled(tmp_path, monkeypatch):
    """Anyone who can write to a shared cache folder must not run code as the user: a pickle
    whose HMAC does not verify under the user's key is a miss, never loaded."""
    from givnav.pipeline.cache import StageCache

    monkeypatch.setenv("GIVNAV_CACHE_KEY", str(tmp_path / "key"))
    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    folder = tmp_path / "cache"
    c = StageCache(folder)
    c.put("spp", "k1", {"ok": 1})
    assert c.get("spp", "k1") == {"ok": 1}
    assert oct((tmp_path / "key").stat().st_mode & 0o777) == "0o600"
    # a planted file under the name of a real key, bare and with a forged tag
    for blob in (pickle.dumps(Payload()), b"\0" * 32 + pickle.dumps(Payload())):
        (folder / "spp-k1.pkl").write_bytes(blob)
        with pytest.warns(UserWarning, match="HMAC does not verify"):
            assert StageCache(folder).get("spp", "k1") is None
        assert not marker.exists()
    # another user's key (a different machine of a cluster): their files are misses too
    c.put("vo", "k2", [1, 2])
    monkeypatch.setenv("GIVNAV_CACHE_KEY", str(tmp_path / "other-key"))
    with pytest.warns(UserWarning):
        assert StageCache(folder).get("vo", "k2") is None


def test_associate_follows_tum_associate_py():
    """TUM's rule: every pair within max_dt is a candidate, greedy from the smallest difference;
    a frame whose nearest partner is taken pairs with its next nearest (the old rule dropped it)."""
    from givnav.timeutil import associate

    rgb = np.array([0.000, 0.030, 0.062, 0.100])
    depth = np.array([0.005, 0.040, 0.050, 0.099])
    ia, ib = associate(rgb, depth, 0.02)
    # rgb 0.030 -> 0.040 (0.010); rgb 0.062 -> 0.050 (0.012, its nearest 0.040 is taken)
    assert list(zip(ia, ib)) == [(0, 0), (1, 1), (2, 2), (3, 3)]
    # strict < as associate.py: a difference of exactly max_dt is not a pair
    assert len(associate(np.array([0.0]), np.array([0.02]), 0.02)[0]) == 0


def test_tum_sequence_keeps_its_clock_and_pairs_every_frame(tmp_path):
    """fr1_rpy 0-199: every colour frame paired (200 of 200), the VO file on the sequence's Unix
    clock so evo matches it against groundtruth.txt, GPS time in the frames CSV."""
    from givnav.cli import main
    from givnav.io import read_tum
    from givnav.vo import open_sequence

    seq_dir = data_path("vo", "tum_fr1_rpy_000_199")
    seq = open_sequence(seq_dir)
    assert len(seq) == 200 and seq.unpaired == 0
    out = tmp_path / "vo" / "rpy.tum"  # its folder does not exist yet
    assert main(["vo", str(seq_dir), "--intrinsics", str(seq_dir / "TUM1.yaml"), "--stop", "30", "-o", str(out), "--quiet"]) == 0
    vo = read_tum(out)
    assert vo.t[0] == pytest.approx(1305031229.528748, abs=1e-6)
    gt = read_tum(seq_dir / "groundtruth.txt")
    assert gt.t[0] <= vo.t[0] <= gt.t[-1]
    head = (tmp_path / "vo" / "rpy.tum.frames.csv").read_text().splitlines()[:2]
    assert head[0].startswith("index,t,t_gps,")
    t_seq, t_gps = map(float, head[1].split(",")[1:3])
    assert t_seq - t_gps == pytest.approx(315964800 - 15, abs=1e-3)  # Unix - GPS in 2011: the epochs' offset less 15 leap s
    assert main(["vo", str(seq_dir), "--intrinsics", str(seq_dir / "TUM1.yaml"), "--stop", "5", "--time", "gps",
                 "-o", str(tmp_path / "gps.tum"), "--quiet"]) == 0
    assert read_tum(tmp_path / "gps.tum").t[0] == pytest.approx(t_gps, abs=1e-6)


def test_eval_static_point_any_rate_folders_and_availability(tmp_path, capsys):
    """`givnav eval` on the cases a user has: a station's published coordinates, a 30 s truth,
    a sequence folder as truth; availability counted against the epochs the solver was given."""
    from givnav.cli import main
    from givnav.io import load, save

    d = data_path("gnss", "esbc00dnk_2020177")
    spp = tmp_path / "spp.csv"
    assert main(["spp", str(d / "DERIVED_ESBC00DNK_20201770200-0400_30S_MO.rnx"), str(d / "ESBC00DNK_R_20201770000_01D_MN.rnx.gz"),
                 "--systems", "GEC", "-o", str(spp)]) == 0
    truth_xyz = ["3582104.766", "532590.178", "5232755.139"]  # ITRF2014 at the epoch (PROVENANCE)
    assert main(["eval", "--truth-point", *truth_xyz, str(spp), "-o", str(tmp_path / "e1")]) == 0
    m = json.loads((tmp_path / "e1" / "metrics.json").read_text())["estimates"]["spp.csv"]
    # measured 0.734 m horizontal RMSE on 239/239 epochs (pyrtklib: see PROVENANCE)
    assert m["n"] == 239 and m["availability"] == 1.0
    assert m["rmse_m"]["h"] == pytest.approx(0.734, abs=0.01)
    assert main(["eval", "--truth-llh", "55.493567821", "8.456829608", "59.494", str(spp), "-o", str(tmp_path / "e2")]) == 0
    m2 = json.loads((tmp_path / "e2" / "metrics.json").read_text())["estimates"]["spp.csv"]
    assert m2["rmse_m"]["h"] == pytest.approx(m["rmse_m"]["h"], abs=0.005)
    # a 30 s truth (the station's point at every epoch of the file): interpolated over its own spacing
    tr = load(spp)
    thirty = type(tr)(tr.t, np.tile(np.array([float(x) for x in truth_xyz]), (len(tr), 1)), tr.frame, name="t30")
    save(thirty, tmp_path / "truth30.csv")
    assert main(["eval", "--truth", str(tmp_path / "truth30.csv"), str(spp), "-o", str(tmp_path / "e3")]) == 0
    m3 = json.loads((tmp_path / "e3" / "metrics.json").read_text())["estimates"]["spp.csv"]
    assert m3["n"] == 239 and m3["rmse_m"]["h"] == pytest.approx(m["rmse_m"]["h"], abs=1e-6)
    # half of the epochs withheld from the solution: availability 50 %, not a share of the truth's rate
    half = tr.select(np.arange(len(tr)) % 2 == 0)
    save(half, tmp_path / "half.csv")
    assert main(["eval", "--truth-point", *truth_xyz, str(tmp_path / "half.csv"), "-o", str(tmp_path / "e4")]) == 0
    m4 = json.loads((tmp_path / "e4" / "metrics.json").read_text())["estimates"]["half.csv"]
    assert m4["availability"] == pytest.approx(120 / 239)
    # bad input: one line, no traceback
    assert main(["eval", "--truth-point", "55", "8", "59", str(spp)]) == 1
    assert "--truth-llh" in capsys.readouterr().err


def test_eval_takes_a_seven_scenes_folder_as_truth(tmp_path):
    from givnav.cli import main

    seq = data_path("vo", "sevenscenes_redkitchen_300")
    assert main(["vo", str(seq), "-o", str(tmp_path / "vo.tum"), "--stop", "60", "--quiet"]) == 0
    assert main(["eval", "--truth", str(seq), str(tmp_path / "vo.tum"), "-o", str(tmp_path / "e")]) == 0
    m = json.loads((tmp_path / "e" / "metrics.json").read_text())["estimates"]["vo.tum"]
    assert m["n"] == 60 and m["ate_rmse_m"] < 0.015  # 0-99 is 0.73 cm (issue 25)


def test_gsdc_height_warning_only_on_gsdc_own_file():
    import warnings

    from givnav.errors import DataWarning
    from givnav.io import load

    d = data_path("gnss", "gsdc2021_mtv1_pixel5")
    with pytest.warns(DataWarning, match="heights"):
        assert load(d / "ground_truth.csv").height_reliable is False
    with warnings.catch_warnings():
        warnings.simplefilter("error", DataWarning)
        assert load(d / "truth_from_SPAN_10Hz_ellh.csv").height_reliable is True


def test_output_folders_made_or_refused_before_any_work(tmp_path, capsys):
    from givnav.cli import main

    d = data_path("gnss", "geonet_0759_2005092")
    args = ["spp", str(d / "07590920.05o"), str(d / "07590920.05n"), "--systems", "G", "-o"]
    assert main(args + [str(tmp_path / "a" / "b" / "spp.csv")]) == 0
    assert (tmp_path / "a" / "b" / "spp.csv").exists()
    capsys.readouterr()
    (tmp_path / "file").write_text("x")
    assert main(args + [str(tmp_path / "file" / "spp.csv")]) == 1
    err = capsys.readouterr().err
    assert "cannot create the output folder" in err and "read " not in err  # refused before reading
    assert main(args + [str(tmp_path / "spp.xyz")]) == 1
    assert "unsupported output extension" in capsys.readouterr().err


def test_gins_config_takes_toml_spellings_and_refuses_bad_types():
    from givnav.errors import ConfigError
    from givnav.gins import GinsConfig
    from givnav.gins.config import BMI260, ICM45686

    assert GinsConfig(imu="bmi260").imu is BMI260
    assert GinsConfig(imu="ICM45686", mounting_rpy_deg=[180, 0, 90]).mounting_rpy_deg == (180.0, 0.0, 90.0)
    assert GinsConfig().with_(imu="icm45686").imu is ICM45686
    assert GinsConfig(imu={"gyro_arw_deg_per_sqrt_h": 0.5, "accel_vrw_m_s_per_sqrt_h": 0.1, "gyro_bias_deg_per_h": 10.0,
                           "accel_bias_mg": 1.0, "gyro_scale_ppm": 100.0, "accel_scale_ppm": 100.0}).imu.name == "custom"
    for bad, key in ((dict(fading_b="0.9"), "fading_b"), (dict(imu="bmi999"), "bmi999"), (dict(nhc="yes"), "nhc"),
                     (dict(lever_arm_m=(1, 2)), "lever_arm_m"), (dict(imu=3), "imu"), (dict(cov_interval_s=float("nan")), "cov_interval_s"),
                     (dict(imu={"gyro_arw": 1}), "gyro_arw")):
        with pytest.raises(ConfigError, match=key):
            GinsConfig(**bad)


def _kfgins_drive(folder, delay_s=0.0, duration=600.0):
    """A simulated KF-GINS drive (KF-GINS files + YAML) whose IMU time tags run `delay_s` late."""
    from givnav.cli import main

    assert main(["simulate", "--scenario", "drive", "--duration", str(duration), "-o", str(folder)]) == 0
    if delay_s:
        imu = folder / "drive_imu.txt"
        a = np.loadtxt(imu)
        a[:, 0] += delay_s
        np.savetxt(imu, a, fmt="%.9f")
    return folder / "drive.yaml"


def _gins_toml(tmp_path, line: str):
    p = tmp_path / "gins.toml"
    p.write_text(f"[gins]\n{line}\n")
    return p


def test_every_gins_flag_takes_effect_with_kfgins_or_is_refused(tmp_path, capsys):
    """Issue 24 item 5: `givnav gins --kfgins` used to drop --estimate-time-offset, --nhc, --ekf,
    --preset, --no-zupt. Each now reaches the run (visible in what it does) or is refused."""
    from givnav.cli import main
    from givnav.io.kfgins import read_nav

    yaml = _kfgins_drive(tmp_path / "late", delay_s=0.04)
    truth = read_nav(yaml.parent / "drive_truth.nav")
    on_time = _kfgins_drive(tmp_path / "on_time")

    def run(*flags, name):
        out = tmp_path / f"{name}.nav"
        assert main(["gins", "--kfgins", str(yaml), "-o", str(out), *flags]) == 0
        return read_nav(out), capsys.readouterr().err

    plain, log0 = run(name="plain")
    est, log1 = run("--estimate-time-offset", name="offset")
    assert "estimate_time_offset=True" in log1
    m = re.search(r"IMU time offset ([-+0-9.]+) \+- ([0-9.]+) ms", log1)
    assert m and abs(float(m.group(1)) + 40.0) < 2 * float(m.group(2)), log1  # the IMU runs 40 ms late
    from givnav.evaluation import evaluate

    assert main(["gins", "--kfgins", str(on_time), "-o", str(tmp_path / "true_clock.nav")]) == 0
    e_true = evaluate(read_nav(tmp_path / "true_clock.nav"), truth)["rmse_m"]["h"]
    e_plain = evaluate(plain, truth)["rmse_m"]["h"]
    e_est = evaluate(est, truth)["rmse_m"]["h"]
    # measured on 600 s: 38 mm late, 11 mm with the estimate, the true clock below 10 mm (target: within 2x)
    assert e_est <= 2.0 * e_true and e_est < 0.5 * e_plain, (e_est, e_true, e_plain)
    # the simulated drive's YAML is KF-GINS's plain EKF without ZUPT: --ekf and --no-zupt state
    # what it already is (same output); the adaptive filter is a config key of the override
    adaptive, _ = run("--config", str(_gins_toml(tmp_path, "adaptive = true")), name="adaptive")
    assert not np.array_equal(adaptive.pos, plain.pos)
    for flags, key, changes in ((["--ekf"], "adaptive=False", False), (["--nhc"], "nhc=True", True),
                                (["--preset", "icm45686"], "imu=icm45686", True), (["--no-zupt"], "zupt=False", False),
                                (["--fading-b", "0.9", "--config", str(_gins_toml(tmp_path, "adaptive = true"))], "fading_b=0.9", True),
                                (["--cov-interval", "0"], "cov_interval_s=0", True)):
        nav, log = run(*flags, name=key.split("=")[0])
        assert key in log, (flags, log)
        assert np.array_equal(nav.pos, plain.pos) != changes, flags
    fb, _ = run("--fading-b", "0.9", "--config", str(_gins_toml(tmp_path, "adaptive = true")), name="fb")
    assert not np.array_equal(fb.pos, adaptive.pos)  # fading_b reached the adaptive filter
    for flags in (["--gnss", "x.pos"], ["--every-imu-epoch"], ["--yaw", "10"], ["--outages", "60:15"], ["--repair", "interpolate"],
                  ["--gnss-std", "1", "1", "1"], ["--imu-delay", "0.1"]):
        assert main(["gins", "--kfgins", str(yaml), *flags]) == 1, flags
        assert "does not apply with --kfgins" in capsys.readouterr().err


def test_fuzz_module_runs_the_campaign(capsys):
    from givnav.bench.fuzz import main

    assert main(["2", "--seed", "3"]) == 0
    out = capsys.readouterr()
    assert "0 findings" in out.out and "[1/" in out.err
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "Damaged-input campaign" in capsys.readouterr().out


def test_bench_rows_say_why_they_cannot_run(tmp_path, monkeypatch, capsys):
    from givnav.bench import harness
    from givnav.cli import main

    empty = tmp_path / "shared" / "data" / "gnss"
    empty.mkdir(parents=True)
    monkeypatch.chdir(tmp_path)
    assert main(["bench", "--json", "--quick", "--only", "spp", "--data", str(tmp_path / "shared")]) == 0
    rows = [json.loads(l) for l in capsys.readouterr().out.splitlines()[1:]]
    assert rows and all(r["seconds"] is None for r in rows)
    assert any("data not found" in r["peer"] for r in rows)
    assert main(["bench", "--only", "spp", "--data", str(tmp_path / "nowhere")]) == 1
    assert "--data" in capsys.readouterr().err
    # the default: ../shared beside the current directory
    monkeypatch.chdir(empty)
    assert harness.resolve_data_root() is None or harness.resolve_data_root().name == "data"
    harness.set_data_root(None)


def test_a_data_set_without_frames_reruns_and_skips_vo_with_a_note(tmp_path):
    from givnav.cli import main

    sim = tmp_path / "sim"
    assert main(["simulate", "--scenario", "open", "--seed", "2", "--laps", "1", "--no-frames", "-o", str(sim), "--quiet"]) == 0
    assert "not written" in (sim / "run.toml").read_text()
    assert main(["run", str(sim / "run.toml"), "-o", str(tmp_path / "out"), "--no-plots"]) == 0
    doc = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert "gnss_imu" in doc["metrics"] and "fused" not in doc["metrics"]
    assert "holds no RGB-D frames" in (tmp_path / "out" / "report.md").read_text()


def test_batch_resume_says_what_it_reused(tmp_path):
    from givnav.batch import progress_label

    assert progress_label({"name": "a", "status": "ok", "seconds": 2.5}) == "a: ok in 2.5 s"
    lab = progress_label({"name": "a", "status": "skipped (done before)", "seconds": 2.5, "finished": "2026-12-16 10:00:00"})
    assert lab == "a: resumed, finished before on 2026-12-16 10:00:00 in 2.5 s"


def test_accuracy_matrix_rows_and_baseline(tmp_path, capsys):
    """Issue 24 item 1: `givnav bench --accuracy` gives one JSON row a case beside the committed
    baseline; the simulated car drive reproduces its baseline figure (deterministic), the
    KF-GINS set without an IMU says why it has no row, a walk runs through `givnav run`."""
    from givnav.bench import accuracy as acc
    from givnav.cli import main

    base = acc.load_baseline()
    assert ("drive.sim", "rmse_h") in base and any(k[0].startswith("walk.field-obstructed.s12") for k in base)
    assert main(["bench", "--accuracy", "--json", "--groups", "drive,kfgins,walks", "--seeds", "3", "--workers", "1",
                 "--write-baseline", str(tmp_path / "b.json")]) == 0
    rows = [json.loads(l) for l in capsys.readouterr().out.splitlines()]
    drive = next(r for r in rows if r["case"] == "drive.sim")
    assert drive["change_pct"] is not None and abs(drive["change_pct"]) < 0.5
    walks = [r for r in rows if r["case"].startswith("walk.") and r["metric"] == "gnss_imu_rmse_h"]
    assert len(walks) == len(acc.WALK_SCENARIOS) and all(abs(r["change_pct"]) < 0.5 for r in walks)
    # the heading against the simulator's attitude: each walk's yaw RMSE and largest error, and
    # the car drive's yaw, reproduce the baseline (walks of seed 3: RMSE 3.3-8.5 deg; car 0.022 deg)
    yaw = [r for r in rows if r["metric"] in ("gnss_imu_yaw_rmse_deg", "gnss_imu_yaw_max_deg", "yaw_rmse_deg")]
    assert len(yaw) == 2 * len(acc.WALK_SCENARIOS) + 1 and all(abs(r["change_pct"]) < 0.5 for r in yaw)
    assert next(r["value"] for r in yaw if r["case"] == "drive.sim") < 0.05
    assert json.loads((tmp_path / "b.json").read_text())["rows"]
    # the README's statement on the walks' level: GNSS/IMU's offset (the mean error over the
    # walk) and shape against the SPP's own offset, seeds 1-12, from the baseline
    s = acc.summary([{"case": c, "metric": m, "value": v, "baseline": None} for (c, m), v in base.items()])
    for grp, (total, offset, shape, spp) in (("open", (3.315, 2.61, 1.81, 2.30)), ("obstructed", (4.613, 3.88, 2.25, 3.27))):
        got = tuple(s[f"walks_{grp}_{k}"] for k in ("gnss_imu_mean", "gnss_imu_offset_mean", "gnss_imu_shape_mean", "spp_offset_mean"))
        assert got == pytest.approx((total, offset, shape, spp), abs=5e-3)
    offsets = [r for r in rows if r["case"].startswith("walk.") and r["metric"] in ("gnss_imu_offset_h", "spp_offset_h")]
    assert len(offsets) == 2 * len(acc.WALK_SCENARIOS) and all(abs(r["change_pct"]) < 0.5 for r in offsets)
    assert main(["bench", "--accuracy", "--groups", "nope"]) == 1
    assert main(["bench", "--accuracy", "--groups", "drive", "--gins", "fading_bb=0.9"]) == 1
    assert "fading_b" in capsys.readouterr().err
    assert main(["bench", "--gins", "fading_b=0.9"]) == 1  # only with --accuracy
    # an SppConfig key on the walks' SPP takes effect (`doppler_sigma_from_data`: GNSS/IMU on
    # open s3 2.840 -> 2.526 m, field-open s3 2.051 -> 1.740 m, measured) or is refused
    assert main(["bench", "--accuracy", "--json", "--groups", "walks", "--seeds", "3", "--workers", "2",
                 "--spp", "doppler_sigma_from_data=true"]) == 0
    tried = {(r["case"], r["metric"]): r["value"] for r in map(json.loads, capsys.readouterr().out.splitlines())}
    assert tried[("walk.open.s3", "gnss_imu_rmse_h")] == pytest.approx(2.5258, rel=5e-3)
    assert tried[("walk.field-open.s3", "gnss_imu_rmse_h")] == pytest.approx(1.7405, rel=5e-3)
    assert tried[("walk.open.s3", "spp_rmse_h")] == pytest.approx(base[("walk.open.s3", "spp_rmse_h")])  # positions unchanged
    assert main(["bench", "--accuracy", "--groups", "walks", "--spp", "doppler_sigma=0.1"]) == 1
    assert "doppler_sigma_from_data" in capsys.readouterr().err
    assert main(["bench", "--accuracy", "--groups", "drive", "--spp", "doppler_sigma_from_data=true"]) == 1
    assert "add walks or fusion" in capsys.readouterr().err


def test_accuracy_matrix_fusion_rows(capsys):
    """Issue 26: the simulated walks through the visual AKF with a VO-level VO, one row per
    figure the issue scores, reproducing the committed baseline (deterministic); a fusion key
    tried across the rows takes effect, a bad one is refused before any work."""
    from givnav.bench import accuracy as acc
    from givnav.cli import main

    base = acc.load_baseline()
    assert ("fusion.field-obstructed.s12", "smoothed_over_best") in base
    # the README's statement: the causal fused result worse than GNSS/IMU in 17 of the 60 walks
    # (32 before the alignment pinned the VO in mid-segment)
    ratios = [v for (case, m), v in base.items() if m == "fused_over_gnss_imu"]
    assert len(ratios) == 60 and sum(v >= 1.0 for v in ratios) == 17
    # and the smoothed fusion above the better input in 33, at most 1.65x (32, 1.67x with the
    # Cholesky RTS gain, whose figures jumped with rounding: `visual.rs::pseudo_inverse`)
    best = [v for (case, m), v in base.items() if m == "smoothed_over_best"]
    assert len(best) == 60 and sum(v > 1.0 for v in best) == 33 and max(best) == pytest.approx(1.653, abs=5e-3)
    # which runs against the RTS-smoothed GNSS/IMU: mean 3.178 m against the causal 3.885 (0.818)
    gis = {case: v for (case, m), v in base.items() if m == "gnss_imu_smoothed_rmse_h"}
    assert len(gis) == 60 and sum(gis.values()) < 0.85 * sum(base[(c, "gnss_imu_rmse_h")] for c in gis)
    # the README's statement on the level: 87 % of the smoothed fused result's squared error is
    # its offset (the mean error over the walk), and 18 of its 33 losses to the better input
    # come with a shape (the error about that mean) no worse than the input's: lost on the
    # offset alone
    s = acc.summary([{"case": c, "metric": m, "value": v, "baseline": None} for (c, m), v in base.items()])
    assert s["fusion_smoothed_runs_over_best"] == 33 and s["fusion_smoothed_lost_on_offset_alone"] == 18
    assert s["fusion_smoothed_offset_share"] == pytest.approx(0.872, abs=5e-4)
    # and the README's: the smoothed fusion does not yet beat the RTS-smoothed GNSS/IMU it runs
    # on (mean 3.215 against 3.178 m, worse in 24 of the 60 walks)
    assert s["fusion_smoothed_runs_over_gnss_imu_smoothed"] == 24
    assert (s["fusion_fused_smoothed_mean_m"], s["fusion_gnss_imu_smoothed_mean_m"]) == pytest.approx((3.215, 3.178), abs=5e-4)
    for x, shape, offset in (("fused_smoothed", 1.20, 2.91), ("vo", 2.86, 2.80), ("gnss_imu", 1.98, 3.19),
                             ("gnss_imu_smoothed", 1.26, 2.82)):
        assert (s[f"fusion_{x}_shape_mean_m"], s[f"fusion_{x}_offset_mean_m"]) == pytest.approx((shape, offset), abs=5e-3)
    # the batch answer's level against its two inputs' (the README's): the smaller of the two
    # levels on each walk would give 2.43 m, which no fusion reaches without knowing which input
    # is the better on that walk; the smoothed fused level is below both in 8 of the 60
    assert s["fusion_smaller_input_offset_mean_m"] == pytest.approx(2.426, abs=5e-4)
    assert s["fusion_smoothed_offset_below_both_inputs"] == 8
    assert main(["bench", "--accuracy", "--json", "--groups", "fusion,walks", "--seeds", "3", "--workers", "2"]) == 0
    rows = [json.loads(l) for l in capsys.readouterr().out.splitlines()]
    by = {(r["case"], r["metric"]): r for r in rows}
    for sc in acc.WALK_SCENARIOS:
        case = f"fusion.{sc}.s3"
        got = {m: by[(case, m)]["value"] for m in ("fused_rmse_h", "fused_smoothed_rmse_h", "vo_rmse_h", "gnss_imu_rmse_h",
                                                    "gnss_imu_smoothed_rmse_h", "fused_over_gnss_imu", "smoothed_over_best",
                                                    "fused_smoothed_offset_h", "vo_offset_h", "gnss_imu_offset_h",
                                                    "gnss_imu_smoothed_offset_h")}
        assert all(0 <= got[f"{x}_offset_h"] <= got[f"{x}_rmse_h"] for x in ("fused_smoothed", "vo", "gnss_imu", "gnss_imu_smoothed"))
        assert got["fused_over_gnss_imu"] == pytest.approx(got["fused_rmse_h"] / got["gnss_imu_rmse_h"])
        assert got["smoothed_over_best"] == pytest.approx(got["fused_smoothed_rmse_h"] / min(got["vo_rmse_h"], got["gnss_imu_rmse_h"]))
        assert all(abs(by[(case, m)]["change_pct"]) < 0.5 for m in got), [by[(case, m)] for m in got]
    # the same walks' GNSS/IMU figure as the walk rows of the same run
    assert by[("fusion.open.s3", "gnss_imu_rmse_h")]["value"] == pytest.approx(by[("walk.open.s3", "gnss_imu_rmse_h")]["value"])
    assert main(["bench", "--accuracy", "--json", "--groups", "fusion", "--seeds", "3", "--workers", "2",
                 "--fusion", "align_heading=true"]) == 0
    tried = {(r["case"], r["metric"]): r["value"] for r in map(json.loads, capsys.readouterr().out.splitlines())}
    assert tried[("fusion.field-open.s3", "fused_smoothed_rmse_h")] != by[("fusion.field-open.s3", "fused_smoothed_rmse_h")]["value"]
    assert main(["bench", "--accuracy", "--groups", "fusion", "--fusion", "align_headng=true"]) == 1
    assert "align_heading" in capsys.readouterr().err
    assert main(["bench", "--accuracy", "--groups", "drive", "--fusion", "align_heading=true"]) == 1
    assert "add fusion to --groups" in capsys.readouterr().err


def test_stage_keys_change_with_the_code_not_only_the_version(monkeypatch):
    """A checkout rebuilt or edited under the same version must not be served the results the
    code before made: the stage key carries a digest of the package's Python files and core."""
    from givnav.pipeline import cache

    k = cache.stage_key("gins", settings={"fading_b": 0.97})
    assert k == cache.stage_key("gins", settings={"fading_b": 0.97})
    monkeypatch.setattr(cache, "code_digest", lambda: "another build")
    assert cache.stage_key("gins", settings={"fading_b": 0.97}) != k
