"""Writes observations and an IMU log as one Android GnssLogger text log (v3 layout): `Raw,`
lines whose clock fields invert exactly what `gnsslogger.read_gnsslogger` computes, and
`UncalAccel,` / `UncalGyro,` lines with a phone's timestamp behaviour -- stamped on the boot
clock (`elapsedRealtimeNanos`), the accelerometer and gyro asynchronous (the accelerometer
half a sample later), stamp jitter, and a wall clock (`utcTimeMillis`) that is off by a
constant like an unsynchronised phone's. `ChipsetElapsedRealtimeNanos` ties the two clocks as
newer phones log it."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from givnav.gnss.constants import C_LIGHT, FREQ_B1I, FREQ_L1
from givnav.gnss.gnsslogger import BDS_OFFSET_NS, CODE_LOCK, TOW_DECODED, WEEK_NS
from givnav.timeutil import GPS_EPOCH_UNIX

RAW_COLUMNS = ("utcTimeMillis,TimeNanos,LeapSecond,TimeUncertaintyNanos,FullBiasNanos,BiasNanos,BiasUncertaintyNanos,"
               "DriftNanosPerSecond,DriftUncertaintyNanosPerSecond,HardwareClockDiscontinuityCount,Svid,TimeOffsetNanos,"
               "State,ReceivedSvTimeNanos,ReceivedSvTimeUncertaintyNanos,Cn0DbHz,PseudorangeRateMetersPerSecond,"
               "PseudorangeRateUncertaintyMetersPerSecond,AccumulatedDeltaRangeState,AccumulatedDeltaRangeMeters,"
               "AccumulatedDeltaRangeUncertaintyMeters,CarrierFrequencyHz,CarrierCycles,CarrierPhase,CarrierPhaseUncertainty,"
               "MultipathIndicator,SnrInDb,ConstellationType,AgcDb,BasebandCn0DbHz,FullInterSignalBiasNanos,"
               "FullInterSignalBiasUncertaintyNanos,SatelliteInterSignalBiasNanos,SatelliteInterSignalBiasUncertaintyNanos,"
               "CodeType,ChipsetElapsedRealtimeNanos")
_CTYPE = {"G": 1, "J": 4, "C": 5, "E": 6}
_CODES = {"G": ("C1C", "D1C", "S1C", FREQ_L1, "C"), "E": ("C1C", "D1C", "S1C", FREQ_L1, "C"),
          "J": ("C1C", "D1C", "S1C", FREQ_L1, "C"), "C": ("C2I", "D2I", "S2I", FREQ_B1I, "I")}


def write_gnsslogger(path, t_rx: np.ndarray, blocks: dict, imu=None, leap_s: int = 18, boot_at_s: float = 5000.0,
                     wall_clock_error_s: float = 0.137, stamp_jitter_s: float = 2e-4, seed: int = 0) -> Path:
    """`t_rx` (E,) receiver GPS seconds; `blocks` system -> (types, epoch, prn, values) as
    `rinex_write.write_obs3` takes them (GPS, Galileo, BeiDou, QZSS single-frequency codes);
    `imu` an `ImuLog` (its sensor axes are written as they are). The phone booted
    `boot_at_s` before the first epoch."""
    path = Path(path)
    rng = np.random.default_rng(seed)
    t0 = float(t_rx[0]) - boot_at_s

    def boot_ns(t):
        return np.round((np.asarray(t, float) - t0) * 1e9).astype(np.int64)

    def utc_ms(t):
        return np.floor((np.asarray(t, float) - leap_s + GPS_EPOCH_UNIX + wall_clock_error_s) * 1e3).astype(np.int64)

    out = ["# ", "# Header Description:", "# ", "# Version: v3.0.6.4 Platform: 14 Manufacturer: givnav Model: simulated phone",
           "# ", f"# Raw,{RAW_COLUMNS}", "# ",
           "# UncalAccel,utcTimeMillis,elapsedRealtimeNanos,UncalAccelXMps2,UncalAccelYMps2,UncalAccelZMps2,BiasXMps2,BiasYMps2,BiasZMps2",
           "# ",
           "# UncalGyro,utcTimeMillis,elapsedRealtimeNanos,UncalGyroXRadPerSec,UncalGyroYRadPerSec,UncalGyroZRadPerSec,"
           "DriftXRadPerSec,DriftYRadPerSec,DriftZRadPerSec",
           "# "]
    events = []  # (boot ns, line)
    t_ns_exact = np.asarray(t_rx, float) * 1e9
    t_int = np.round(t_ns_exact).astype(np.int64)
    hw = boot_ns(t_rx)
    for s, (types, epoch, prn, values) in blocks.items():
        if s not in _CODES:
            continue
        cc, dc, sc, freq, code_type = _CODES[s]
        if cc not in types:
            continue
        P = values[:, types.index(cc)]
        D = values[:, types.index(dc)] if dc in types else np.full(len(P), np.nan)
        S = values[:, types.index(sc)] if sc in types else np.full(len(P), 40.0)
        lam = C_LIGHT / freq
        shift = -BDS_OFFSET_NS if s == "C" else 0
        for e, p, pr, dop, cn0 in zip(epoch, prn, P, D, S):
            if not (np.isfinite(pr) and 1.0e7 < pr < 6.0e7):
                continue  # no phone reports a range outside what the Raw fields can hold
            e = int(e)
            bias = -(t_ns_exact[e] - t_int[e])  # sub-ns part: t = (TimeNanos - FullBias - Bias) ns
            full_bias = int(hw[e] - t_int[e])
            tau = pr / C_LIGHT * 1e9
            t_sys = (int(t_int[e]) + shift) % WEEK_NS
            rx_sv = t_sys - int(np.ceil(tau))
            offset = tau - np.ceil(tau) + bias
            prr = -dop * lam if np.isfinite(dop) else 0.0
            svid = int(p) + (192 if s == "J" else 0)
            line = (f"Raw,{utc_ms(t_rx[e])},{int(hw[e])},{leap_s},,{full_bias},{float(bias)!r},5.0,0.0,1.0,0,{svid},{float(offset)!r},"
                    f"{CODE_LOCK | TOW_DECODED},{rx_sv},10,{cn0:.2f},{float(prr)!r},0.1,0,0.0,0.0,{float(freq)!r},,,,0,,{_CTYPE[s]},,,,,,,"
                    f"{code_type},{int(hw[e])}")
            events.append((int(hw[e]), 0, line))
    if imu is not None:
        t = imu.t
        dt = np.diff(t, prepend=t[0] - np.median(np.diff(t)))
        gyro, acc = imu.dtheta / dt[:, None], imu.dvel / dt[:, None]
        half = 0.5 * float(np.median(dt))
        # the rate of a sample applies over the interval ending at it; phones stamp at the
        # end too, with jitter
        g_stamp = boot_ns(t + stamp_jitter_s * rng.standard_normal(t.size))
        a_time = t + half  # the accelerometer samples half an interval later
        acc_at = np.column_stack([np.interp(a_time, t, acc[:, k]) for k in range(3)])
        a_stamp = boot_ns(a_time + stamp_jitter_s * rng.standard_normal(t.size))
        g_stamp = np.maximum.accumulate(g_stamp)
        a_stamp = np.maximum.accumulate(a_stamp)
        for k in range(t.size):
            events.append((int(g_stamp[k]), 1, f"UncalGyro,{utc_ms(t[k])},{int(g_stamp[k])},{float(gyro[k, 0])!r},{float(gyro[k, 1])!r},"
                                               f"{float(gyro[k, 2])!r},0.0,0.0,0.0"))
            events.append((int(a_stamp[k]), 2, f"UncalAccel,{utc_ms(a_time[k])},{int(a_stamp[k])},{float(acc_at[k, 0])!r},"
                                               f"{float(acc_at[k, 1])!r},{float(acc_at[k, 2])!r},0.0,0.0,0.0"))
    events.sort(key=lambda x: (x[0], x[1]))
    out.extend(e[2] for e in events)
    path.write_text("\n".join(out) + "\n")
    return path
