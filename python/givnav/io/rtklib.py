"""RTKLIB solution files (``.pos``, rnx2rtkp / rtkpost output).

Reads latitude/longitude/height in degrees or ECEF x/y/z, times as ``yyyy/mm/dd hh:mm:ss.s``
(GPST, or UTC when the header says so) or ``week tow``; the quality flag Q and satellite count
go to ``extra``; sdn/sde/sdu (and sdne, sdeu, sdun) to an ENU covariance; vn/ve/vu, when
present, to an ENU velocity. Damaged solution lines (unreadable time, short, non-numeric or
non-finite, time not increasing) are skipped with one warning naming the first file:line.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from givnav.errors import Damaged, FormatError, format_error, read_lines
from givnav.io.textrows import increasing
from givnav.timeutil import gps_from_calendar, gps_from_utc, gps_from_week_tow
from givnav.trajectory import Frame, Trajectory


def _time(parts, utc: bool, path, line):
    try:
        if "/" in parts[0]:
            y, mo, d = (int(v) for v in parts[0].split("/"))
            hh, mm, ss = parts[1].split(":")
            if utc:
                import datetime as dt

                base = dt.datetime(y, mo, d, int(hh), int(mm))
                return gps_from_utc(base) + float(ss), 2
            return gps_from_calendar(y, mo, d, int(hh), int(mm), float(ss)), 2
        return float(gps_from_week_tow(int(parts[0]), float(parts[1]))), 2
    except (ValueError, IndexError, OverflowError):
        raise format_error(path, line, f"cannot read the time {' '.join(parts[:2])!r}") from None


def read_pos(path) -> Trajectory:
    path = Path(path)
    lines = read_lines(path)
    utc = False
    cols = None
    rows, lines_of = [], []
    dmg = Damaged(path)
    for i, line in enumerate(lines, 1):
        s = line.strip().lstrip("\ufeff")
        if not s:
            continue
        if s.startswith("%"):
            if "UTC" in s and ("GPST" not in s):
                utc = True
            if re.search(r"latitude|x-ecef", s):
                cols = s.lstrip("%").split()
            continue
        parts = s.split()
        if cols is None:
            raise format_error(path, i, "no RTKLIB column header (% GPST latitude(deg) ... or x-ecef(m)) before the data")
        try:
            t, k = _time(parts, utc, path, i)
        except FormatError as e:
            dmg.skip(i, str(e).split(": ", 1)[-1])
            continue
        try:
            vals = [float(v) for v in parts[k:]]
        except ValueError:
            dmg.skip(i, f"non-numeric value in {s[:60]!r}")
            continue
        if len(vals) < 5:
            dmg.skip(i, f"expected position, Q and ns after the time, got {len(vals)} values")
            continue
        if not (np.isfinite(t) and np.all(np.isfinite(vals))):
            dmg.skip(i, f"non-finite value in {s[:60]!r}")
            continue
        rows.append([t] + vals)
        lines_of.append(i)
    dmg.report()
    if not rows:
        raise format_error(path, None, "no solutions in file")
    width = min(len(r) for r in rows)
    a = np.array([r[:width] for r in rows])
    names = cols[1:] if cols[0] in ("GPST", "UTC") else cols
    names = ["t"] + names[-(width - 1):] if len(names) >= width - 1 else ["t"] + names
    idx = {n.split("(")[0].lower(): j for j, n in enumerate(names)}
    ecef = "x-ecef" in idx
    if ecef:
        pos, frame = a[:, 1:4], Frame.ecef()
    else:
        pos, frame = np.column_stack([np.radians(a[:, 1]), np.radians(a[:, 2]), a[:, 3]]), Frame.llh()
    cov = None
    if not ecef and all(k in idx for k in ("sdn", "sde", "sdu")):
        sn, se, su = a[:, idx["sdn"]], a[:, idx["sde"]], a[:, idx["sdu"]]
        cov = np.zeros((len(a), 3, 3))
        cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2] = se**2, sn**2, su**2
        if all(k in idx for k in ("sdne", "sdeu", "sdun")):
            # RTKLIB stores signed square roots of the covariances
            f = lambda x: np.sign(x) * x * x
            cne, ceu, cun = f(a[:, idx["sdne"]]), f(a[:, idx["sdeu"]]), f(a[:, idx["sdun"]])
            cov[:, 0, 1] = cov[:, 1, 0] = cne
            cov[:, 0, 2] = cov[:, 2, 0] = ceu
            cov[:, 1, 2] = cov[:, 2, 1] = cun
    vel = None
    if all(k in idx for k in ("vn", "ve", "vu")):
        vel = np.column_stack([a[:, idx["ve"]], a[:, idx["vn"]], a[:, idx["vu"]]])
    extra = {}
    if all(k in idx for k in ("sdvn", "sdve", "sdvu")):
        extra["vel_std_n"], extra["vel_std_e"], extra["vel_std_u"] = a[:, idx["sdvn"]], a[:, idx["sdve"]], a[:, idx["sdvu"]]
    if "q" in idx:
        extra["q"] = a[:, idx["q"]]
    if "ns" in idx:
        extra["ns"] = a[:, idx["ns"]]
    _, kept = increasing(path, a[:, :1], np.array(lines_of))
    keep = np.isin(np.array(lines_of), kept)
    tr = Trajectory(a[:, 0], pos, frame, vel=vel, cov=cov, extra=extra, name=path.stem)
    return tr.select(keep)
