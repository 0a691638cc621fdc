"""`givnav eval --truth T EST... [-o DIR]`: evaluates trajectory files (TUM, givnav CSV, KF-GINS
.nav, RTKLIB .pos) against a truth -- a trajectory file of any rate, a TUM RGB-D / 7-Scenes
sequence folder (its poses), or a static point (``--truth-point`` ECEF, ``--truth-llh``);
prints the table and writes DIR/metrics.json."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from givnav.errors import ConfigError, DataError
from givnav.evaluation import evaluate
from givnav.evaluation.metrics import attitude_unscorable
from givnav.io import load
from givnav.trajectory import Frame, Trajectory


def configure(p):
    p.add_argument("estimates", nargs="+", help="trajectory files to evaluate")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--truth", help="ground truth: a trajectory file (.csv, .pos, .nav, .tum, .txt) or a TUM RGB-D / 7-Scenes "
                                   "sequence folder (groundtruth.txt / frame-*.pose.txt, on the sequence's own clock)")
    g.add_argument("--truth-point", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="static truth: ECEF position [m], e.g. a station's published coordinates")
    g.add_argument("--truth-llh", type=float, nargs=3, metavar=("LAT", "LON", "H"),
                   help="static truth: geodetic latitude, longitude [deg] and ellipsoidal height [m]")
    p.add_argument("-o", "--output", help="folder for metrics.json (and plots)")
    p.add_argument("--max-gap", type=float, default=None, metavar="S",
                   help="longest truth gap interpolated across [s] (default 1.5x the truth's median spacing, at least 1 s)")
    p.add_argument("--max-diff", type=float, default=0.01, help="pose association window for local frames [s] (evo default 0.01)")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate of a 7-Scenes folder given as truth (default 30)")
    p.add_argument("--plots", action="store_true", help="also write trajectory and error plots")
    p.add_argument("--attitude", action="store_true",
                   help="also score roll, pitch and yaw (RMSE and largest error, deg): every estimate and the truth carry "
                        "the same body's attitude, e.g. GNSS/IMU output against a KF-GINS .nav truth or givnav simulate's truth.csv")


def read_truth(args) -> Trajectory:
    """The truth the options name, as a Trajectory (a static point is one epoch)."""
    if args.truth_point is not None:
        xyz = np.asarray(args.truth_point, float)
        if np.linalg.norm(xyz) < 6.0e6:
            raise ConfigError(f"--truth-point {' '.join(map(str, args.truth_point))}: not an ECEF position on the Earth "
                              "(|X,Y,Z| < 6000 km); geodetic coordinates go to --truth-llh LAT LON H")
        return Trajectory(np.zeros(1), xyz[None, :], Frame.ecef(), name="truth point")
    if args.truth_llh is not None:
        lat, lon, h = args.truth_llh
        if not (-90 <= lat <= 90 and -180 <= lon <= 360):
            raise ConfigError(f"--truth-llh: latitude {lat} / longitude {lon} out of range (degrees)")
        return Trajectory(np.zeros(1), np.array([[np.radians(lat), np.radians(lon), h]]), Frame.llh(), name="truth point")
    p = Path(args.truth)
    if p.is_dir():
        from givnav.vo import open_sequence

        tr = open_sequence(p, fps=args.fps).truth(clock="sequence")
        if tr is None:
            raise DataError(f"{p}: the sequence folder has no poses (groundtruth.txt or frame-*.pose.txt)")
        return tr
    return load(p)


def run(args) -> int:
    truth = read_truth(args)
    static = len(truth) == 1
    if args.max_gap is not None and args.max_gap <= 0:
        raise ConfigError(f"--max-gap {args.max_gap}: expected a positive number of seconds")
    results = {}
    trajs = {}
    print(f"{'estimate':28s} {'epochs':>7s} {'STD E':>8s} {'STD N':>8s} {'STD H':>8s} {'RMSE E':>8s} {'RMSE N':>8s} "
          f"{'RMSE H':>8s} {'ATE':>8s} {'GSDC':>8s} {'avail':>6s}")
    for f in args.estimates:
        est = load(f)
        if static and est.frame.kind == "local":
            raise DataError(f"{f}: a trajectory in a local frame cannot be scored against a static point")
        if args.attitude and (why := attitude_unscorable(est, truth)):
            raise DataError(f"{f}: --attitude: {why}")
        m = evaluate(est, truth, max_gap_s=args.max_gap, max_diff_s=args.max_diff, attitude=args.attitude)
        if getattr(truth, "height_reliable", True) is False:
            m["height_reliable"] = False
        key = Path(f).name
        results[key] = {"file": str(f), **m}
        trajs[Path(f).stem] = est
        s, r = m["std_m"], m["rmse_m"]
        print(f"{key[:28]:28s} {m['n']:7d} {s['e']:8.3f} {s['n']:8.3f} {s['h']:8.3f} {r['e']:8.3f} {r['n']:8.3f} {r['h']:8.3f} "
              f"{m['ate_rmse_m']:8.4f} " + (f"{m['challenge']['score_m']:8.3f} {100 * m['availability']:5.1f}%" if "challenge" in m else ""))
    if args.attitude:
        print(f"{'attitude [deg]':28s} {'RMSE roll':>10s} {'pitch':>8s} {'yaw':>8s} {'max roll':>9s} {'pitch':>8s} {'yaw':>8s}")
        for key, m in results.items():
            r, x = m["attitude"]["rmse_deg"], m["attitude"]["max_deg"]
            print(f"{key[:28]:28s} {r['roll']:10.3f} {r['pitch']:8.3f} {r['yaw']:8.3f} {x['roll']:9.3f} {x['pitch']:8.3f} {x['yaw']:8.3f}")
    truth_name = args.truth or (f"ECEF {' '.join(map(str, args.truth_point))}" if args.truth_point
                                else f"LLH {' '.join(map(str, args.truth_llh))}")
    if args.output:
        out = Path(args.output)
        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics.json").write_text(json.dumps({"truth": str(truth_name), "estimates": results}, indent=2))
        if args.plots and truth.frame.kind != "local" and not static:
            from givnav.evaluation import plots

            plots.plot_trajectories(trajs, truth, out / "trajectories.png", title=f"Trajectories against {Path(str(truth_name)).name}")
            plots.plot_errors(trajs, truth, out / "error_time.png", out / "error_cdf.png")
            if args.attitude:
                plots.plot_attitude_errors(trajs, truth, out / "attitude_error.png")
        print(f"wrote {out / 'metrics.json'}")
    return 0
