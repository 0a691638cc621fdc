"""Broadcast ephemerides: selection by time of ephemeris and health, satellite position,
velocity and clock at transmit time. Vectorised over any number of (satellite, time) queries.

Kepler orbits (IS-GPS-200 §20.3.3.4.3) for GPS, Galileo, BeiDou (GEO included) and QZSS;
GLONASS by RK4 integration of the PZ-90 equations of motion (GLONASS ICD A.3.1.2).
"""
from __future__ import annotations

import numpy as np

from givnav.gnss.constants import (
    AE_GLO, C_LIGHT, J2_GLO, MAX_EPH_AGE, MU_BDS, MU_GAL, MU_GLO, MU_GPS, OMEGA_E_BDS,
    OMEGA_E_GLO, OMEGA_E_GPS,
)
from givnav.gnss.rinex_nav import BDT_MINUS_GPST, EphTable

WEEK = 604800.0


def _toe_abs(tab: EphTable) -> np.ndarray:
    """Absolute time of ephemeris in GPS seconds, from the record's toc and its toe TOW."""
    if tab.system == "R":
        return tab.toc
    shift = -BDT_MINUS_GPST if tab.system == "C" else 0.0  # GPST - system time
    toc_sys = tab.toc - shift
    toe = toc_sys - np.mod(toc_sys, WEEK) + tab["toe"]
    toe = np.where(toe - toc_sys > WEEK / 2, toe - WEEK, toe)
    toe = np.where(toe - toc_sys < -WEEK / 2, toe + WEEK, toe)
    return toe + shift


def usable(tab: EphTable) -> EphTable:
    """Healthy ephemerides; for Galileo the I/NAV ones (E1 single-frequency users)."""
    ok = tab["health"] == 0
    if tab.system == "E":
        codes = np.nan_to_num(tab["codes"]).astype(np.int64)
        inav = (codes & 0b101) != 0
        ok &= inav if inav.any() else True
    return tab.take(np.flatnonzero(ok))


def select(tab: EphTable, prn: np.ndarray, t: np.ndarray):
    """Index of the nearest usable ephemeris for each (prn, t) or -1, and the table used."""
    tab = usable(tab)
    ref = _toe_abs(tab)
    key = tab.prn.astype(float) * 1e10 + ref
    order = np.argsort(key, kind="stable")
    key_s = key[order]
    q = prn.astype(float) * 1e10 + t
    hi = np.clip(np.searchsorted(key_s, q), 0, max(len(key_s) - 1, 0))
    lo = np.clip(hi - 1, 0, None)
    if len(key_s) == 0:
        return np.full(prn.shape, -1), tab
    d_hi = np.abs(key_s[hi] - q)
    d_lo = np.abs(key_s[lo] - q)
    pick = np.where(d_lo < d_hi, lo, hi)
    idx = order[pick]
    good = (tab.prn[idx] == prn) & (np.abs(ref[idx] - t) <= MAX_EPH_AGE[tab.system])
    return np.where(good, idx, -1), tab


def _kepler(tab: EphTable, idx: np.ndarray, t: np.ndarray, prn: np.ndarray):
    """(pos (m,3) ECEF m, clock bias (m,) s without group delay) at GPS times t."""
    s = tab.system
    mu = {"G": MU_GPS, "J": MU_GPS, "E": MU_GAL, "C": MU_BDS}[s]
    om_e = OMEGA_E_BDS if s == "C" else OMEGA_E_GPS
    g = lambda k: tab[k][idx]
    toe = _toe_abs(tab)[idx]
    tk = t - toe
    a = g("sqrt_a") ** 2
    n = np.sqrt(mu / a**3) + g("dn")
    m = g("m0") + n * tk
    e = g("e")
    ek = m.copy()
    for _ in range(30):
        d = (ek - e * np.sin(ek) - m) / (1 - e * np.cos(ek))
        ek -= d
        if np.max(np.abs(d), initial=0) < 1e-14:
            break
    sin_e, cos_e = np.sin(ek), np.cos(ek)
    nu = np.arctan2(np.sqrt(1 - e * e) * sin_e, cos_e - e)
    phi = nu + g("omega")
    s2, c2 = np.sin(2 * phi), np.cos(2 * phi)
    u = phi + g("cus") * s2 + g("cuc") * c2
    r = a * (1 - e * cos_e) + g("crs") * s2 + g("crc") * c2
    inc = g("i0") + g("idot") * tk + g("cis") * s2 + g("cic") * c2
    x, y = r * np.cos(u), r * np.sin(u)
    toe_tow = g("toe")
    geo = (s == "C") & ((prn <= 5) | (prn >= 59))
    omega = g("omega0") + (g("omega_dot") - om_e) * tk - om_e * toe_tow
    if np.any(geo):
        # BeiDou GEO: orbit in an inertial-like frame, then rotated by -5 deg and Earth rotation
        om_geo = g("omega0") + g("omega_dot") * tk - om_e * toe_tow
        omega = np.where(geo, om_geo, omega)
    co, so = np.cos(omega), np.sin(omega)
    ci, si = np.cos(inc), np.sin(inc)
    pos = np.column_stack([x * co - y * ci * so, x * so + y * ci * co, y * si])
    if np.any(geo):
        xg, yg, zg = pos[geo].T
        sino, coso = np.sin(om_e * tk[geo]), np.cos(om_e * tk[geo])
        c5, s5 = np.cos(np.radians(-5.0)), np.sin(np.radians(-5.0))
        pos[geo] = np.column_stack([
            xg * coso + yg * sino * c5 + zg * sino * s5,
            -xg * sino + yg * coso * c5 + zg * coso * s5,
            -yg * s5 + zg * c5,
        ])
    dt = t - tab.toc[idx]
    f_rel = -2.0 * np.sqrt(mu) / C_LIGHT**2
    clk = g("af0") + g("af1") * dt + g("af2") * dt * dt + f_rel * e * g("sqrt_a") * sin_e
    return pos, clk


def _glonass_deriv(x: np.ndarray, acc: np.ndarray) -> np.ndarray:
    r2 = np.sum(x[:, :3] ** 2, axis=1)
    r3 = r2 * np.sqrt(r2)
    a = 1.5 * J2_GLO * MU_GLO * AE_GLO**2 / r2 / r3
    b = 5.0 * x[:, 2] ** 2 / r2
    c = -MU_GLO / r3 - a * (1.0 - b)
    w2 = OMEGA_E_GLO**2
    out = np.empty_like(x)
    out[:, :3] = x[:, 3:]
    out[:, 3] = (c + w2) * x[:, 0] + 2 * OMEGA_E_GLO * x[:, 4] + acc[:, 0]
    out[:, 4] = (c + w2) * x[:, 1] - 2 * OMEGA_E_GLO * x[:, 3] + acc[:, 1]
    out[:, 5] = (c - 2 * a) * x[:, 2] + acc[:, 2]
    return out


def _glonass(tab: EphTable, idx: np.ndarray, t: np.ndarray):
    g = lambda k: tab[k][idx]
    dt = t - tab.toc[idx]
    x = np.column_stack([g("x"), g("y"), g("z"), g("vx"), g("vy"), g("vz")])
    acc = np.column_stack([g("ax"), g("ay"), g("az")])
    nstep = int(np.ceil(np.max(np.abs(dt), initial=0) / 60.0)) if dt.size else 0
    if nstep:
        h = (dt / nstep)[:, None]
        for _ in range(nstep):
            k1 = _glonass_deriv(x, acc)
            k2 = _glonass_deriv(x + 0.5 * h * k1, acc)
            k3 = _glonass_deriv(x + 0.5 * h * k2, acc)
            k4 = _glonass_deriv(x + h * k3, acc)
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    clk = g("minus_tau_n") + g("gamma_n") * dt
    return x[:, :3], clk


def group_delay(tab: EphTable, idx: np.ndarray) -> np.ndarray:
    """Group delay [s] to subtract from the clock for the single-frequency code used:
    GPS/QZSS TGD (L1), Galileo BGD E5b/E1 (I/NAV, E1), BeiDou TGD1 (B1I)."""
    if tab.system in ("G", "J", "C"):
        return np.nan_to_num(tab["tgd"][idx])
    if tab.system == "E":
        return np.nan_to_num(tab["iodc"][idx])  # the BGD E5b/E1 slot of the Galileo record
    return np.zeros(idx.shape)


def sat_state(tab: EphTable, idx: np.ndarray, t: np.ndarray, prn: np.ndarray, velocity: bool = False):
    """Satellite ECEF position [m] (at signal transmit time, Earth-fixed at that instant),
    clock bias [s] (relativity and group delay applied) and optionally velocity [m/s] and
    clock drift [s/s]. ``idx`` must be valid rows of ``tab`` (from `select`)."""
    f = (lambda tt: _glonass(tab, idx, tt)) if tab.system == "R" else (lambda tt: _kepler(tab, idx, tt, prn))
    pos, clk = f(t)
    clk = clk - group_delay(tab, idx)
    if not velocity:
        return pos, clk
    h = 0.01
    p1, c1 = f(t + h)
    p0, c0 = f(t - h)
    return pos, clk, (p1 - p0) / (2 * h), (c1 - c0) / (2 * h)
