"""The givnav exception family.

The classes are created in the Rust core so that an error raised there arrives in Python as the
same class a pure-Python reader raises. Catch :class:`GivnavError` to catch them all.
"""
from __future__ import annotations

from givnav._core import ConfigError, DataError, FormatError, GivnavError, NumericalError

__all__ = ["GivnavError", "FormatError", "ConfigError", "DataError", "NumericalError", "format_error"]


def read_bytes(path) -> bytes:
    """The bytes of a file, or a :class:`FormatError` naming it (readers' shared first step)."""
    from pathlib import Path

    try:
        return Path(path).read_bytes()
    except OSError as e:
        raise format_error(path, None, f"cannot read: {e}") from None


def read_lines(path) -> list:
    """The text lines of a file (undecodable bytes replaced), or a :class:`FormatError`."""
    return read_bytes(path).decode(errors="replace").splitlines()


def format_error(path, line: int | None, what: str) -> FormatError:
    """A :class:`FormatError` naming the file and (1-based) line, for readers to raise."""
    where = f"{path}" if line is None else f"{path}:{line}"
    return FormatError(f"{where}: {what}")
