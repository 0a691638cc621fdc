"""Trajectory files: TUM, givnav CSV, KML/GPX, and the formats of the tools users switch from
(ORB-SLAM2 trajectories, KF-GINS `.nav`, RTKLIB `.pos`). ``load``/``save`` pick by extension."""
from __future__ import annotations

from pathlib import Path

from givnav.errors import FormatError
from givnav.io.csvfile import read_csv, write_csv
from givnav.io.imu import read_imu
from givnav.io.kml import write_gpx, write_kml
from givnav.io.tum import read_orbslam, read_tum, write_tum

__all__ = ["load", "save", "read_imu", "read_tum", "write_tum", "read_orbslam", "read_csv", "write_csv", "write_kml", "write_gpx"]


def load(path, **kw):
    """Reads a trajectory, choosing the reader by extension (.tum/.txt -> TUM, .csv (givnav or a
    GSDC ground_truth.csv), .pos, .nav)."""
    p = Path(path)
    ext = p.suffix.lower()
    if ext == ".csv":
        from givnav.io.gsdc_truth import is_gsdc_truth, read_gsdc_truth

        return read_gsdc_truth(p) if is_gsdc_truth(p) else read_csv(p)
    if ext == ".pos":
        from givnav.io.rtklib import read_pos

        return read_pos(p)
    if ext == ".nav":
        from givnav.io.kfgins import read_nav

        return read_nav(p)
    if ext in (".tum", ".txt"):
        return read_tum(p, **kw)
    raise FormatError(f"{p}: unknown trajectory extension {ext!r}; expected .tum, .txt, .csv, .pos or .nav")


def save(traj, path):
    """Writes a trajectory by extension (.csv, .tum/.txt, .kml, .gpx)."""
    p = Path(path)
    ext = p.suffix.lower()
    if ext == ".csv":
        return write_csv(traj, p)
    if ext in (".tum", ".txt"):
        return write_tum(traj, p)
    if ext == ".kml":
        return write_kml(traj, p)
    if ext == ".gpx":
        return write_gpx(traj, p)
    raise FormatError(f"{p}: cannot write extension {ext!r}; expected .csv, .tum, .txt, .kml or .gpx")
