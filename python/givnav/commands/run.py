"""`givnav run CONFIG.toml [-o DIR]`: the whole chain from raw files to an output folder with
every stage's trajectory (CSV/TUM/KML), report.md, metrics.json and plots."""
from __future__ import annotations

import sys

from givnav.pipeline import load_config, run_chain
from givnav.progress import Progress


def configure(p):
    p.add_argument("config", help="TOML file: [run] [gnss] [imu] [gins] [vo] [fusion] [truth] (see docs/ARCHITECTURE.md)")
    p.add_argument("-o", "--output", help="output folder (default: [run] output, else ./givnav-run)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--quiet", action="store_true")


def run(args) -> int:
    cfg, base = load_config(args.config)
    res = run_chain(cfg, base, args.output, progress=Progress("run", enabled=not args.quiet), plots=not args.no_plots)
    for k, v in res.skipped.items():
        print(f"skipped {k}: {v}", file=sys.stderr)
    for n in res.notes:
        print(n, file=sys.stderr)
    for k, m in res.metrics.items():
        print(f"{k:18s} STD H {m['std_m']['h']:7.3f} m   RMSE H {m['rmse_m']['h']:7.3f} m   ({m['n']} epochs)")
    print(f"wrote {res.out_dir}/report.md, metrics.json and {len(res.trajectories)} trajectories")
    if not res.trajectories:
        print("givnav run: no stage had its inputs (see 'skipped' above)", file=sys.stderr)
        return 1
    return 0
