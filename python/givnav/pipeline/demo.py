"""The paper's experiment on simulated data, through the one orchestrator: a walk is simulated
at the raw level and written as the files `givnav simulate` writes (RINEX, IMU CSV, truth,
run.toml), then processed by `run_chain` on that run.toml -- the code `givnav run` runs. Only
the rendered RGB-D frames stay in memory (PNG-identical pixels and times), so that six walks
take minutes, not the time of writing and decoding every frame."""
from __future__ import annotations

import time
from pathlib import Path

#: the paper's Table 3 averages [m]
PAPER_RMSE = {"open": {"spp": 5.8128, "gnss_imu": 3.8178, "fused": 2.8853},
              "obstructed": {"spp": 10.68, "gnss_imu": 7.1339, "fused": 4.5068}}


def simulate_and_process(args) -> dict:
    """One demo run (in a worker process): (name, scenario key, seed, out, fading_b, plots,
    laps or None to keep the scenario's, smoothed, phone_log, {VoConfig key: value} set on the
    run's [vo]). Returns its Table 2/3 record."""
    name, key, seed, out, fading_b, plots, laps = args[:7]
    smoothed = args[7] if len(args) > 7 else False
    phone_log = args[8] if len(args) > 8 else False
    vo_set = args[9] if len(args) > 9 else {}
    from givnav.pipeline import load_config, run_chain
    from givnav.sim import scenario as sc

    t0 = time.perf_counter()
    s = sc.SCENARIOS[key]()
    if laps is not None:
        s = sc.with_laps(s, laps)
    sim = sc.build(s, seed=seed)
    run_dir = Path(out) / name.lower()
    toml = sc.write(sim, run_dir, frames=False, name=name, fading_b=fading_b, smoothed=smoothed, phone_log=phone_log)
    t_sim = time.perf_counter() - t0
    table, base = load_config(toml)
    table["vo"].update(vo_set)
    res = run_chain(table, base, run_dir, plots=plots, sources={"vo.sequence": sim.camera}, source=toml)
    rec = dict(res.record or {})
    rec["scenario"] = sim.scenario.name
    rec["seed"] = seed
    vo_note = next((n for n in res.notes if n.startswith("VO: ")), "")
    rec["vo"] = {**rec.get("vo", {}), "frames": len(sim.camera), "tracked": res.vo_poses, "dropped": sim.camera.n_dropped, "summary": vo_note[4:]}
    rec["gnss"] = {"nlos_observations": int(sim.raw.n_nlos), "blocked_observations": int(sim.raw.n_blocked)}
    rec["seconds"] = {"simulate+write": round(t_sim, 2), **{k: round(v, 2) for k, v in res.seconds.items()},
                      "total": round(time.perf_counter() - t0, 2)}
    rec["provenance"] = {"version": res.provenance.get("version"), "stages": res.provenance.get("stages"),
                         "run_toml": str(toml)}
    return rec
