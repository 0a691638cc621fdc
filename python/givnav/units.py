"""Physical constants and unit conversions used across givnav (one place for each)."""
from __future__ import annotations

import difflib

import numpy as np

#: standard gravity [m/s^2] (the g of datasheets' mg and ug)
G0 = 9.80665
DEG = np.pi / 180.0
#: GPS time zero (1980-01-06) in Unix seconds (no leap seconds)
GPS_MINUS_UNIX_S = 315964800.0
#: speed of light [m/s]
C_LIGHT = 299792458.0


def nearest_key(key: str, known) -> str:
    """'; did you mean X?' for the closest known key, or the list of known keys."""
    best = difflib.get_close_matches(str(key), sorted(map(str, known)), n=1, cutoff=0.5)
    if best:
        return f"; did you mean {best[0]!r}?"
    return f"; known: {sorted(map(str, known))}"
