"""The paper's experiment on simulated data: one walk simulated at the raw level and taken
through every real stage -- RINEX files -> SPP, IMU CSV -> adaptive GNSS/IMU filter, rendered
RGB-D frames -> VO -> alignment -> visual AKF (and the VO-velocity mode) -> eq. (14) against
the truth. `givnav demo` runs six of these; `givnav simulate` writes one as files."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from givnav import gins
from givnav.gins import GinsConfig, GnssFixes, ImuLog
from givnav.io import save

#: the paper's Table 3 averages [m]
PAPER_RMSE = {"open": {"spp": 5.8128, "gnss_imu": 3.8178, "fused": 2.8853},
              "obstructed": {"spp": 10.68, "gnss_imu": 7.1339, "fused": 4.5068}}


def read_imu_csv(path) -> ImuLog:
    a = np.loadtxt(path, delimiter=",", comments="#")
    return ImuLog.from_rates(a[:, 0], a[:, 1:4], a[:, 4:7], name=Path(path).stem)


def process(sim, out: Path, name: str, fading_b: float = 0.97, plots: bool = True) -> dict:
    """Writes the simulated run's files into ``out/name`` and processes them; returns the
    Table 2/3 record (with per-stage seconds and VO statistics)."""
    from givnav.evaluation import evaluate, run_record
    from givnav.fusion import VisualFusionConfig, align_segments, fuse, vo_velocity_updates
    from givnav.gnss import SppConfig, read_nav, read_obs, solve_spp
    from givnav.io import load
    from givnav.sim import scenario as sc
    from givnav.vo import VoConfig, run_vo

    secs = {}
    clock = time.perf_counter
    t0 = clock()
    run_dir = out / name.lower()
    sc.write(sim, run_dir, frames=False)
    secs["simulate+write"] = clock() - t0
    # the real readers on the written files
    t0 = clock()
    spp_sol = solve_spp(read_obs(run_dir / "obs.rnx"), read_nav(run_dir / "nav.rnx"), SppConfig.smartphone(systems="GEC"))
    spp = spp_sol.to_trajectory()
    spp.name = "spp"
    secs["spp"] = clock() - t0
    t0 = clock()
    imu = read_imu_csv(run_dir / "imu.csv")
    fixes = GnssFixes.from_trajectory(spp)
    cfg = GinsConfig(fading_b=fading_b)
    res = gins.run(imu, fixes, cfg)
    gi = res.trajectory(at=spp.t)
    secs["gnss_imu"] = clock() - t0
    t0 = clock()
    vres = run_vo(sim.camera, sim.camera.camera, VoConfig(n_features=500))
    vo = vres.trajectory()
    secs["vo"] = clock() - t0
    t0 = clock()
    truth = load(run_dir / "truth.csv")
    ref = tuple(truth.to_llh().pos[0])
    # VO aligned to ENU with the GNSS fixes over the whole segment (the paper's §3.3): their
    # errors average out there, where the filtered GNSS/IMU keeps a slowly varying bias
    vo_enu, fits, _ = align_segments(vo, spp, ref_llh=ref)
    fused = fuse(gi, vo_enu, VisualFusionConfig.rgbd_local_map(fading_b)).fused
    vv = gins.run(imu, fixes, cfg, velocity_updates=vo_velocity_updates(vo_enu))
    fused_v = vv.trajectory(at=spp.t)
    secs["fusion"] = clock() - t0
    trajs = {"spp": spp, "gnss_imu": gi, "fused": fused, "fused_vo_velocity": fused_v}
    metrics = {k: evaluate(v, truth) for k, v in trajs.items()}
    for k, v in trajs.items():
        save(v, run_dir / f"{k}.csv")
    if plots:
        from givnav.evaluation import plots as pl

        pl.plot_trajectories(trajs, truth, out / f"{name.lower()}_trajectories.png",
                             f"{name} run ({sim.scenario.group}): Figure 4")
        pl.plot_alignment(next(iter(fits.values())), out / f"{name.lower()}_alignment.png")
    rec = run_record(name, sim.scenario.group, metrics)
    rec["scenario"] = sim.scenario.name
    rec["seed"] = sim.seed
    rec["vo"] = {"frames": len(vres), "tracked": int(vres.tracked.sum()), "segments": len(fits),
                 "frames_per_s": round(len(vres) / max(vres.seconds, 1e-9), 1)}
    rec["gnss"] = {"epochs": int(spp_sol.t.size), "solved": int(spp_sol.solved.sum()),
                   "nlos_observations": int(sim.raw.n_nlos), "blocked_observations": int(sim.raw.n_blocked)}
    rec["seconds"] = {k: round(v, 2) for k, v in secs.items()}
    return rec


def simulate_and_process(args) -> dict:
    """One demo run in a worker process: (name, scenario key, seed, out, fading_b, plots,
    laps or None to keep the scenario's)."""
    name, key, seed, out, fading_b, plots, laps = args
    from dataclasses import replace

    from givnav.sim import scenario as sc

    t0 = time.perf_counter()
    s = sc.SCENARIOS[key]()
    if laps is not None:
        s = replace(s, path=replace(s.path, laps=laps, stops=s.path.stops[:1]))
    sim = sc.build(s, seed=seed)
    rec = process(sim, Path(out), name, fading_b, plots)
    rec["seconds"]["total"] = round(time.perf_counter() - t0, 2)
    return rec
