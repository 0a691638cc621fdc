"""The README runs as it reads (issue 27): its tour block and Python blocks are executed from a
fresh working folder with ../shared beside it, and every figure its "What it prints" list states
is compared with what those commands wrote. The set-up blocks are what CI runs (`.ci/run` calls
the test command verbatim, `tests/wheel_smoke.py` builds with the wheel command's flags); that
is checked here too, so neither can drift from the README."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT, SHARED

README = (ROOT / "README.md").read_text()


def fenced(lang: str) -> list:
    return re.findall(rf"```{lang}\n(.*?)```", README, flags=re.S)


def bullet(prefix: str) -> str:
    """The README's 'What it prints' line that starts with `prefix` (joined with its continuation)."""
    m = re.search(rf"^- {re.escape(prefix)}(.*?)(?=^- |^\S|\Z)", README, flags=re.S | re.M)
    assert m, f"README has no bullet starting {prefix!r}"
    return " ".join(m.group(1).split())


def stated(text: str) -> list:
    """The bold figures of a bullet, in order."""
    return [float(x) for x in re.findall(r"\*\*([0-9.]+) (?:m|cm)\*\*", text)]


def test_ci_runs_the_readme_commands():
    setup = fenced("bash")[:3]
    assert setup[0].strip() == "pip install . && givnav demo"
    ci = (ROOT / ".ci" / "run").read_text()
    assert setup[1].strip() in ci, "the README's test command is not what CI runs"
    assert "givnav demo" in ci, "CI does not run the README's main job"
    wheel = setup[2].strip()
    assert wheel.startswith("pip install ziglang && maturin build --release")
    flags = wheel.split("maturin build --release", 1)[1].split()
    smoke = (ROOT / "tests" / "wheel_smoke.py").read_text()
    assert "readme_wheel_flags" in smoke and flags == ["--zig", "--compatibility", "manylinux2014"]


@pytest.fixture(scope="module")
def tour(tmp_path_factory):
    if not (SHARED / "data").is_dir():
        pytest.skip(f"real data not available: {SHARED / 'data'} (../shared/data is absent beside the checkout)")
    base = tmp_path_factory.mktemp("readme")
    work = base / "work"
    work.mkdir()
    (base / "shared").symlink_to(SHARED.resolve())
    (work / "examples").symlink_to(ROOT / "examples")
    block = fenced("bash")[3]
    env = {**os.environ, "GIVNAV_CACHE_KEY": str(base / "cache.key"), "MPLBACKEND": "Agg"}
    r = subprocess.run(["bash", "-euo", "pipefail", "-c", block], cwd=work, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, f"README tour failed:\n{r.stdout[-3000:]}\n{r.stderr[-5000:]}"
    outs = []
    for i, code in enumerate(fenced("python")):
        p = subprocess.run([sys.executable, "-c", code], cwd=work, env=env, capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, f"README Python block {i + 1} failed:\n{p.stderr[-4000:]}"
        outs.append(p.stdout)
    return work, r.stdout + r.stderr, outs


def metrics(work: Path, folder: str) -> dict:
    return json.loads((work / "out" / folder / "metrics.json").read_text())["estimates"]


def test_tour_station_and_phone_figures(tour):
    work, _, _ = tour
    esbc = metrics(work, "esbc_eval")["esbc.csv"]
    (rmse,) = stated(bullet("ESBC"))
    assert esbc["n"] == 239 and esbc["availability"] == 1.0
    assert round(esbc["rmse_m"]["h"], 2) == rmse
    l1_rmse, l1_score, ph_rmse, ph_score = stated(bullet("Pixel 5"))
    p5 = metrics(work, "pixel5_eval")
    assert round(p5["pixel5_l1.csv"]["rmse_m"]["h"], 2) == l1_rmse
    assert round(p5["pixel5_l1.csv"]["challenge"]["score_m"], 2) == l1_score
    assert round(p5["pixel5.csv"]["rmse_m"]["h"], 2) == ph_rmse
    assert round(p5["pixel5.csv"]["challenge"]["score_m"], 2) == ph_score


def test_tour_vo_gins_and_chain(tour):
    work, log, outs = tour
    (ate_cm,) = stated(bullet("TUM fr1_rpy"))
    rpy = metrics(work, "rpy_eval")["rpy.tum"]
    assert round(100 * rpy["ate_rmse_m"], 2) == ate_cm
    first = (work / "out" / "rpy.tum").read_text().splitlines()[1]
    assert first.startswith("1305031229.528748"), "TUM output is not on the sequence's clock"
    (drift,) = stated(bullet("rtkx drive"))
    assert f"drift at the end mean {drift:.2f} m" in (work / "out" / "drive.outages.md").read_text()
    walk = metrics(work, "walk/eval")
    assert walk["fused.csv"]["rmse_m"]["h"] < walk["gnss_imu.csv"]["rmse_m"]["h"]
    assert (work / "out" / "walk" / "eval" / "error_cdf.png").exists()
    att = metrics(work, "walk/eval_attitude")["gnss_imu.csv"]["attitude"]  # the README's 3.90 and 12.6 deg
    assert round(att["rmse_deg"]["yaw"], 2) == 3.90 and round(att["max_deg"]["yaw"], 1) == 12.6
    assert max(att["rmse_deg"]["roll"], att["rmse_deg"]["pitch"]) < 1.0
    run_report = (work / "out" / "walk" / "run" / "report.md").read_text()  # `givnav run` scores and plots it too
    assert "Attitude against the truth" in run_report and "attitude_error.png" in run_report
    assert "time offset" in log  # --kfgins --estimate-time-offset took effect
    assert json.loads((work / "out" / "sweep" / "batch.json").read_text())
    assert "0 findings" in log
    # the Python blocks print what they say they do
    assert "239/239 epochs solved" in outs[0]
    ate = float(outs[1].split()[-1])
    assert ate < 0.02  # 7-Scenes frames 0-99: ~0.7 cm
    fused = eval(outs[2].strip())  # a dict literal of floats: the same fusion `givnav fuse` ran
    assert fused["h"] == pytest.approx(walk["fused_cli.csv"]["rmse_m"]["h"], rel=1e-6)
