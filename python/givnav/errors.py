"""The givnav exception family.

The classes are created in the Rust core so that an error raised there arrives in Python as the
same class a pure-Python reader raises. Catch :class:`GivnavError` to catch them all.
"""
from __future__ import annotations

from givnav._core import ConfigError, DataError, FormatError, GivnavError, NumericalError

__all__ = ["GivnavError", "FormatError", "ConfigError", "DataError", "NumericalError", "format_error"]


def format_error(path, line: int | None, what: str) -> FormatError:
    """A :class:`FormatError` naming the file and (1-based) line, for readers to raise."""
    where = f"{path}" if line is None else f"{path}:{line}"
    return FormatError(f"{where}: {what}")
