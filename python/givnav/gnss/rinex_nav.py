"""RINEX 2/3/4 broadcast navigation files -> per-system ephemeris tables.

Kepler systems (G, E, C, J) share one column layout (`KEPLER_FIELDS`); GLONASS has its own
(`GLONASS_FIELDS`, km in the file, metres here). Reference times are converted to GPS seconds:
BeiDou records are in BDT (GPST - 14 s), GLONASS records in UTC (GPST - leap seconds).
RINEX 4 files give their LNAV/INAV/FNAV/D1/D2/FDMA ephemerides (the RINEX 3 record layout
behind a `> EPH` line); other messages (CNAV, STO, EOP, ION) are counted and named once. A
truncated or unreadable record is skipped with one warning (file:line, count).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from givnav.errors import Damaged, format_error
from givnav.gnss.rinex_text import floats_of_good_rows, read_rinex_bytes, split_header
from givnav.timeutil import gps_from_calendar

KEPLER_FIELDS = [
    "af0", "af1", "af2", "iode", "crs", "dn", "m0", "cuc", "e", "cus", "sqrt_a", "toe", "cic",
    "omega0", "cis", "i0", "crc", "omega", "omega_dot", "idot", "codes", "week", "l2p", "accuracy",
    "health", "tgd", "iodc", "ttr", "fit",
]
GLONASS_FIELDS = [
    "minus_tau_n", "gamma_n", "tk", "x", "vx", "ax", "health", "y", "vy", "ay", "freq", "z", "vz", "az", "age",
]
BDT_MINUS_GPST = -14.0


@dataclass
class EphTable:
    """Ephemerides of one system: ``prn`` (n,), ``toc`` GPS seconds (n,), named columns."""

    system: str
    prn: np.ndarray
    toc: np.ndarray
    cols: dict

    def __len__(self):
        return int(self.prn.size)

    def __getitem__(self, name):
        return self.cols[name]

    def take(self, idx) -> "EphTable":
        return EphTable(self.system, self.prn[idx], self.toc[idx], {k: v[idx] for k, v in self.cols.items()})


@dataclass
class NavData:
    paths: list
    tables: dict  # system -> EphTable
    iono_gps: np.ndarray | None = None  # Klobuchar alpha0..3, beta0..3
    iono_bds: np.ndarray | None = None
    leap_seconds: int | None = None
    extras: dict = field(default_factory=dict)

    def merge(self, other: "NavData") -> "NavData":
        tables = dict(self.tables)
        for s, t in other.tables.items():
            if s in tables:
                a = tables[s]
                tables[s] = EphTable(s, np.concatenate([a.prn, t.prn]), np.concatenate([a.toc, t.toc]),
                                     {k: np.concatenate([a.cols[k], t.cols[k]]) for k in a.cols})
            else:
                tables[s] = t
        return NavData(self.paths + other.paths, tables,
                       self.iono_gps if self.iono_gps is not None else other.iono_gps,
                       self.iono_bds if self.iono_bds is not None else other.iono_bds,
                       self.leap_seconds if self.leap_seconds is not None else other.leap_seconds)

    def summary(self) -> str:
        return ", ".join(f"{s}:{len(t)}" for s, t in self.tables.items())


def _f(b: bytes) -> float:
    return float(b.replace(b"D", b"E").replace(b"d", b"E"))


def read_nav(*paths) -> NavData:
    """Reads and merges one or more navigation files (RINEX 2 GPS `n`, GLONASS `g`, RINEX 3 mixed)."""
    out = None
    for p in paths:
        nd = _read_one(Path(p))
        out = nd if out is None else out.merge(nd)
    if out is None:
        raise format_error("<none>", None, "no navigation file given")
    return out


def _read_one(path: Path) -> NavData:
    text = read_rinex_bytes(path)
    header, body, line0 = split_header(path, text)
    first = header[0]
    try:
        version = float(first[:9])
    except ValueError:
        raise format_error(path, 1, f"unreadable RINEX version {first[:9]!r}") from None
    ftype = first[20:21].upper()
    if ftype not in (b"N", b"G", b"H") and b"NAV" not in first[20:40].upper():
        raise format_error(path, 1, f"not a navigation file (type {ftype.decode()!r})")
    nav = NavData([path], {})
    alpha = beta = bds_a = bds_b = None
    for l in header:
        lab = l[60:].rstrip()
        try:
            if lab == b"ION ALPHA":
                alpha = [_f(l[2 + 12 * k : 14 + 12 * k]) for k in range(4)]
            elif lab == b"ION BETA":
                beta = [_f(l[2 + 12 * k : 14 + 12 * k]) for k in range(4)]
            elif lab == b"IONOSPHERIC CORR":
                vals = [_f(l[5 + 12 * k : 17 + 12 * k]) for k in range(4)]
                kind = l[:4]
                if kind == b"GPSA":
                    alpha = vals
                elif kind == b"GPSB":
                    beta = vals
                elif kind == b"BDSA":
                    bds_a = vals
                elif kind == b"BDSB":
                    bds_b = vals
            elif lab == b"LEAP SECONDS":
                nav.leap_seconds = int(l[:6])
        except ValueError:
            raise format_error(path, header.index(l) + 1, f"unreadable {lab.decode()} values") from None
    if alpha and beta:
        nav.iono_gps = np.array(alpha + beta)
    if bds_a and bds_b:
        nav.iono_bds = np.array(bds_a + bds_b)
    v3 = version >= 3
    dmg = Damaged(path)
    if version >= 4:
        body, line_no, unused, ion = _v4_records(body, line0)
        for (sv, msg), lines in ion.items():
            vals = _v4_klobuchar(lines)
            if vals is None:
                dmg.skip(None, f"unreadable ION {sv} {msg} record")
            elif sv == "G" and nav.iono_gps is None:
                nav.iono_gps = vals
            elif sv == "C" and nav.iono_bds is None:
                nav.iono_bds = vals
        for msg, (cnt, first) in unused.items():
            nav.extras.setdefault("unused_messages", {})[msg] = cnt
            import warnings

            from givnav.errors import DataWarning

            warnings.warn(f"{path}:{first}: {cnt} '{msg}' record(s) not used (givnav reads EPH LNAV/INAV/FNAV/D1/D2/FDMA)",
                          DataWarning, stacklevel=3)
    else:
        line_no = [line0 + i + 1 for i in range(len(body))]
    default_sys = {b"N": "G", b"G": "R", b"H": "S"}.get(ftype, "G") if not v3 else None
    # records start where column 1 is not blank; their continuation lines are indented
    if v3:
        starts = [i for i, l in enumerate(body) if l[:1] not in (b" ", b"") and l.strip()]
    else:  # RINEX 2: the PRN sits in columns 1-2, continuation lines are indented by three
        starts = [i for i, l in enumerate(body) if l[:2].strip()]
    recs: dict = {}
    for k, i in enumerate(starts):
        j = starts[k + 1] if k + 1 < len(starts) else len(body)
        sy = body[i][:1].decode(errors="replace") if v3 else default_sys
        recs.setdefault(sy, []).append((i, j))
    leap = nav.leap_seconds if nav.leap_seconds is not None else 18
    for sy, spans in recs.items():
        if sy in "GECJI":
            nfields, names = 29, KEPLER_FIELDS
        elif sy == "R":
            nfields, names = 15, GLONASS_FIELDS
        elif sy == "S":
            continue  # SBAS ephemerides are not used for positioning
        else:
            for i, _ in spans:
                dmg.skip(line_no[i], f"not a navigation record: {body[i][:23]!r}")
            continue
        head_w = 23 if v3 else 22
        cont_off = 4 if v3 else 3
        need_rows = 1 + (nfields - 3 + 3) // 4
        flat, prns, tocs, lines_no = [], [], [], []
        for i, j in spans:
            l0 = body[i]
            if j - i < need_rows:
                dmg.skip(line_no[i], f"truncated {sy} ephemeris: {j - i} line(s), expected {need_rows}")
                continue
            try:
                if v3:
                    prn = int(l0[1:3])
                    y, mo, d, h, mi, sec = int(l0[4:8]), int(l0[9:11]), int(l0[12:14]), int(l0[15:17]), int(l0[18:20]), float(l0[21:23])
                else:
                    prn = int(l0[0:2])
                    y, mo, d, h, mi, sec = int(l0[3:5]), int(l0[6:8]), int(l0[9:11]), int(l0[12:14]), int(l0[15:17]), float(l0[17:22])
                    y += 2000 if y < 80 else 1900
                toc = gps_from_calendar(y, mo, d, h, mi, sec)
            except (ValueError, OverflowError):
                dmg.skip(line_no[i], f"unreadable {sy} ephemeris header {l0[:23]!r}")
                continue
            rec = l0[head_w : head_w + 57].ljust(57)
            for c in body[i + 1 : j]:
                rec += c[cont_off : cont_off + 76].ljust(76)
            flat.append(rec)
            lines_no.append(line_no[i])
            prns.append(prn)
            tocs.append(toc)
        fstarts = [19 * k for k in range(3)] + [57 + 76 * ((k - 3) // 4) + 19 * ((k - 3) % 4) for k in range(3, nfields)]
        vals, keep = floats_of_good_rows(
            flat, fstarts, 19, dexp=True,
            on_bad=lambda row, bf, lines_no=lines_no, sy=sy, names=names:
            dmg.skip(lines_no[row], f"{sy} ephemeris field {names[bf.col]}: {bf}"))
        if not keep.any():
            continue
        toc = np.array(tocs)[keep]
        if sy == "C":
            toc = toc - BDT_MINUS_GPST
        elif sy == "R":
            toc = toc + leap
        cols = {nm: vals[:, k] for k, nm in enumerate(names)}
        if sy == "R":
            for nm in ("x", "vx", "ax", "y", "vy", "ay", "z", "vz", "az"):
                cols[nm] = cols[nm] * 1e3
        nav.tables[sy] = EphTable(sy, np.array(prns)[keep], toc, cols)
    dmg.report()
    return nav


#: RINEX 4 ephemeris messages whose records have the RINEX 3 layout givnav reads
V4_MESSAGES = {("EPH", "G", "LNAV"), ("EPH", "J", "LNAV"), ("EPH", "E", "INAV"), ("EPH", "E", "FNAV"),
               ("EPH", "C", "D1"), ("EPH", "C", "D2"), ("EPH", "R", "FDMA"), ("EPH", "I", "LNAV")}


def _v4_records(body: list, line0: int):
    """RINEX 4 navigation body -> (the record lines of the messages givnav reads, in the RINEX
    3 layout; their file line numbers; {message: (count, first line)} of the rest). A record
    is the `> TYPE SV MSG` line and the lines up to the next `>`."""
    keep, nums, unused, ion = [], [], {}, {}
    take = False
    ion_key = None
    for i, l in enumerate(body):
        if l.startswith(b">"):
            parts = l[1:].decode(errors="replace").split()
            typ = parts[0] if parts else "?"
            sv = parts[1] if len(parts) > 1 else "?"
            msg = parts[2] if len(parts) > 2 else ""
            take = (typ, sv[:1], msg) in V4_MESSAGES
            ion_key = (sv[:1], msg) if typ == "ION" and (sv[:1], msg) in (("G", "LNAV"), ("C", "D1D2")) else None
            if ion_key is not None and ion_key not in ion:
                ion[ion_key] = []
            elif not take:
                key = f"{typ} {sv[:1]} {msg}".strip() if typ == "EPH" else typ
                cnt, first = unused.get(key, (0, line0 + i + 1))
                unused[key] = (cnt + 1, first)
                ion_key = None
            continue
        if take:
            keep.append(l)
            nums.append(line0 + i + 1)
        elif ion_key is not None:
            ion[ion_key].append(l)
    return keep, nums, unused, ion


def _v4_klobuchar(lines: list):
    """alpha0..3, beta0..3 of a RINEX 4 `> ION G LNAV` (or BDS D1D2) record, or None."""
    if len(lines) < 3:
        return None
    try:
        vals = [_f(lines[0][23 + 19 * k : 42 + 19 * k]) for k in range(3)]
        vals += [_f(lines[1][4 + 19 * k : 23 + 19 * k]) for k in range(4)]
        vals += [_f(lines[2][4:23])]
    except ValueError:
        return None
    return np.array(vals)
