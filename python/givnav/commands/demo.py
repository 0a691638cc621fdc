"""`givnav demo [-o DIR]`: simulated walks in the paper's two settings, processed by the stages
built so far (GNSS position fixes -> adaptive GNSS/IMU filter), scored like Tables 2 and 3."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from givnav import gins
from givnav.evaluation import enu_errors, horizontal_metrics, improvement_pct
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


def run(args) -> int:
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    print("givnav demo: simulated pedestrian walks (BMI260 IMU, Table 1 SPP error figures, 1 Hz fixes)")
    print("stages run: GNSS fixes -> adaptive GNSS/IMU filter (eq. 7-11); the visual stage is not built yet\n")
    runs = []
    for name, group, sc, seed in RUNS:
        t0 = time.perf_counter()
        d = simulate_walk(sc, seed=seed)
        res = gins.run(d.imu, d.fixes, GinsConfig(fading_b=args.fading_b))
        gi = res.trajectory(at=d.spp.t)
        m_spp = horizontal_metrics(enu_errors(d.spp, d.truth)[1])
        m_gi = horizontal_metrics(enu_errors(gi, d.truth)[1])
        save(d.spp, out / f"{name.lower()}_spp.csv")
        save(gi, out / f"{name.lower()}_gnss_imu.csv")
        save(d.truth.select(slice(None, None, 100)), out / f"{name.lower()}_truth.csv")
        runs.append({
            "name": name, "group": group, "scenario": sc.name, "spp": m_spp, "gnss_imu": m_gi,
            "improvement_pct": {
                "rmse_vs_spp": improvement_pct(m_spp["rmse_m"]["h"], m_gi["rmse_m"]["h"]),
                "std_vs_spp": improvement_pct(m_spp["std_m"]["h"], m_gi["std_m"]["h"]),
            },
        })
        print(f"  {name:7s} {group:10s} {sc.name:17s} {len(d.imu.t):6d} IMU epochs  ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    groups = {}
    for g in ("open", "obstructed"):
        rs = [r for r in runs if r["group"] == g]
        avg = lambda key, kind: sum(r[key][kind]["h"] for r in rs) / len(rs)
        groups[g] = {
            "spp": {"std_m": {"h": avg("spp", "std_m")}, "rmse_m": {"h": avg("spp", "rmse_m")}},
            "gnss_imu": {"std_m": {"h": avg("gnss_imu", "std_m")}, "rmse_m": {"h": avg("gnss_imu", "rmse_m")}},
        }
        groups[g]["improvement_pct"] = {
            "rmse_vs_spp": improvement_pct(groups[g]["spp"]["rmse_m"]["h"], groups[g]["gnss_imu"]["rmse_m"]["h"]),
            "std_vs_spp": improvement_pct(groups[g]["spp"]["std_m"]["h"], groups[g]["gnss_imu"]["std_m"]["h"]),
        }
    (out / "metrics.json").write_text(json.dumps({"runs": runs, "groups": groups}, indent=2))
    for kind, title in (("std_m", "Table 2 (STD, eq. 14)"), ("rmse_m", "Table 3 (RMSE, eq. 14)")):
        key = "std_vs_spp" if kind == "std_m" else "rmse_vs_spp"
        print(f"\n{title}  [m]")
        print(f"{'Environment':12s} {'Run':7s} {'Satellite':>10s} {'GNSS/IMU':>10s} {'Improvement %':>14s}")
        for g in ("open", "obstructed"):
            for r in [r for r in runs if r["group"] == g]:
                print(f"{g:12s} {r['name']:7s} {r['spp'][kind]['h']:10.3f} {r['gnss_imu'][kind]['h']:10.3f} {r['improvement_pct'][key]:14.1f}")
            gg = groups[g]
            print(f"{g:12s} {'Average':7s} {gg['spp'][kind]['h']:10.3f} {gg['gnss_imu'][kind]['h']:10.3f} {gg['improvement_pct'][key]:14.1f}")
    print(f"\npaper (Table 3 averages): GNSS/IMU improves RMSE by {100 * (5.8128 - 3.8178) / 5.8128:.1f}% (open) and "
          f"{100 * (10.68 - 7.1339) / 10.68:.1f}% (obstructed) over satellite positioning")
    print(f"wrote {out}/metrics.json and per-run CSV trajectories")
    return 0
