"""A phone's IMU from its Android GnssLogger text log (the `UncalAccel,` `UncalGyro,` `Accel,`
`Gyro,` lines beside the `Raw,` GNSS lines), on GPS time.

The sensor lines are stamped with `elapsedRealtimeNanos` (the phone's boot clock); the GNSS
lines with the receiver clock, whose GPS time is TimeNanos - (FullBiasNanos + BiasNanos). The
two are tied by, in order of preference:

* ``chipset``: the Raw lines' `ChipsetElapsedRealtimeNanos` (newer logs) or
  `ElapsedRealtimeMillis` (GnssLogger 1.x), which stamp each GNSS measurement on the boot
  clock: a straight-line fit boot clock -> GPS time;
* ``utc``: both kinds of line carry `utcTimeMillis` of the same system clock, so GPS time =
  boot time + median(utc - boot) over the sensor lines + median(GPS - utc) over the Raw lines;
  the system clock's own error cancels; what remains is the delivery latency of the lines
  (ms-level, reported as the spread).

Accelerometer and gyroscope samples arrive asynchronously: the accelerometer is interpolated
onto the gyroscope's time base, samples outside the overlap are dropped, and gaps longer than
three sample intervals are reported. Uncalibrated streams are preferred (the filter estimates
the biases; the OS's bias estimate steps when it re-calibrates); their bias columns are kept
in the report.

Axes stay the Android sensor frame (x right, y up along the screen, z out of the screen; the
accelerometer reads +9.8 m/s^2 on z lying flat): `ANDROID_TO_FRD` is the body rotation for a
phone lying flat, screen up, top pointing forward."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from givnav.errors import Damaged, format_error, read_lines
from givnav.imulog import ImuLog, plausible

#: C_body_sensor for a phone lying flat, screen up, its top pointing forward: FRD body axes
#: from the Android sensor axes (x right, y forward, z up)
ANDROID_TO_FRD = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

_STREAMS = {
    "UncalAccel": ("accel", True), "Accel": ("accel", False),
    "UncalGyro": ("gyro", True), "Gyro": ("gyro", False),
}


@dataclass
class PhoneImuReport:
    """How the IMU was read: streams used, clock tie, rates, gaps."""

    accel_stream: str = ""
    gyro_stream: str = ""
    clock: str = ""
    #: spread (std) of the clock tie's residuals [s]
    clock_spread_s: float = float("nan")
    accel_rate_hz: float = float("nan")
    gyro_rate_hz: float = float("nan")
    #: (start GPS s, length s) of each gap longer than three gyro intervals
    gaps: list = field(default_factory=list)
    #: the OS's bias estimate at the first and last sample of an uncalibrated stream
    accel_bias_mps2: np.ndarray | None = None
    gyro_bias_rad_s: np.ndarray | None = None

    def summary(self) -> str:
        g = f", {len(self.gaps)} gap(s) (longest {max(x[1] for x in self.gaps):.2f} s)" if self.gaps else ", no gaps"
        return (f"{self.gyro_stream} {self.gyro_rate_hz:.0f} Hz + {self.accel_stream} {self.accel_rate_hz:.0f} Hz, "
                f"clock tied by {self.clock} (spread {self.clock_spread_s * 1e3:.1f} ms){g}")


def has_imu_lines(path) -> bool:
    with open(path, errors="replace") as f:
        for ln in f:
            if ln.split(",", 1)[0] in _STREAMS:
                return True
    return False


def _parse(path: Path):
    lines = read_lines(path)
    heads: dict[str, list[str]] = {}
    rows: dict[str, list] = {k: [] for k in list(_STREAMS) + ["Raw"]}
    dmg = Damaged(path)
    for i, ln in enumerate(lines, 1):
        ln = ln.lstrip("\ufeff").rstrip()
        if ln.startswith("# "):
            tag = ln[2:].split(",", 1)[0]
            if tag in rows:
                heads[tag] = [n.strip() for n in ln[2:].split(",")[1:]]
            continue
        tag = ln.split(",", 1)[0]
        if tag not in rows:
            continue
        names = heads.get(tag)
        if names is None:
            dmg.skip(i, f"a {tag} line before the '# {tag},...' header that names its columns")
            continue
        parts = ln.split(",")[1:]
        if tag == "Raw":
            rows[tag].append((i, parts))
            continue
        if len(parts) < len(names):
            dmg.skip(i, f"{tag} line with {len(parts)} fields, the header names {len(names)} (half-written?)")
            continue
        try:
            vals = [float(v) for v in parts[: len(names)]]
        except ValueError:
            dmg.skip(i, f"{tag} line with a field that is not a number")
            continue
        if not np.all(np.isfinite(vals)):
            dmg.skip(i, f"{tag} line with a non-finite value")
            continue
        rows[tag].append(vals)
    return heads, rows, dmg


def _gps_from_raw(path: Path, head: list[str], raw: list):
    """(GPS ns, utc ms, chipset elapsed ns or NaN) of each readable Raw line."""
    col = {n: j for j, n in enumerate(head)}
    for need in ("TimeNanos", "FullBiasNanos"):
        if need not in col:
            raise format_error(path, None, f"the Raw header lacks {need}: cannot put the IMU on GPS time")
    if "utcTimeMillis" not in col and "ElapsedRealtimeMillis" not in col:
        raise format_error(path, None, "the Raw header has neither utcTimeMillis nor ElapsedRealtimeMillis: cannot put the IMU on GPS time")
    out = []
    for _, parts in raw:
        try:
            tn = int(parts[col["TimeNanos"]])
            fb = int(parts[col["FullBiasNanos"]])
            b = parts[col["BiasNanos"]].strip() if "BiasNanos" in col and col["BiasNanos"] < len(parts) else ""
            utc = float(parts[col["utcTimeMillis"]]) if "utcTimeMillis" in col else np.nan
            j = col.get("ChipsetElapsedRealtimeNanos")
            ch = parts[j].strip() if j is not None and j < len(parts) else ""
            if not ch and "ElapsedRealtimeMillis" in col:
                # GnssLogger 1.x: the boot clock in milliseconds
                ch = str(float(parts[col["ElapsedRealtimeMillis"]]) * 1e6)
            out.append((float(tn - fb) - (float(b) if b else 0.0), utc, float(ch) if ch else np.nan))
        except (ValueError, IndexError):
            continue  # the GNSS reader names damaged Raw lines
    if not out:
        raise format_error(path, None, "no readable 'Raw,' line to tie the IMU clock to GPS time")
    a = np.array(out)
    return a[a[:, 0] > 1e17] if (a[:, 0] > 1e17).any() else a  # FullBiasNanos 0: clock not set


def read_gnsslogger_imu(path, prefer_uncalibrated: bool = True) -> tuple[ImuLog, PhoneImuReport]:
    """The IMU of a GnssLogger log as an `ImuLog` on GPS seconds (Android sensor axes), with a
    report of how it was read (see module)."""
    path = Path(path)
    heads, rows, dmg = _parse(path)
    rep = PhoneImuReport()
    picked = {}
    for kind in ("accel", "gyro"):
        order = [k for k, (what, unc) in sorted(_STREAMS.items(), key=lambda kv: not kv[1][1] == prefer_uncalibrated) if what == kind]
        for tag in order:
            if len(rows[tag]) >= 2:
                picked[kind] = tag
                break
        else:
            dmg.report()
            raise format_error(path, None, f"no {kind} lines (UncalAccel/Accel, UncalGyro/Gyro): is IMU logging on?")
    dmg.report()
    rep.accel_stream, rep.gyro_stream = picked["accel"], picked["gyro"]
    if "Raw" not in heads or not rows["Raw"]:
        raise format_error(path, None, "no 'Raw,' lines: the IMU cannot be put on GPS time without them")
    gps = _gps_from_raw(path, heads["Raw"], rows["Raw"])

    def stream(tag):
        names = heads[tag]
        a = np.array(rows[tag])
        col = {n: j for j, n in enumerate(names)}
        el = a[:, col["elapsedRealtimeNanos"]]
        utc = a[:, col["utcTimeMillis"]]
        vals = a[:, 2:5]
        bias = a[:, 5:8] if a.shape[1] >= 8 else None
        order = np.argsort(el, kind="stable")
        el, utc, vals = el[order], utc[order], vals[order]
        keep = np.concatenate([[True], np.diff(el) > 0])  # duplicated boot stamps
        return el[keep], utc[keep], vals[keep], (bias[order][keep] if bias is not None else None)

    ae, au, av, ab = stream(picked["accel"])
    ge, gu, gv, gb = stream(picked["gyro"])
    chip = gps[np.isfinite(gps[:, 2])]
    if len(chip) >= 2:
        # boot clock -> GPS: a straight line (the boot clock's rate error is ppm-level)
        p = np.polyfit(chip[:, 2] - chip[0, 2], chip[:, 0] - chip[0, 0], 1)
        res = np.polyval(p, chip[:, 2] - chip[0, 2]) - (chip[:, 0] - chip[0, 0])

        def to_gps(el):
            return (chip[0, 0] + np.polyval(p, el - chip[0, 2])) * 1e-9

        rep.clock, rep.clock_spread_s = "chipset", float(np.std(res) * 1e-9)
    else:
        sensor_el = np.concatenate([ae, ge])
        sensor_utc = np.concatenate([au, gu])
        off_sensor = sensor_utc * 1e6 - sensor_el  # utc ns - boot ns
        off_raw = gps[:, 0] - gps[:, 1] * 1e6  # GPS ns - utc ns
        o1, o2 = np.median(off_sensor), np.median(off_raw)

        def to_gps(el):
            return (el + o1 + o2) * 1e-9

        spread = np.hypot(np.std(off_sensor - o1), np.std(off_raw - o2)) * 1e-9
        rep.clock, rep.clock_spread_s = "utc", float(spread)
    ta, tg = to_gps(ae), to_gps(ge)
    inside = (tg >= ta[0]) & (tg <= ta[-1])
    if inside.sum() < 2:
        raise format_error(path, None, "the accelerometer and gyroscope samples do not overlap in time")
    tg, gv = tg[inside], gv[inside]
    acc = np.column_stack([np.interp(tg, ta, av[:, k]) for k in range(3)])
    ok = plausible(gv, acc)
    if not ok.all():
        tg, gv, acc = tg[ok], gv[ok], acc[ok]
    dt = np.diff(tg)
    med = float(np.median(dt)) if dt.size else float("nan")
    rep.gyro_rate_hz = 1.0 / med
    rep.accel_rate_hz = 1.0 / float(np.median(np.diff(ta)))
    big = np.flatnonzero(dt > 3 * med)
    rep.gaps = [(float(tg[i]), float(dt[i])) for i in big]
    if ab is not None:
        rep.accel_bias_mps2 = np.array([ab[0], ab[-1]])
    if gb is not None:
        rep.gyro_bias_rad_s = np.array([gb[0], gb[-1]])
    return ImuLog.from_rates(tg, gv, acc, name=f"{path.name} ({rep.gyro_stream}+{rep.accel_stream})"), rep
