"""IMU increments synthesised from a known 6-DoF motion, exactly as the strapdown
mechanization models them: body angular rate w_ib^b and specific force f^b in FRD, integrated
over each sample interval by 3-point Gauss-Legendre quadrature. Noise-free increments
navigate back to the motion (tested to < 1 mm over 300 s at 200 Hz).

A motion is a callable ``motion(t) -> Motion`` giving, at times t, north/east/up offsets from
a reference point [m] with their first and second derivatives, and roll/pitch/yaw [rad] with
their rates -- all analytic, because finite differences of geodetic coordinates lose the
millimetres this has to keep. The offsets map onto the ellipsoid as
lat = lat0 + n / (M0 + h0), lon = lon0 + e / ((N0 + h0) cos lat0), h = h0 + u."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from givnav import rotations
from givnav.imulog import ImuLog

OMEGA_E = 7.2921151467e-5
_A, _E2 = 6378137.0, 6.69437999014e-3
_GL = (np.array([-np.sqrt(0.6), 0.0, np.sqrt(0.6)]), np.array([5.0, 8.0, 5.0]) / 18.0)


@dataclass
class Motion:
    """(N,3) arrays: neu [m], neu_dot [m/s], neu_ddot [m/s^2], rpy [rad] (yaw continuous, not
    wrapped), rpy_dot [rad/s]."""

    neu: np.ndarray
    neu_dot: np.ndarray
    neu_ddot: np.ndarray
    rpy: np.ndarray
    rpy_dot: np.ndarray


def normal_gravity(lat, h):
    """WGS84 normal gravity [m/s^2], the formula of the Rust core's mechanization."""
    s2 = np.sin(lat) ** 2
    g0 = 9.7803253359 * (1 + 0.00193185265241 * s2) / np.sqrt(1 - _E2 * s2)
    return g0 + (-3.087691089e-6 + 4.397731e-9 * s2) * h + 0.721e-12 * h * h


def _radii(lat):
    """Meridian M and prime-vertical N radii and their derivatives d/dlat."""
    s, c = np.sin(lat), np.cos(lat)
    w = 1 - _E2 * s * s
    rn = _A / np.sqrt(w)
    rm = _A * (1 - _E2) / w**1.5
    drn = _A * _E2 * s * c / w**1.5
    drm = 3 * _A * (1 - _E2) * _E2 * s * c / w**2.5
    return rm, rn, drm, drn


def kinematics(motion, t, ref_llh):
    """At times t: llh (rad, rad, m), v_ned [m/s], rpy [rad], w_ib^b [rad/s], f^b [m/s^2]."""
    t = np.asarray(t, dtype=float)
    m = motion(t)
    lat0, lon0, h0 = ref_llh
    rm0, rn0, _, _ = _radii(np.array(lat0))
    km, ke = 1.0 / (rm0 + h0), 1.0 / ((rn0 + h0) * np.cos(lat0))
    n, e, u = m.neu.T
    nd, ed, ud = m.neu_dot.T
    ndd, edd, udd = m.neu_ddot.T
    lat, lon, h = lat0 + km * n, lon0 + ke * e, h0 + u
    latd, lond = km * nd, ke * ed
    rm, rn, drm, drn = _radii(lat)
    sl, cl = np.sin(lat), np.cos(lat)
    # v_N = (M + h) lat', v_E = (N + h) cos(lat) lon', v_D = -h'
    v = np.column_stack([(rm + h) * latd, (rn + h) * cl * lond, -ud])
    a = np.column_stack([
        (drm * latd + ud) * latd + (rm + h) * km * ndd,
        ((drn * latd + ud) * cl - (rn + h) * sl * latd) * lond + (rn + h) * cl * ke * edd,
        -udd,
    ])
    wie = np.column_stack([OMEGA_E * cl, 0 * lat, -OMEGA_E * sl])
    wen = np.column_stack([v[:, 1] / (rn + h), -v[:, 0] / (rm + h), -v[:, 1] * np.tan(lat) / (rn + h)])
    g_n = np.column_stack([0 * lat, 0 * lat, normal_gravity(lat, h)])
    c_nb = rotations.euler_to_dcm(m.rpy)
    f_n = a - g_n + np.cross(2 * wie + wen, v)
    f_b = np.einsum("nji,nj->ni", c_nb, f_n)
    r, p = m.rpy[:, 0], m.rpy[:, 1]
    rd, pd, yd = m.rpy_dot.T
    w_nb = np.column_stack([
        rd - yd * np.sin(p),
        pd * np.cos(r) + yd * np.sin(r) * np.cos(p),
        -pd * np.sin(r) + yd * np.cos(r) * np.cos(p),
    ])
    w_ib = w_nb + np.einsum("nji,nj->ni", c_nb, wie + wen)
    return np.column_stack([lat, lon, h]), v, m.rpy, w_ib, f_b


def synthesize(motion, t, ref_llh) -> ImuLog:
    """Noise-free increments over the intervals (t[k-1], t[k]], k >= 1 (the first sample of
    the log is t[1]), exactly consistent with the mechanization: the Rust core inverts its
    strapdown step against the true velocity and attitude at every sample, so coning and
    sculling truncation does not appear as drift (the physical integrals of `integrate` differ
    from these by that truncation: centimetres in 300 s for a swaying hand-held phone)."""
    from givnav import _core

    t = np.asarray(t, dtype=float)
    llh, v, rpy, _, _ = kinematics(motion, t, ref_llh)
    out = _core.imu_from_truth(np.ascontiguousarray(np.column_stack([t, llh, v, rpy])))
    return ImuLog(out[:, 0], out[:, 1:4], out[:, 4:7], name="synthetic")


def integrate(motion, t, ref_llh) -> ImuLog:
    """The physical increments: w_ib^b and f^b integrated over each interval by 3-point
    Gauss-Legendre quadrature (what an ideal sensor measures)."""
    t = np.asarray(t, dtype=float)
    t0, t1 = t[:-1], t[1:]
    mid, half = 0.5 * (t0 + t1), 0.5 * (t1 - t0)
    dth = np.zeros((t1.size, 3))
    dv = np.zeros((t1.size, 3))
    for x, wgt in zip(*_GL):
        _, _, _, w, f = kinematics(motion, mid + x * half, ref_llh)
        dth += (wgt * 2 * half)[:, None] * w
        dv += (wgt * 2 * half)[:, None] * f
    return ImuLog(t1, dth, dv, name="synthetic")
