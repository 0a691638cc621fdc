"""RINEX 3.04 writers for observation and broadcast navigation files (what the simulator
produces, and what `gnss.rinex_obs` / `gnss.rinex_nav` -- or RTKLIB -- read back)."""
from __future__ import annotations

import datetime as _dt
from pathlib import Path

import numpy as np

from givnav.gnss.rinex_nav import BDT_MINUS_GPST, KEPLER_FIELDS
from givnav.timeutil import GPS_EPOCH


def _cal(t_gps: float):
    """(y, mo, d, h, mi, seconds float) of GPS seconds (GPS time scale, no leap seconds)."""
    whole = np.floor(t_gps)
    d = GPS_EPOCH + _dt.timedelta(seconds=float(whole))
    return d.year, d.month, d.day, d.hour, d.minute, d.second + (t_gps - whole)


def _label(text: str, label: str) -> str:
    return f"{text:<60s}{label}\n"


def _d(v: float) -> str:
    return f"{v: .12E}"


def write_nav3(path, tables: dict, iono_gps=None, leap_seconds: int = 18, program: str = "givnav sim"):
    """Kepler ephemerides (EphTables of G/E/C/J) as a mixed RINEX 3.04 navigation file."""
    out = [_label("     3.04           N: GNSS NAV DATA    M: MIXED", "RINEX VERSION / TYPE"),
           _label(f"{program:<20s}{'givnav':<20s}{_dt.datetime.now(_dt.timezone.utc):%Y%m%d %H%M%S} UTC", "PGM / RUN BY / DATE")]
    if iono_gps is not None:
        a, b = iono_gps[:4], iono_gps[4:]
        out.append(_label("GPSA " + "".join(f"{v:12.4E}" for v in a), "IONOSPHERIC CORR"))
        out.append(_label("GPSB " + "".join(f"{v:12.4E}" for v in b), "IONOSPHERIC CORR"))
    out.append(_label(f"{leap_seconds:6d}", "LEAP SECONDS"))
    out.append(_label("", "END OF HEADER"))
    for s in ("G", "E", "C", "J"):
        tab = tables.get(s)
        if tab is None:
            continue
        shift = BDT_MINUS_GPST if s == "C" else 0.0
        for i in range(len(tab)):
            y, mo, d, h, mi, sec = _cal(tab.toc[i] + shift)
            vals = [float(tab[k][i]) for k in KEPLER_FIELDS]
            lines = [f"{s}{int(tab.prn[i]):02d} {y:04d} {mo:02d} {d:02d} {h:02d} {mi:02d} {int(round(sec)):02d}"
                     + "".join(_d(v) for v in vals[:3])]
            rest = vals[3:]
            for k in range(0, len(rest), 4):
                chunk = rest[k:k + 4]
                lines.append("    " + "".join(_d(v) for v in chunk))
            out.extend(l + "\n" for l in lines)
    Path(path).write_text("".join(out))


def write_obs3(path, t_gps: np.ndarray, blocks: dict, approx_ecef=None, marker: str = "GIVNAV SIM",
               glonass_slots: dict | None = None, program: str = "givnav sim", interval: float | None = None):
    """Observations as RINEX 3.04: ``blocks`` maps a system letter to (types, epoch (m,),
    prn (m,), values (m, len(types)) with NaN where not observed)."""
    out = [_label("     3.04           OBSERVATION DATA    M: MIXED", "RINEX VERSION / TYPE"),
           _label(f"{program:<20s}{'givnav':<20s}{_dt.datetime.now(_dt.timezone.utc):%Y%m%d %H%M%S} UTC", "PGM / RUN BY / DATE"),
           _label(marker, "MARKER NAME"),
           _label(f"{'simulated':<20s}{'smartphone':<20s}{'':20s}", "REC # / TYPE / VERS"),
           _label("", "ANT # / TYPE")]
    xyz = np.zeros(3) if approx_ecef is None else np.asarray(approx_ecef, float)
    out.append(_label("".join(f"{v:14.4f}" for v in xyz), "APPROX POSITION XYZ"))
    out.append(_label("".join(f"{v:14.4f}" for v in (0.0, 0.0, 0.0)), "ANTENNA: DELTA H/E/N"))
    for s in ("G", "R", "E", "C", "J"):
        if s not in blocks:
            continue
        types = blocks[s][0]
        for k in range(0, len(types), 13):
            head = f"{s}  {len(types):3d}" if k == 0 else "      "
            out.append(_label(head + "".join(f" {c}" for c in types[k:k + 13]), "SYS / # / OBS TYPES"))
    if interval:
        out.append(_label(f"{interval:10.3f}", "INTERVAL"))
    y, mo, d, h, mi, sec = _cal(float(t_gps[0]))
    out.append(_label(f"{y:6d}{mo:6d}{d:6d}{h:6d}{mi:6d}{sec:13.7f}     GPS", "TIME OF FIRST OBS"))
    if glonass_slots:
        items = sorted(glonass_slots.items())
        out.append(_label(f"{len(items):3d} " + "".join(f"{sv} {k:2d} " for sv, k in items[:8]), "GLONASS SLOT / FRQ #"))
    out.append(_label("", "END OF HEADER"))
    # rows per epoch: group every system's rows by epoch index
    per_epoch = [[] for _ in range(len(t_gps))]
    for s in ("G", "R", "E", "C", "J"):
        if s not in blocks:
            continue
        types, ep, prn, vals = blocks[s]
        for r in np.argsort(ep * 1000 + prn, kind="stable"):
            v = vals[r]
            fields = "".join(f"{x:14.3f}  " if np.isfinite(x) else " " * 16 for x in v).rstrip()
            per_epoch[int(ep[r])].append(f"{s}{int(prn[r]):02d}{fields}")
    for e, rows in enumerate(per_epoch):
        if not rows:
            continue
        y, mo, d, h, mi, sec = _cal(float(t_gps[e]))
        out.append(f"> {y:04d} {mo:02d} {d:02d} {h:02d} {mi:02d}{sec:11.7f}  0{len(rows):3d}\n")
        out.extend(r + "\n" for r in rows)
    Path(path).write_text("".join(out))
