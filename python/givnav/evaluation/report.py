"""Evaluation of whole runs: per-estimate metrics (eq. 14 STD/RMSE, ATE), improvement
percentages, and the paper's Table 2/3 layout for several runs and groups, written as Markdown,
CSV and JSON."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from givnav.errors import DataError
from givnav.evaluation.ate import ate
from givnav.evaluation.metrics import (attitude_errors, attitude_metrics, attitude_unscorable, availability, challenge_metric,
                                       enu_errors, horizontal_metrics, improvement_pct)
from givnav.trajectory import Trajectory

#: the solutions of the paper's tables, in column order, with their headings
SOLUTIONS = {"spp": "Satellite positioning", "gnss_imu": "GNSS/IMU integrated", "fused": "GNSS/IMU/visual fused"}


def evaluate(est: Trajectory, truth: Trajectory, max_gap_s: float | None = None, max_diff_s: float = 0.01,
             attitude: bool = False) -> dict:
    """Metrics of one estimate. Geo-referenced estimate and truth: eq. (14) STD/RMSE of the
    east/north errors (truth interpolated, no gap > ``max_gap_s``, default 1.5x the truth's
    median spacing; a one-epoch truth is a static point) and ``ate_rmse_m``, the 3D RMSE
    without alignment; ``availability``, the share of the epochs the solver was given that are
    scored. Local frames (VO, TUM): SE(3) Umeyama alignment first, as evo does;
    then e/n stand for the aligned x/y errors. ``attitude``: also ``attitude`` -- roll, pitch
    and yaw RMSE and largest error [deg] (`attitude_errors`), for an estimate whose attitude is
    the truth's body (GNSS/IMU output against an INS truth; a camera's is not)."""
    if attitude and (why := attitude_unscorable(est, truth)):
        raise DataError(why)
    geo = est.frame.kind != "local" and truth.frame.kind != "local"
    if geo:
        t, err = enu_errors(est, truth, max_gap_s)
        if len(t) == 0:
            raise DataError(f"{est.name}: no epoch within the truth without a gap > {max_gap_s} s "
                            "(--max-gap sets the limit)")
        m = horizontal_metrics(err)
        m["ate_rmse_m"] = float(np.sqrt(np.mean(np.sum(err * err, axis=1))))
        m["rmse_m"]["u"] = float(np.sqrt(np.mean(err[:, 2] ** 2)))
        m["std_m"]["u"] = float(np.std(err[:, 2]))
        m["challenge"] = challenge_metric(err)
        m["availability"] = availability(est, len(est))
        m["frame"] = "enu"
        if attitude:
            m["attitude"] = attitude_metrics(attitude_errors(est, truth, max_gap_s)[1])
        return m
    a = ate(est, truth, max_diff=max_diff_s)
    err = a.alignment.apply(est.pos[a.est_index]) - truth.pos[a.ref_index]
    m = horizontal_metrics(err)
    m.update(a.as_dict())
    m["frame"] = "local, SE(3)-aligned"
    return m


def improvements(base: dict, new: dict) -> dict:
    return {"rmse": improvement_pct(base["rmse_m"]["h"], new["rmse_m"]["h"]),
            "std": improvement_pct(base["std_m"]["h"], new["std_m"]["h"])}


def table_improvements(sol: dict) -> dict:
    """The paper's improvement columns for one row (solution -> metrics): fused vs satellite
    positioning and vs GNSS/IMU, and GNSS/IMU vs satellite positioning, in percent."""
    imp = {}
    for new, bases, prefix in (("fused", ("spp", "gnss_imu"), ""), ("gnss_imu", ("spp",), "gnss_imu_")):
        if new not in sol:
            continue
        for base in bases:
            if base in sol:
                i = improvements(sol[base], sol[new])
                imp[f"{prefix}rmse_vs_{base}"], imp[f"{prefix}std_vs_{base}"] = i["rmse"], i["std"]
    return imp


def run_record(name: str, group: str, metrics: dict) -> dict:
    """One row of Tables 2/3: ``metrics`` maps solution name -> evaluate() output."""
    rec = {"name": name, "group": group}
    rec.update({k: metrics[k] for k in SOLUTIONS if k in metrics})
    rec.update({k: v for k, v in metrics.items() if k not in SOLUTIONS})
    rec["improvement_pct"] = table_improvements(metrics)
    return rec


def group_summary(runs: list) -> dict:
    """Per group: the average of each solution's e/n/h STD and RMSE over its runs, and the
    improvements of those averages (as the paper's 'Average' rows)."""
    groups = {}
    for g in dict.fromkeys(r["group"] for r in runs):
        rs = [r for r in runs if r["group"] == g]
        out = {"n_runs": len(rs)}
        for sol in SOLUTIONS:
            have = [r[sol] for r in rs if sol in r]
            if not have:
                continue
            out[sol] = {kind: {ax: float(np.mean([h[kind][ax] for h in have])) for ax in ("e", "n", "h")}
                        for kind in ("std_m", "rmse_m")}
        out["improvement_pct"] = table_improvements(out)
        groups[g] = out
    return groups


def table_markdown(runs: list, groups: dict, kind: str = "rmse_m", title: str | None = None) -> str:
    """The paper's Table 2 (kind='std_m') or Table 3 (kind='rmse_m'): one row per run, an
    'Average' row per group, horizontal figures (eq. 14) in metres."""
    short = "std" if kind == "std_m" else "rmse"
    cols = [s for s in SOLUTIONS if any(s in r for r in runs)]
    head = ["Environment", "Run"] + [f"{SOLUTIONS[c]} /m" for c in cols]
    imp_cols = [b for b in ("spp", "gnss_imu") if "fused" in cols and b in cols]
    head += [f"Improvement vs {SOLUTIONS[b].lower()} /%" for b in imp_cols]
    lines = []
    if title:
        lines += [f"**{title}**", ""]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    fmt = lambda v: "—" if v is None or not np.isfinite(v) else f"{v:.3f}"
    pct = lambda v: "—" if v is None or not np.isfinite(v) else f"{v:.1f}"
    for g, gs in groups.items():
        for r in [r for r in runs if r["group"] == g]:
            row = [g, r["name"]] + [fmt(r[c][kind]["h"]) if c in r else "—" for c in cols]
            row += [pct(r["improvement_pct"].get(f"{short}_vs_{b}")) for b in imp_cols]
            lines.append("| " + " | ".join(row) + " |")
        row = [g, "**Average**"] + [fmt(gs[c][kind]["h"]) if c in gs else "—" for c in cols]
        row += [pct(gs["improvement_pct"].get(f"{short}_vs_{b}")) for b in imp_cols]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def write_tables(runs: list, groups: dict, out_dir, extra: dict | None = None) -> dict:
    """metrics.json ({"runs", "groups"}), tables.md (Tables 2 and 3) and tables.csv."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"runs": runs, "groups": groups}
    if extra:
        doc.update(extra)
    (out / "metrics.json").write_text(json.dumps(doc, indent=2, default=_json_default))
    md = table_markdown(runs, groups, "std_m", "Table 2. Horizontal STD (eq. 14) and its improvement") + "\n" + \
        table_markdown(runs, groups, "rmse_m", "Table 3. Horizontal RMSE (eq. 14) and its improvement")
    (out / "tables.md").write_text(md)
    with open(out / "tables.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["group", "run", "solution", "std_e_m", "std_n_m", "std_h_m", "rmse_e_m", "rmse_n_m", "rmse_h_m"])
        for r in runs:
            for s in SOLUTIONS:
                if s in r:
                    w.writerow([r["group"], r["name"], s] + [f"{r[s][k][a]:.4f}" for k in ("std_m", "rmse_m") for a in ("e", "n", "h")])
        for g, gs in groups.items():
            for s in SOLUTIONS:
                if s in gs:
                    w.writerow([g, "Average", s] + [f"{gs[s][k][a]:.4f}" for k in ("std_m", "rmse_m") for a in ("e", "n", "h")])
    return {"json": out / "metrics.json", "markdown": out / "tables.md", "csv": out / "tables.csv"}


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o))
