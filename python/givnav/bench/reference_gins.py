"""A straightforward numpy implementation of the same GNSS/INS filter, one IMU epoch per
Python iteration with dense 21x21 matrices: the peer the Rust core is benchmarked against,
and a readable cross-check of its equations. Not for production use."""
from __future__ import annotations

import numpy as np

from givnav import _core

OMEGA_E = _core.OMEGA_E
A, E2 = 6378137.0, 6.69437999014e-3


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def _exp(phi):
    th = np.linalg.norm(phi)
    k = _skew(phi)
    if th < 1e-8:
        return np.eye(3) + k + 0.5 * k @ k
    return np.eye(3) + np.sin(th) / th * k + (1 - np.cos(th)) / th**2 * k @ k


def run_reference(imu: np.ndarray, gnss: np.ndarray, init, config, n_epochs: int):
    """Runs `n_epochs` IMU epochs of the filter (`config` a `GinsConfig`); returns the final
    (llh, v_ned, P)."""
    from givnav.units import DEG

    spec = config.imu
    lat, lon, h, vn, ve, vd, r, p, y = init
    llh = np.array([lat, lon, h])
    v = np.array([vn, ve, vd])
    c = _core.euler_to_dcm(np.array([[r, p, y]]))[0]
    P = np.eye(21) * 1e-2
    T = spec.corr_time_h * 3600.0
    q = np.zeros(21)
    q[3:6] = (spec.accel_vrw_m_s_per_sqrt_h / 60.0) ** 2
    q[6:9] = (spec.gyro_arw_deg_per_sqrt_h * DEG / 60.0) ** 2
    q[9:] = 2 / T * 1e-8
    gi = 0
    for k in range(1, n_epochs):
        dt = imu[k, 0] - imu[k - 1, 0]
        dth, dv = imu[k, 1:4], imu[k, 4:7]
        sl, cl = np.sin(llh[0]), np.cos(llh[0])
        rm = A * (1 - E2) / (1 - E2 * sl * sl) ** 1.5
        rn = A / np.sqrt(1 - E2 * sl * sl)
        wie = np.array([OMEGA_E * cl, 0, -OMEGA_E * sl])
        wen = np.array([v[1] / (rn + llh[2]), -v[0] / (rm + llh[2]), -v[1] * sl / cl / (rn + llh[2])])
        g = np.array([0, 0, _core.normal_gravity(llh[0], llh[2])])
        f_n = c @ (dv + 0.5 * np.cross(dth, dv))
        v_new = v + f_n + (g - np.cross(2 * wie + wen, v)) * dt
        vm = 0.5 * (v + v_new)
        llh = llh + np.array([vm[0] / (rm + llh[2]), vm[1] / ((rn + llh[2]) * cl), -vm[2]]) * dt
        v = v_new
        c = _exp(-(wie + wen) * dt) @ c @ _exp(dth)
        F = np.zeros((21, 21))
        F[0:3, 3:6] = np.eye(3)
        F[3:6, 6:9] = _skew(c @ dv / dt)
        F[3:6, 12:15] = c
        F[3:6, 18:21] = c @ np.diag(dv / dt)
        F[6:9, 6:9] = -_skew(wie + wen)
        F[6:9, 9:12] = -c
        F[6:9, 15:18] = -c @ np.diag(dth / dt)
        F[9:, 9:] = -np.eye(12) / T
        Phi = np.eye(21) + F * dt
        P = Phi @ P @ Phi.T + np.diag(q) * dt
        if gi < len(gnss) and gnss[gi, 0] <= imu[k, 0]:
            H = np.zeros((3, 21))
            H[:, :3] = np.eye(3)
            z = np.array([(llh[0] - gnss[gi, 1]) * (rm + llh[2]), (llh[1] - gnss[gi, 2]) * (rn + llh[2]) * cl, -(llh[2] - gnss[gi, 3])])
            R = np.diag(gnss[gi, 4:7] ** 2)
            S = H @ P @ H.T + R
            K = P @ H.T @ np.linalg.inv(S)
            x = K @ z
            I_KH = np.eye(21) - K @ H
            P = I_KH @ P @ I_KH.T + K @ R @ K.T
            llh = llh - np.array([x[0] / (rm + llh[2]), x[1] / ((rn + llh[2]) * cl), -x[2]])
            v = v - x[3:6]
            c = _exp(x[6:9]) @ c
            gi += 1
    return llh, v, P
