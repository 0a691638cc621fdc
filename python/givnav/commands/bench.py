"""`givnav bench [--json] [--only NAME]`: the throughput table, each figure a same-run ratio."""
from __future__ import annotations

import json

from givnav.bench import harness
from givnav.bench.suites import SUITES


def configure(p):
    p.add_argument("--json", action="store_true", help="print one JSON line per measurement")
    p.add_argument("--only", action="append", default=[], help=f"run only these suites: {', '.join(SUITES)}")
    p.add_argument("--quick", action="store_true", help="smaller inputs (seconds, not minutes)")
    p.add_argument("--data", metavar="DIR", help="the real data sets (a shared/ or shared/data folder; default ../shared beside "
                                               "the current directory, then $GIVNAV_SHARED); rows without their data say so")


def run(args) -> int:
    from givnav.errors import ConfigError

    root = harness.resolve_data_root(args.data)
    if args.data and root is None:
        raise ConfigError(f"--data {args.data}: no gnss/, gins/ or vo/ folder there (nor under data/)")
    harness.set_data_root(root)
    recs = []
    names = args.only or list(SUITES)
    if args.json:
        print(json.dumps({"machine": harness.machine()}))
    for name in names:
        if name not in SUITES:
            print(f"unknown suite {name!r}; choose from {', '.join(SUITES)}")
            return 2
        for rec in SUITES[name](quick=args.quick):
            recs.append(rec)
            if args.json:
                harness.emit(rec)
    if not args.json:
        m = harness.machine()
        print(f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}; data: {root or 'not found (rows say so)'}")
        print(harness.format_table(recs))
    return 0
