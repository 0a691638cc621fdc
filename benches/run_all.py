"""Runs every benchmark suite and prints one JSON line per measurement (see givnav/bench/harness.py).

    python benches/run_all.py [--quick] [suite ...]

Each line holds name, n, seconds, rate, peer, peer_seconds and ratio (peer time / ours,
measured in the same run). Long runs live here, not in tests/.
"""
from __future__ import annotations

import json
import sys

from givnav.bench import harness as bench
from givnav.bench.suites import SUITES


def main(argv) -> int:
    quick = "--quick" in argv
    names = [a for a in argv if not a.startswith("--")] or list(SUITES)
    print(json.dumps({"machine": bench.machine()}), flush=True)
    for name in names:
        for rec in SUITES[name](quick=quick):
            bench.emit(rec)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
