"""Google Smartphone Decimeter Challenge ground truth (`ground_truth.csv`) as a `Trajectory`.

* GSDC 2021: millisSinceGpsEpoch, latDeg, lngDeg, heightAboveWgs84EllipsoidM. PITFALL: the
  2021 heights are wrong by about +60 m (../shared/data PROVENANCE: SPAN gives -4.9 m where
  the file says 58.3 m), so this reader warns and `height_reliable` is False: score
  horizontally (eq. 14 and the GSDC metric are horizontal) or use the SPAN-derived file.
* GSDC 2022/2023: MessageType, Provider, LatitudeDegrees, LongitudeDegrees, AltitudeMeters
  (WGS84 ellipsoidal), ..., UnixTimeMillis (UTC: converted with the leap seconds then)."""
from __future__ import annotations

import csv
import warnings
from pathlib import Path

import numpy as np

from givnav.errors import DataWarning, Damaged, format_error
from givnav.timeutil import gps_from_unix
from givnav.trajectory import Frame, Trajectory

_V2021 = ("millisSinceGpsEpoch", "latDeg", "lngDeg", "heightAboveWgs84EllipsoidM")
_V2022 = ("UnixTimeMillis", "LatitudeDegrees", "LongitudeDegrees", "AltitudeMeters")


def is_gsdc_truth(path) -> bool:
    try:
        with open(path, errors="replace") as f:
            head = f.readline()
    except OSError:
        return False
    names = {n.strip() for n in head.split(",")}
    return set(_V2021) <= names or set(_V2022) <= names


def read_gsdc_truth(path) -> Trajectory:
    path = Path(path)
    dmg = Damaged(path)
    with open(path, newline="", errors="replace") as f:
        reader = csv.reader(f)
        head = [n.strip() for n in next(reader, [])]
        col = {n: j for j, n in enumerate(head)}
        if set(_V2021) <= set(col):
            names, year = _V2021, 2021
        elif set(_V2022) <= set(col):
            names, year = _V2022, 2022
        else:
            raise format_error(path, 1, f"not a GSDC ground_truth.csv: expected the columns {list(_V2021)} or {list(_V2022)}")
        rows = []
        for i, r in enumerate(reader, 2):
            try:
                v = [float(r[col[n]]) for n in names]
            except (ValueError, IndexError):
                dmg.skip(i, f"expected numbers in {list(names)}")
                continue
            if not np.all(np.isfinite(v)):
                dmg.skip(i, "a non-finite value")
                continue
            rows.append(v)
    dmg.report()
    if not rows:
        raise format_error(path, None, "no readable truth row")
    a = np.array(rows)
    t = a[:, 0] * 1e-3 if year == 2021 else gps_from_unix(a[:, 0] * 1e-3)
    order = np.argsort(t, kind="stable")
    a, t = a[order], t[order]
    keep = np.concatenate([[True], np.diff(t) > 0])
    llh = np.column_stack([np.radians(a[keep, 1]), np.radians(a[keep, 2]), a[keep, 3]])
    traj = Trajectory(t[keep], llh, Frame.llh(), name=path.stem)
    # the heights are wrong in GSDC's own 2021 file (it names the collection and the phone),
    # not in a truth derived from the SPAN log with the same time and position columns
    original = year == 2021 and {"collectionName", "phoneName"} <= set(head)
    if original:
        warnings.warn(f"{path}: GSDC 2021 ground-truth heights are about +60 m off (see PROVENANCE): "
                      "use the horizontal figures only", DataWarning, stacklevel=2)
    traj.height_reliable = not original
    return traj
