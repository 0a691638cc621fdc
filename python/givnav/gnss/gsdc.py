"""Google Smartphone Decimeter Challenge 2022/2023 files: `device_gnss.csv` (one row per signal
and epoch: the GnssLogger Raw fields plus Google's derived pseudorange, satellite states and
corrections, and its baseline WLS position) and `device_imu.csv` (UncalAccel / UncalGyro /
UncalMag rows).

`read_device_gnss` gives the pseudoranges as `ObsData` (epochs at ArrivalTimeNanosSinceGpsEpoch,
RawPseudorangeMeters, Doppler from PseudorangeRateMetersPerSecond), so `solve_spp` runs on it
with givnav's own orbits and corrections; `DeviceGnss.states` keeps Google's per-row satellite
positions, clocks, ionosphere and troposphere for comparison, and `baseline_wls` its WLS fix.
Damaged rows are skipped with one warning naming file:line."""
from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from givnav.errors import Damaged, format_error
from givnav.gnss.gnsslogger import CONSTELLATION, observations_from_measurements
from givnav.gnss.rinex_obs import ObsData

_NEED = ("ArrivalTimeNanosSinceGpsEpoch", "RawPseudorangeMeters", "Svid", "ConstellationType", "CarrierFrequencyHz",
         "Cn0DbHz", "PseudorangeRateMetersPerSecond")
#: fields a row must have as numbers; the others may be empty (a signal without a usable
#: pseudorange is an unusable measurement, counted, not a damaged line)
_KEY = ("Svid", "ConstellationType")
_STATES = ("SvPositionXEcefMeters", "SvPositionYEcefMeters", "SvPositionZEcefMeters", "SvClockBiasMeters",
           "IsrbMeters", "IonosphericDelayMeters", "TroposphericDelayMeters")
_WLS = ("WlsPositionXEcefMeters", "WlsPositionYEcefMeters", "WlsPositionZEcefMeters")


@dataclass
class DeviceGnss:
    obs: ObsData
    #: per kept row: t [GPS s], system letter, prn, carrier [Hz], Google's satellite ECEF [m],
    #: clock bias [m], inter-signal bias [m], iono [m], tropo [m]
    t: np.ndarray
    system: np.ndarray
    prn: np.ndarray
    freq_hz: np.ndarray
    states: np.ndarray  # (n, 7) in _STATES order
    #: Google's baseline WLS position per epoch of `obs` [ECEF m] (NaN where absent)
    baseline_wls: np.ndarray


def _floats(rows, col, name):
    j = col.get(name)
    if j is None:
        return np.full(len(rows), np.nan)
    out = np.empty(len(rows))
    for i, r in enumerate(rows):
        v = r[j].strip() if j < len(r) else ""
        out[i] = float(v) if v else np.nan
    return out


def read_device_gnss(path, min_cn0_dbhz: float = 0.0) -> DeviceGnss:
    path = Path(path)
    dmg = Damaged(path)
    try:
        with open(path, newline="", errors="replace") as f:
            reader = csv.reader(f)
            head = next(reader, None)
            if head is None:
                raise format_error(path, None, "empty file")
            col = {n.strip(): j for j, n in enumerate(head)}
            miss = [n for n in _NEED if n not in col]
            if miss:
                raise format_error(path, 1, f"not a GSDC device_gnss.csv: the header lacks {miss}")
            rows, lines = [], []
            for i, r in enumerate(reader, 2):
                if len(r) < len(head):
                    dmg.skip(i, f"{len(r)} fields, the header names {len(head)} (half-written?)")
                    continue
                try:
                    for n in _KEY:
                        float(r[col[n]])
                    for n in _NEED:
                        v = r[col[n]].strip()
                        if v:
                            float(v)
                except ValueError:
                    dmg.skip(i, "a time, satellite or measurement field that is not a number")
                    continue
                rows.append(r)
                lines.append(i)
    except OSError as e:
        raise format_error(path, None, f"cannot read: {e}") from None
    dmg.report()
    if not rows:
        raise format_error(path, None, "no readable measurement row")
    arr_txt = [r[col["ArrivalTimeNanosSinceGpsEpoch"]].strip() for r in rows]
    has_t = np.array([bool(v) for v in arr_txt])
    # integer nanoseconds: a float64 of ~1.4e18 ns keeps only ~256 ns
    arrival_ns = np.array([int(float(v)) if v else 0 for v in arr_txt], dtype=np.int64)
    P = _floats(rows, col, "RawPseudorangeMeters")
    svid = _floats(rows, col, "Svid").astype(np.int64)
    ctype = _floats(rows, col, "ConstellationType").astype(np.int64)
    freq = _floats(rows, col, "CarrierFrequencyHz")
    cn0 = _floats(rows, col, "Cn0DbHz")
    prr = _floats(rows, col, "PseudorangeRateMetersPerSecond")
    sysl = np.array([CONSTELLATION.get(int(c), "") for c in ctype], dtype=object)
    ok = has_t & (sysl != "") & np.isfinite(P) & (P > 1.0e7) & (P < 6.0e7) & np.isfinite(freq)
    if min_cn0_dbhz > 0:
        ok &= cn0 >= min_cn0_dbhz
    uniq, ev_ok = np.unique(arrival_ns[ok], return_inverse=True)
    t_epoch = uniq.astype(np.float64) * 1e-9
    ev = np.full(len(rows), -1)
    ev[ok] = ev_ok
    ep_of_row = ev
    obs = observations_from_measurements(path, t_epoch, ep_of_row, ok, sysl, svid, freq, P, prr, cn0,
                                         int((~ok).sum()), "GSDC device_gnss")
    states = np.column_stack([_floats(rows, col, n) for n in _STATES])
    wls_rows = np.column_stack([_floats(rows, col, n) for n in _WLS])
    wls = np.full((t_epoch.size, 3), np.nan)
    wls[ev[ok]] = wls_rows[ok]
    prn = svid - np.where(sysl == "J", 192, 0)
    return DeviceGnss(obs, t_epoch[ev[ok]], sysl[ok], prn[ok], freq[ok], states[ok], wls)


def read_device_imu(path):
    """`device_imu.csv` -> (ImuLog on GPS time through utcTimeMillis + leap seconds, report).
    Rows: MessageType (UncalAccel / UncalGyro / UncalMag), utcTimeMillis, elapsedRealtimeNanos,
    MeasurementX/Y/Z, BiasX/Y/Z; the gyro is the time base, the accelerometer interpolated."""
    from givnav.imulog import ImuLog
    from givnav.timeutil import gps_from_unix

    path = Path(path)
    dmg = Damaged(path)
    acc, gyr = [], []
    with open(path, newline="", errors="replace") as f:
        reader = csv.reader(f)
        head = next(reader, None) or []
        col = {n.strip(): j for j, n in enumerate(head)}
        need = ("MessageType", "utcTimeMillis", "MeasurementX", "MeasurementY", "MeasurementZ")
        miss = [n for n in need if n not in col]
        if miss:
            raise format_error(path, 1, f"not a GSDC device_imu.csv: the header lacks {miss}")
        for i, r in enumerate(reader, 2):
            try:
                kind = r[col["MessageType"]].strip()
                vals = [float(r[col[n]]) for n in need[1:]]
            except (ValueError, IndexError):
                dmg.skip(i, "a row whose time or measurement is not a number")
                continue
            if not np.all(np.isfinite(vals)):
                dmg.skip(i, "a non-finite value")
                continue
            (acc if kind == "UncalAccel" else gyr if kind == "UncalGyro" else []).append(vals)
    dmg.report()
    if len(acc) < 2 or len(gyr) < 2:
        raise format_error(path, None, f"{len(acc)} UncalAccel and {len(gyr)} UncalGyro rows: need two of each")
    a, g = np.array(acc), np.array(gyr)
    a, g = a[np.argsort(a[:, 0], kind="stable")], g[np.argsort(g[:, 0], kind="stable")]
    ta, tg = gps_from_unix(a[:, 0] * 1e-3), gps_from_unix(g[:, 0] * 1e-3)
    keep = np.concatenate([[True], np.diff(tg) > 0]) & (tg >= ta[0]) & (tg <= ta[-1])
    tg, g = tg[keep], g[keep]
    ka = np.concatenate([[True], np.diff(ta) > 0])
    ta, a = ta[ka], a[ka]
    accel = np.column_stack([np.interp(tg, ta, a[:, 1 + k]) for k in range(3)])
    dt = np.diff(tg)
    med = float(np.median(dt))
    gaps = [(float(tg[i]), float(dt[i])) for i in np.flatnonzero(dt > 3 * med)]
    return ImuLog.from_rates(tg, g[:, 1:4], accel, name=path.name), {"gyro_rate_hz": 1 / med, "gaps": gaps}
