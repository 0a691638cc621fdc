"""`givnav eval --truth T EST... [-o DIR]`: evaluates trajectory files (TUM, givnav CSV, KF-GINS
.nav, RTKLIB .pos) against a truth; prints the table and writes DIR/metrics.json."""
from __future__ import annotations

import json
from pathlib import Path

from givnav.evaluation import evaluate
from givnav.io import load


def configure(p):
    p.add_argument("estimates", nargs="+", help="trajectory files to evaluate")
    p.add_argument("--truth", required=True, help="ground-truth trajectory file")
    p.add_argument("-o", "--output", help="folder for metrics.json (and plots)")
    p.add_argument("--max-diff", type=float, default=0.01, help="pose association window for local frames [s] (evo default 0.01)")
    p.add_argument("--plots", action="store_true", help="also write trajectory and error plots")


def run(args) -> int:
    truth = load(args.truth)
    results = {}
    trajs = {}
    print(f"{'estimate':28s} {'epochs':>7s} {'STD E':>8s} {'STD N':>8s} {'STD H':>8s} {'RMSE E':>8s} {'RMSE N':>8s} "
          f"{'RMSE H':>8s} {'ATE':>8s} {'GSDC':>8s} {'avail':>6s}")
    for f in args.estimates:
        est = load(f)
        m = evaluate(est, truth, max_diff_s=args.max_diff)
        key = Path(f).name
        results[key] = {"file": str(f), **m}
        trajs[Path(f).stem] = est
        s, r = m["std_m"], m["rmse_m"]
        print(f"{key[:28]:28s} {m['n']:7d} {s['e']:8.3f} {s['n']:8.3f} {s['h']:8.3f} {r['e']:8.3f} {r['n']:8.3f} {r['h']:8.3f} "
              f"{m['ate_rmse_m']:8.4f} " + (f"{m['challenge']['score_m']:8.3f} {100 * m['availability']:5.1f}%" if "challenge" in m else ""))
    if args.output:
        out = Path(args.output)
        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics.json").write_text(json.dumps({"truth": str(args.truth), "estimates": results}, indent=2))
        if args.plots and truth.frame.kind != "local":
            from givnav.evaluation import plots

            plots.plot_trajectories(trajs, truth, out / "trajectories.png")
            plots.plot_errors(trajs, truth, out / "error_time.png", out / "error_cdf.png")
        print(f"wrote {out / 'metrics.json'}")
    return 0
