"""Batch reprocessing: many data sets (configuration files, or folders of them) and parameter
sweeps through the pipeline, locally in a process pool or on a Dask cluster. Each run is
isolated (a failure is recorded, the others finish) and resumable (a run whose output folder
holds a finished marker is not run again); the results gather into one table."""
from __future__ import annotations

import copy
import csv
import itertools
import json
import traceback
from dataclasses import dataclass
from pathlib import Path

from givnav.errors import ConfigError
from givnav.progress import silent

DONE = ".done"


@dataclass
class Job:
    name: str
    config: dict
    base: str  # folder relative paths in the config are taken from
    out_dir: str
    plots: bool = False


def parse_sweep(specs) -> list:
    """['gins.fading_b=0.9,0.97', 'fusion.smooth=true,false'] -> [{('gins','fading_b'): 0.9, ...}, ...]
    (the grid's every combination)."""
    axes = []
    for spec in specs or []:
        if "=" not in spec or "." not in spec.split("=", 1)[0]:
            raise ConfigError(f"--sweep {spec!r}: expected SECTION.KEY=V1,V2,...")
        key, vals = spec.split("=", 1)
        section, name = key.split(".", 1)
        axes.append([((section, name), parse_value(v)) for v in vals.split(",") if v != ""])
    return [dict(c) for c in itertools.product(*axes)] if axes else [{}]


def parse_overrides(items, flag: str) -> dict:
    """{KEY: value} from a repeated --FLAG KEY=VALUE option (values as `parse_value` reads them);
    ConfigError naming the flag on an item without '=' or without a key."""
    out = {}
    for kv in items or []:
        key, sep, val = kv.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--{flag} {kv!r}: expected KEY=VALUE")
        out[key.strip()] = parse_value(val)
    return out


def parse_value(text: str):
    """A sweep or override value as TOML would read it: bool, int, float, else the string."""
    t = text.strip()
    if t.lower() in ("true", "false"):
        return t.lower() == "true"
    try:
        return int(t)
    except ValueError:
        try:
            return float(t)
        except ValueError:
            return t


def collect_jobs(inputs, out_dir, sweep=None, plots: bool = False) -> list:
    """A Job per configuration file (a folder contributes every *.toml in it) and grid point."""
    from givnav.pipeline import load_config

    files = []
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            found = sorted(p.glob("*.toml"))
            if not found:
                raise ConfigError(f"{p}: no *.toml configuration files in this folder")
            files += found
        elif p.exists():
            files.append(p)
        else:
            raise ConfigError(f"{p}: no such configuration file or folder")
    grid = parse_sweep(sweep)
    jobs, seen = [], set()
    for f in files:
        cfg, base = load_config(f)
        stem = cfg.get("run", {}).get("name", f.stem)
        for point in grid:
            c = copy.deepcopy(cfg)
            for (section, key), v in point.items():
                c.setdefault(section, {})[key] = v
            tag = "".join(f"_{k[1]}-{v}" for k, v in point.items())
            name = f"{stem}{tag}"
            if name in seen:
                raise ConfigError(f"two runs are both named {name!r}; give each [run] a distinct name")
            seen.add(name)
            c.setdefault("run", {})["name"] = name
            # one stage cache for the whole batch: a sweep over filter keys reuses SPP and VO
            c["run"].setdefault("cache", str((Path(out_dir) / ".cache").resolve()))
            jobs.append(Job(name, c, str(base), str(Path(out_dir) / name), plots))
    return jobs


def run_job(job: Job) -> dict:
    """Runs one job in isolation: a record with status 'ok' (and its metrics) or 'failed'
    (and the error); 'skipped' when a finished marker is already there. ``seconds`` is how long
    the run took (for a resumed run: how long it took when it ran)."""
    import time

    out = Path(job.out_dir)
    if (out / DONE).exists():
        try:
            doc = json.loads((out / "metrics.json").read_text())
            try:
                before = json.loads((out / DONE).read_text())
            except ValueError:
                before = {}
            return {"name": job.name, "status": "skipped (done before)", "group": doc.get("group"), "metrics": doc.get("metrics", {}),
                    "params": _params(job), "seconds": before.get("seconds"), "finished": before.get("finished")}
        except (OSError, ValueError):
            pass  # a damaged earlier result: run again
    t0 = time.perf_counter()
    try:
        from givnav.pipeline import run_chain

        res = run_chain(job.config, Path(job.base), out, plots=job.plots)
        secs = time.perf_counter() - t0
        if not res.trajectories:  # every stage skipped: a broken data set, not a finished run
            return {"name": job.name, "status": "failed", "error": "no stage had its inputs: " + "; ".join(
                f"{k}: {v}" for k, v in res.skipped.items()), "params": _params(job), "seconds": secs}
        (out / DONE).write_text(json.dumps({"seconds": round(secs, 3), "finished": time.strftime("%Y-%m-%d %H:%M:%S")}) + "\n")
        return {"name": job.name, "status": "ok", "group": res.group, "metrics": res.metrics, "skipped": res.skipped,
                "params": _params(job), "seconds": secs}
    except Exception as e:  # isolation: one bad data set must not stop the batch
        return {"name": job.name, "status": "failed", "error": f"{type(e).__name__}: {e}",
                "trace": traceback.format_exc(limit=3), "params": _params(job), "seconds": time.perf_counter() - t0}


def progress_label(rec: dict) -> str:
    """What the progress line says of a finished run: its name, status and own time."""
    secs = rec.get("seconds")
    took = f"{secs:.1f} s" if isinstance(secs, (int, float)) else "time not recorded"
    if rec["status"].startswith("skipped"):
        when = f" on {rec['finished']}" if rec.get("finished") else ""
        return f"{rec['name']}: resumed, finished before{when} in {took}"
    return f"{rec['name']}: {rec['status']} in {took}"


def _params(job: Job) -> dict:
    return {f"{s}.{k}": v for s in ("gins", "fusion", "vo") for k, v in job.config.get(s, {}).items()
            if isinstance(v, (int, float, str, bool))}


def run_batch(jobs: list, workers: int = 1, dask_address=None, progress=silent) -> list:
    """Runs the jobs; records come back in job order."""
    if dask_address is not None:
        from dask.distributed import Client, as_completed

        client = dask_address if hasattr(dask_address, "submit") else Client(dask_address)
        futs = {client.submit(run_job, j, pure=False): i for i, j in enumerate(jobs)}
        out = [None] * len(jobs)
        for k, f in enumerate(as_completed(futs), 1):
            out[futs[f]] = f.result()
            progress(k, len(jobs), progress_label(out[futs[f]]))
        return out
    if workers <= 1:
        out = []
        for k, j in enumerate(jobs, 1):
            out.append(run_job(j))
            progress(k, len(jobs), progress_label(out[-1]))
        return out
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    out = [None] * len(jobs)
    deaths = [0] * len(jobs)
    pending = list(range(len(jobs)))
    done = 0
    while pending:
        # a worker that dies (killed, out of memory) breaks the pool: the runs it took down are
        # given one more go in a fresh pool; a run that kills its worker twice is recorded failed
        retry = []
        with ProcessPoolExecutor(max_workers=workers) as ex:
            futs = {ex.submit(run_job, jobs[i]): i for i in pending}
            for f in as_completed(futs):
                i = futs[f]
                try:
                    out[i] = f.result()
                except BrokenProcessPool:
                    deaths[i] += 1
                    if deaths[i] < 2:
                        retry.append(i)
                        continue
                    out[i] = {"name": jobs[i].name, "status": "failed",
                              "error": "its worker process died twice (killed or out of memory)", "params": _params(jobs[i])}
                done += 1
                progress(done, len(jobs), progress_label(out[i]))
        pending = sorted(retry)
    return out


def metric_value(rec: dict, key: str):
    """'fused.rmse_h' -> rec['metrics']['fused']['rmse_m']['h'] (None when absent)."""
    sol, _, m = key.partition(".")
    kind, _, ax = m.partition("_")
    try:
        return float(rec["metrics"][sol][f"{kind}_m"][ax])
    except (KeyError, TypeError, ValueError):
        return None


def write_summary(records: list, out_dir, sort_by: str | None = None) -> dict:
    """batch.json, batch.csv and batch.md: one row per run (status, parameters, horizontal STD
    and RMSE of every solution), sorted by ``sort_by`` (e.g. 'fused.rmse_h'); plus Tables 2/3
    of the finished runs by group."""
    from givnav.evaluation.report import group_summary, run_record, table_markdown

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sols = []
    for r in records:
        for s in r.get("metrics", {}):
            if s not in sols:
                sols.append(s)
    if sort_by is None:
        sort_by = next((f"{s}.rmse_h" for s in ("fused", "gnss_imu", "spp") if s in sols), None)
    key = lambda r: (metric_value(r, sort_by) is None, metric_value(r, sort_by) or 0.0) if sort_by else 0
    rows = sorted(records, key=key)
    params = sorted({k for r in records for k in r.get("params", {})})
    cols = ["name", "status"] + params + [f"{s}.{m}" for s in sols for m in ("std_h", "rmse_h")]
    with open(out / "batch.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow([r["name"], r["status"]] + [r.get("params", {}).get(p, "") for p in params]
                       + [_fmt(metric_value(r, f"{s}.{m}")) for s in sols for m in ("std_h", "rmse_h")])
    md = [f"sorted by {sort_by}" if sort_by else "", "", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        md.append("| " + " | ".join([r["name"], r["status"]] + [str(r.get("params", {}).get(p, "")) for p in params]
                                    + [_fmt(metric_value(r, f"{s}.{m}")) for s in sols for m in ("std_h", "rmse_h")]) + " |")
    failed = [r for r in records if r["status"] == "failed"]
    if failed:
        md += ["", "## Failed runs", ""] + [f"- {r['name']}: {r['error']}" for r in failed]
    done = [run_record(r["name"], r.get("group") or "default", r["metrics"]) for r in records if r["status"] != "failed" and r.get("metrics")]
    groups = group_summary(done) if done else {}
    if done and any(s in sols for s in ("spp", "gnss_imu", "fused")):
        md += ["", table_markdown(done, groups, "std_m", "Table 2 (STD)"), table_markdown(done, groups, "rmse_m", "Table 3 (RMSE)")]
    (out / "batch.md").write_text("\n".join(md) + "\n")
    (out / "batch.json").write_text(json.dumps({"sorted_by": sort_by, "runs": rows, "groups": groups}, indent=2, default=str))
    return {"csv": out / "batch.csv", "markdown": out / "batch.md", "json": out / "batch.json", "sorted_by": sort_by}


def _fmt(v):
    return "" if v is None else f"{v:.3f}"
