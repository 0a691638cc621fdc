"""A GNSS-only position-velocity smoother: SPP positions and Doppler velocities (each with its
own covariance) fused by a constant-velocity Kalman filter on ECEF, then a Rauch-Tung-Striebel
backward pass. Innovations beyond the 99.9 % chi-square gate are left out (phone multipath).
Process noise: white acceleration of `accel_psd` [m^2/s^3] per axis -- a dynamics prior (a
car's or a walker's manoeuvres, ~1 m/s^2 over a second), not fitted to any truth."""
from __future__ import annotations

import numpy as np

#: chi-square 99.9 % quantiles, 3 dof
GATE_3DOF = 16.27
#: this many position fixes gated out in a row restart the position from the fix
RESET_AFTER = 5


def smooth_pv(t, ecef, cov_ecef, vel, vel_cov, accel_psd: float = 1.0, backward: bool = True):
    """(ecef (E,3), cov (E,3,3), vel (E,3), used (E,) bool): filtered or smoothed states at
    every epoch; NaN before the first solved epoch. Inputs as `SppResult` holds them."""
    n = len(t)
    x = np.full((n, 6), np.nan)
    P = np.full((n, 6, 6), np.nan)
    xp_all = np.full((n, 6), np.nan)
    Pp_all = np.full((n, 6, 6), np.nan)
    used = np.zeros(n, bool)
    xk = None
    rejected = 0
    for k in range(n):
        has_p = np.isfinite(ecef[k]).all() and np.isfinite(cov_ecef[k]).all()
        has_v = np.isfinite(vel[k]).all() and np.isfinite(vel_cov[k]).all()
        if xk is None:
            if not has_p:
                continue
            xk = np.concatenate([ecef[k], vel[k] if has_v else np.zeros(3)])
            Pk = np.zeros((6, 6))
            Pk[:3, :3] = cov_ecef[k]
            Pk[3:, 3:] = vel_cov[k] if has_v else np.eye(3) * 100.0
            xp, Pp = xk.copy(), Pk.copy()
        else:
            dt = t[k] - t[k - 1]
            F = np.eye(6)
            F[:3, 3:] = np.eye(3) * dt
            Q = np.zeros((6, 6))
            Q[:3, :3] = np.eye(3) * accel_psd * dt**3 / 3
            Q[:3, 3:] = Q[3:, :3] = np.eye(3) * accel_psd * dt**2 / 2
            Q[3:, 3:] = np.eye(3) * accel_psd * dt
            xp = F @ xk
            Pp = F @ Pk @ F.T + Q
            xk, Pk = xp.copy(), Pp.copy()
            for ok, z, R, sl in ((has_p, ecef[k], cov_ecef[k], slice(0, 3)), (has_v, vel[k], vel_cov[k], slice(3, 6))):
                if not ok:
                    continue
                H = np.zeros((3, 6))
                H[:, sl] = np.eye(3)
                nu = z - H @ xk
                S = H @ Pk @ H.T + R
                try:
                    Si = np.linalg.inv(S)
                except np.linalg.LinAlgError:
                    continue
                if nu @ Si @ nu > GATE_3DOF:
                    if sl.start == 0:
                        rejected += 1
                        if rejected >= RESET_AFTER:
                            # the fixes keep disagreeing: the filter has lost them, not the
                            # reverse; restart the position from this fix
                            xk[:3], Pk[:3, :], Pk[:, :3] = z, 0.0, 0.0
                            Pk[:3, :3] = R
                            rejected = 0
                            used[k] = True
                    continue
                if sl.start == 0:
                    rejected = 0
                K = Pk @ H.T @ Si
                xk = xk + K @ nu
                IKH = np.eye(6) - K @ H
                Pk = IKH @ Pk @ IKH.T + K @ R @ K.T
                if sl.start == 0:
                    used[k] = True
        x[k], P[k], xp_all[k], Pp_all[k] = xk, Pk, xp, Pp
    if backward:
        valid = np.flatnonzero(np.isfinite(x[:, 0]))
        for a, b in zip(valid[-2::-1], valid[:0:-1]):
            dt = t[b] - t[a]
            F = np.eye(6)
            F[:3, 3:] = np.eye(3) * dt
            try:
                G = P[a] @ F.T @ np.linalg.inv(Pp_all[b])
            except np.linalg.LinAlgError:
                continue
            x[a] = x[a] + G @ (x[b] - xp_all[b])
            P[a] = P[a] + G @ (P[b] - Pp_all[b]) @ G.T
    return x[:, :3], P[:, :3, :3], x[:, 3:], used
