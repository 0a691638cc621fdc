"""`givnav demo [-o DIR]`: the paper's experiment (§4) on simulated data -- six walks, three in
the open and three between buildings, each simulated at the raw level (RINEX GNSS, BMI260 IMU,
rendered RGB-D frames) and taken through every real stage -- scored as Tables 2 and 3."""
from __future__ import annotations

import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from givnav.pipeline.demo import PAPER_RMSE, simulate_and_process

RUNS = [
    ("First", "open", 1),
    ("Second", "open", 2),
    ("Third", "field-open", 3),
    ("Fourth", "obstructed", 4),
    ("Fifth", "obstructed", 5),
    ("Sixth", "field-obstructed", 6),
]
QUICK = [("First", "open", 1), ("Fourth", "obstructed", 4)]


def configure(p):
    p.add_argument("-o", "--output", default="givnav-demo", help="output folder (default ./givnav-demo)")
    p.add_argument("--fading-b", type=float, default=0.97, help="fading factor b of eq. (11)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--quick", action="store_true", help="two one-lap walks (open, obstructed) instead of six")
    p.add_argument("--seed-offset", type=int, default=0,
                   help="add this to every run's seed: the same scenarios on other draws (6: seeds 7-12, the check "
                        "on seeds nothing was chosen on)")
    p.add_argument("--phone-log", action="store_true",
                   help="write each run's GNSS and IMU as one GnssLogger log and process that")
    p.add_argument("--smoothed", action="store_true", help="also write the RTS-smoothed fusion (post-processing) of each run")
    p.add_argument("--vo-set", action="append", default=[], metavar="KEY=VALUE",
                   help="a VO tracker setting (a [vo] key of run.toml, e.g. orb_pyramid_correction=true) on every run")


def _vo_settings(items: list) -> dict:
    """{VoConfig key: value} from --vo-set KEY=VALUE items, refused before any work when a key
    or value is not the tracker's."""
    from givnav.batch import parse_overrides
    from givnav.vo import VoConfig

    out = parse_overrides(items, "vo-set")
    VoConfig.from_dict(out)
    return out


def run(args) -> int:
    from givnav.evaluation import group_summary, table_markdown, write_tables

    vo_set = _vo_settings(args.vo_set)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    runs_def = QUICK if args.quick else RUNS
    laps = 1.0 if args.quick else None
    workers = max(1, min(args.workers or os.cpu_count() or 1, len(runs_def)))
    print(f"givnav demo: {len(runs_def)} simulated walks on {workers} process(es): phone GNSS as RINEX (G+E+C written, G+C used, "
          "multipath, NLOS behind buildings), BMI260 IMU, rendered Xtion RGB-D frames in daylight / dim light")
    print("stages: RINEX -> SPP -> adaptive GNSS/IMU filter (eq. 7-11) -> ORB VO on the frames -> alignment "
          "-> visual AKF (eq. 12-13) -> eq. (14) vs truth\n")
    t_start = time.perf_counter()
    jobs = [(name, key, seed + args.seed_offset, str(out), args.fading_b, not args.no_plots, laps, args.smoothed, args.phone_log,
             vo_set) for name, key, seed in runs_def]
    recs = {}
    if workers == 1:
        for i, j in enumerate(jobs):
            recs[j[0]] = simulate_and_process(j)
            _progress(i + 1, len(jobs), recs[j[0]], t_start)
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futs = {pool.submit(simulate_and_process, j): j[0] for j in jobs}
            for i, f in enumerate(as_completed(futs)):
                recs[futs[f]] = f.result()
                _progress(i + 1, len(jobs), recs[futs[f]], t_start)
    runs = [recs[name] for name, _, _ in runs_def]
    groups = group_summary(runs)
    paths = write_tables(runs, groups, out, extra={"paper_rmse_m": PAPER_RMSE})
    print(table_markdown(runs, groups, "std_m", "Table 2. Horizontal STD [m] (eq. 14)"))
    print(table_markdown(runs, groups, "rmse_m", "Table 3. Horizontal RMSE [m] (eq. 14)"))
    print("Fused RMSE improvement, givnav vs paper (Table 3 averages):")
    for g in ("open", "obstructed"):
        if g not in groups:
            continue
        gs, pp = groups[g], PAPER_RMSE[g]
        ours = gs["improvement_pct"]
        paper_spp = 100 * (pp["spp"] - pp["fused"]) / pp["spp"]
        paper_gi = 100 * (pp["gnss_imu"] - pp["fused"]) / pp["gnss_imu"]
        print(f"  {g:10s} SPP {gs['spp']['rmse_m']['h']:.2f} m (paper {pp['spp']:.2f}); fused vs SPP {ours['rmse_vs_spp']:5.1f}% "
              f"(paper {paper_spp:.1f}%), vs GNSS/IMU {ours['rmse_vs_gnss_imu']:5.1f}% (paper {paper_gi:.1f}%)")
    vv = {g: sum(r["fused_vo_velocity"]["rmse_m"]["h"] for r in runs if r["group"] == g) / max(1, sum(r["group"] == g for r in runs))
          for g in groups}
    print("  second mode (VO displacements as velocity updates in the 21-state filter), average RMSE H: "
          + ", ".join(f"{g} {v:.2f} m" for g, v in vv.items()))
    print(f"\nwrote {paths['json']}, {paths['markdown']}, {paths['csv']}, per-run RINEX/IMU/truth files and plots in {out} "
          f"({time.perf_counter() - t_start:.0f} s)")
    return 0


def _progress(i, n, rec, t_start):
    h = lambda k: rec[k]["rmse_m"]["h"] if k in rec else float("nan")
    print(f"  [{i}/{n}] {rec['name']:7s} {rec['group']:10s} {rec['scenario']:17s} SPP {h('spp'):5.2f} m, GNSS/IMU {h('gnss_imu'):5.2f} m, "
          f"fused {h('fused'):5.2f} m; VO {rec['vo']['summary'][:60]} ({time.perf_counter() - t_start:.0f} s)",
          file=sys.stderr, flush=True)
