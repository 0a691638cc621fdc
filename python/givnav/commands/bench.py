"""`givnav bench [--json] [--only NAME]`: the throughput table, each figure a same-run ratio."""
from __future__ import annotations

import json

from givnav.bench import harness
from givnav.bench.suites import SUITES


def configure(p):
    p.add_argument("--json", action="store_true", help="print one JSON line per measurement")
    p.add_argument("--only", action="append", default=[], help=f"run only these suites: {', '.join(SUITES)}")
    p.add_argument("--quick", action="store_true", help="smaller inputs (seconds, not minutes)")


def run(args) -> int:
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
        print(f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}")
        print(harness.format_table(recs))
    return 0
