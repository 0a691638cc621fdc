"""Whitespace-separated numeric text files, read with errors that name the file and line."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from givnav.errors import format_error


def read_rows(path, n_cols: int, layout: str, comments: str = "#%", exact: bool = False, sep_comma: bool = False) -> np.ndarray:
    """(N, n_cols) float64 of the data lines. ``layout`` names the columns for error messages;
    lines with more columns keep the first ``n_cols`` unless ``exact``."""
    path = Path(path)
    if not sep_comma:
        fast = _read_fast(path, n_cols, comments, exact)
        if fast is not None:
            return fast
    try:
        text = path.read_text()
    except OSError as e:
        raise format_error(path, None, f"cannot read: {e}") from None
    rows = []
    for i, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s[0] in comments:
            continue
        parts = (s.replace(",", " ") if sep_comma else s).split()
        if len(parts) < n_cols or (exact and len(parts) != n_cols):
            raise format_error(path, i, f"expected {n_cols} columns '{layout}', got {len(parts)}")
        try:
            rows.append([float(v) for v in parts[:n_cols]])
        except ValueError:
            raise format_error(path, i, f"non-numeric value in {s!r}") from None
    if not rows:
        raise format_error(path, None, "no data lines in file")
    return np.array(rows)


def _read_fast(path: Path, n_cols: int, comments: str, exact: bool):
    """numpy's C parser for well-formed files (a 672,000-line IMU log in well under a second);
    None when the file needs the line-by-line reader, which then names the bad line."""
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            a = np.loadtxt(path, comments=list(comments), ndmin=2, dtype=float)
    except (ValueError, OSError):
        return None
    if a.size == 0 or a.shape[1] < n_cols or (exact and a.shape[1] != n_cols):
        return None
    return np.ascontiguousarray(a[:, :n_cols])
