"""Stage results cached by a hash of what made them: the bytes of the input files, the stage's
settings, the upstream stages' hashes and the package version. A sweep over filter keys then
reruns only the stages downstream of the change (a `fading_b` sweep reuses SPP and VO).

A cache folder may be shared (a Dask cluster's scratch space), and unpickling a file runs
whatever code it names. So every file carries an HMAC-SHA256 over its bytes under a per-user key
kept outside the cache (``$GIVNAV_CACHE_KEY`` names its file; default
``~/.config/givnav/cache.key``, created 0600). A file whose tag does not verify is never
unpickled: it counts as a miss, with one warning naming it."""
from __future__ import annotations

import functools
import hashlib
import hmac
import json
import os
import pickle
import warnings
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


@functools.lru_cache(maxsize=1)
def code_digest() -> str:
    """sha256 of the code that makes the stage results: the package's Python files and its
    compiled core. The version alone is not enough: a checkout rebuilt or edited under the same
    version would otherwise be served the results of the code before."""
    from givnav import _core

    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")) + [Path(_core.__file__)]:
        h.update(str(f.relative_to(root) if f.is_relative_to(root) else f.name).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def stage_key(stage: str, **parts) -> str:
    """The hash of a stage's inputs: file digests, settings, upstream keys, and the code."""
    from givnav import __version__

    doc = json.dumps({"stage": stage, "version": __version__, "code": code_digest(),
                      **{k: _plain(v) for k, v in parts.items()}}, sort_keys=True, default=str)
    return hashlib.sha256(doc.encode()).hexdigest()[:24]


TAG_BYTES = 32  # HMAC-SHA256


def user_key_path() -> Path:
    """The file of this user's cache key: ``$GIVNAV_CACHE_KEY`` or ``~/.config/givnav/cache.key``."""
    env = os.environ.get("GIVNAV_CACHE_KEY")
    if env:
        return Path(env)
    base = Path(os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config")
    return base / "givnav" / "cache.key"


def user_key() -> bytes:
    """This user's 32-byte cache key, made (readable by the user alone) the first time."""
    p = user_key_path()
    try:
        k = p.read_bytes()
        if len(k) >= 32:
            return k
    except FileNotFoundError:
        pass
    p.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    k = os.urandom(32)
    tmp = p.with_name(f".{p.name}.{os.getpid()}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(k)
    try:
        os.link(tmp, p)  # first writer wins; a concurrent one reads the winner's key
    except FileExistsError:
        pass
    finally:
        tmp.unlink()
    return p.read_bytes()


class StageCache:
    """Pickled stage results in a folder, one file per key (written whole or not at all), each
    behind an HMAC tag that is checked before the bytes are unpickled."""

    def __init__(self, folder: Path | None, key: bytes | None = None):
        self.folder = Path(folder) if folder else None
        self._key = key
        self.hits: list = []
        self.misses: list = []
        self.rejected: list = []

    def key(self) -> bytes:
        if self._key is None:
            self._key = user_key()
        return self._key

    def _tag(self, payload: bytes) -> bytes:
        return hmac.new(self.key(), payload, hashlib.sha256).digest()

    def get(self, stage: str, key: str):
        if self.folder is None:
            return None
        p = self.folder / f"{stage}-{key}.pkl"
        if not p.exists():
            self.misses.append(stage)
            return None
        try:
            blob = p.read_bytes()
        except OSError:
            self.misses.append(stage)
            return None
        tag, payload = blob[:TAG_BYTES], blob[TAG_BYTES:]
        if len(blob) <= TAG_BYTES or not hmac.compare_digest(tag, self._tag(payload)):
            warnings.warn(f"{p}: cache file not written by this user's givnav (HMAC does not verify); not loaded, stage rerun",
                          stacklevel=2)
            self.rejected.append(str(p))
            self.misses.append(stage)
            return None
        try:
            v = pickle.loads(payload)
        except (pickle.UnpicklingError, EOFError, AttributeError, ImportError, ValueError):
            self.misses.append(stage)
            return None
        self.hits.append(stage)
        return v

    def put(self, stage: str, key: str, value) -> None:
        if self.folder is None:
            return
        self.folder.mkdir(parents=True, exist_ok=True)
        payload = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
        write_bytes(self.folder / f"{stage}-{key}.pkl", self._tag(payload) + payload)
