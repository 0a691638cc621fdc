"""Whitespace-separated numeric text files, read with errors that name the file and line."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from givnav.errors import format_error


def read_rows(path, n_cols: int, layout: str, comments: str = "#%", exact: bool = False, sep_comma: bool = False) -> np.ndarray:
    """(N, n_cols) float64 of the data lines. ``layout`` names the columns for error messages;
    lines with more columns keep the first ``n_cols`` unless ``exact``."""
    path = Path(path)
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
