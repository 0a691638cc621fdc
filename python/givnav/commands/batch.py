"""`givnav batch CONFIGS_OR_DIRS... [--workers N] [--dask ADDRESS] [--sweep S.K=V1,V2] -o DIR`:
the pipeline over many data sets or a parameter grid, isolated, resumable, one table."""
from __future__ import annotations

import os
import sys

from givnav.batch import collect_jobs, run_batch, write_summary
from givnav.progress import Progress


def configure(p):
    p.add_argument("inputs", nargs="+", help="TOML configuration files, or folders of them")
    p.add_argument("-o", "--output", required=True, help="output folder: one sub-folder per run, batch.md/csv/json")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="local processes (default: all cores)")
    p.add_argument("--dask", metavar="ADDRESS", help="run on an existing dask.distributed scheduler instead")
    p.add_argument("--sweep", action="append", default=[], metavar="SECTION.KEY=V1,V2",
                   help="parameter grid, e.g. gins.fading_b=0.9,0.95,0.99 (repeat for more axes)")
    p.add_argument("--sort-by", help="metric to sort the table by, e.g. fused.rmse_h or gnss_imu.std_h")
    p.add_argument("--plots", action="store_true", help="write each run's plots too")


def run(args) -> int:
    jobs = collect_jobs(args.inputs, args.output, args.sweep, plots=args.plots)
    print(f"batch: {len(jobs)} run(s)" + (f" on {args.dask}" if args.dask else f", {args.workers} worker(s)"), file=sys.stderr)
    recs = run_batch(jobs, workers=args.workers, dask_address=args.dask, progress=Progress("batch"))
    paths = write_summary(recs, args.output, args.sort_by)
    print(paths["markdown"].read_text())
    n_failed = sum(r["status"] == "failed" for r in recs)
    print(f"wrote {paths['markdown']}, {paths['csv']}, {paths['json']}; {n_failed} failed", file=sys.stderr)
    return 1 if n_failed == len(recs) else 0
