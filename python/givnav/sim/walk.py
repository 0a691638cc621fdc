"""A pedestrian loop around a sports ground, with an IMU synthesised from it and GNSS
position/velocity fixes whose errors follow the paper's Table 1 (Hi1105 SPP: E 5.58 m,
N 6.04 m, U 15.9 m), time-correlated as multipath and atmosphere make them.

This is the position-level simulator (the raw-RINEX and RGB-D levels are separate work):
it exercises the GNSS/IMU filter with the sensor figures the paper states.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from givnav import _core, geodesy, rotations
from givnav.gins import GnssFixes, ImuLog
from givnav.gins.config import BMI260, ImuSpec
from givnav.trajectory import Frame, Trajectory
from givnav.units import G0

OMEGA_E = 7.2921151467e-5


@dataclass
class WalkScenario:
    name: str = "open"
    #: semi-axes of the loop [m]: a basketball court is 28 x 15 m, a football field 105 x 68 m
    half_length_m: float = 14.0
    half_width_m: float = 7.5
    speed_mps: float = 1.3
    laps: float = 3.0
    imu_rate_hz: float = 100.0
    gnss_rate_hz: float = 1.0
    ref_llh_deg: tuple = (34.75, 113.65, 110.0)
    spp_std_enu_m: tuple = (5.5779, 6.0365, 15.9024)  # paper Table 1
    spp_corr_time_s: float = 20.0
    vel_std_mps: float = 0.3
    imu: ImuSpec = BMI260


@dataclass
class WalkData:
    truth: Trajectory  # LLH at the IMU rate
    imu: ImuLog
    fixes: GnssFixes
    spp: Trajectory  # the same fixes as a trajectory (the 'satellite positioning' solution)


def _loop(s: WalkScenario, t: np.ndarray):
    """Ellipse walked at a near-constant speed: ENU position, velocity, acceleration, yaw."""
    a, b = s.half_length_m, s.half_width_m
    perim = np.pi * (3 * (a + b) - np.sqrt((3 * a + b) * (a + 3 * b)))
    w = 2 * np.pi * s.speed_mps / perim
    th = w * t
    e, n = a * np.cos(th), b * np.sin(th)
    ve, vn = -a * w * np.sin(th), b * w * np.cos(th)
    ae, an = -a * w * w * np.cos(th), -b * w * w * np.sin(th)
    return np.column_stack([e, n, 0 * e]), np.column_stack([ve, vn, 0 * e]), np.column_stack([ae, an, 0 * e])


def simulate_walk(s: WalkScenario, seed: int = 0, t0_gps: float = 1.3e9) -> WalkData:
    rng = np.random.default_rng(seed)
    a, b = s.half_length_m, s.half_width_m
    perim = np.pi * (3 * (a + b) - np.sqrt((3 * a + b) * (a + 3 * b)))  # Ramanujan
    dur = s.laps * perim / s.speed_mps
    dt = 1.0 / s.imu_rate_hz
    t = np.arange(0.0, dur, dt)
    ref = np.array([np.radians(s.ref_llh_deg[0]), np.radians(s.ref_llh_deg[1]), s.ref_llh_deg[2]])
    pos, vel, acc = _loop(s, t)
    llh = geodesy.ecef_to_llh(geodesy.enu_to_ecef(pos, ref))
    # IMU synthesis at interval midpoints (second-order accurate increments)
    tm = t[1:] - 0.5 * dt
    pm, vm, am = _loop(s, tm)
    llh_m = geodesy.ecef_to_llh(geodesy.enu_to_ecef(pm, ref))
    lat = llh_m[:, 0]
    v_ned = rotations.enu_to_ned(vm)
    a_ned = rotations.enu_to_ned(am)
    rm = np.array([_core.radii(x)[0] for x in lat[:: max(1, len(lat) // 50)]]).mean()
    rn = np.array([_core.radii(x)[1] for x in lat[:: max(1, len(lat) // 50)]]).mean()
    h = llh_m[:, 2]
    wie = np.column_stack([OMEGA_E * np.cos(lat), 0 * lat, -OMEGA_E * np.sin(lat)])
    wen = np.column_stack([v_ned[:, 1] / (rn + h), -v_ned[:, 0] / (rm + h), -v_ned[:, 1] * np.tan(lat) / (rn + h)])
    g = np.array([_core.normal_gravity(lat[0], h[0])])
    f_ned = a_ned + np.cross(2 * wie + wen, v_ned) - np.column_stack([0 * lat, 0 * lat, np.full(lat.size, g[0])])
    yaw_m = np.pi / 2 - np.arctan2(vm[:, 1], vm[:, 0])
    yaw_rate = np.gradient(np.unwrap(yaw_m), tm)
    cy, sy = np.cos(yaw_m), np.sin(yaw_m)
    # C_bn for a level body with heading yaw: rotate NED vectors into FRD
    to_b = lambda v: np.column_stack([cy * v[:, 0] + sy * v[:, 1], -sy * v[:, 0] + cy * v[:, 1], v[:, 2]])
    f_b = to_b(f_ned)
    w_b = to_b(wie + wen) + np.column_stack([0 * lat, 0 * lat, yaw_rate])
    # BMI260 errors: turn-on biases (a draw within the datasheet range), scale, white noise
    sp = s.imu
    bg = rng.normal(0, 0.3, 3) * sp.gyro_bias_deg_per_h / 3600.0 * np.pi / 180.0
    ba = rng.normal(0, 0.3, 3) * sp.accel_bias_mg * 1e-3 * G0
    sg = rng.normal(0, 1.0, 3) * sp.gyro_scale_ppm * 1e-6
    sa = rng.normal(0, 1.0, 3) * sp.accel_scale_ppm * 1e-6
    arw = sp.gyro_arw_deg_per_sqrt_h / 60.0 * np.pi / 180.0  # rad/sqrt(s)
    vrw = sp.accel_vrw_m_s_per_sqrt_h / 60.0
    n = tm.size
    dth = (w_b * (1 + sg) + bg) * dt + rng.normal(0, arw * np.sqrt(dt), (n, 3))
    dv = (f_b * (1 + sa) + ba) * dt + rng.normal(0, vrw * np.sqrt(dt), (n, 3))
    imu = ImuLog(t0_gps + t[1:], dth, dv, name="bmi260-sim")
    truth = Trajectory(t0_gps + t, llh, Frame.llh(), vel=vel, name="truth")
    # GNSS: first-order Gauss-Markov errors per ENU axis with the Table 1 std
    tg = np.arange(2.0, dur - 1.0, 1.0 / s.gnss_rate_hz)
    pg, vg, _ = _loop(s, tg)
    phi = np.exp(-1.0 / (s.gnss_rate_hz * s.spp_corr_time_s))
    err = np.zeros((tg.size, 3))
    std = np.asarray(s.spp_std_enu_m)
    err[0] = rng.normal(0, std)
    for k in range(1, tg.size):  # a short recursive filter over ~1e3 fixes
        err[k] = phi * err[k - 1] + rng.normal(0, std * np.sqrt(1 - phi * phi))
    llh_g = geodesy.ecef_to_llh(geodesy.enu_to_ecef(pg + err, ref))
    vel_enu = vg + rng.normal(0, s.vel_std_mps, vg.shape)
    cov = np.zeros((tg.size, 3, 3))
    cov[:, [0, 1, 2], [0, 1, 2]] = std**2
    spp = Trajectory(t0_gps + tg, llh_g, Frame.llh(), vel=vel_enu, cov=cov, name="spp")
    # the simulator's own velocity noise: a stated std, as a receiver's would be
    fixes = replace(GnssFixes.from_trajectory(spp, default_vel_std_mps=s.vel_std_mps), vel_std_assumed=False)
    return WalkData(truth, imu, fixes, spp)
