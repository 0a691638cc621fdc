"""GNSS/IMU on simulated walks against another commit's filter, each fed the same inputs (#24
item 2: "never worse than the old code by > 5 % on any walk").

This checkout simulates each walk and runs `givnav run` on it (no camera); the filter's inputs
(IMU increments, GNSS fixes with their stds, the run's [gins] table) are captured and handed to
the reference checkout's `gins.run` in a subprocess. Both trajectories are scored here by one
function: horizontal RMSE at the fix epochs against the simulator's truth, and the
heading's RMSE at the filter's output epochs.

    git worktree add ../ref ba2d124 && (cd ../ref && cargo build --release --features python,pyo3/extension-module \\
        && cp target/release/libgivnav_core.so python/givnav/_core.abi3.so)
    python benches/walks_against_ref.py --ref ../ref --seeds 13-24 [--spp K=V] [--gins K=V] [--ref-given-vel-std]
        [--draws 5 --perturb-m 0.3]

The reference takes the [gins] table the simulator wrote (the candidate's --gins overrides are
not passed on) and, unless --ref-given-vel-std, the velocity std its own reader assumed for an
SPP without one (0.3 m/s) -- the reference as it ran.

One walk's figure is one draw of its inputs. `--draws D` reruns both filters D more times on the
same walk with white noise of `--perturb-m` [m] (default 0.3) added to each fix's horizontal
position -- the same noise for both filters, a few per mille of the fixes' own error variance --
and reports each filter's range over the draws and the ratio of their medians: a per-walk
ratio that a 0.3 m perturbation of the inputs moves by more than 5 % measures the filter's
sensitivity, not its accuracy. It also holds each filter to its own exact run: the walks where
one of its draws is more than 5 % worse than its figure on the unperturbed fixes.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import zlib
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

SCENARIOS = ("open", "obstructed", "field-open", "field-obstructed")
GROUPS = {"open": ("open", "field-open"), "obstructed": ("obstructed", "field-obstructed")}
REF_ASSUMED_VEL_STD_MPS = 0.3


def horizontal_rmse(t, llh, truth_t, truth_llh) -> float:
    """Horizontal RMSE [m] of llh (rad, rad, m) at t against the truth interpolated there."""
    import pymap3d as pm

    deg = np.degrees
    ref = truth_llh[0]
    at = [np.interp(t, truth_t, truth_llh[:, i]) for i in range(3)]
    e, n, _ = pm.geodetic2enu(deg(llh[:, 0]), deg(llh[:, 1]), llh[:, 2], deg(ref[0]), deg(ref[1]), ref[2])
    e0, n0, _ = pm.geodetic2enu(deg(at[0]), deg(at[1]), at[2], deg(ref[0]), deg(ref[1]), ref[2])
    inside = (t >= truth_t[0]) & (t <= truth_t[-1])
    return float(np.sqrt(np.mean((e - e0)[inside] ** 2 + (n - n0)[inside] ** 2)))


def yaw_rmse_deg(t, yaw, truth_t, truth_yaw) -> float:
    """RMSE [deg] of the heading `yaw` [rad] at t against the truth's (unwrapped) there."""
    inside = (t >= truth_t[0]) & (t <= truth_t[-1])
    d = yaw[inside] - np.interp(t[inside], truth_t, np.unwrap(truth_yaw))
    return float(np.degrees(np.sqrt(np.mean(np.angle(np.exp(1j * d)) ** 2))))


def _candidate(job) -> str:
    """Runs one walk through this checkout's pipeline; saves the filter's inputs and output."""
    key, seed, out, gins_over, spp_over = job
    from givnav import gins
    from givnav.io import load
    from givnav.pipeline import load_config, run_chain
    from givnav.sim import scenario as sc

    captured = {}
    run = gins.run

    def capture(imu, fixes, cfg, **kw):
        res = run(imu, fixes, cfg, **kw)
        if not cfg.smooth and "fixes" not in captured:
            captured.update(imu=imu, fixes=fixes, t=res.t, yaw=res.rpy[:, 2])
        return res

    gins.run = capture
    with tempfile.TemporaryDirectory(prefix="givnav-ref-") as tmp:
        toml = sc.write(sc.build(sc.SCENARIOS[key](), seed=seed), Path(tmp), frames=False)
        cfg, base = load_config(toml)
        for section in ("vo", "fusion"):
            cfg.pop(section, None)
        ref_gins = dict(cfg.get("gins", {}))
        cfg.setdefault("gins", {}).update(gins_over)
        cand_gins = dict(cfg["gins"])
        cfg["gnss"].update(spp_over)
        cfg.setdefault("run", {})["cache"] = ""
        res = run_chain(cfg, base, Path(tmp) / "out", plots=False)
        truth = load(Path(tmp) / "truth.csv").to_llh()
    from givnav.rotations import ned_euler_from_enu_quat

    truth_yaw = ned_euler_from_enu_quat(truth.quat)[:, 2]
    gins.run = run
    f, imu, gi = captured["fixes"], captured["imu"], res.trajectories["gnss_imu"].to_llh()
    stem = f"{key}.s{seed}"
    none = np.zeros((0, 3))
    np.savez(Path(out) / f"{stem}.npz", t=f.t, llh=f.llh, std=f.std_ned,
             vel=none if f.vel_ned is None else f.vel_ned, vstd=none if f.vel_std_ned is None else f.vel_std_ned,
             imu_t=imu.t, dtheta=imu.dtheta, dvel=imu.dvel, truth_t=truth.t, truth_llh=truth.pos,
             truth_yaw=truth_yaw, candidate=horizontal_rmse(gi.t, gi.pos, truth.t, truth.pos),
             candidate_yaw=yaw_rmse_deg(captured["t"], captured["yaw"], truth.t, truth_yaw))
    (Path(out) / f"{stem}.json").write_text(json.dumps({"gins": ref_gins, "candidate_gins": cand_gins,
                                                         "vel_std_assumed": bool(f.vel_std_assumed)}))
    return stem


def perturbed_llh(z, stem: str, draw: int, sigma_m: float) -> np.ndarray:
    """The captured fixes' llh (rad, rad, m) with white horizontal noise of `sigma_m` [m] per
    axis, the same for every checkout (seeded by the walk's name and the draw)."""
    llh = np.array(z["llh"], dtype=float)
    if draw == 0:
        return llh
    rng = np.random.default_rng([zlib.crc32(stem.encode()), draw])
    d = rng.normal(0.0, sigma_m, (len(llh), 2)) / 6_371_000.0
    llh[:, 0] += d[:, 0]
    llh[:, 1] += d[:, 1] / np.cos(llh[:, 0])
    return llh


def _score(z, res) -> tuple:
    tr = res.trajectory(at=z["t"]).to_llh()
    return (horizontal_rmse(tr.t, tr.pos, z["truth_t"], z["truth_llh"]),
            yaw_rmse_deg(res.t, res.rpy[:, 2], z["truth_t"], z["truth_yaw"]))


def _candidate_draws(job) -> tuple:
    """This checkout's filter on one captured walk: the exact inputs, then each draw."""
    path, draws, sigma_m = job
    from dataclasses import replace

    from givnav import gins
    from givnav.gins import GinsConfig, GnssFixes, ImuLog

    f = Path(path)
    z = np.load(f, allow_pickle=False)
    meta = json.loads(f.with_suffix(".json").read_text())
    cfg = GinsConfig.from_dict(meta["candidate_gins"])
    imu = ImuLog(z["imu_t"], z["dtheta"], z["dvel"])
    vel = z["vel"] if len(z["vel"]) else None
    out = []
    for d in range(draws + 1):
        fixes = replace(GnssFixes(z["t"], perturbed_llh(z, f.stem, d, sigma_m), z["std"], vel, z["vstd"] if vel is not None else None),
                        vel_std_assumed=meta["vel_std_assumed"])
        out.append(_score(z, gins.run(imu, fixes, cfg)))
    return f.stem, out


def _reference_side(folder: Path, given_vel_std: bool, draws: int = 0, sigma_m: float = 0.0) -> None:
    """Runs in the reference checkout's interpreter: its filter on each captured walk (and on
    each draw of perturbed fixes)."""
    from givnav import gins
    from givnav.gins import GinsConfig, GnssFixes, ImuLog

    scores = {}
    for f in sorted(folder.glob("*.npz")):
        z = np.load(f, allow_pickle=False)
        vel = z["vel"] if len(z["vel"]) else None
        vstd = None if vel is None else (z["vstd"] if given_vel_std else np.full_like(vel, REF_ASSUMED_VEL_STD_MPS))
        cfg = GinsConfig.from_dict(json.loads(f.with_suffix(".json").read_text())["gins"])
        imu = ImuLog(z["imu_t"], z["dtheta"], z["dvel"])
        runs = [_score(z, gins.run(imu, GnssFixes(z["t"], perturbed_llh(z, f.stem, d, sigma_m), z["std"], vel, vstd), cfg))
                for d in range(draws + 1)]
        scores[f.stem] = runs[0] if not draws else runs
    (folder / "reference.json").write_text(json.dumps(scores))


def _kv(items) -> dict:
    from givnav.batch import parse_value

    out = {}
    for kv in items:
        k, sep, v = kv.partition("=")
        if not sep:
            raise SystemExit(f"expected KEY=VALUE, got {kv!r}")
        out[k] = parse_value(v)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ref", type=Path, help="the reference checkout (its python/ tree with _core built)")
    ap.add_argument("--seeds", default="13-24", help="A-B or a comma list (default 13-24, held out)")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--gins", action="append", default=[], help="KEY=VALUE on the candidate's [gins]")
    ap.add_argument("--spp", action="append", default=[], help="KEY=VALUE on [gnss] (both get its fixes)")
    ap.add_argument("--ref-given-vel-std", action="store_true", help="hand the reference the candidate's velocity stds")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--draws", type=int, default=0, help="reruns of both filters on perturbed fixes (see above)")
    ap.add_argument("--perturb-m", type=float, default=0.3, help="std [m] of each draw's horizontal noise per fix")
    ap.add_argument("--json", action="store_true", help="one JSON row per walk")
    ap.add_argument("--reference-side", type=Path, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.reference_side is not None:
        _reference_side(a.reference_side, a.ref_given_vel_std, a.draws, a.perturb_m)
        return 0
    if a.draws < 0 or not (a.perturb_m > 0.0 and np.isfinite(a.perturb_m)):
        raise SystemExit("--draws: expected a count >= 0; --perturb-m: expected a std > 0 [m]")
    if a.ref is None or not (a.ref / "python" / "givnav").is_dir():
        raise SystemExit("--ref: expected a givnav checkout with python/givnav (and its _core built)")
    lo, _, hi = a.seeds.partition("-")
    seeds = range(int(lo), int(hi or lo) + 1) if "," not in a.seeds else [int(s) for s in a.seeds.split(",")]
    gins_over, spp_over = _kv(a.gins), _kv(a.spp)
    with tempfile.TemporaryDirectory(prefix="givnav-ref-cmp-") as tmp:
        jobs = [(k, int(s), tmp, gins_over, spp_over) for k in a.scenarios.split(",") for s in seeds]
        with ProcessPoolExecutor(a.workers) as ex:
            for i, stem in enumerate(ex.map(_candidate, jobs), 1):
                print(f"[{i}/{len(jobs)}] {stem}", file=sys.stderr, flush=True)
        env = {**os.environ, "PYTHONPATH": str((a.ref / "python").resolve())}
        cmd = [sys.executable, str(Path(__file__).resolve()), "--reference-side", tmp] + (["--ref-given-vel-std"] if a.ref_given_vel_std else [])
        if a.draws:
            cmd += ["--draws", str(a.draws), "--perturb-m", repr(a.perturb_m)]
        subprocess.run(cmd, env=env, check=True, cwd=tmp)
        ref = json.loads((Path(tmp) / "reference.json").read_text())
        cand, drawn = {}, {}
        for s in ref:
            z = np.load(Path(tmp) / f"{s}.npz")
            cand[s] = (float(z["candidate"]), float(z["candidate_yaw"]))
        if a.draws:
            with ProcessPoolExecutor(a.workers) as ex:
                drawn = dict(ex.map(_candidate_draws, [(str(Path(tmp) / f"{s}.npz"), a.draws, a.perturb_m) for s in sorted(ref)]))
            for s in ref:
                # the rerun on the exact inputs must be the pipeline's own run
                if abs(drawn[s][0][0] - cand[s][0]) > 1e-6 * max(1.0, cand[s][0]):
                    raise SystemExit(f"{s}: the candidate's rerun gives {drawn[s][0][0]:.6f} m, its pipeline run {cand[s][0]:.6f} m")
            ref_draws = {s: [r[0] for r in ref[s][1:]] for s in ref}
            ref = {s: tuple(ref[s][0]) for s in ref}
    rows = [{"walk": s, "reference_rmse_h": ref[s][0], "candidate_rmse_h": cand[s][0], "ratio": cand[s][0] / ref[s][0],
             "reference_yaw_rmse_deg": ref[s][1], "candidate_yaw_rmse_deg": cand[s][1]} for s in sorted(ref)]
    for r in rows if a.draws else ():
        rd, cd = ref_draws[r["walk"]], [x[0] for x in drawn[r["walk"]][1:]]
        r.update(reference_draws_rmse_h=rd, candidate_draws_rmse_h=cd, median_ratio=float(np.median(cd) / np.median(rd)))
    if a.json:
        for r in rows:
            print(json.dumps(r))
        return 0
    drawn_head = f" {'ref draws':>13s} {'cand draws':>13s} {'median':>7s}" if a.draws else ""
    print(f"{'walk':26s} {'reference':>10s} {'candidate':>10s} {'ratio':>7s} {'yaw ref':>8s} {'yaw cand':>8s}{drawn_head}")
    span = lambda v: f"{min(v):6.2f}-{max(v):<6.2f}"
    for r in rows:
        flag = "  > 5 % worse" if r["ratio"] > 1.05 else ""
        more = (f" {span(r['reference_draws_rmse_h'])} {span(r['candidate_draws_rmse_h'])} {r['median_ratio']:7.3f}"
                if a.draws else "")
        print(f"{r['walk']:26s} {r['reference_rmse_h']:10.3f} {r['candidate_rmse_h']:10.3f} {r['ratio']:7.3f} "
              f"{r['reference_yaw_rmse_deg']:8.2f} {r['candidate_yaw_rmse_deg']:8.2f}{more}{flag}")
    for name, keys in GROUPS.items():
        g = [r for r in rows if r["walk"].rsplit(".", 1)[0] in keys]
        if g:
            worse = sum(r["ratio"] > 1.05 for r in g)
            print(f"{name}: {len(g)} walks, mean reference {np.mean([r['reference_rmse_h'] for r in g]):.3f} m, "
                  f"candidate {np.mean([r['candidate_rmse_h'] for r in g]):.3f} m; {worse} more than 5 % worse "
                  f"(worst {max(r['ratio'] for r in g):.3f}); yaw RMSE mean {np.mean([r['reference_yaw_rmse_deg'] for r in g]):.2f} / "
                  f"{np.mean([r['candidate_yaw_rmse_deg'] for r in g]):.2f} deg, over 30 deg "
                  f"{sum(r['reference_yaw_rmse_deg'] > 30 for r in g)} / {sum(r['candidate_yaw_rmse_deg'] > 30 for r in g)}")
            if a.draws:
                rel = lambda v: (max(v) - min(v)) / float(np.median(v))
                spread = {side: [rel(r[f"{side}_draws_rmse_h"]) for r in g] for side in ("reference", "candidate")}
                print(f"  over {a.draws} draws (+{a.perturb_m:g} m per fix): {sum(r['median_ratio'] > 1.05 for r in g)} more than 5 % "
                      f"worse on the medians (worst {max(r['median_ratio'] for r in g):.3f}); walks whose draws span > 10 %: "
                      + ", ".join(f"{side} {sum(v > 0.1 for v in spread[side])} (widest {max(spread[side]):.2f})" for side in spread))
                # the per-walk clause held against each filter itself: its own perturbed draws
                # against its own exact run
                own = {side: [max(r[f"{side}_draws_rmse_h"]) / r[f"{side}_rmse_h"] for r in g] for side in spread}
                print("  each against its own exact run, walks with a draw more than 5 % worse: "
                      + ", ".join(f"{side} {sum(x > 1.05 for x in v)} (worst {max(v):.3f})" for side, v in own.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
