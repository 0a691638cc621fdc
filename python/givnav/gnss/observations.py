"""One entry for pseudorange files: RINEX 2/3 (plain, gz, Hatanaka), an Android GnssLogger
text log, or a GSDC `device_gnss.csv`, recognised by content."""
from __future__ import annotations

from pathlib import Path

from givnav.gnss.rinex_obs import ObsData


def is_device_gnss(path) -> bool:
    p = Path(path)
    if p.suffix.lower() != ".csv":
        return False
    try:
        with open(p, errors="replace") as f:
            head = f.readline()
    except OSError:
        return False
    return "ArrivalTimeNanosSinceGpsEpoch" in head and "RawPseudorangeMeters" in head


def read_observations(path) -> ObsData:
    from givnav.gnss.gnsslogger import is_gnsslogger, read_gnsslogger

    if is_device_gnss(path):
        from givnav.gnss.gsdc import read_device_gnss

        return read_device_gnss(path).obs
    if is_gnsslogger(path):
        return read_gnsslogger(path)
    from givnav.gnss.rinex_obs import read_obs

    return read_obs(path)
