"""A run's output folder: every stage's trajectory (CSV with its covariance, TUM, KML),
``report.md``, ``metrics.json`` (the figures, the settings, the stage hashes and the package
version that made them) and plots."""
from __future__ import annotations

import json

from givnav.errors import GivnavError
from givnav.io.atomic import write_text


#: the stages whose attitude is the IMU body's (the 21-state filter's output), scored against a
#: truth that carries attitude; the VO's is the camera's, the others carry none
BODY_ATTITUDE_STAGES = ("gnss_imu", "gnss_imu_smoothed", "fused_vo_velocity")


def write_outputs(res, truth, plots: bool, provenance: dict):
    from givnav.evaluation import evaluate
    from givnav.evaluation.metrics import attitude_unscorable
    from givnav.evaluation.report import run_record
    from givnav.io import save

    out = res.out_dir
    for name, tr in res.trajectories.items():
        save(tr, out / f"{name}.csv")
        if tr.frame.kind != "local":
            save(tr, out / f"{name}.kml")
        save(tr, out / f"{name}.tum")
    if truth is not None:
        for name, tr in res.trajectories.items():
            try:
                attitude = name in BODY_ATTITUDE_STAGES and not attitude_unscorable(tr, truth)
                res.metrics[name] = evaluate(tr, truth, attitude=attitude)
            except GivnavError as e:
                res.notes.append(f"{name} not evaluated: {e}")
        res.record = run_record(res.name, res.group, res.metrics)
    if plots and truth is not None and res.metrics:
        from givnav.evaluation import plots as pl

        evald = {k: v for k, v in res.trajectories.items() if k in res.metrics}
        pl.plot_trajectories(evald, truth, out / "trajectories.png", f"{res.name}: trajectories (Figure 4)")
        pl.plot_errors(evald, truth, out / "error_time.png", out / "error_cdf.png", f"{res.name}: horizontal error")
        att = {k: v for k, v in evald.items() if "attitude" in res.metrics[k]}
        if att:
            pl.plot_attitude_errors(att, truth, out / "attitude_error.png", f"{res.name}: GNSS/IMU attitude error")
    if plots and res.alignment is not None:
        from givnav.evaluation import plots as pl

        pl.plot_alignment(res.alignment, out / "alignment_deviation.png",
                          f"{res.name}: reference − aligned VO ({res.alignment.mode})")
    doc = {"name": res.name, "group": res.group, "metrics": res.metrics, "skipped": res.skipped, "notes": res.notes,
           "seconds": res.seconds, "improvement_pct": (res.record or {}).get("improvement_pct", {}), "provenance": provenance}
    write_text(out / "metrics.json", json.dumps(doc, indent=2, default=float))
    write_text(out / "report.md", report_markdown(res, provenance))


def report_markdown(res, provenance: dict | None = None) -> str:
    lines = [f"# givnav run: {res.name}", "", f"group: {res.group}", ""]
    if res.metrics:
        lines += ["## Accuracy against the truth (eq. 14, horizontal = sqrt(E^2 + N^2))", "",
                  "| solution | STD E | STD N | STD H | RMSE E | RMSE N | RMSE H | ATE 3D | epochs |", "|---|---|---|---|---|---|---|---|---|"]
        for k, m in res.metrics.items():
            s, r = m["std_m"], m["rmse_m"]
            lines.append(f"| {k} | {s['e']:.3f} | {s['n']:.3f} | {s['h']:.3f} | {r['e']:.3f} | {r['n']:.3f} | {r['h']:.3f} | "
                         f"{m.get('ate_rmse_m', float('nan')):.3f} | {m['n']} |")
        att = {k: m["attitude"] for k, m in res.metrics.items() if "attitude" in m}
        if att:
            lines += ["", "Attitude against the truth [deg]:", "", "| solution | RMSE roll | pitch | yaw | largest roll | pitch | yaw |",
                      "|---|---|---|---|---|---|---|"]
            lines += [f"| {k} | " + " | ".join(f"{a[w][ax]:.2f}" for w in ("rmse_deg", "max_deg") for ax in ("roll", "pitch", "yaw")) + " |"
                      for k, a in att.items()]
        imp = (res.record or {}).get("improvement_pct", {})
        if imp:
            lines += ["", "Improvements [%]: " + ", ".join(f"{k} {v:.1f}" for k, v in imp.items())]
    else:
        lines += ["(no truth given: nothing evaluated)"]
    if res.skipped:
        lines += ["", "## Skipped stages", ""] + [f"- {k}: {v}" for k, v in res.skipped.items()]
    lines += ["", "## Notes", ""] + [f"- {n}" for n in res.notes]
    lines += ["", "## Time per stage [s]", ""] + [f"- {k}: {v:.2f}" for k, v in res.seconds.items()]
    if provenance:
        lines += ["", "## Provenance", "", f"givnav {provenance.get('version')}; stage hashes: "
                  + ", ".join(f"{k} {v}" for k, v in provenance.get("stages", {}).items())
                  + (f"; reused from the cache: {', '.join(provenance['cache_hits'])}" if provenance.get("cache_hits") else "")]
    pngs = sorted(p.name for p in res.out_dir.glob("*.png"))
    if pngs:
        lines += ["", "## Plots", ""] + [f"![{p}]({p})" for p in pngs]
    return "\n".join(lines) + "\n"
