"""The givnav exception family.

The classes are created in the Rust core so that an error raised there arrives in Python as the
same class a pure-Python reader raises. Catch :class:`GivnavError` to catch them all.
"""
from __future__ import annotations

from givnav._core import ConfigError, DataError, FormatError, GivnavError, NumericalError

__all__ = ["GivnavError", "FormatError", "ConfigError", "DataError", "NumericalError", "DataWarning", "format_error",
           "Damaged"]


class DataWarning(UserWarning):
    """Input that was kept in part: damaged records skipped, values repaired (file:line named)."""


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


def read_strict_text(path) -> str:
    """The UTF-8 text of a configuration file (a BOM dropped), or a :class:`FormatError` that
    names the line of the first byte that is not text."""
    raw = read_bytes(path)
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise format_error(path, raw[: e.start].count(b"\n") + 1, f"not UTF-8 text (byte {raw[e.start]:#04x})") from None


def format_error(path, line: int | None, what: str) -> FormatError:
    """A :class:`FormatError` naming the file and (1-based) line, for readers to raise."""
    where = f"{path}" if line is None else f"{path}:{line}"
    return FormatError(f"{where}: {what}")


class Damaged:
    """Collects the damaged records of one file as a reader skips them, and says so once:
    ``file:line: why; skipped N damaged line(s) in all, kept the rest`` (the first one named). Readers call `skip` per bad
    record and `report` at the end (also when raising: what was skipped is named)."""

    def __init__(self, path, what: str = "line"):
        self.path = path
        self.what = what
        self.items: list = []

    def skip(self, line: int | None, why: str):
        self.items.append((line, why))

    def __len__(self) -> int:
        return len(self.items)

    def message(self) -> str:
        line, why = self.items[0]
        where = f"{self.path}:{line}" if line is not None and self.what == "line" else (
            f"{self.path} ({self.what} {line})" if line is not None else f"{self.path}")
        return f"{where}: {why}; skipped {len(self)} damaged {self.what}(s) in all, kept the rest"

    def report(self, notes: list | None = None):
        """Warns (and appends to `notes`) when anything was skipped."""
        if not self.items:
            return
        import warnings

        msg = self.message()
        if notes is not None:
            notes.append(msg)
        warnings.warn(msg, DataWarning, stacklevel=3)
