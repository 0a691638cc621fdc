"""`givnav demo [-o DIR]`: simulated walks in the paper's two settings (three open, three
obstructed), processed by every stage and scored as the paper's Tables 2 and 3."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from givnav import gins
from givnav.gins import GinsConfig
from givnav.io import save
from givnav.sim.walk import WalkScenario, simulate_walk

RUNS = [
    ("First", "open", WalkScenario("court", 14.0, 7.5), 1),
    ("Second", "open", WalkScenario("court", 14.0, 7.5), 2),
    ("Third", "open", WalkScenario("field", 52.5, 34.0, laps=1.0), 3),
    ("Fourth", "obstructed", WalkScenario("court-obstructed", 14.0, 7.5, spp_std_enu_m=(9.0, 10.0, 25.0), spp_corr_time_s=30.0), 4),
    ("Fifth", "obstructed", WalkScenario("court-obstructed", 14.0, 7.5, spp_std_enu_m=(9.0, 10.0, 25.0), spp_corr_time_s=30.0), 5),
    ("Sixth", "obstructed", WalkScenario("field-obstructed", 52.5, 34.0, laps=1.0, spp_std_enu_m=(9.0, 10.0, 25.0), spp_corr_time_s=30.0), 6),
]


def configure(p):
    p.add_argument("-o", "--output", default="givnav-demo", help="output folder (default ./givnav-demo)")
    p.add_argument("--fading-b", type=float, default=0.97, help="fading factor b of eq. (11)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")


PAPER_RMSE = {"open": {"spp": 5.8128, "gnss_imu": 3.8178, "fused": 2.8853},
              "obstructed": {"spp": 10.68, "gnss_imu": 7.1339, "fused": 4.5068}}


def run_one(name, group, sc, seed, fading_b, out, plots=True):
    """One simulated walk through every stage; returns its Table 2/3 record."""
    from givnav.evaluation import evaluate, run_record
    from givnav.fusion import VisualFusionConfig, align_segments, fuse, vo_velocity_updates
    from givnav.sim.vo import VoErrorModel, simulate_vo

    d = simulate_walk(sc, seed=seed)
    cfg = GinsConfig(fading_b=fading_b)
    res = gins.run(d.imu, d.fixes, cfg)
    gi = res.trajectory(at=d.spp.t)
    ref = tuple(d.truth.pos[0])
    model = VoErrorModel.xtion_open() if group == "open" else VoErrorModel.xtion_dim()
    vo = simulate_vo(d.truth.to_enu(ref), model, seed=seed)
    vo_enu, fits, _ = align_segments(vo, gi, ref_llh=ref)  # the smoother of the two references
    fused = fuse(gi, vo_enu, VisualFusionConfig(fading_b=fading_b)).fused
    vres = gins.run(d.imu, d.fixes, cfg, velocity_updates=vo_velocity_updates(vo_enu))
    fused_v = vres.trajectory(at=d.spp.t)
    trajs = {"spp": d.spp, "gnss_imu": gi, "fused": fused, "fused_vo_velocity": fused_v}
    metrics = {k: evaluate(v, d.truth) for k, v in trajs.items()}
    stem = name.lower()
    for k, v in trajs.items():
        save(v, out / f"{stem}_{k}.csv")
    save(d.truth.select(slice(None, None, 100)), out / f"{stem}_truth.csv")
    if plots:
        from givnav.evaluation import plots as pl

        pl.plot_trajectories(trajs, d.truth.select(slice(None, None, 10)), out / f"{stem}_trajectories.png",
                             f"{name} run ({group}): Figure 4")
        pl.plot_alignment(next(iter(fits.values())), out / f"{stem}_alignment.png")
    rec = run_record(name, group, metrics)
    rec["scenario"] = sc.name
    rec["vo_segments"] = len(fits)
    return rec


def run(args) -> int:
    from givnav.evaluation import group_summary, table_markdown, write_tables

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    print("givnav demo: six simulated walks (BMI260 IMU, Table 1 SPP errors at 1 Hz, Xtion-like VO keyframes)")
    print("stages: GNSS fixes -> adaptive GNSS/IMU filter (eq. 7-11) -> VO aligned to ENU -> visual AKF (eq. 12-13)\n")
    runs = []
    for i, (name, group, sc, seed) in enumerate(RUNS):
        t0 = time.perf_counter()
        runs.append(run_one(name, group, sc, seed, args.fading_b, out, plots=not args.no_plots))
        print(f"  [{i + 1}/{len(RUNS)}] {name:7s} {group:10s} {sc.name:17s} ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    groups = group_summary(runs)
    paths = write_tables(runs, groups, out, extra={"paper_rmse_m": PAPER_RMSE})
    print(table_markdown(runs, groups, "std_m", "Table 2. Horizontal STD [m] (eq. 14)"))
    print(table_markdown(runs, groups, "rmse_m", "Table 3. Horizontal RMSE [m] (eq. 14)"))
    print("Fused RMSE improvement, givnav vs paper (Table 3 averages):")
    for g in ("open", "obstructed"):
        gs, pp = groups[g], PAPER_RMSE[g]
        ours = gs["improvement_pct"]
        paper_spp = 100 * (pp["spp"] - pp["fused"]) / pp["spp"]
        paper_gi = 100 * (pp["gnss_imu"] - pp["fused"]) / pp["gnss_imu"]
        print(f"  {g:10s} vs SPP {ours['rmse_vs_spp']:5.1f}% (paper {paper_spp:.1f}%), "
              f"vs GNSS/IMU {ours['rmse_vs_gnss_imu']:5.1f}% (paper {paper_gi:.1f}%)")
    vv = {g: sum(r["fused_vo_velocity"]["rmse_m"]["h"] for r in runs if r["group"] == g) / 3 for g in groups}
    print("  second mode (VO displacements as velocity updates in the 21-state filter), average RMSE H: "
          + ", ".join(f"{g} {v:.2f} m" for g, v in vv.items()))
    print(f"\nwrote {paths['json']}, {paths['markdown']}, {paths['csv']} and per-run trajectories/plots in {out}")
    return 0
