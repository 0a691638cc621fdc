"""Runs a KF-GINS YAML configuration as is: its files, time span, initial state and noise,
with the result written as KF-GINS's `.nav` at every IMU epoch."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from givnav.errors import DataError
from givnav.gins.alignment import Alignment
from givnav.gins.engine import GinsResult, clock_wanted, priors_wanted, run
from givnav.gins.kfgins_config import KfginsConfig, read_config
from givnav.io import kfgins


@dataclass
class KfginsRunReport:
    output: Path
    imu_epochs: int
    seconds: dict  # read, filter, write (streamed runs: read+filter+write under "stream")
    counters: dict
    notes: list
    updates: np.ndarray
    #: the whole result where the run held the log in memory (smoothing), else None
    result: GinsResult | None = None
    outputs: list = field(default_factory=list)
    peak_rss_mib: float | None = None

    def summary(self) -> str:
        s = self.seconds
        total = sum(s.values())
        parts = ", ".join(f"{k} {v:.2f}" for k, v in s.items())
        pos = self.updates[self.updates[:, 1] == 0] if len(self.updates) else self.updates
        acc = int((pos[:, 2] != 0).sum()) if len(pos) else 0
        text = f"{self.imu_epochs} IMU epochs in {total:.2f} s ({parts}); position updates {acc}/{len(pos)} accepted"
        if self.result is not None:
            text += f"; {self.result.summary()}"
        return text


def _windowed(cfg, imu, gnss):
    # keep the interval that straddles starttime: the filter starts inside it
    keep = (imu.t > cfg.start_sow - 1.5 / cfg.imu_rate_hz) & (imu.t <= cfg.end_sow)
    if keep.sum() < 2:
        raise DataError(f"{cfg.imu_path}: no IMU data between starttime {cfg.start_sow} and endtime {cfg.end_sow} "
                        f"(the file spans {imu.t[0]:.3f}..{imu.t[-1]:.3f} s of week)")
    return type(imu)(imu.t[keep], imu.dtheta[keep], imu.dvel[keep], imu.name)


def run_config(config, output=None, overrides: dict | None = None, chunk_rows: int = 100_000) -> KfginsRunReport:
    """``config``: a path to the YAML or a `KfginsConfig`. ``output`` defaults to
    KF-GINS's own name, ``<outputpath>/KF_GINS_Navresult.nav``. ``overrides``: GinsConfig
    keys on top of the YAML's (e.g. ``smooth=True``).

    The log is streamed: read in chunks of `chunk_rows` lines, filtered and written as it goes,
    so memory does not grow with its length. Smoothing and the time-offset search need the
    whole log and hold it in memory (the smoother's nodes spill to disk)."""
    cfg = config if isinstance(config, KfginsConfig) else read_config(config)
    gcfg = cfg.gins.with_(**(overrides or {}))
    notes = list(cfg.notes)
    out = Path(output) if output else cfg.output_dir / "KF_GINS_Navresult.nav"
    t0 = time.perf_counter()
    gnss = kfgins.read_gnss(cfg.gnss_path)
    gnss = gnss.select((gnss.t > cfg.start_sow) & (gnss.t <= cfg.end_sow))
    if len(gnss.t) == 0:
        raise DataError(f"{cfg.gnss_path}: no GNSS fixes between starttime {cfg.start_sow} and endtime {cfg.end_sow}")
    init = np.asarray(cfg.init)
    al = Alignment(float(cfg.start_sow), init[:3], init[3:6], init[6:9], "given (KF-GINS initpos/initvel/initatt)")
    # the clock search and the smoother need the whole log in memory; otherwise it streams
    if gcfg.smooth or clock_wanted(gcfg, gnss)[0] or priors_wanted(gcfg, gnss)[0]:
        return _run_in_memory(cfg, gcfg, gnss, al, out, notes, t0)
    return _run_streamed(cfg, gcfg, gnss, al, out, notes, t0, chunk_rows)


def _run_in_memory(cfg, gcfg, gnss, al, out: Path, notes: list, t0: float) -> KfginsRunReport:
    imu = _windowed(cfg, kfgins.read_imu(cfg.imu_path, cfg.imu_columns, notes=notes), gnss)
    t1 = time.perf_counter()
    res = run(imu, gnss, gcfg, alignment=al, output_stride=1)
    res.notes[:0] = notes
    t2 = time.perf_counter()
    sol = res.solution()
    kfgins.write_nav(out, sol.t, sol.llh, sol.v_ned, sol.rpy, week=0)
    outputs = [out]
    if res.smoothed is not None:
        fwd = out.with_name(f"{out.stem}.forward{out.suffix}")
        kfgins.write_nav(fwd, res.t, res.llh, res.v_ned, res.rpy, week=0)
        outputs.append(fwd)
    t3 = time.perf_counter()
    return KfginsRunReport(out, int(res.t.size), {"read": t1 - t0, "filter": t2 - t1, "write": t3 - t2}, res.counters,
                           res.notes, res.updates, res, outputs, _peak_rss_mib())


def _run_streamed(cfg, gcfg, gnss, al, out: Path, notes: list, t0: float, chunk_rows: int) -> KfginsRunReport:
    from givnav import _core
    from givnav.errors import Damaged
    from givnav.io.atomic import atomic_open
    from givnav.io.textrows import iter_row_chunks

    stream = _core.GinsStream(float(al.t0), al.as_init(), gcfg.to_core(), 1.0 / cfg.imu_rate_hz, None)
    pos, vel = gnss.core_arrays(gcfg.use_velocity)
    stream.push_gnss(pos)
    if len(vel):
        stream.push_gnss_vel(vel)
    dmg = Damaged(cfg.imu_path)
    last_t = -np.inf
    t_ref = None
    n = 0
    lo = cfg.start_sow - 1.5 / cfg.imu_rate_hz
    with atomic_open(out, "wb") as f:
        for rows, lines in iter_row_chunks(cfg.imu_path, 7, "sow dtheta_x dtheta_y dtheta_z dvel_x dvel_y dvel_z",
                                           chunk_rows, notes=notes):
            t = rows[:, 0]
            # times must increase across the whole file, chunk boundaries included
            inc = np.empty(len(t), bool)
            prev = np.maximum.accumulate(np.concatenate([[last_t], t[:-1]]))
            inc[:] = t > prev
            for k in np.flatnonzero(~inc):
                dmg.skip(int(lines[k]), f"time {t[k]!r} does not increase")
            rows = rows[inc]
            if len(rows):
                last_t = max(last_t, float(rows[-1, 0]))
            rows = rows[(rows[:, 0] > lo) & (rows[:, 0] <= cfg.end_sow)]
            if not len(rows):
                continue
            if gcfg.imu_time_offset_s or gcfg.imu_clock_rate_ppm:
                # the IMU clock as configured, from the first sample in the window (as the in-memory
                # path's ImuLog.retimed after _windowed)
                t_ref = float(rows[0, 0]) if t_ref is None else t_ref
                rows = rows.copy()
                rows[:, 0] += gcfg.imu_time_offset_s + gcfg.imu_clock_rate_ppm * 1e-6 * (rows[:, 0] - t_ref)
            nav = stream.push_imu(np.ascontiguousarray(rows))
            n += len(nav)
            if len(nav):
                f.write(kfgins.nav_bytes(nav[:, 0], nav[:, 1:4], nav[:, 4:7], nav[:, 7:10], week=0))
    dmg.report(notes)
    if n == 0:
        raise DataError(f"{cfg.imu_path}: no IMU data between starttime {cfg.start_sow} and endtime {cfg.end_sow}")
    counters = dict(stream.counters())
    t1 = time.perf_counter()
    return KfginsRunReport(out, n, {"stream": t1 - t0}, counters, notes, stream.take_updates(), None, [out], _peak_rss_mib())


def _peak_rss_mib() -> float | None:
    try:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    except (ImportError, OSError):
        return None


def write_dataset(drive, directory, name: str = "drive") -> Path:
    """Writes a simulated drive (`givnav.sim.drive.DriveData`) in the KF-GINS layout: IMU and
    GNSS text, the truth `.nav` and a ready `kf-gins.yaml` whose initial state is the truth
    perturbed by its stated std. Returns the YAML path."""
    from givnav.units import G0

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
