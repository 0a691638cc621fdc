"""A car drive with a known trajectory, an IMU synthesised from it and RTK-grade GNSS fixes:
the accuracy and throughput test bed for the GNSS/IMU filter (issue 4: 1 h at 200 Hz with a
tactical-grade IMU, 1 Hz fixes). Written in the KF-GINS formats by `givnav.io.kfgins`, so the
same data runs through KF-GINS and `givnav gins --kfgins`.

The path is an epicycle (a 7.5 km loop with 60 m wiggles, 10-22 m/s) over gentle hills, with
body roll and pitch following the road plus a small sway; all derivatives are analytic."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from givnav import geodesy, rotations
from givnav.gins import GnssFixes, ImuLog
from givnav.gins.config import TACTICAL, ImuSpec
from givnav.sim.imu_synth import Motion, kinematics, synthesize
from givnav.units import G0



@dataclass
class DriveScenario:
    duration_s: float = 3600.0
    imu_rate_hz: float = 200.0
    gnss_rate_hz: float = 1.0
    ref_llh_deg: tuple = (30.5284, 114.3557, 21.0)
    imu: ImuSpec = TACTICAL
    #: RTK fix noise (white) N, E, D [m]
    rtk_std_m: tuple = (0.01, 0.01, 0.02)
    #: GNSS antenna in the body frame (FRD) [m]
    lever_arm_m: tuple = (0.2, -0.1, -1.2)
    #: GPS time of the first sample [s]
    t0_gps: float = 2200 * 604800.0 + 100000.0


@dataclass
class DriveData:
    scenario: DriveScenario
    t: np.ndarray  # truth times at the IMU rate (GPS s)
    llh: np.ndarray  # rad, rad, m
    v_ned: np.ndarray
    rpy: np.ndarray
    imu: ImuLog
    fixes: GnssFixes
    #: the sensor errors drawn for this run: bg rad/s, ba m/s^2, sg, sa
    sensor_errors: dict


def drive_motion(t):
    """North/east/up [m] and roll/pitch/yaw [rad] with analytic derivatives (see module)."""
    w1, w2, w3 = 2 * np.pi / 480.0, 2 * np.pi / 61.0, 2 * np.pi / 150.0
    a, b, hu = 1200.0, 60.0, 6.0
    s1, c1, s2, c2 = np.sin(w1 * t), np.cos(w1 * t), np.sin(w2 * t), np.cos(w2 * t)
    n = a * (1 - c1) - b * c2
    nd = a * w1 * s1 + b * w2 * s2
    ndd = a * w1**2 * c1 + b * w2**2 * c2
    e = a * s1 + b * s2
    ed = a * w1 * c1 + b * w2 * c2
    edd = -a * w1**2 * s1 - b * w2**2 * s2
    u = hu * np.sin(w3 * t)
    ud = hu * w3 * np.cos(w3 * t)
    udd = -hu * w3**2 * np.sin(w3 * t)
    sp2 = nd**2 + ed**2
    yaw = _continuous_yaw(t, nd, ed)
    yd = (nd * edd - ed * ndd) / sp2
    sp = np.sqrt(sp2)
    # pitch follows the road grade; roll leans into turns a little and sways
    pitch = np.arctan2(ud, sp)
    spd = (nd * ndd + ed * edd) / sp
    pd = (udd * sp - ud * spd) / (sp2 + ud**2)
    roll = 0.01 * np.sin(t / 2.0) + 0.02 * np.tanh(yd * 5.0)
    # d/dt tanh(5 yd) needs yd': differentiate the turn rate analytically
    nddd = -a * w1**3 * s1 - b * w2**3 * s2
    eddd = -a * w1**3 * c1 - b * w2**3 * c2
    ydd = ((nd * eddd - ed * nddd) * sp2 - (nd * edd - ed * ndd) * 2 * (nd * ndd + ed * edd)) / sp2**2
    rd = 0.005 * np.cos(t / 2.0) + 0.02 * 5.0 * ydd / np.cosh(yd * 5.0) ** 2
    c = np.column_stack
    return Motion(c([n, e, u]), c([nd, ed, ud]), c([ndd, edd, udd]), c([roll, pitch, yaw]), c([rd, pd, yd]))


def _continuous_yaw(t, nd, ed):
    """Course angle without 2 pi jumps at any set of times (not only sorted, dense ones):
    the wrapped angle plus the whole turns the loop has made by time t."""
    # the loop's course is pi/2 - w1 t; the wiggle (slower than the loop) moves it by less
    # than a quarter turn, so rounding the difference to that course finds the branch
    w1 = 2 * np.pi / 480.0
    mean = np.pi / 2 - w1 * np.asarray(t)
    yaw = np.arctan2(ed, nd)
    return yaw + 2 * np.pi * np.round((mean - yaw) / (2 * np.pi))


def simulate_drive(s: DriveScenario | None = None, seed: int = 0) -> DriveData:
    s = s or DriveScenario()
    rng = np.random.default_rng(seed)
    ref = (np.radians(s.ref_llh_deg[0]), np.radians(s.ref_llh_deg[1]), float(s.ref_llh_deg[2]))
    dt = 1.0 / s.imu_rate_hz
    tr = np.arange(int(round(s.duration_s * s.imu_rate_hz)) + 1) * dt
    clean = synthesize(drive_motion, tr, ref)
    llh, v, rpy, _, _ = kinematics(drive_motion, tr, ref)
    sp = s.imu
    deg = np.pi / 180.0
    bg = rng.normal(0, sp.gyro_bias_deg_per_h * deg / 3600.0, 3)
    ba = rng.normal(0, sp.accel_bias_mg * 1e-3 * G0, 3)
    sg = rng.normal(0, sp.gyro_scale_ppm * 1e-6, 3)
    sa = rng.normal(0, sp.accel_scale_ppm * 1e-6, 3)
    arw = sp.gyro_arw_deg_per_sqrt_h / 60.0 * deg
    vrw = sp.accel_vrw_m_s_per_sqrt_h / 60.0
    n = clean.t.size
    dth = clean.dtheta * (1 + sg) + bg * dt + rng.normal(0, arw * np.sqrt(dt), (n, 3))
    dvel = clean.dvel * (1 + sa) + ba * dt + rng.normal(0, vrw * np.sqrt(dt), (n, 3))
    t_gps = s.t0_gps + tr
    imu = ImuLog(t_gps[1:], dth, dvel, name=f"{sp.name}-drive-sim")
    # RTK fixes of the antenna: IMU position + C_nb * lever arm, with white noise
    step = int(round(s.imu_rate_hz / s.gnss_rate_hz))
    k = np.arange(step, tr.size, step)
    c_nb = rotations.euler_to_dcm(rpy[k])
    lever_ned = c_nb @ np.asarray(s.lever_arm_m, float)
    ant = _offset_ned(llh[k], lever_ned + rng.normal(0, s.rtk_std_m, (k.size, 3)))
    std = np.tile(np.asarray(s.rtk_std_m, float), (k.size, 1))
    fixes = GnssFixes(t_gps[k], ant, std)
    return DriveData(s, t_gps, llh, v, rpy, imu, fixes, {"bg": bg, "ba": ba, "sg": sg, "sa": sa})


def _offset_ned(llh, d_ned):
    """Geodetic positions moved by NED offsets [m] (exact through ECEF)."""
    enu = rotations.ned_to_enu(d_ned)
    out = np.empty_like(llh)
    for i in range(0, llh.shape[0], 4096):  # rows carry their own reference point
        sl = slice(i, i + 4096)
        rot = geodesy.enu_rotation(llh[sl])  # (n,3,3) ECEF -> ENU
        ecef = geodesy.llh_to_ecef(llh[sl]) + np.einsum("nji,nj->ni", rot, enu[sl])
        out[sl] = geodesy.ecef_to_llh(ecef)
    return out
