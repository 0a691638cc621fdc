"""Benchmark harness: every measurement is one JSON line with the same keys, and every one is
timed beside a named peer in the same run, so numbers are ratios, not lone absolute times.

Keys: name, n (work items), seconds (ours, best of `repeat`), rate (n / seconds), peer,
peer_seconds, ratio (peer_seconds / seconds; > 1 means givnav is faster), plus free-form extras.
"""
from __future__ import annotations

import json
from pathlib import Path
import os
import platform
import sys
import time
from typing import Callable, Optional


def best_time(fn: Callable[[], object], repeat: int = 3) -> float:
    """Best wall time of ``repeat`` calls [s] (the least disturbed run)."""
    best = float("inf")
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def machine() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "platform": sys.platform}


def measure(
    name: str,
    n: int,
    ours: Callable[[], object],
    peer: Optional[str] = None,
    peer_fn: Optional[Callable[[], object]] = None,
    repeat: int = 3,
    peer_repeat: Optional[int] = None,
    peer_n: Optional[int] = None,
    **extra,
) -> dict:
    """Times ``ours`` and, in the same run, ``peer_fn``; returns the JSON-ready record.

    ``peer_n`` lets a slow peer run on fewer items; its time is scaled to ``n`` for the ratio.
    """
    if peer_fn is not None and (peer_repeat or repeat) == repeat:
        # alternate the two so a slow spell of the machine hits both alike
        s = ps = float("inf")
        for _ in range(max(1, repeat)):
            s = min(s, best_time(ours, 1))
            ps = min(ps, best_time(peer_fn, 1))
    else:
        s = best_time(ours, repeat)
        ps = best_time(peer_fn, peer_repeat or repeat) if peer_fn is not None else None
    rec = {"name": name, "n": int(n), "seconds": s, "rate": n / s if s > 0 else float("inf"),
           "peer": peer, "peer_seconds": None, "ratio": None}
    if peer_fn is not None:
        if peer_n:
            ps *= n / peer_n
        rec["peer_seconds"] = ps
        rec["ratio"] = ps / s if s > 0 else None
    rec.update(extra)
    return rec


_DATA_ROOT: list = [None]


def resolve_data_root(explicit=None) -> Path | None:
    """The real-data folder (``shared/data``): ``explicit`` (a ``shared`` or ``shared/data``
    folder) when given, else ``../shared`` beside the current directory, else
    ``$GIVNAV_SHARED``; None when none of them exists."""
    import os

    cands = [Path(explicit)] if explicit else [Path.cwd().parent / "shared", Path.cwd() / "shared"]
    if not explicit and os.environ.get("GIVNAV_SHARED"):
        cands.append(Path(os.environ["GIVNAV_SHARED"]))
    for c in cands:
        for d in (c / "data", c):
            if (d / "gnss").is_dir() or (d / "gins").is_dir() or (d / "vo").is_dir():
                return d.resolve()
    return None


def set_data_root(path) -> None:
    """Where the suites read the real data sets from (``givnav bench --data``)."""
    _DATA_ROOT[0] = Path(path) if path is not None else None


def data_path(*parts) -> Path | None:
    """A path under the real-data folder, or None when there is no such folder."""
    root = _DATA_ROOT[0] if _DATA_ROOT[0] is not None else resolve_data_root()
    return None if root is None else root.joinpath(*parts)


def data_missing(name: str, path) -> dict:
    """The record of a row whose data set is absent (the row stays, saying why)."""
    where = path if path is not None else "no shared/data folder (../shared beside the current directory or $GIVNAV_SHARED)"
    return {"name": name, "n": 0, "seconds": None, "rate": None, "peer": f"skipped: data not found: {where}; give --data DIR",
            "peer_seconds": None, "ratio": None}


def peer_missing(name: str, package: str) -> dict:
    """The record of a comparison whose peer is not installed (the row stays, saying why)."""
    return {"name": name, "n": 0, "seconds": None, "rate": None, "peer": f"peer not installed: pip install 'givnav[bench]' ({package})",
            "peer_seconds": None, "ratio": None}


def emit(rec: dict, stream=None) -> None:
    print(json.dumps(rec), file=stream or sys.stdout, flush=True)


def format_table(recs: list) -> str:
    lines = [f"{'benchmark':38s} {'n':>9s} {'ours [s]':>10s} {'rate [/s]':>12s} {'peer':>22s} {'peer [s]':>10s} {'ratio':>8s}"]
    for r in recs:
        if r.get("seconds") is None:
            lines.append(f"{r['name']:38s} {r.get('peer')}")
            continue
        ps = "-" if r.get("peer_seconds") is None else f"{r['peer_seconds']:.4f}"
        ratio = "-" if r.get("ratio") is None else f"{r['ratio']:.1f}x"
        lines.append(
            f"{r['name']:38s} {r['n']:9d} {r['seconds']:10.4f} {r['rate']:12.0f} {str(r.get('peer') or '-'):>22s} {ps:>10s} {ratio:>8s}"
        )
    return "\n".join(lines)
