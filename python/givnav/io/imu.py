"""IMU logs in, one reader for all of givnav: ``read_imu`` recognises

* the givnav CSV (``t, gx, gy, gz [rad/s], ax, ay, az [m/s^2]``, one header or ``#`` lines),
  as `givnav simulate` writes it (`write_imu_csv`);
* KF-GINS text increments (``sow dtheta xyz [rad] dvel xyz [m/s]``, whitespace columns);
* RTKLIB demo5 IMU logs with their ``.tag`` time-tag file (rtklibexplorer's GNSS_IMU data);
* Android GnssLogger text logs (``UncalAccel``/``UncalGyro``/``Accel``/``Gyro`` lines, put on
  GPS time through the ``Raw`` lines; `gnsslogger_imu`).

Damaged lines are skipped with one warning naming file:line; a file with no usable sample
raises a `FormatError` naming it."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from givnav.errors import ConfigError, Damaged, format_error, read_lines
from givnav.imulog import ImuLog, plausible
from givnav.io.textrows import increasing

CSV_COLUMNS = "t, gx, gy, gz [rad/s], ax, ay, az [m/s^2]"


def detect_format(path) -> str:
    """'rtklib' (a .tag beside it), 'kfgins' (whitespace columns) or 'csv'."""
    p = Path(path)
    if Path(str(p) + ".tag").exists():
        return "rtklib"
    try:
        with open(p, errors="replace") as f:
            for line in f:
                s = line.strip()
                if s.startswith("# Raw,") or s.split(",", 1)[0] in ("UncalAccel", "UncalGyro", "Accel", "Gyro"):
                    return "gnsslogger"
                if s and s[0] not in "#%" and not s[0].isalpha():
                    return "csv" if "," in s else ("kfgins" if len(s.split()) >= 7 else "csv")
    except OSError as e:
        raise format_error(p, None, f"cannot read: {e}") from None
    return "csv"


REPAIRS = ("drop", "interpolate")


def read_imu(path, fmt: str | None = None, delay_s: float | None = None, notes: list | None = None,
             repair: str = "drop") -> ImuLog:
    """An IMU log as an `ImuLog` in the sensor frame (see module). ``delay_s``: seconds added
    to the time tags (RTKLIB logs default to the -0.125 s logging delay of their author).
    ``repair``: samples with non-finite values are dropped (their interval joins the next
    one's) or, "interpolate", filled from their neighbours; either way the reader says how
    many and where. Duplicated or reversed time tags are always dropped and named."""
    if repair not in REPAIRS:
        raise ConfigError(f"repair: expected one of {REPAIRS}, got {repair!r}")
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: the IMU file does not exist")
    fmt = fmt or detect_format(p)
    if fmt == "rtklib":
        from givnav.io import rtklib_imu

        return rtklib_imu.read_imu(p, delay_s=-0.125 if delay_s is None else delay_s, notes=notes)
    if fmt == "kfgins":
        from givnav.io import kfgins

        imu = kfgins.read_imu(p, notes=notes, repair=repair)
    elif fmt == "csv":
        imu = read_imu_csv(p, notes=notes, repair=repair)
    elif fmt == "gnsslogger":
        from givnav.io.gnsslogger_imu import read_gnsslogger_imu

        imu, rep = read_gnsslogger_imu(p)
        if notes is not None:
            notes.append(f"{p.name}: phone IMU {rep.summary()}")
    else:
        raise ConfigError(f"{p}: IMU format {fmt!r} is not one of 'csv', 'kfgins', 'rtklib', 'gnsslogger'")
    return imu.shifted(delay_s) if delay_s else imu


def read_imu_csv(path, notes: list | None = None, repair: str = "drop") -> ImuLog:
    """The givnav IMU CSV (rates, see module); ``repair`` as in `read_imu`."""
    p = Path(path)
    dmg = Damaged(p)
    rows, lines = [], []
    for i, line in enumerate(read_lines(p), 1):
        s = line.strip().lstrip("\ufeff")
        if not s or s[0] == "#" or (not rows and not dmg and s[0].isalpha()):
            continue
        parts = s.split(",")
        if len(parts) < 7:
            dmg.skip(i, f"expected 7 comma-separated values '{CSV_COLUMNS}', got {len(parts)}")
            continue
        try:
            v = [float(x) for x in parts[:7]]
        except ValueError:
            dmg.skip(i, f"non-numeric value in {s[:60]!r}")
            continue
        if not np.isfinite(v[0]) or (repair == "drop" and not all(np.isfinite(v))):
            dmg.skip(i, "non-finite value")
            continue
        rows.append(v)
        lines.append(i)
    if len(rows) < 2:
        dmg.report(notes)
        raise format_error(p, None, f"fewer than two usable IMU samples ('{CSV_COLUMNS}')")
    a, ln = np.array(rows), np.array(lines)
    ok = plausible(a[:, 1:4], a[:, 4:7]) | (repair == "interpolate")
    for k in np.flatnonzero(~ok):
        dmg.skip(int(ln[k]), "a rate or force no IMU measures")
    dmg.report(notes)
    a, ln = increasing(p, a[ok], ln[ok], notes=notes)
    if len(a) < 2:
        raise format_error(p, None, f"fewer than two IMU samples with increasing times ('{CSV_COLUMNS}')")
    imu = ImuLog.from_rates(a[:, 0], a[:, 1:4], a[:, 4:7], name=p.stem)
    # a garbled time tag a day or more ahead of its neighbour makes its interval (and the
    # increment) absurd; real logging gaps are shorter and are propagated through
    dt = np.diff(imu.t, prepend=imu.t[0])
    odd = dt > 86400.0
    if odd.any() and not odd.all():
        gap = Damaged(p)
        for k in np.flatnonzero(odd):
            gap.skip(int(ln[k]), f"time {imu.t[k]!r} jumps {dt[k]:.3g} s from the sample before")
        gap.report(notes)
        keep = ~odd
        imu = ImuLog.from_rates(a[keep, 0], a[keep, 1:4], a[keep, 4:7], name=p.stem)
        ln = ln[keep]
    return imu.interpolated(p, ln, notes) if repair == "interpolate" else imu


def write_imu_csv(path, imu: ImuLog, frame_note: str = "sensor axes"):
    """Writes rates in the givnav CSV (see module)."""
    dt = np.diff(imu.t, prepend=imu.t[0] - np.median(np.diff(imu.t)))[:, None]
    rates = np.column_stack([imu.t, imu.dtheta / dt, imu.dvel / dt])
    np.savetxt(path, rates, delimiter=",", fmt=["%.6f"] + ["%.9e"] * 6,
               header=f"t_gps,gx_rad_s,gy_rad_s,gz_rad_s,ax_mps2,ay_mps2,az_mps2 ({frame_note})")
