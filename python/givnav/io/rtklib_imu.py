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

from givnav.errors import Damaged, format_error, read_bytes, read_lines
from givnav.imulog import ImuLog, plausible
from givnav.io.textrows import increasing
from givnav.units import G0, GPS_MINUS_UNIX_S


def read_timetag(path) -> tuple:
    """(start [GPS s], span [s] = last tick / 1000) of an RTKLIB time-tag file."""
    path = Path(path)
    raw = read_bytes(path)
    if len(raw) < 76 + 8 or not raw[:7] == b"TIMETAG":
        raise format_error(path, None, "not an RTKLIB time-tag file (expected a 'TIMETAG' header and records)")
    _, t_int = struct.unpack_from("<II", raw, 60)
    (t_frac,) = struct.unpack_from("<d", raw, 68)
    if not (np.isfinite(t_frac) and 0.0 <= t_frac < 1.0):
        raise format_error(path, None, f"time-tag start fraction {t_frac!r} is not a fraction of a second")
    n = (len(raw) - 76) // 8  # a cut last record is left out
    last_tick, _ = struct.unpack_from("<II", raw, 76 + 8 * (n - 1))
    # the tag counts GPST seconds like Unix time
    return t_int + t_frac - GPS_MINUS_UNIX_S, last_tick / 1000.0


def read_imu(path, tag_path=None, delay_s: float = -0.125, notes: list | None = None) -> ImuLog:
    """The IMU CSV (sensor axes, converted to m/s^2 and rad/s, then to increments) on GPS time.
    The logger cuts the first and last lines: both are dropped, as the data's author does;
    other damaged lines are skipped and named once."""
    path = Path(path)
    tag_path = Path(tag_path) if tag_path else path.with_name(path.name + ".tag")
    lines = read_lines(path)
    dmg = Damaged(path)
    rows, nums = [], []
    for i, line in enumerate(lines):
        parts = line.split(",")
        edge = i in (0, len(lines) - 1)
        if len(parts) != 7:
            if not edge and line.strip():
                dmg.skip(i + 1, f"expected 7 comma-separated values 'ax ay az [g] gx gy gz [deg/s] t [ms]', got {len(parts)}")
            continue
        try:
            v = [float(x) for x in parts]
        except ValueError:
            if not edge:
                dmg.skip(i + 1, f"non-numeric value in {line[:60]!r}")
            continue
        if not all(np.isfinite(v)):
            dmg.skip(i + 1, "non-finite value")
            continue
        rows.append(v)
        nums.append(i + 1)
    dmg.report(notes)
    if len(rows) < 4:
        raise format_error(path, None, "fewer than two IMU samples ('ax ay az [g] gx gy gz [deg/s] t [ms]')")
    a = np.array(rows)
    nums = np.array(nums)
    # a cut first/last line can still parse with a truncated number: drop both, as the author does
    if nums[0] == 1:
        a, nums = a[1:], nums[1:]
    if nums[-1] == len(lines):
        a, nums = a[:-1], nums[:-1]
    ok = plausible(np.radians(a[:, 3:6]), a[:, 0:3] * G0)
    for k in np.flatnonzero(~ok):
        dmg.skip(int(nums[k]), "a rate or force no IMU measures")
    if (~ok).any():
        dmg.report(notes)
    a, nums = a[ok], nums[ok]
    a, _ = increasing(path, a, nums, col=6, notes=notes, what="IMU millisecond tick")
    if len(a) < 2:
        raise format_error(path, None, "fewer than two IMU samples with increasing ticks")
    ms = a[:, 6]
    start, span = read_timetag(tag_path)
    logged = (ms[-1] - ms[0]) / 1000.0
    if not (np.isfinite(span) and span > 0):
        raise format_error(tag_path, None, f"time-tag span {span!r} s is not a duration")
    rate = span / logged
    if abs(rate - 1.0) > 0.01:
        # a cut log (or a damaged tag) covers only part of the tag's span: stretching it onto
        # the whole span would put every sample at the wrong time, so its own clock is kept
        msg = (f"{path}: the log spans {logged:.1f} s of its time tag's {span:.1f} s (truncated?); the IMU clock is "
               "used as it is, not stretched onto the tag")
        import warnings

        from givnav.errors import DataWarning

        warnings.warn(msg, DataWarning, stacklevel=2)
        if notes is not None:
            notes.append(msg)
        rate = 1.0
    t = start + (ms - ms[0]) / 1000.0 * rate + delay_s
    return ImuLog.from_rates(t, np.radians(a[:, 3:6]), a[:, 0:3] * G0, name=path.stem)
