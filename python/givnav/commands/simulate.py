"""`givnav simulate --scenario {open,obstructed,field-open,field-obstructed,poor-camera,drive} --seed N -o DIR`:
a simulated data set in the formats the real readers take.

Walks (the paper's experiment): obs.rnx + nav.rnx (RINEX 3.04, G+E+C raw phone measurements),
imu.csv (BMI260 rates, body FRD), rgbd/ (TUM layout: rendered grey + 16-bit depth PNGs,
associations, camera.yaml), truth.csv and run.toml (`givnav run DIR/run.toml`).
drive: a 1 h car drive with a tactical IMU and RTK fixes in KF-GINS files (`givnav gins
--kfgins DIR/drive.yaml`)."""
from __future__ import annotations

import sys
from pathlib import Path

from givnav.errors import ConfigError
from givnav.progress import Progress


def configure(p):
    p.add_argument("--scenario", default="open",
                   choices=["open", "obstructed", "field-open", "field-obstructed", "poor-camera", "drive"],
                   help="open / obstructed: basketball-court walks; field-*: football field; poor-camera: the open court "
                        "with a camera as poor as the paper's; drive: KF-GINS car drive")
    p.add_argument("--seed", type=int, default=1, help="random seed (runs with different seeds see different skies)")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--laps", type=float, default=None, help="laps of the ground (default: 3 court / 1 field)")
    p.add_argument("--duration", type=float, default=3600.0, help="drive length [s] (default 3600)")
    p.add_argument("--phone-log", action="store_true",
                   help="GNSS and IMU as one Android GnssLogger log (phone.txt) read through [phone] log")
    p.add_argument("--no-frames", action="store_true", help="skip writing the RGB-D PNGs (fast)")
    p.add_argument("--quiet", action="store_true", help="no progress output")


def run(args) -> int:
    out = Path(args.output)
    if args.scenario == "drive":
        from givnav.gins.kfgins_run import write_dataset
        from givnav.sim.drive import DriveScenario, simulate_drive

        if args.duration <= 10:
            raise ConfigError("--duration: a drive needs more than 10 s")
        y = write_dataset(simulate_drive(DriveScenario(duration_s=args.duration), seed=args.seed), out)
        print(f"wrote a {args.duration:g} s KF-GINS data set: {y} (run it: givnav gins --kfgins {y})", file=sys.stderr)
        return 0
    from givnav.sim import scenario as sc

    s = sc.SCENARIOS[args.scenario]()
    if args.laps is not None:
        s = sc.with_laps(s, args.laps)
    d = sc.build(s, seed=args.seed)
    prog = Progress("writing RGB-D frames", stream=sys.stderr, enabled=not args.quiet)
    toml = sc.write(d, out, frames=not args.no_frames, progress=prog, phone_log=args.phone_log)
    g = d.raw
    n_obs = sum(len(b[1]) for b in g.blocks.values())
    print(f"wrote {s.name} seed {args.seed}: {d.scenario.path.duration_s:.0f} s walk, {g.t_rx.size} GNSS epochs "
          f"({n_obs} pseudoranges, {g.n_nlos} NLOS, {g.n_blocked} blocked), {d.imu.t.size} IMU samples, "
          f"{len(d.camera)} RGB-D frames{' (not written)' if args.no_frames else ''} -> {out}", file=sys.stderr)
    print(f"process it: givnav run {toml}" + (" (VO and fusion are skipped: no frames were written)" if args.no_frames else ""),
          file=sys.stderr)
    return 0
