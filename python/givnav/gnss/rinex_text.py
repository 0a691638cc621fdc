"""Opening RINEX files (plain, gzip, Hatanaka) and parsing their fixed-width numbers."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from givnav.errors import format_error, read_bytes


def read_rinex_bytes(path) -> bytes:
    """The plain RINEX text of ``path``: gzip/Z/bz2/zip and Hatanaka (.crx, .##d) undone."""
    path = Path(path)
    raw = read_bytes(path)
    packed = raw[:2] in (b"\x1f\x8b", b"\x1f\x9d") or raw[:3] == b"BZh" or raw[:4] == b"PK\x03\x04"
    if packed or b"CRINEX" in raw[:200] or b"COMPACT RINEX" in raw[:200]:
        import hatanaka

        try:
            raw = hatanaka.decompress(raw)
        except Exception as e:  # the package raises plain exceptions on corrupt input
            raise format_error(path, None, f"cannot decompress: {e}") from None
    return raw


def split_header(path, text: bytes):
    """(header lines, body lines) split at END OF HEADER, with a clear error when absent."""
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line[60:73] == b"END OF HEADER":
            return lines[: i + 1], lines[i + 1 :], i + 1
    raise format_error(path, None, "no 'END OF HEADER' line: not a RINEX file or truncated header")


def fixed_floats(lines: list, starts: list, width: int, dexp: bool = False) -> np.ndarray:
    """(len(lines), len(starts)) float array from fixed-width fields; blank fields are NaN.

    Vectorised: the lines become one byte matrix and each field column is converted at once.
    """
    n = len(lines)
    if n == 0:
        return np.empty((0, len(starts)))
    span = max(starts) + width
    buf = b"".join(l[:span].ljust(span) for l in lines)
    mat = np.frombuffer(buf, dtype=np.uint8).reshape(n, span)
    out = np.empty((n, len(starts)))
    for k, s in enumerate(starts):
        block = mat[:, s : s + width].copy()
        if dexp:
            block = np.where((block == ord("D")) | (block == ord("d")), ord("E"), block).astype(np.uint8)
        blank = np.all(block == 32, axis=1)
        if blank.all():
            out[:, k] = np.nan
            continue
        block[blank] = np.frombuffer(b"nan".rjust(width), dtype=np.uint8)
        strs = block.view(f"S{width}").reshape(n)
        try:
            out[:, k] = strs.astype(float)
        except ValueError:
            for i, s_ in enumerate(strs):
                try:
                    np.array([s_]).astype(float)  # the same parser as the block's
                except ValueError:
                    raise BadField(i, k, s, s_.decode(errors="replace")) from None
            raise BadField(0, k, s, "unparsable field") from None
    return out


class BadField(ValueError):
    """A field that is not a number: row index into the lines given, column, text."""

    def __init__(self, row: int, col: int, start: int, text: str):
        super().__init__(f"not a number: {text.strip()!r}")
        self.row, self.col, self.start, self.text = row, col, start, text


def floats_of_good_rows(lines: list, starts: list, width: int, dexp: bool = False, on_bad=None) -> tuple:
    """`fixed_floats` over the rows that parse: a row with a field that is not a number is
    left out and reported through ``on_bad(row, BadField)``. Returns (values of the kept rows,
    boolean mask of the rows kept)."""
    keep = np.ones(len(lines), bool)
    while True:
        idx = np.flatnonzero(keep)
        try:
            return fixed_floats([lines[i] for i in idx], starts, width, dexp), keep
        except BadField as bf:
            row = int(idx[bf.row])
            keep[row] = False
            if on_bad is not None:
                on_bad(row, bf)
