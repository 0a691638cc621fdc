"""KML and GPX writers, for looking at a trajectory on a map."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from givnav.timeutil import datetime_from_gps, leap_seconds
from givnav.trajectory import Trajectory


def _lonlath(traj: Trajectory) -> np.ndarray:
    llh = traj.to_llh().pos
    return np.column_stack([np.degrees(llh[:, 1]), np.degrees(llh[:, 0]), llh[:, 2]])


def write_kml(traj: Trajectory, path, color: str = "ff0000ff") -> Path:
    """A KML LineString (absolute altitudes); ``color`` is KML aabbggrr."""
    path = Path(path)
    pts = _lonlath(traj)
    coords = "\n".join(f"{lon:.9f},{lat:.9f},{h:.3f}" for lon, lat, h in pts)
    path.write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n<kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
        f"<name>{traj.name or 'givnav'}</name>"
        f'<Style id="s"><LineStyle><color>{color}</color><width>3</width></LineStyle></Style>'
        f"<Placemark><name>{traj.name or 'trajectory'}</name><styleUrl>#s</styleUrl>"
        f"<LineString><altitudeMode>absolute</altitudeMode><coordinates>\n{coords}\n</coordinates></LineString>"
        "</Placemark></Document></kml>\n"
    )
    return path


def write_gpx(traj: Trajectory, path) -> Path:
    """A GPX track with UTC times."""
    path = Path(path)
    pts = _lonlath(traj)
    out = []
    for t, (lon, lat, h) in zip(traj.t, pts):
        d = datetime_from_gps(t)
        utc = datetime_from_gps(t - leap_seconds(d))
        out.append(f'<trkpt lat="{lat:.9f}" lon="{lon:.9f}"><ele>{h:.3f}</ele><time>{utc.isoformat()}Z</time></trkpt>')
    path.write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n<gpx version="1.1" creator="givnav" '
        'xmlns="http://www.topografix.com/GPX/1/1"><trk><name>'
        f"{traj.name or 'givnav'}</name><trkseg>\n" + "\n".join(out) + "\n</trkseg></trk></gpx>\n"
    )
    return path
