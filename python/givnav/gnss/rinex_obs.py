"""RINEX 2.10/2.11 and 3.0x observation files -> per-system observation blocks.

Epoch times become GPS seconds (fractional epochs kept: phones do not steer their clocks).
Event records (epoch flag > 1) are skipped with their special records and counted. Damage
costs only what it touches: an unreadable or truncated epoch, or a satellite record with a
field that is not a number, is skipped (one warning names the first file:line and the count)
and the reader resyncs at the next epoch record; the epochs before a cut are kept.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import re

from givnav.errors import Damaged, format_error
from givnav.gnss.rinex_text import floats_of_good_rows, read_rinex_bytes, split_header
from givnav.timeutil import gps_from_calendar

SYSTEMS = "GRECJIS"


@dataclass
class ObsBlock:
    """All records of one constellation: row i is satellite ``prn[i]`` at epoch ``epoch[i]``."""

    system: str
    types: list
    epoch: np.ndarray  # (m,) index into ObsData.t
    prn: np.ndarray  # (m,) int
    values: np.ndarray  # (m, len(types)) float, NaN where not observed
    snr_flag: np.ndarray | None = None

    def column(self, code: str) -> np.ndarray | None:
        return self.values[:, self.types.index(code)] if code in self.types else None


@dataclass
class ObsData:
    path: Path
    version: float
    t: np.ndarray  # (E,) GPS seconds of each epoch
    blocks: dict  # system letter -> ObsBlock
    approx_ecef: np.ndarray | None = None
    antenna_delta_hen: np.ndarray | None = None
    interval: float | None = None
    glonass_slots: dict = field(default_factory=dict)  # "R01" -> frequency number k
    marker: str = ""
    skipped_events: int = 0

    @property
    def n_epochs(self) -> int:
        return int(self.t.size)

    def summary(self) -> str:
        per = ", ".join(f"{s}:{len(b.prn)}" for s, b in self.blocks.items())
        return f"{self.path.name}: RINEX {self.version}, {self.n_epochs} epochs, records {per}"


def _header_value(lines, label: bytes):
    return [l for l in lines if l[60:].rstrip() == label]


def read_obs(path) -> ObsData:
    """Reads a RINEX 2 or 3 observation file (plain, .gz or Hatanaka)."""
    path = Path(path)
    text = read_rinex_bytes(path)
    header, body, body_line0 = split_header(path, text)
    first = header[0]
    if first[60:80].rstrip() != b"RINEX VERSION / TYPE":
        raise format_error(path, 1, "first line is not 'RINEX VERSION / TYPE'")
    try:
        version = float(first[:9])
    except ValueError:
        raise format_error(path, 1, f"unreadable RINEX version {first[:9]!r}") from None
    if first[20:21] not in (b"O", b"o"):
        raise format_error(path, 1, f"not an observation file (type {first[20:21].decode()!r})")
    if not (2.0 <= version < 5.0):
        raise format_error(path, 1, f"unsupported RINEX version {version}")
    obs = ObsData(path, version, np.empty(0), {})
    dmg = Damaged(path)
    for hl, l in enumerate(header, 1):
        lab = l[60:].rstrip()
        try:
            if lab == b"APPROX POSITION XYZ":
                v = [float(x) for x in l[:42].split()]
                if len(v) == 3 and any(v) and all(np.isfinite(v)):
                    obs.approx_ecef = np.array(v)
            elif lab == b"ANTENNA: DELTA H/E/N":
                v = [float(x) for x in l[:42].split()]
                if len(v) == 3 and all(np.isfinite(v)):
                    obs.antenna_delta_hen = np.array(v)
            elif lab == b"INTERVAL":
                obs.interval = float(l[:10])
            elif lab == b"MARKER NAME":
                obs.marker = l[:60].decode(errors="replace").strip()
            elif lab == b"GLONASS SLOT / FRQ #":
                # "I3,1X,8(A3,1X,I2,1X)", but some writers (Google's GNSSToRINEX) shift the
                # satellites by a column: read tokens, not columns
                items = l[:60].split()
                if items and items[0].isdigit():
                    items = items[1:]
                for sv, k in zip(items[0::2], items[1::2]):
                    obs.glonass_slots[sv.decode(errors="replace")] = int(k)
        except ValueError:
            # optional header values: a damaged one is named and left out, the data kept
            dmg.skip(hl, f"unreadable {lab.decode(errors='replace')} header values")
    if version >= 3:
        _read_v3(path, header, body, body_line0, obs, dmg)
    else:
        _read_v2(path, header, body, body_line0, obs, dmg)
    dmg.report()
    if obs.t.size == 0:
        raise format_error(path, None, "no readable epoch" + (f" ({dmg.message()})" if len(dmg) else ""))
    return obs


class _BadEpoch(ValueError):
    """An epoch record that cannot be read (its date or satellite count)."""


def _epoch_time(y, mo, d, h, mi, s):
    try:
        y, mo, d, h, mi = int(y), int(mo), int(d), int(h), int(mi)
        sec = float(s)
        if not np.isfinite(sec):
            raise ValueError
    except ValueError:
        raise _BadEpoch("unreadable epoch date") from None
    if y < 100:
        y += 2000 if y < 80 else 1900
    try:
        return gps_from_calendar(y, mo, d, h, mi, sec)
    except (ValueError, OverflowError) as e:
        raise _BadEpoch(f"invalid epoch date: {e}") from None


def _blocks(path, per_sys: dict, types_of, starts_of, dmg: Damaged, obs: ObsData, line_of_field=None):
    """Per-system observation blocks from the collected records; a record with a field that
    is not a number, or an unreadable satellite number, is skipped (named in `dmg`)."""
    for s, (ep, prn, lines) in per_sys.items():
        if not ep:
            continue
        types = types_of(s)
        ok_prn = np.array([p.strip().isdigit() for p in prn], bool)
        for k in np.flatnonzero(~ok_prn):
            dmg.skip(lines[k][1], f"unreadable satellite number {prn[k]!r}")

        idx = np.flatnonzero(ok_prn)

        def bad(row, bf, rows=idx, lines=lines, s=s, types=types):
            r = int(rows[row])
            where = lines[r][1] + (line_of_field(bf.start) if line_of_field else 0)
            dmg.skip(where, f"{s} observation {types[bf.col] if bf.col < len(types) else ''}: {bf}")

        vals, keep = floats_of_good_rows([lines[i][0] for i in idx], starts_of(s), 14, on_bad=bad)
        idx = idx[keep]
        if idx.size:
            obs.blocks[s] = ObsBlock(s, list(types), np.array(ep, dtype=np.int64)[idx],
                                     np.array([int(prn[i]) for i in idx]), vals)


def _read_v3(path, header, body, line0, obs: ObsData, dmg: Damaged):
    types: dict = {}
    last = None
    for l in header:
        if l[60:].rstrip() == b"SYS / # / OBS TYPES":
            if l[0:1] != b" ":
                last = l[0:1].decode(errors="replace")
                types[last] = []
            if last is None:
                raise format_error(path, header.index(l) + 1, "'SYS / # / OBS TYPES' continuation before any system")
            types[last] += [x.decode(errors="replace") for x in l[7:60].split()]
    if not types:
        raise format_error(path, None, "header has no 'SYS / # / OBS TYPES'")
    times = []
    per_sys: dict = {s: ([], [], []) for s in types}  # epoch idx, prn, (line, line number)
    i, n = 0, len(body)
    while i < n:
        l = body[i]
        if not l.startswith(b">"):
            if l.strip():
                # not where an epoch should start: skip to the next epoch record
                j = i
                while j < n and not body[j].startswith(b">"):
                    j += 1
                dmg.skip(line0 + i + 1, f"expected an epoch record starting with '>', got {l[:40]!r} "
                                        f"({j - i} line(s) up to the next epoch skipped)")
                i = j
                continue
            i += 1
            continue
        flag = l[31:32]
        try:
            nsat = int(l[32:35])
            if nsat < 0:
                raise ValueError
            if flag not in (b"0", b"1", b" ", b""):
                obs.skipped_events += 1
                i += 1 + nsat
                continue
            t = _epoch_time(l[2:6], l[7:9], l[10:12], l[13:15], l[16:18], l[18:29])
        except (ValueError, _BadEpoch) as e:
            why = str(e) if isinstance(e, _BadEpoch) else "unreadable satellite count in epoch record"
            dmg.skip(line0 + i + 1, f"{why}; the epoch is skipped")
            i += 1
            continue
        sat_lines = body[i + 1 : i + 1 + nsat]
        cut = next((k for k, sl in enumerate(sat_lines) if sl.startswith(b">")), None)
        if cut is not None or len(sat_lines) < nsat:
            got = cut if cut is not None else len(sat_lines)
            end = "the next epoch starts" if cut is not None else "the file ends"
            dmg.skip(line0 + i + 1, f"truncated epoch: it announces {nsat} satellites, {end} after {got}; the epoch is skipped")
            i += 1 + got
            continue
        e = len(times)
        times.append(t)
        for j, sl in enumerate(sat_lines, start=i + 1):
            sy = sl[0:1].decode(errors="replace")
            if sy not in per_sys:
                if sy not in SYSTEMS or not sy.strip():
                    dmg.skip(line0 + j + 1, f"expected a satellite record 'Xnn', got {sl[:20]!r}")
                continue  # a system without observation types in the header
            lst = per_sys[sy]
            lst[0].append(e)
            lst[1].append(sl[1:3])
            lst[2].append((sl, line0 + j + 1))
        i += 1 + nsat
    obs.t = np.array(times)
    _blocks(path, per_sys, lambda sy: types[sy], lambda sy: [3 + 16 * k for k in range(len(types[sy]))], dmg, obs)


#: a RINEX 2 epoch record: " yy mm dd hh mm ss.sssssss  f nnn" (what the reader resyncs on)
_V2_EPOCH = re.compile(rb"^ [ \d]\d [ \d]\d [ \d]\d [ \d]\d [ \d]\d [ \d]\d\.\d{7}  [0-6][ \d]{2}\d")


def _read_v2(path, header, body, line0, obs: ObsData, dmg: Damaged):
    types = []
    for l in header:
        if l[60:].rstrip() == b"# / TYPES OF OBSERV":
            types += [x.decode(errors="replace") for x in l[6:60].split()]
    if not types:
        raise format_error(path, None, "header has no '# / TYPES OF OBSERV'")
    nt = len(types)
    lines_per_sat = (nt + 4) // 5
    times = []
    per_sys: dict = {}
    i, n = 0, len(body)

    def resync(k, why):
        j = k + 1
        while j < n and not _V2_EPOCH.match(body[j]):
            j += 1
        dmg.skip(line0 + k + 1, f"{why} ({j - k} line(s) up to the next epoch skipped)")
        return j

    while i < n:
        l = body[i]
        if not l.strip():
            i += 1
            continue
        flag = l[28:29]
        try:
            nsat = int(l[29:32])
            if nsat < 0:
                raise ValueError
        except ValueError:
            i = resync(i, f"expected an epoch record, got {l[:40]!r}")
            continue
        if flag not in (b"0", b"1", b" "):
            obs.skipped_events += 1
            i += 1 + nsat
            continue
        try:
            t = _epoch_time(l[1:3], l[4:6], l[7:9], l[10:12], l[13:15], l[15:26])
        except _BadEpoch as e:
            i = resync(i, f"{e}; the epoch is skipped")
            continue
        sats = []
        hdr_lines = (nsat + 11) // 12
        for k in range(hdr_lines):
            hl = body[i + k] if i + k < n else b""
            sats += [hl[32 + 3 * m : 35 + 3 * m] for m in range(min(12, nsat - 12 * k))]
        start = i
        i += hdr_lines
        if i + nsat * lines_per_sat > n:
            dmg.skip(line0 + start + 1, f"truncated epoch: it announces {nsat} satellites, the file ends first; the epoch is skipped")
            break
        chunk_lines = body[i : i + nsat * lines_per_sat]
        if any(_V2_EPOCH.match(c) for c in chunk_lines):
            i = resync(start, f"epoch announces {nsat} satellites but the next epoch starts first; the epoch is skipped")
            continue
        e = len(times)
        times.append(t)
        for sv in sats:
            chunk = body[i : i + lines_per_sat]
            i += lines_per_sat
            sy = sv[0:1].decode(errors="replace")
            sy = "G" if sy == " " else sy
            # lay the 5-per-line fields out as one long line so the v3 field maths applies
            flat = b"".join(c[:80].ljust(80) for c in chunk)
            lst = per_sys.setdefault(sy, ([], [], []))
            lst[0].append(e)
            lst[1].append(sv[1:3])
            lst[2].append((flat, line0 + i - lines_per_sat + 1))
    obs.t = np.array(times)
    _blocks(path, per_sys, lambda sy: types, lambda sy: [80 * (k // 5) + 16 * (k % 5) for k in range(nt)], dmg, obs,
            line_of_field=lambda start: start // 80)
