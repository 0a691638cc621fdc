"""Progress reporting for long work: a callable taking (done, total, note). The default writes
one updating line to stderr when it is a terminal and a line per 10% otherwise (logs stay short)."""
from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, label: str, stream=None, enabled: bool = True):
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.t0 = time.perf_counter()
        self.last_decile = -1
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def __call__(self, done: int, total: int, note: str = "") -> None:
        if not self.enabled or total <= 0:
            return
        frac = done / total
        el = time.perf_counter() - self.t0
        msg = f"{self.label}: {done}/{total} ({100 * frac:.0f}%) {el:.1f} s {note}".rstrip()
        if self.tty:
            self.stream.write("\r" + msg + ("\n" if done >= total else ""))
            self.stream.flush()
        else:
            dec = int(frac * 10)
            if dec != self.last_decile or done >= total or note.startswith("stage"):
                self.last_decile = dec
                print(msg, file=self.stream, flush=True)


def silent(done: int, total: int, note: str = "") -> None:
    return None
