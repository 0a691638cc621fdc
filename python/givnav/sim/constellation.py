"""Nominal GPS, Galileo and BeiDou constellations as broadcast Kepler ephemerides, so that a
simulated RINEX navigation file describes them and every reader of broadcast navigation
(givnav, RTKLIB) puts the satellites where the simulator did.

GPS: 24 satellites in 6 planes (55 deg, a = 26,560 km), the nominal slot layout's uneven
spacing; Galileo: Walker 24/3/1 (56 deg, 29,600 km); BeiDou-3: Walker 24/3/1 MEO (55 deg,
27,906 km), 3 IGSO (55 deg, nodes crossing at 118 E) and 5 GEO (58.75-160 E)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from givnav.gnss.constants import OMEGA_E_BDS, OMEGA_E_GPS
from givnav.gnss.rinex_nav import BDT_MINUS_GPST, KEPLER_FIELDS, EphTable

WEEK = 604800.0
DEG = np.pi / 180.0
MU = {"G": 3.986005e14, "E": 3.986004418e14, "C": 3.986004418e14}


@dataclass
class Satellite:
    system: str
    prn: int
    a_m: float
    inc_rad: float
    #: longitude of the ascending node (Earth-fixed) at toe [rad]
    node_lon_rad: float
    #: argument of latitude at toe [rad]
    u_rad: float
    geo: bool = False


def nominal_satellites(systems: str = "GEC") -> list:
    sats = []
    if "G" in systems:
        # six planes 60 deg apart; slots at the nominal uneven arguments of latitude
        slots = np.array([0.0, 102.0, 206.0, 308.0])
        for p in range(6):
            for k, u in enumerate(slots):
                sats.append(Satellite("G", 4 * p + k + 1, 26_559_700.0, 55 * DEG, (60 * p + 17) * DEG, (u + 15 * p) * DEG))
    if "E" in systems:
        for p in range(3):
            for k in range(8):
                sats.append(Satellite("E", 8 * p + k + 1, 29_600_318.0, 56 * DEG, (120 * p + 40) * DEG, (45 * k + 15 * p) * DEG))
    if "C" in systems:
        for i, lon in enumerate((58.75, 80.0, 110.5, 140.0, 160.0)):
            sats.append(Satellite("C", i + 1, 42_164_200.0, 0.0, 0.0, lon * DEG, geo=True))
        for i in range(3):  # IGSO: figure-eight tracks over 118 E
            # synchronous: the Earth-fixed node moves back as the satellite moves on, so a
            # track crossing the equator at 118 E has its node at 118 E - u at toe
            u = 120.0 * i
            sats.append(Satellite("C", 6 + i, 42_164_200.0, 55 * DEG, (118.0 - u) * DEG, u * DEG))
        for p in range(3):
            for k in range(8):
                sats.append(Satellite("C", 19 + 8 * p + k, 27_906_100.0, 55 * DEG, (120 * p + 10) * DEG, (45 * k + 15 * p) * DEG))
    return sats


def ephemerides(sats: list, t_toe_gps: float, rng: np.random.Generator, clock_bias_s: float = 3e-4) -> dict:
    """Broadcast records (one per satellite, valid around ``t_toe_gps``) as the EphTables the
    RINEX reader returns, keyed by system. Clock offsets are drawn per satellite (up to
    ``clock_bias_s``, drift 1e-11 s/s) -- the simulator's truth, broadcast exactly."""
    out = {}
    for s in sorted({x.system for x in sats}):
        group = [x for x in sats if x.system == s]
        shift = -BDT_MINUS_GPST if s == "C" else 0.0  # GPST - system time
        t_sys = t_toe_gps - shift
        toe_tow = float(np.mod(t_sys, WEEK))
        om_e = OMEGA_E_BDS if s == "C" else OMEGA_E_GPS
        n = len(group)
        cols = {k: np.zeros(n) for k in KEPLER_FIELDS}
        for i, x in enumerate(group):
            cols["sqrt_a"][i] = np.sqrt(x.a_m)
            cols["e"][i] = 0.001 + 0.004 * rng.random() if not x.geo else 0.0002
            cols["toe"][i] = toe_tow
            cols["week"][i] = np.floor(t_sys / WEEK) - (1356 if s == "C" else 0)
            cols["af0"][i] = rng.uniform(-clock_bias_s, clock_bias_s)
            cols["af1"][i] = rng.normal(0, 1e-11)
            cols["accuracy"][i] = 2.0
            cols["fit"][i] = 4.0
            cols["iode"][i] = 1.0
            # Galileo records keep BGD E5b/E1 [s] in this slot: a zero group delay, not IODC 1
            # (which made every simulated Galileo range 1 s long before issue #18)
            cols["iodc"][i] = 0.0 if s == "E" else 1.0
            cols["codes"][i] = 517.0 if s == "E" else 1.0
            cols["ttr"][i] = toe_tow - 30.0
            cols["tgd"][i] = 0.0
            if x.geo:
                # BeiDou GEO: the ICD's GEO algorithm tilts the orbital frame by -5 deg; an
                # orbit at i0 = -5 deg with the node on the x axis comes out equatorial there
                cols["i0"][i] = -5.0 * DEG
                cols["omega0"][i] = om_e * toe_tow
                cols["m0"][i] = x.u_rad
                cols["omega_dot"][i] = 0.0
            else:
                cols["i0"][i] = x.inc_rad
                # Omega(t) = Omega0 + (Omega_dot - om_e) tk - om_e toe: node at x.node_lon at toe
                cols["omega0"][i] = x.node_lon_rad + om_e * toe_tow
                cols["omega_dot"][i] = -8.0e-9
                cols["m0"][i] = x.u_rad  # argument of perigee 0: u = M at toe (e ~ 0)
        prn = np.array([x.prn for x in group])
        toc = np.full(n, float(t_toe_gps))
        out[s] = EphTable(s, prn, toc, cols)
    return out
