"""Time conversions. Every array in givnav holds float64 seconds of GPS time (since
1980-01-06 00:00:00 GPST); readers convert at the edge with these helpers."""
from __future__ import annotations

import datetime as _dt

import numpy as np

GPS_EPOCH = _dt.datetime(1980, 1, 6)
SECONDS_PER_WEEK = 604800.0
#: Unix time of the GPS epoch.
GPS_EPOCH_UNIX = 315964800.0

# (UTC date from which it applies, GPS - UTC in seconds)
_LEAP_TABLE = [
    (_dt.datetime(1981, 7, 1), 1), (_dt.datetime(1982, 7, 1), 2), (_dt.datetime(1983, 7, 1), 3),
    (_dt.datetime(1985, 7, 1), 4), (_dt.datetime(1988, 1, 1), 5), (_dt.datetime(1990, 1, 1), 6),
    (_dt.datetime(1991, 1, 1), 7), (_dt.datetime(1992, 7, 1), 8), (_dt.datetime(1993, 7, 1), 9),
    (_dt.datetime(1994, 7, 1), 10), (_dt.datetime(1996, 1, 1), 11), (_dt.datetime(1997, 7, 1), 12),
    (_dt.datetime(1999, 1, 1), 13), (_dt.datetime(2006, 1, 1), 14), (_dt.datetime(2009, 1, 1), 15),
    (_dt.datetime(2012, 7, 1), 16), (_dt.datetime(2015, 7, 1), 17), (_dt.datetime(2017, 1, 1), 18),
]


def leap_seconds(utc: _dt.datetime) -> int:
    """GPS - UTC [s] in force at the UTC instant ``utc``."""
    n = 0
    for start, value in _LEAP_TABLE:
        if utc >= start:
            n = value
    return n


def gps_from_week_tow(week, tow):
    """GPS seconds from GPS week number (full, not modulo 1024) and time of week [s]."""
    return np.asarray(week, dtype=float) * SECONDS_PER_WEEK + np.asarray(tow, dtype=float)


def week_tow_from_gps(t_gps):
    """(week, time of week [s]) of GPS seconds."""
    t = np.asarray(t_gps, dtype=float)
    week = np.floor(t / SECONDS_PER_WEEK)
    return week.astype(int), t - week * SECONDS_PER_WEEK


def gps_from_datetime(d: _dt.datetime) -> float:
    """GPS seconds of a calendar instant that is already in the GPS time scale (RINEX epochs)."""
    return (d - GPS_EPOCH).total_seconds()


def gps_from_calendar(year: int, month: int, day: int, hour: int, minute: int, second: float) -> float:
    """GPS seconds of a GPST calendar date; whole seconds exact, fraction kept in float64."""
    whole = int(np.floor(second))
    d = _dt.datetime(year, month, day, hour, minute, whole)
    return (d - GPS_EPOCH).total_seconds() + (second - whole)


def gps_from_utc(d: _dt.datetime) -> float:
    """GPS seconds of a UTC instant (adds the leap seconds in force)."""
    return (d - GPS_EPOCH).total_seconds() + leap_seconds(d)


def datetime_from_gps(t_gps: float) -> _dt.datetime:
    """Calendar date in the GPS time scale of GPS seconds."""
    return GPS_EPOCH + _dt.timedelta(seconds=float(t_gps))


def gps_from_unix(t_unix, leap: int | None = None):
    """GPS seconds of Unix (UTC) seconds. ``leap`` defaults to the value in force then."""
    t = np.asarray(t_unix, dtype=float)
    if leap is None:
        first = _dt.datetime.utcfromtimestamp(float(np.min(t))) if t.size else _dt.datetime(2017, 1, 1)
        leap = leap_seconds(first)
    return t - GPS_EPOCH_UNIX + leap


def unix_from_gps(t_gps, leap: int | None = None):
    """Unix (UTC) seconds of GPS seconds."""
    t = np.asarray(t_gps, dtype=float)
    if leap is None:
        leap = leap_seconds(datetime_from_gps(float(np.min(t))) if t.size else _dt.datetime(2017, 1, 1))
    return t + GPS_EPOCH_UNIX - leap


def associate(t_a: np.ndarray, t_b: np.ndarray, max_dt: float = 0.02) -> tuple:
    """TUM's ``associate.py`` rule: every pair (a, b) with |t_a - t_b| < ``max_dt`` [s] is a
    candidate; candidates are taken greedily from the smallest difference up (ties by t_a, then
    t_b, as its tuple sort), each a and each b once. A frame whose nearest partner is taken still
    pairs with its next nearest. Returns index arrays (ia, ib), sorted by ia."""
    t_a, t_b = np.asarray(t_a, float), np.asarray(t_b, float)
    if len(t_a) == 0 or len(t_b) == 0:
        return np.zeros(0, int), np.zeros(0, int)
    lo = np.searchsorted(t_b, t_a - max_dt, "left")
    hi = np.searchsorted(t_b, t_a + max_dt, "right")
    counts = hi - lo
    ca = np.repeat(np.arange(len(t_a)), counts)
    cb = np.repeat(lo, counts) + (np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts))
    d = np.abs(t_a[ca] - t_b[cb])
    ok = d < max_dt
    ca, cb, d = ca[ok], cb[ok], d[ok]
    order = np.lexsort((t_b[cb], t_a[ca], d))
    used_a, used_b = np.zeros(len(t_a), bool), np.zeros(len(t_b), bool)
    ia, ib = [], []
    for k in order:  # candidates, not samples: a few per frame
        i, j = ca[k], cb[k]
        if not used_a[i] and not used_b[j]:
            used_a[i] = used_b[j] = True
            ia.append(i)
            ib.append(j)
    ia, ib = np.array(ia, int), np.array(ib, int)
    s = np.argsort(ia)
    return ia[s], ib[s]
