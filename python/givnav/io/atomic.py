"""Files written whole or not at all: the data goes to a temporary file beside the target and
is renamed over it at the end, so a killed process never leaves a half-written result."""
from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_open(path, mode: str = "wb"):
    """``with atomic_open(p) as f: f.write(...)`` -- `p` appears only once the block ends
    without an exception."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as f:
            yield f
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def write_bytes(path, data: bytes):
    with atomic_open(path, "wb") as f:
        f.write(data)


def write_text(path, text: str):
    write_bytes(path, text.encode())
