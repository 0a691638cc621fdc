"""One module per `givnav` subcommand: `configure(parser)` and `run(args) -> exit code`.

A command whose ``-o`` names a file declares ``OUTPUT_SUFFIXES``; `prepare_outputs` checks the
suffix and makes the parent folders before any work starts, so a typo costs a one-line error,
not a whole solve."""
from __future__ import annotations

from pathlib import Path

from givnav.errors import ConfigError

#: argparse destinations that name something the command writes
OUTPUT_ARGS = ("output", "keyframes")


def ensure_parent(*paths) -> None:
    """Makes each path's parent folder, or raises a one-line ConfigError."""
    for p in paths:
        parent = Path(p).expanduser().parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ConfigError(f"cannot create the output folder {parent}: {e.strerror or e}") from None


def prepare_outputs(mod, args) -> None:
    """Suffix check (for file outputs) and parent folders of every output argument."""
    suffixes = getattr(mod, "OUTPUT_SUFFIXES", None)
    for name in OUTPUT_ARGS:
        v = getattr(args, name, None)
        if not isinstance(v, str) or not v:
            continue
        p = Path(v)
        if suffixes and name == "output" and p.suffix.lower() not in suffixes:
            raise ConfigError(f"-o {v}: unsupported output extension {p.suffix or '(none)'!r}; expected one of {', '.join(suffixes)}")
        ensure_parent(p)
