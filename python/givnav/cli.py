"""`givnav` command line. Each subcommand lives in `givnav.commands.<name>` with
`configure(parser)` and `run(args) -> int`; one that is not built yet says so and exits 2."""
from __future__ import annotations

import argparse
import importlib
import sys

from givnav import __version__
from givnav.errors import GivnavError

#: subcommand -> one-line help; the order is the pipeline's.
COMMANDS = {
    "spp": "single point positioning from RINEX observation + navigation files",
    "gins": "loosely coupled GNSS/IMU adaptive Kalman filter (also runs KF-GINS configs)",
    "vo": "RGB-D visual odometry over a TUM or 7-Scenes sequence",
    "fuse": "fuse integrated navigation with visual odometry (second adaptive filter)",
    "eval": "evaluate trajectories against ground truth (STD/RMSE eq. 14, ATE)",
    "run": "run the whole chain from a TOML configuration",
    "simulate": "simulate a paper-style data set (phone GNSS + IMU + RGB-D + RTK truth)",
    "demo": "simulate the paper's six runs, process them and print Tables 2 and 3",
    "bench": "throughput benchmarks against named peers",
    "batch": "reprocess many data sets or parameter sweeps",
}


def _load(name: str):
    try:
        return importlib.import_module(f"givnav.commands.{name}")
    except ModuleNotFoundError as e:
        if e.name == f"givnav.commands.{name}":
            return None
        raise


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="givnav", description="GNSS/IMU/visual fusion positioning with adaptive Kalman filtering.")
    p.add_argument("--version", action="version", version=f"givnav {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text in COMMANDS.items():
        mod = _load(name)
        sp = sub.add_parser(name, help=help_text + ("" if mod else " [not built yet]"), description=help_text)
        if mod is not None:
            mod.configure(sp)
        else:
            sp.add_argument("rest", nargs=argparse.REMAINDER)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return 0
    mod = _load(args.command)
    if mod is None:
        print(f"givnav {args.command}: not built yet in givnav {__version__}", file=sys.stderr)
        return 2
    try:
        from givnav.commands import prepare_outputs

        prepare_outputs(mod, args)
        return int(mod.run(args) or 0)
    except GivnavError as e:
        print(f"givnav {args.command}: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
