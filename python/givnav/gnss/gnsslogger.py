"""Android GnssLogger logs (`Raw,` lines of the GnssMeasurement API) turned into the same
observation arrays the RINEX reader gives: pseudoranges from the receiver and satellite clocks
(the Google white-paper recipe), Doppler from the pseudorange rate, C/N0, per system and
signal (L1/E1/B1I/G1 -> C1C-type codes, L5/E5a -> C5Q).

Receiver time  t_rx = TimeNanos + TimeOffsetNanos - (FullBiasNanos + BiasNanos)  [ns, GPS];
pseudorange    P = (t_rx mod period - ReceivedSvTimeNanos) c, with the period and offset of
each system's time (GPS/Galileo/QZSS week, BeiDou week 14 s behind, GLONASS day in UTC(SU)).
Measurements whose State lacks code lock and time-of-week (day for GLONASS) are dropped and
counted, as are Galileo E1 measurements known only modulo 100 ms."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from givnav.errors import Damaged, format_error, read_lines
from givnav.gnss.constants import C_LIGHT
from givnav.gnss.rinex_obs import ObsBlock, ObsData

WEEK_NS = 604800 * 10**9
DAY_NS = 86400 * 10**9
BDS_OFFSET_NS = 14 * 10**9
# Android GnssMeasurement.State bits
CODE_LOCK, TOW_DECODED, GLO_TOD_DECODED, GAL_E1C_2ND, TOW_KNOWN, GLO_TOD_KNOWN = 1, 8, 128, 2048, 16384, 32768
# ConstellationType -> RINEX letter (SBAS 2 and IRNSS 7 are not used)
CONSTELLATION = {1: "G", 3: "R", 4: "J", 5: "C", 6: "E"}


def is_gnsslogger(path) -> bool:
    try:
        with open(path, errors="replace") as f:
            for _, line in zip(range(200), f):
                if line.startswith("# Raw,") or line.startswith("Raw,"):
                    return True
    except OSError:
        return False
    return False


def _band(system: str, f_hz: np.ndarray) -> np.ndarray:
    """RINEX band/attribute of each measurement from its carrier: '1C', '5Q', '2I' (B1I)."""
    out = np.full(f_hz.shape, "", dtype=object)
    l1 = np.abs(f_hz - 1575.42e6) < 2e6
    l5 = np.abs(f_hz - 1176.45e6) < 2e6
    if system == "C":
        out[np.abs(f_hz - 1561.098e6) < 2e6] = "2I"
        out[l5] = "5P"
        out[l1] = "1P"
    elif system == "R":
        out[(f_hz > 1590e6) & (f_hz < 1610e6)] = "1C"
    else:
        out[l1] = "1C"
        out[l5] = "5Q"
    return out


def read_gnsslogger(path, min_cn0_dbhz: float = 0.0) -> ObsData:
    """Reads the `Raw,` measurements of a GnssLogger text log into `ObsData` (epochs on the
    receiver's unsteered GPS time, fractional seconds kept)."""
    path = Path(path)
    lines = read_lines(path)
    names = None
    rows, line_no = [], []
    dmg = Damaged(path)
    for i, ln in enumerate(lines, 1):
        ln = ln.lstrip("\ufeff")
        if ln.startswith("# Raw,"):
            names = [n.strip() for n in ln[2:].split(",")[1:]]
        elif ln.startswith("Raw,"):
            if names is None:
                dmg.skip(i, "a Raw line before the '# Raw,...' header that names its columns")
                continue
            parts = ln.split(",")[1:]
            if len(parts) < len(names) - 2:  # newer fields may be missing at the end of old rows
                dmg.skip(i, f"Raw line with {len(parts)} fields, the header names {len(names)} (half-written?)")
                continue
            rows.append(parts)
            line_no.append(i)
    if not rows:
        why = f" ({dmg.message()})" if len(dmg) else " (is this a GnssLogger log with raw measurements on?)"
        raise format_error(path, None, f"no 'Raw,' measurement lines to use{why}")
    col = {n: j for j, n in enumerate(names)}
    need = ["TimeNanos", "FullBiasNanos", "Svid", "State", "ReceivedSvTimeNanos", "Cn0DbHz", "ConstellationType",
            "PseudorangeRateMetersPerSecond"]
    miss = [n for n in need if n not in col]
    if miss:
        raise format_error(path, None, f"the Raw header lacks {miss}")
    ints = ("TimeNanos", "FullBiasNanos", "ReceivedSvTimeNanos", "Svid", "State", "ConstellationType")
    floats = ("BiasNanos", "TimeOffsetNanos", "Cn0DbHz", "PseudorangeRateMetersPerSecond", "CarrierFrequencyHz", "LeapSecond")

    def bad_field(r):
        for n in ints + floats:
            j = col.get(n)
            v = r[j].strip() if j is not None and j < len(r) else ""
            if not v:
                continue
            try:
                x = int(v) if n in ints else float(v)
            except ValueError:
                return f"{n} {v[:20]!r} is not a number"
            if n not in ints and not np.isfinite(x):
                return f"{n} {v[:20]!r} is not finite"
            if n in ints and abs(x) >= 2**62:
                return f"{n} {v[:20]!r} is out of range"
        return None

    good = []
    for r, i in zip(rows, line_no):
        why = bad_field(r)
        if why:
            dmg.skip(i, why)
        else:
            good.append(r)
    dmg.report()
    rows = good
    if not rows:
        raise format_error(path, None, "no readable 'Raw,' measurement line")

    def num(name, default=np.nan, as_int=False):
        j = col.get(name)
        if j is None:
            return np.full(len(rows), default)
        vals = [r[j] if j < len(r) else "" for r in rows]
        if as_int:
            return np.array([int(v) if v.strip() else 0 for v in vals], dtype=np.int64)
        return np.array([float(v) if v.strip() else default for v in vals])

    try:
        time_ns = num("TimeNanos", as_int=True)
        full_bias = num("FullBiasNanos", as_int=True)
        rx_sv_ns = num("ReceivedSvTimeNanos", as_int=True)
        bias = num("BiasNanos", 0.0)
        offset = num("TimeOffsetNanos", 0.0)
        svid = num("Svid", as_int=True)
        state = num("State", as_int=True)
        ctype = num("ConstellationType", as_int=True)
        cn0 = num("Cn0DbHz")
        prr = num("PseudorangeRateMetersPerSecond")
        freq = num("CarrierFrequencyHz", 1575.42e6)
    except (ValueError, OverflowError) as e:
        raise format_error(path, None, f"non-numeric value in a Raw line: {e}") from None
    freq = np.where(np.isfinite(freq), freq, 1575.42e6)
    # receiver time: integer nanoseconds kept apart from the sub-nanosecond parts
    t_rx_int = time_ns - full_bias  # ns since the GPS epoch
    t_rx_frac = offset - bias  # ns
    sysl = np.array([CONSTELLATION.get(int(c), "") for c in ctype], dtype=object)
    ok = (sysl != "") & (full_bias != 0)
    tow_ok = ((state & CODE_LOCK) > 0) & (((state & TOW_DECODED) > 0) | ((state & TOW_KNOWN) > 0))
    tod_ok = ((state & CODE_LOCK) > 0) & (((state & GLO_TOD_DECODED) > 0) | ((state & GLO_TOD_KNOWN) > 0))
    ok &= np.where(sysl == "R", tod_ok, tow_ok)
    period = np.where(sysl == "R", DAY_NS, WEEK_NS)
    shift = np.where(sysl == "C", -BDS_OFFSET_NS, np.where(sysl == "R", 3 * 3600 * 10**9, 0)).astype(np.int64)
    leap = num("LeapSecond", 18.0)
    leap = np.where(np.isfinite(leap), leap, 18.0).astype(np.int64)
    shift = shift - np.where(sysl == "R", leap * 10**9, 0)
    t_sys = np.mod(t_rx_int + shift, period)
    d_ns = (t_sys - rx_sv_ns).astype(np.float64) + t_rx_frac
    # the week/day may have rolled over between transmission and reception
    d_ns = np.where(d_ns < -period / 2, d_ns + period, d_ns)
    P = d_ns * 1e-9 * C_LIGHT
    ok &= np.isfinite(P) & (P > 1.0e7) & (P < 6.0e7)
    if min_cn0_dbhz > 0:
        ok &= cn0 >= min_cn0_dbhz
    dropped = int(np.sum(~ok))

    # epochs: one per TimeNanos (rows of one measurement event share it)
    ev_key = time_ns * 0 + time_ns  # events are identified by the hardware clock reading
    uniq, ev = np.unique(ev_key[ok], return_inverse=True)
    # the epoch time: receiver time of the event (TimeOffsetNanos excluded: it is per signal)
    first = np.zeros(uniq.size, dtype=int)
    okidx = np.flatnonzero(ok)
    first[ev[::-1]] = okidx[::-1]
    t_epoch = (t_rx_int[first].astype(np.float64) - bias[first]) * 1e-9
    order = np.argsort(t_epoch, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    t_epoch = t_epoch[order]
    ep_of_row = np.full(len(rows), -1)
    ep_of_row[okidx] = rank[ev]

    return observations_from_measurements(path, t_epoch, ep_of_row, ok, sysl, svid, freq, P, prr, cn0, dropped, "GnssLogger")


def observations_from_measurements(path, t_epoch, ep_of_row, ok, sysl, svid, freq, P, prr, cn0, dropped: int,
                                   marker: str) -> ObsData:
    """`ObsData` from per-measurement arrays (one row per signal and epoch, as Android logs
    them): epoch index of each row into `t_epoch` [GPS s], usable flags, system letters,
    Svid, carrier [Hz], pseudorange [m], pseudorange rate [m/s], C/N0 [dB-Hz]."""
    blocks, slots = {}, {}
    for s in "GRECJ":
        m = ok & (sysl == s)
        if not m.any():
            continue
        prn = svid[m] - (192 if s == "J" else 0)
        band = _band(s, freq[m])
        keep = band != ""
        idx = np.flatnonzero(m)[keep]
        prn, band = prn[keep], band[keep]
        if s == "R":
            k = np.round((freq[idx] - 1602e6) / 0.5625e6).astype(int)
            good = (prn >= 1) & (prn <= 24)  # frequency-channel ids (93-106) have no slot
            for p, kk in zip(prn[good], k[good]):
                slots[f"R{int(p):02d}"] = int(kk)
            idx, prn, band = idx[good], prn[good], band[good]
        bands = sorted(set(band), key=lambda b: (b[0] != "1" and b[0] != "2", b))
        types = [f"{o}{b}" for b in bands for o in "CDS"]
        key = ep_of_row[idx] * 1000 + prn
        ukey, row = np.unique(key, return_inverse=True)
        vals = np.full((ukey.size, len(types)), np.nan)
        lam = C_LIGHT / freq[idx]
        for bi, b in enumerate(bands):
            sel = band == b
            vals[row[sel], 3 * bi] = P[idx][sel]
            vals[row[sel], 3 * bi + 1] = -prr[idx][sel] / lam[sel]
            vals[row[sel], 3 * bi + 2] = cn0[idx][sel]
        blocks[s] = ObsBlock(s, types, (ukey // 1000).astype(int), (ukey % 1000).astype(int), vals)
    if not blocks:
        raise format_error(path, None, f"no usable measurements ({dropped} dropped: no code lock / time of week, "
                                       "or an unsupported constellation)")
    obs = ObsData(path, 3.03, t_epoch, blocks, glonass_slots=slots, marker=marker)
    obs.skipped_events = dropped
    return obs
