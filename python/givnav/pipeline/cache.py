"""Stage results cached by a hash of what made them: the bytes of the input files, the stage's
settings, the upstream stages' hashes and the package version. A sweep over filter keys then
reruns only the stages downstream of the change (a `fading_b` sweep reuses SPP and VO)."""
from __future__ import annotations

import hashlib
import json
import pickle
from dataclasses import asdict, is_dataclass
from pathlib import Path

from givnav.io.atomic import write_bytes


def file_digest(path) -> str:
    """sha256 of a file's bytes, or of a folder's files (names, sizes and bytes) in order."""
    p = Path(path)
    h = hashlib.sha256()
    files = [p] if p.is_file() else sorted(x for x in p.rglob("*") if x.is_file())
    for f in files:
        h.update(str(f.relative_to(p) if f != p else f.name).encode())
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def _plain(v):
    if is_dataclass(v):
        return {k: _plain(x) for k, x in asdict(v).items()}
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    return v


def stage_key(stage: str, **parts) -> str:
    """The hash of a stage's inputs: file digests, settings, upstream keys."""
    from givnav import __version__

    doc = json.dumps({"stage": stage, "version": __version__, **{k: _plain(v) for k, v in parts.items()}},
                     sort_keys=True, default=str)
    return hashlib.sha256(doc.encode()).hexdigest()[:24]


class StageCache:
    """Pickled stage results in a folder, one file per key (written whole or not at all)."""

    def __init__(self, folder: Path | None):
        self.folder = Path(folder) if folder else None
        self.hits: list = []
        self.misses: list = []

    def get(self, stage: str, key: str):
        if self.folder is None:
            return None
        p = self.folder / f"{stage}-{key}.pkl"
        if not p.exists():
            self.misses.append(stage)
            return None
        try:
            with open(p, "rb") as f:
                v = pickle.load(f)
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError):
            self.misses.append(stage)
            return None
        self.hits.append(stage)
        return v

    def put(self, stage: str, key: str, value) -> None:
        if self.folder is None:
            return
        self.folder.mkdir(parents=True, exist_ok=True)
        write_bytes(self.folder / f"{stage}-{key}.pkl", pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL))
