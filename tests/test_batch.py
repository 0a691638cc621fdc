"""Batch reprocessing: many filters in one Rust call, the batch runner (local pool, Dask),
isolation, resumability, sweeps and the aggregated table."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import comma_toml
from givnav import DataError, gins
from givnav.gins import GinsConfig
from givnav.sim.walk import WalkScenario, simulate_walk


def test_run_many_equals_single_runs_and_names_a_bad_run():
    jobs = []
    for seed, b in ((1, 0.97), (2, 0.9), (3, 0.99)):
        d = simulate_walk(WalkScenario("court", 14.0, 7.5, laps=1.0), seed=seed)
        jobs.append((d.imu, d.fixes, GinsConfig(fading_b=b)))
    many = gins.run_many(jobs, threads=2)
    for (imu, fixes, cfg), r in zip(jobs, many):
        one = gins.run(imu, fixes, cfg)
        assert np.array_equal(one.llh, r.llh) and np.array_equal(one.std, r.std)
    from givnav import _core

    bad = [j[0].as_array() for j in jobs]
    bad[1] = bad[1][::-1].copy()  # times backwards in run 1 only
    with pytest.raises(DataError, match="run 1"):
        _core.gins_run_many(bad, [np.column_stack([j[1].t, j[1].llh, j[1].std_ned]) for j in jobs], [np.empty((0, 7))] * 3,
                            [float(j[0].t[0]) for j in jobs], [[0.6, 2.0, 100, 0, 0, 0, 0, 0, 0]] * 3,
                            [j[2].to_core() for j in jobs])


def _configs(tmp_path):
    d = tmp_path / "cfg"
    d.mkdir()
    (d / "comma.toml").write_text(comma_toml(group="real"))
    (d / "broken.toml").write_text('[run]\nname = "broken"\n[gnss]\nsolution = "missing.pos"\n')
    return d


def test_batch_sweep_isolation_resume_and_table(tmp_path):
    from givnav.cli import main

    cfg = _configs(tmp_path)
    out = tmp_path / "out"
    args = ["batch", str(cfg), "-o", str(out), "--workers", "2", "--sweep", "gins.fading_b=0.9,0.97", "--sort-by", "gnss_imu.rmse_h"]
    assert main(args) == 0
    doc = json.loads((out / "batch.json").read_text())
    status = {r["name"]: r["status"] for r in doc["runs"]}
    assert status == {"comma_fading_b-0.9": "ok", "comma_fading_b-0.97": "ok",
                      "broken_fading_b-0.9": "failed", "broken_fading_b-0.97": "failed"}
    ok = [r for r in doc["runs"] if r["status"] == "ok"]
    vals = [r["metrics"]["gnss_imu"]["rmse_m"]["h"] for r in ok]
    assert vals == sorted(vals) and doc["sorted_by"] == "gnss_imu.rmse_h"
    assert "missing.pos does not exist" in (out / "batch.md").read_text()
    # rerun: finished runs are not run again
    assert main(args) == 0
    doc2 = json.loads((out / "batch.json").read_text())
    assert {r["name"]: r["status"] for r in doc2["runs"]}["comma_fading_b-0.9"].startswith("skipped")


def test_batch_on_a_dask_local_cluster(tmp_path):
    distributed = pytest.importorskip("dask.distributed", reason="dask.distributed is not installed")
    from givnav.batch import collect_jobs, run_batch

    jobs = collect_jobs([_configs(tmp_path) / "comma.toml"], tmp_path / "out", ["fusion.smooth=true,false"])
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            recs = run_batch(jobs, dask_address=client)
    assert [r["status"] for r in recs] == ["ok", "ok"]
    assert all("fused" in r["metrics"] for r in recs)


def test_a_killed_batch_leaves_no_half_result_and_a_rerun_resumes(tmp_path):
    """Issue 15: `givnav batch` killed with SIGKILL in the middle of its runs (the whole
    process group, workers included) leaves every result either whole (metrics.json that
    parses, the done marker) or absent; rerun, it skips the finished runs and completes the
    rest. A single worker killed under a live batch takes only its run down for one retry."""
    import os
    import signal
    import subprocess
    import sys
    import time

    d = tmp_path / "cfg"
    d.mkdir()
    (d / "comma.toml").write_text(comma_toml(group="real"))
    out = tmp_path / "out"
    args = [sys.executable, "-m", "givnav", "batch", str(d), "-o", str(out), "--workers", "2",
            "--sweep", "gins.fading_b=0.9,0.93,0.95,0.97,0.98,0.99"]
    p = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    t0 = time.time()
    while time.time() - t0 < 120 and not list(out.glob("*/.done")):
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    runs = [r for r in out.iterdir() if r.is_dir() and not r.name.startswith(".")]
    finished = [r for r in runs if (r / ".done").exists()]
    assert finished, "the batch was killed before any run finished"
    assert len(finished) < 6, "the batch finished before it could be killed"
    for r in runs:
        m = r / "metrics.json"
        if m.exists():
            json.loads(m.read_text())  # whole, never half-written
        assert (r / ".done").exists() or not (r / "report.md").exists() or m.exists()
    from givnav.cli import main

    assert main(["batch", str(d), "-o", str(out), "--workers", "2", "--sweep", "gins.fading_b=0.9,0.93,0.95,0.97,0.98,0.99"]) == 0
    doc = json.loads((out / "batch.json").read_text())
    status = {r["name"]: r["status"] for r in doc["runs"]}
    assert len(status) == 6 and all(s == "ok" or s.startswith("skipped") for s in status.values()), status
    assert sum(s.startswith("skipped") for s in status.values()) == len(finished)


def _dies_once(job):
    """A run_job whose worker kills itself the first time it takes the run named 'b'."""
    import os
    import signal
    from pathlib import Path

    from givnav import batch

    marker = Path(job.out_dir).parent / "died"
    if job.name == "b" and not marker.exists():
        marker.write_text("x")
        os.kill(os.getpid(), signal.SIGKILL)
    return {"name": job.name, "status": "ok", "params": batch._params(job)}


def test_a_worker_killed_under_a_live_batch_costs_one_retry(tmp_path, monkeypatch):
    from givnav import batch

    monkeypatch.setattr(batch, "run_job", _dies_once)
    jobs = [batch.Job(n, {}, str(tmp_path), str(tmp_path / n), False) for n in "abcd"]
    recs = batch.run_batch(jobs, workers=2)
    assert [r["name"] for r in recs] == list("abcd") and all(r["status"] == "ok" for r in recs)
    assert (tmp_path / "died").exists()
