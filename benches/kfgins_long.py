"""A long KF-GINS-format log through `givnav gins --kfgins`, every epoch written: peak memory
and whole-process throughput against the same command on a log a sixth as long (memory must
not grow with the log; issue 14 targets: 6 h at 200 Hz, peak RSS <= 250 MiB, >= 300 k
epochs/s including text I/O).

    python benches/kfgins_long.py [HOURS [GINS OPTION ...]]   (default 6 h; the data are
    simulated first; options go to `givnav gins`, e.g. --cov-interval 0)

Prints one JSON line per run: hours, epochs, seconds, epochs/s, peak RSS MiB (the command's
own, measured inside it: a parent's pages must not count)."""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SIMULATE = """
import sys
from givnav.gins.kfgins_run import write_dataset
from givnav.sim.drive import DriveScenario, simulate_drive
print(write_dataset(simulate_drive(DriveScenario(duration_s=float(sys.argv[1]) * 3600.0), seed=1), sys.argv[2]))
"""

RUN = """
import resource, sys
from givnav.cli import main
rc = main(["gins", "--kfgins", sys.argv[1], "-o", sys.argv[2], *sys.argv[3:]])
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
sys.exit(rc)
"""


def main(argv) -> int:
    hours = float(argv[0]) if argv else 6.0
    extra = list(argv[1:])
    for h in (hours / 6.0, hours):
        with tempfile.TemporaryDirectory() as tmp:
            y = subprocess.run([sys.executable, "-c", SIMULATE, str(h), tmp], capture_output=True, text=True, check=True).stdout.strip()
            out = Path(tmp) / "out.nav"
            t0 = time.perf_counter()
            p = subprocess.run([sys.executable, "-c", RUN, y, str(out), *extra], capture_output=True, text=True)
            wall = time.perf_counter() - t0
            if p.returncode != 0:
                raise SystemExit(p.stderr)
            epochs = sum(1 for _ in open(out))
            print(json.dumps({"hours": h, "options": " ".join(extra), "epochs": epochs, "seconds": round(wall, 2),
                              "epochs_per_s": round(epochs / wall),
                              "peak_rss_mib": round(float(p.stdout.split()[-1]), 1)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
