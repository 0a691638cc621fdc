"""Propagation corrections: Klobuchar ionosphere, Saastamoinen troposphere, azimuth/elevation."""
from __future__ import annotations

import numpy as np

from givnav.gnss.constants import C_LIGHT, FREQ_L1

# Klobuchar defaults (RTKLIB's ion_default) for files without ION ALPHA/BETA
KLOBUCHAR_DEFAULT = np.array([0.1118e-07, -0.7451e-08, -0.5961e-07, 0.1192e-06,
                              0.1167e06, -0.2294e06, -0.1311e06, 0.1049e07])


def az_el(rx_llh: np.ndarray, los_ecef: np.ndarray):
    """Azimuth and elevation [rad] of unit line-of-sight vectors ``los_ecef`` (m,3) seen
    from receivers at ``rx_llh`` (m,3)."""
    lat, lon = rx_llh[:, 0], rx_llh[:, 1]
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    e = -so * los_ecef[:, 0] + co * los_ecef[:, 1]
    n = -sl * co * los_ecef[:, 0] - sl * so * los_ecef[:, 1] + cl * los_ecef[:, 2]
    u = cl * co * los_ecef[:, 0] + cl * so * los_ecef[:, 1] + sl * los_ecef[:, 2]
    az = np.mod(np.arctan2(e, n), 2 * np.pi)
    el = np.arcsin(np.clip(u, -1, 1))
    return az, el


def klobuchar(t_gps: np.ndarray, rx_llh: np.ndarray, az: np.ndarray, el: np.ndarray, coeffs=None) -> np.ndarray:
    """L1 ionospheric delay [m] (IS-GPS-200 §20.3.3.5.2.5), vectorised."""
    a = KLOBUCHAR_DEFAULT if coeffs is None or not np.any(coeffs) else np.asarray(coeffs)
    alpha, beta = a[:4], a[4:]
    el_sc = el / np.pi
    psi = 0.0137 / (el_sc + 0.11) - 0.022
    phi_i = rx_llh[:, 0] / np.pi + psi * np.cos(az)
    phi_i = np.clip(phi_i, -0.416, 0.416)
    lam_i = rx_llh[:, 1] / np.pi + psi * np.sin(az) / np.cos(phi_i * np.pi)
    phi_m = phi_i + 0.064 * np.cos((lam_i - 1.617) * np.pi)
    t = np.mod(43200.0 * lam_i + t_gps, 86400.0)
    f = 1.0 + 16.0 * (0.53 - el_sc) ** 3
    amp = np.maximum(0.0, alpha[0] + phi_m * (alpha[1] + phi_m * (alpha[2] + phi_m * alpha[3])))
    per = np.maximum(72000.0, beta[0] + phi_m * (beta[1] + phi_m * (beta[2] + phi_m * beta[3])))
    x = 2 * np.pi * (t - 50400.0) / per
    delay = np.where(np.abs(x) < 1.57, 5e-9 + amp * (1 + x * x * (-0.5 + x * x / 24.0)), 5e-9)
    return C_LIGHT * f * delay


def iono_scale(freq_hz) -> np.ndarray:
    """Factor taking an L1 ionospheric delay to another frequency ((f_L1/f)^2)."""
    return (FREQ_L1 / np.asarray(freq_hz, dtype=float)) ** 2


def saastamoinen(rx_llh: np.ndarray, el: np.ndarray, humidity: float = 0.7) -> np.ndarray:
    """Slant tropospheric delay [m] from the standard atmosphere (RTKLIB's tropmodel)."""
    h = np.clip(rx_llh[:, 2], -100.0, 1e4)
    hgt = np.maximum(h, 0.0)
    pres = 1013.25 * (1.0 - 2.2557e-5 * hgt) ** 5.2568
    temp = 15.0 - 6.5e-3 * hgt + 273.16
    e = 6.108 * humidity * np.exp((17.15 * temp - 4684.0) / (temp - 38.45))
    z = np.pi / 2.0 - np.maximum(el, 1e-3)
    trph = 0.0022768 * pres / (1.0 - 0.00266 * np.cos(2.0 * rx_llh[:, 0]) - 0.00028 * hgt / 1e3) / np.cos(z)
    trpw = 0.002277 * (1255.0 / temp + 0.05) * e / np.cos(z)
    out = trph + trpw
    return np.where((rx_llh[:, 2] < -100.0) | (rx_llh[:, 2] > 1e4) | (el <= 0), 0.0, out)
