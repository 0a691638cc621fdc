"""Runs a KF-GINS YAML configuration as is: its files, time span, initial state and noise,
with the result written as KF-GINS's `.nav` at every IMU epoch."""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from givnav.errors import DataError
from givnav.gins.alignment import Alignment
from givnav.gins.engine import GinsResult, run
from givnav.io import kfgins


@dataclass
class KfginsRunReport:
    result: GinsResult
    output: Path
    imu_epochs: int
    seconds: dict  # read, filter, write

    def summary(self) -> str:
        s = self.seconds
        total = sum(s.values())
        return (f"{self.imu_epochs} IMU epochs in {total:.2f} s (read {s['read']:.2f}, filter {s['filter']:.2f}, "
                f"write {s['write']:.2f}); {self.result.summary()}")


def run_config(config, output=None) -> KfginsRunReport:
    """``config``: a path to the YAML or a `kfgins.KfginsConfig`. ``output`` defaults to
    KF-GINS's own name, ``<outputpath>/KF_GINS_Navresult.nav``."""
    cfg = config if isinstance(config, kfgins.KfginsConfig) else kfgins.read_config(config)
    t0 = time.perf_counter()
    imu = kfgins.read_imu(cfg.imu_path, cfg.imu_columns)
    gnss = kfgins.read_gnss(cfg.gnss_path)
    t_read = time.perf_counter() - t0
    # keep the interval that straddles starttime: the filter starts inside it
    keep = (imu.t > cfg.start_sow - 1.5 / cfg.imu_rate_hz) & (imu.t <= cfg.end_sow)
    if keep.sum() < 2:
        raise DataError(f"{cfg.imu_path}: no IMU data between starttime {cfg.start_sow} and endtime {cfg.end_sow} "
                        f"(the file spans {imu.t[0]:.3f}..{imu.t[-1]:.3f} s of week)")
    imu = type(imu)(imu.t[keep], imu.dtheta[keep], imu.dvel[keep], imu.name)
    gnss = gnss.select((gnss.t > cfg.start_sow) & (gnss.t <= cfg.end_sow))
    if len(gnss.t) == 0:
        raise DataError(f"{cfg.gnss_path}: no GNSS fixes between starttime {cfg.start_sow} and endtime {cfg.end_sow}")
    init = np.asarray(cfg.init)
    al = Alignment(float(cfg.start_sow), init[:3], init[3:6], init[6:9], "given (KF-GINS initpos/initvel/initatt)")
    t1 = time.perf_counter()
    res = run(imu, gnss, cfg.gins, alignment=al, output_stride=1)
    res.notes[:0] = cfg.notes
    t2 = time.perf_counter()
    out = Path(output) if output else cfg.output_dir / "KF_GINS_Navresult.nav"
    out.parent.mkdir(parents=True, exist_ok=True)
    kfgins.write_nav(out, res.t, res.llh, res.v_ned, res.rpy, week=0)
    t3 = time.perf_counter()
    return KfginsRunReport(res, out, int(res.t.size), {"read": t_read, "filter": t2 - t1, "write": t3 - t2})


def write_dataset(drive, directory, name: str = "drive") -> Path:
    """Writes a simulated drive (`givnav.sim.drive.DriveData`) in the KF-GINS layout: IMU and
    GNSS text, the truth `.nav` and a ready `kf-gins.yaml` whose initial state is the truth
    perturbed by its stated std. Returns the YAML path."""
    from givnav.gins.config import G0

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    s = drive.scenario
    week = int(drive.t[0] // 604800)
    sow = lambda t: t - week * 604800.0
    imu = drive.imu
    rows = np.column_stack([sow(imu.t), imu.dtheta, imu.dvel])
    (d / f"{name}_imu.txt").write_bytes(kfgins._core.format_table(np.ascontiguousarray(rows), [6] + [12] * 6))
    g = drive.fixes
    grow = np.column_stack([sow(g.t), np.degrees(g.llh[:, 0]), np.degrees(g.llh[:, 1]), g.llh[:, 2], g.std_ned])
    (d / f"{name}_gnss.txt").write_bytes(kfgins._core.format_table(np.ascontiguousarray(grow), [3, 11, 11, 4, 4, 4, 4]))
    step = max(1, int(round(s.imu_rate_hz / 10)))  # truth at 10 Hz, as KF-GINS's references
    # week 0 as KF-GINS writes it: the files carry seconds of week only
    kfgins.write_nav(d / f"{name}_truth.nav", sow(drive.t[::step]), drive.llh[::step], drive.v_ned[::step], drive.rpy[::step], 0)
    sp = s.imu
    lat, lon, h = drive.llh[0]
    mgal = 1e-3 * G0 / 1e-5  # mg -> mGal
    text = f"""# KF-GINS configuration written by givnav for a simulated drive ({sp.name} IMU)
imupath: "{name}_imu.txt"
gnsspath: "{name}_gnss.txt"
outputpath: "."
imudatalen: 7
imudatarate: {s.imu_rate_hz:g}
starttime: {sow(drive.t[0]):.3f}
endtime: -1
initpos: [ {np.degrees(lat):.10f}, {np.degrees(lon):.10f}, {h:.4f} ]
initvel: [ {drive.v_ned[0][0]:.4f}, {drive.v_ned[0][1]:.4f}, {drive.v_ned[0][2]:.4f} ]
initatt: [ {np.degrees(drive.rpy[0][0]):.6f}, {np.degrees(drive.rpy[0][1]):.6f}, {np.degrees(drive.rpy[0][2]):.6f} ]
initgyrbias: [ 0, 0, 0 ]
initaccbias: [ 0, 0, 0 ]
initgyrscale: [ 0, 0, 0 ]
initaccscale: [ 0, 0, 0 ]
initposstd: [ 0.05, 0.05, 0.1 ]
initvelstd: [ 0.05, 0.05, 0.05 ]
initattstd: [ 0.1, 0.1, 0.5 ]
imunoise:
  arw: [{sp.gyro_arw_deg_per_sqrt_h:g}, {sp.gyro_arw_deg_per_sqrt_h:g}, {sp.gyro_arw_deg_per_sqrt_h:g}]
  vrw: [{sp.accel_vrw_m_s_per_sqrt_h:g}, {sp.accel_vrw_m_s_per_sqrt_h:g}, {sp.accel_vrw_m_s_per_sqrt_h:g}]
  gbstd: [{sp.gyro_bias_deg_per_h:g}, {sp.gyro_bias_deg_per_h:g}, {sp.gyro_bias_deg_per_h:g}]
  abstd: [{sp.accel_bias_mg * mgal:g}, {sp.accel_bias_mg * mgal:g}, {sp.accel_bias_mg * mgal:g}]
  gsstd: [{sp.gyro_scale_ppm:g}, {sp.gyro_scale_ppm:g}, {sp.gyro_scale_ppm:g}]
  asstd: [{sp.accel_scale_ppm:g}, {sp.accel_scale_ppm:g}, {sp.accel_scale_ppm:g}]
  corrtime: {sp.corr_time_h:g}
antlever: [ {s.lever_arm_m[0]:g}, {s.lever_arm_m[1]:g}, {s.lever_arm_m[2]:g} ]
"""
    y = d / f"{name}.yaml"
    y.write_text(text)
    return y
