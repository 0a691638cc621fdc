"""RINEX 2.10/2.11 and 3.0x observation files -> per-system observation blocks.

Epoch times become GPS seconds (fractional epochs kept: phones do not steer their clocks).
Event records (epoch flag > 1) are skipped with their special records and counted.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from givnav.errors import format_error
from givnav.gnss.rinex_text import BadField, fixed_floats, read_rinex_bytes, split_header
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
    for l in header:
        lab = l[60:].rstrip()
        if lab == b"APPROX POSITION XYZ":
            v = [float(x) for x in l[:42].split()]
            if len(v) == 3 and any(v):
                obs.approx_ecef = np.array(v)
        elif lab == b"ANTENNA: DELTA H/E/N":
            obs.antenna_delta_hen = np.array([float(x) for x in l[:42].split()])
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
                try:
                    obs.glonass_slots[sv.decode()] = int(k)
                except ValueError:
                    raise format_error(path, None, f"GLONASS SLOT / FRQ #: cannot read {sv!r} {k!r}") from None
    if version >= 3:
        _read_v3(path, header, body, body_line0, obs)
    else:
        _read_v2(path, header, body, body_line0, obs)
    return obs


def _epoch_time(path, lineno, y, mo, d, h, mi, s):
    try:
        y, mo, d, h, mi = int(y), int(mo), int(d), int(h), int(mi)
        sec = float(s)
    except ValueError:
        raise format_error(path, lineno, "unreadable epoch date") from None
    if y < 100:
        y += 2000 if y < 80 else 1900
    try:
        return gps_from_calendar(y, mo, d, h, mi, sec)
    except ValueError as e:
        raise format_error(path, lineno, f"invalid epoch date: {e}") from None


def _read_v3(path, header, body, line0, obs: ObsData):
    types: dict = {}
    last = None
    for l in header:
        if l[60:].rstrip() == b"SYS / # / OBS TYPES":
            if l[0:1] != b" ":
                last = l[0:1].decode()
                types[last] = []
            types[last] += [x.decode() for x in l[7:60].split()]
    if not types:
        raise format_error(path, None, "header has no 'SYS / # / OBS TYPES'")
    times = []
    per_sys: dict = {s: ([], [], []) for s in types}  # epoch idx, prn, line
    i, n = 0, len(body)
    while i < n:
        l = body[i]
        if not l.startswith(b">"):
            if not l.strip():
                i += 1
                continue
            raise format_error(path, line0 + i + 1, f"expected an epoch record starting with '>', got {l[:40]!r}")
        flag = l[31:32]
        try:
            nsat = int(l[32:35])
        except ValueError:
            raise format_error(path, line0 + i + 1, "unreadable satellite count in epoch record") from None
        if flag not in (b"0", b"1", b" ", b""):
            obs.skipped_events += 1
            i += 1 + nsat
            continue
        t = _epoch_time(path, line0 + i + 1, l[2:6], l[7:9], l[10:12], l[13:15], l[16:18], l[18:29])
        e = len(times)
        times.append(t)
        if i + nsat >= n + 0 and i + nsat > n - 1 + 1:
            raise format_error(path, line0 + i + 1, f"truncated: epoch announces {nsat} satellites, file ends first")
        for j in range(i + 1, i + 1 + nsat):
            sl = body[j]
            s = sl[0:1].decode(errors="replace")
            if s not in per_sys:
                if s.strip() == "" or s not in SYSTEMS:
                    raise format_error(path, line0 + j + 1, f"expected a satellite record 'Xnn', got {sl[:20]!r}")
                continue  # a system without observation types in the header
            lst = per_sys[s]
            lst[0].append(e)
            lst[1].append(sl[1:3])
            lst[2].append((sl, line0 + j + 1))
        i += 1 + nsat
    obs.t = np.array(times)
    for s, (ep, prn, lines) in per_sys.items():
        if not ep:
            continue
        nt = len(types[s])
        starts = [3 + 16 * k for k in range(nt)]
        raw = [x[0] for x in lines]
        try:
            vals = fixed_floats(raw, starts, 14)
            prns = np.array([int(p) for p in prn])
        except BadField as bf:
            raise format_error(path, lines[bf.row][1], f"{s} observation {types[s][bf.col] if bf.col < nt else ''}: {bf}") from None
        except ValueError:
            bad = next(k for k, p in enumerate(prn) if not p.strip().isdigit())
            raise format_error(path, lines[bad][1], f"unreadable satellite number {prn[bad]!r}") from None
        obs.blocks[s] = ObsBlock(s, types[s], np.array(ep, dtype=np.int64), prns, vals)


def _read_v2(path, header, body, line0, obs: ObsData):
    types = []
    for l in header:
        if l[60:].rstrip() == b"# / TYPES OF OBSERV":
            types += [x.decode() for x in l[6:60].split()]
    if not types:
        raise format_error(path, None, "header has no '# / TYPES OF OBSERV'")
    nt = len(types)
    lines_per_sat = (nt + 4) // 5
    times = []
    per_sys: dict = {}
    i, n = 0, len(body)
    while i < n:
        l = body[i]
        if not l.strip():
            i += 1
            continue
        flag = l[28:29]
        try:
            nsat = int(l[29:32])
        except ValueError:
            raise format_error(path, line0 + i + 1, f"expected an epoch record, got {l[:40]!r}") from None
        if flag not in (b"0", b"1", b" "):
            obs.skipped_events += 1
            i += 1 + nsat
            continue
        t = _epoch_time(path, line0 + i + 1, l[1:3], l[4:6], l[7:9], l[10:12], l[13:15], l[15:26])
        sats = []
        hdr_lines = (nsat + 11) // 12
        for k in range(hdr_lines):
            hl = body[i + k] if i + k < n else b""
            sats += [hl[32 + 3 * m : 35 + 3 * m] for m in range(min(12, nsat - 12 * k))]
        i += hdr_lines
        e = len(times)
        times.append(t)
        if i + nsat * lines_per_sat > n:
            raise format_error(path, line0 + i + 1, f"truncated: epoch announces {nsat} satellites, file ends first")
        for sv in sats:
            chunk = body[i : i + lines_per_sat]
            i += lines_per_sat
            s = sv[0:1].decode()
            s = "G" if s == " " else s
            rec = b"".join(c[:80].ljust(80) for c in chunk)
            # lay the 5-per-line fields out as one long line so the v3 field maths applies
            flat = b"".join(rec[80 * r : 80 * r + 80] for r in range(lines_per_sat))
            lst = per_sys.setdefault(s, ([], [], []))
            lst[0].append(e)
            lst[1].append(sv[1:3])
            lst[2].append((flat, line0 + i - lines_per_sat + 1))
    obs.t = np.array(times)
    for s, (ep, prn, lines) in per_sys.items():
        starts = [80 * (k // 5) + 16 * (k % 5) for k in range(nt)]
        try:
            vals = fixed_floats([x[0] for x in lines], starts, 14)
            prns = np.array([int(p) for p in prn])
        except BadField as bf:
            raise format_error(path, lines[bf.row][1] + bf.start // 80, f"observation {types[bf.col]}: {bf}") from None
        except ValueError:
            raise format_error(path, None, "unreadable satellite number in an epoch record") from None
        obs.blocks[s] = ObsBlock(s, list(types), np.array(ep, dtype=np.int64), prns, vals)
