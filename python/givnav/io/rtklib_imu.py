"""IMU logs recorded through RTKLIB demo5's stream server (as in rtklibexplorer's GNSS_IMU
data): a CSV of ``acc_x acc_y acc_z [g], gyro_x gyro_y gyro_z [deg/s], t [ms since IMU
power-up]`` plus a binary ``.tag`` file that pins the log to GPS time.

The tag file is a 60-byte text header, uint32 tick_f, uint32 start time (whole seconds, GPST
counted like Unix time), float64 fraction, then (uint32 tick_ms, uint32 file_pos) records.
As the data's author does, the IMU's millisecond clock is stretched linearly onto
[start, start + last tick / 1000] -- it drifts against the logger's clock -- and a logging
delay is added."""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from givnav.errors import format_error, read_bytes, read_lines
from givnav.gins.imu import ImuLog

G0 = 9.80665
GPS_MINUS_UNIX = 315964800.0  # 1980-01-06 in Unix seconds (no leap seconds: the tag is GPST)


def read_timetag(path) -> tuple:
    """(start [GPS s], span [s] = last tick / 1000) of an RTKLIB time-tag file."""
    path = Path(path)
    raw = read_bytes(path)
    if len(raw) < 76 + 8 or not raw[:7] == b"TIMETAG":
        raise format_error(path, None, "not an RTKLIB time-tag file (expected a 'TIMETAG' header and records)")
    _, t_int = struct.unpack_from("<II", raw, 60)
    (t_frac,) = struct.unpack_from("<d", raw, 68)
    n = (len(raw) - 76) // 8
    last_tick, _ = struct.unpack_from("<II", raw, 76 + 8 * (n - 1))
    return t_int + t_frac - GPS_MINUS_UNIX, last_tick / 1000.0


def read_imu(path, tag_path=None, delay_s: float = -0.125) -> ImuLog:
    """The IMU CSV (sensor axes, converted to m/s^2 and rad/s, then to increments) on GPS time.
    The first and last lines are dropped when incomplete (the logger cuts them)."""
    path = Path(path)
    tag_path = Path(tag_path) if tag_path else path.with_name(path.name + ".tag")
    lines = read_lines(path)
    first, last = 0, len(lines)
    rows = []
    for i in range(first, last):
        parts = lines[i].split(",")
        if len(parts) != 7:
            if i in (0, last - 1):  # a partial first or last line
                continue
            raise format_error(path, i + 1, f"expected 7 comma-separated values 'ax ay az [g] gx gy gz [deg/s] t [ms]', got {len(parts)}")
        try:
            rows.append([float(v) for v in parts])
        except ValueError:
            if i in (0, last - 1):
                continue
            raise format_error(path, i + 1, f"non-numeric value in {lines[i]!r}") from None
    if len(rows) < 2:
        raise format_error(path, None, "fewer than two IMU samples")
    a = np.array(rows)
    # a cut first/last line can still parse with a truncated number: drop both, as the author does
    a = a[1:-1]
    ms = a[:, 6]
    bad = np.flatnonzero(np.diff(ms) <= 0)
    if bad.size:
        raise format_error(path, None, f"IMU milliseconds must increase: sample {bad[0] + 2} has {ms[bad[0] + 1]} after {ms[bad[0]]}")
    start, span = read_timetag(tag_path)
    t = start + (ms - ms[0]) * (span / (ms[-1] - ms[0])) + delay_s
    return ImuLog.from_rates(t, np.radians(a[:, 3:6]), a[:, 0:3] * G0, name=path.stem)
