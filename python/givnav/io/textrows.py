"""Numeric text files (whitespace or comma separated), read with the file's own line numbers:
a damaged line is skipped and named once (`givnav.errors.Damaged`), a file with no usable
line raises a `FormatError` naming it."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from givnav.errors import Damaged, format_error, read_lines


def read_rows(path, n_cols: int, layout: str, comments: str = "#%", exact: bool = False, sep_comma: bool = False,
              notes: list | None = None, with_lines: bool = False, finite_cols: int | None = None):
    """(N, n_cols) float64 of the data lines (and, with ``with_lines``, their 1-based line
    numbers). ``layout`` names the columns for messages; lines with more columns keep the
    first ``n_cols`` unless ``exact``. Lines that are short, non-numeric or not finite (in the
    first ``finite_cols`` columns; default all) are skipped with one warning."""
    path = Path(path)
    nf = n_cols if finite_cols is None else finite_cols
    if not sep_comma and nf == n_cols:
        fast = _read_fast(path, n_cols, comments, exact)
        if fast is not None:
            a, lines = fast
            return (a, lines) if with_lines else a
    dmg = Damaged(path)
    rows, lines = [], []
    for i, line in enumerate(read_lines(path), 1):
        s = line.strip().lstrip("\ufeff")
        if not s or s[0] in comments:
            continue
        parts = (s.replace(",", " ") if sep_comma else s).split()
        if len(parts) < n_cols or (exact and len(parts) != n_cols):
            dmg.skip(i, f"expected {n_cols} columns '{layout}', got {len(parts)}")
            continue
        try:
            v = [float(x) for x in parts[:n_cols]]
        except ValueError:
            dmg.skip(i, f"non-numeric value in {s[:60]!r}")
            continue
        if not all(np.isfinite(v[:nf])):
            dmg.skip(i, f"non-finite value in {s[:60]!r}")
            continue
        rows.append(v)
        lines.append(i)
    dmg.report(notes)
    if not rows:
        raise format_error(path, None, f"no usable data lines ('{layout}')")
    a, ln = np.array(rows), np.array(lines)
    return (a, ln) if with_lines else a


def _read_fast(path: Path, n_cols: int, comments: str, exact: bool):
    """numpy's C parser for well-formed files (a 672,000-line IMU log in well under a second),
    with the data lines' numbers; None when the file needs the line-by-line reader, which
    then names the bad lines."""
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            a = np.loadtxt(path, comments=list(comments), ndmin=2, dtype=float)
    except (ValueError, OSError):
        return None
    if a.size == 0 or a.shape[1] < n_cols or (exact and a.shape[1] != n_cols) or not np.isfinite(a[:, :n_cols]).all():
        return None
    # line numbers only when somebody needs them (see `increasing`): counting costs a read
    return np.ascontiguousarray(a[:, :n_cols]), None


def data_line_numbers(path, comments: str = "#%") -> np.ndarray:
    """The 1-based numbers of a text file's data lines (not blank, not comments)."""
    return np.array([i for i, line in enumerate(read_lines(path), 1) if line.strip() and line.strip()[0] not in comments])


def increasing(path, a: np.ndarray, lines: np.ndarray, col: int = 0, notes: list | None = None, what: str = "time"):
    """The rows whose column `col` increases strictly, with their line numbers (`lines` None:
    counted here if needed). Where the times do not increase, the longest strictly increasing
    run of rows is kept -- one garbled time far ahead costs that row, not every row after it
    -- and the rows left out are skipped and named."""
    t = a[:, col]
    bad = np.flatnonzero(np.diff(t) <= 0)
    if not bad.size:
        return a, lines
    if lines is None:
        lines = data_line_numbers(path)
        if len(lines) != len(a):
            lines = np.arange(1, len(a) + 1)
    keep = np.zeros(len(a), bool)
    keep[_longest_increasing(t)] = True
    dmg = Damaged(path)
    for k in np.flatnonzero(~keep):
        dmg.skip(int(lines[k]), f"{what} {t[k]!r} out of order")
    dmg.report(notes)
    return a[keep], lines[keep]


def _longest_increasing(t: np.ndarray) -> np.ndarray:
    """Indices of a longest strictly increasing subsequence of `t` (patience sorting)."""
    import bisect

    tails, tails_idx = [], []
    prev = np.full(t.size, -1)
    for i, v in enumerate(t.tolist()):
        j = bisect.bisect_left(tails, v)
        if j == len(tails):
            tails.append(v)
            tails_idx.append(i)
        else:
            tails[j] = v
            tails_idx[j] = i
        prev[i] = tails_idx[j - 1] if j > 0 else -1
    out = []
    k = tails_idx[-1] if tails_idx else -1
    while k >= 0:
        out.append(k)
        k = prev[k]
    return np.array(out[::-1], dtype=int)


def iter_row_chunks(path, n_cols: int, layout: str, chunk_lines: int = 100_000, comments: str = "#%",
                    notes: list | None = None):
    """The data rows of a whitespace-separated numeric file in chunks, (rows (K, n_cols), their
    1-based line numbers (K,)) for up to `chunk_lines` lines at a time, so that a log of any
    length is read in bounded memory. Damaged lines are skipped as in `read_rows` (one
    warning at the end)."""
    import itertools
    import warnings

    path = Path(path)
    dmg = Damaged(path)
    line0 = 1
    try:
        f = open(path, "r", errors="replace")
    except OSError as e:
        raise format_error(path, None, f"cannot read: {e}") from None
    any_rows = False
    with f:
        while True:
            lines = list(itertools.islice(f, chunk_lines))
            if not lines:
                break
            a = None
            nums = None
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    a = np.loadtxt(lines, comments=list(comments), ndmin=2, dtype=float)
                if a.size and (a.shape[1] < n_cols or not np.isfinite(a[:, :n_cols]).all()):
                    a = None
                elif len(a) == len(lines):
                    nums = line0 + np.arange(len(lines))
                else:
                    nums = line0 + np.array([k for k, line in enumerate(lines) if line.strip() and line.strip()[0] not in comments])
            except ValueError:
                a = None
            if a is None:
                rows, kept = [], []
                for k, line in enumerate(lines):
                    s = line.strip().lstrip("\ufeff")
                    if not s or s[0] in comments:
                        continue
                    parts = s.split()
                    try:
                        v = [float(x) for x in parts[:n_cols]] if len(parts) >= n_cols else None
                    except ValueError:
                        v = None
                    if v is None or not all(np.isfinite(v)):
                        dmg.skip(line0 + k, f"expected {n_cols} finite numbers '{layout}', got {s[:60]!r}")
                        continue
                    rows.append(v)
                    kept.append(line0 + k)
                a = np.array(rows).reshape(-1, n_cols) if rows else np.empty((0, n_cols))
                nums = np.array(kept, dtype=int)
            line0 += len(lines)
            if a.size:
                any_rows = True
                yield np.ascontiguousarray(a[:, :n_cols]), nums
    dmg.report(notes)
    if not any_rows:
        raise format_error(path, None, f"no usable data lines ('{layout}')")
