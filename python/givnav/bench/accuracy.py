"""The GNSS/IMU accuracy matrix (`givnav bench --accuracy`): every case the project can score
against what the filter did not use, one row each, beside the figure of the committed
baseline (`givnav/bench/accuracy_baseline.json`, the previous release's) and the change.

Cases (each skipped with its reason when its data are absent):

* ``rtkx.*``: the real consumer drive (ICM-45686 MEMS + RTK, ../shared/data/gins/rtkx_drive0708);
  ``*.given`` rows on the time tags and with the preset's priors as given (the default estimates
  the IMU clock and refines the sensor priors from the log: `estimate_time_offset`,
  `sensor_priors_from_data`)
  with and without NHC, with the default preset and with the chip's, causal / EKF / RTS-smoothed,
  GNSS outages `60:15` and the peer's `40:45:15`: mean and max horizontal drift at the outage
  ends against the withheld fixes (for the smoothed solution, which the next fix pins at the
  end, also ``drift_max_rms``: the RMS over the outages of each one's largest error); and the
  whole run's accepted share and antenna RMS.
* ``comma2k19``: real phone-grade IMU + u-blox against the segment's fused reference pose.
* ``kfgins_ds2``: the KF-GINS-format set in ../shared has no IMU log: the row says so.
* ``walk.<scenario>.s<seed>``: simulated walks of the paper's experiment (every scenario,
  seeds 1-12 unless asked otherwise) through `givnav run` without the camera: GNSS/IMU RMSE
  against the simulator's truth, beside SPP's.
* ``fusion.<scenario>.s<seed>``: the same walks with the VO-level simulator's VO (`[vo]
  simulate`, keyframes with scale and heading drift) through the visual AKF (eq. 12-13):
  causal and smoothed fused RMSE, the aligned VO's and GNSS/IMU's, and the ratios issue #26
  scores (causal fused / GNSS/IMU, smoothed fused / the better input).
* ``drive.sim``: the simulated KF-GINS car drive (tactical IMU, RTK): horizontal RMSE.

Lower is better for every figure except ``accepted``; `change_pct` is (new - base) / base.
Rows carry ``noise_pct``: the run-to-run spread below which a change is not a change (0 for
these deterministic runs; the threshold of `regressions` is 1 %)."""
from __future__ import annotations

import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from givnav.bench.harness import data_path

RTKX_MOUNTING = (-179.364, 6.760, -174.612)  # the author's rotation in givnav's convention (PROVENANCE)
RTKX_LEVER = (0.0, -0.05, 0.0)
WALK_SCENARIOS = ("open", "obstructed", "field-open", "field-obstructed", "poor-camera")
BASELINE = Path(__file__).resolve().with_name("accuracy_baseline.json")  # shipped in the wheel
#: GinsConfig keys set on every case (`givnav bench --accuracy --gins KEY=VALUE`): a change
#: tried across the whole matrix before it becomes a default
OVERRIDES: dict = {}
#: the same for the visual AKF's keys (VisualFusionConfig) on the fusion rows (`--fusion KEY=VALUE`)
FUSION_OVERRIDES: dict = {}
#: ... and SppConfig keys on the simulated walks' SPP, walk and fusion rows (`--spp KEY=VALUE`)
SPP_OVERRIDES: dict = {}


def _cfg(**kw):
    from givnav.gins import GinsConfig

    return GinsConfig(**{**kw, **OVERRIDES})


@dataclass
class Row:
    case: str
    metric: str
    value: float | None
    unit: str = "m"
    note: str = ""
    seconds: float = 0.0

    def as_dict(self) -> dict:
        return {"case": self.case, "metric": self.metric, "value": self.value, "unit": self.unit, "note": self.note,
                "seconds": round(self.seconds, 2)}


def _skip(case: str, why: str) -> Row:
    return Row(case, "-", None, "", f"skipped: {why}")


def rtkx_rows(schedules=("60:15", "40:45:15")):
    """The real drive: preset x NHC x estimator x outage schedule."""
    from givnav import gins
    from givnav.fixes import GnssFixes
    from givnav.gins.outages import antenna_errors, run_with_outages
    from givnav.io import load
    from givnav.io.imu import read_imu

    root = data_path("gins", "rtkx_drive0708")
    if root is None or not root.exists():
        yield _skip("rtkx", f"data not found: {root}")
        return
    imu = read_imu(root / "imu_1934.csv")
    fixes = GnssFixes.from_trajectory(load(root / "gnss_1934_sf.pos"))
    for preset in ("icm45686", "bmi260"):
        base = _cfg(imu=preset, mounting_rpy_deg=RTKX_MOUNTING, lever_arm_m=RTKX_LEVER)
        t0 = time.perf_counter()
        r = gins.run(imu, fixes, base)
        _, d = antenna_errors(r.forward, fixes, RTKX_LEVER)
        secs = time.perf_counter() - t0
        yield Row(f"rtkx.{preset}.full", "accepted", float(r.accepted_fraction), "share", seconds=secs)
        yield Row(f"rtkx.{preset}.full", "antenna_rms_h", float(np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2))), seconds=secs)
        for nhc in (True, False):
            for est in ("causal", "ekf", "smoothed"):
                cfg = base.with_(nhc=nhc, adaptive=est != "ekf", smooth=est == "smoothed")
                for sch in schedules:
                    t0 = time.perf_counter()
                    rep = run_with_outages(imu, fixes, cfg, schedule=sch)
                    s = rep.summary()
                    tag = "_smoothed" if est == "smoothed" else ""
                    case = f"rtkx.{preset}.{'nhc' if nhc else 'no_nhc'}.{est}.{sch}"
                    secs = time.perf_counter() - t0
                    yield Row(case, "drift_end_mean", s[f"drift_end_mean_m{tag}"], seconds=secs)
                    yield Row(case, "drift_end_max", s[f"drift_end_max_m{tag}"], seconds=secs)
                    if est == "smoothed":
                        yield Row(case, "drift_max_rms", s["drift_max_rms_m_smoothed"], seconds=secs)
        # the time tags and the preset's priors as given (the defaults before this release):
        # what the log's own clock and priors estimates change
        given = base.with_(estimate_time_offset=False, sensor_priors_from_data=False)
        t0 = time.perf_counter()
        r = gins.run(imu, fixes, given)
        _, d = antenna_errors(r.forward, fixes, RTKX_LEVER)
        secs = time.perf_counter() - t0
        yield Row(f"rtkx.{preset}.full.given", "accepted", float(r.accepted_fraction), "share", seconds=secs)
        yield Row(f"rtkx.{preset}.full.given", "antenna_rms_h", float(np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2))),
                  seconds=secs)
        for nhc in (True, False):
            for sch in schedules:
                t0 = time.perf_counter()
                s = run_with_outages(imu, fixes, given.with_(nhc=nhc), schedule=sch).summary()
                case = f"rtkx.{preset}.{'nhc' if nhc else 'no_nhc'}.causal.{sch}.given"
                secs = time.perf_counter() - t0
                yield Row(case, "drift_end_mean", s["drift_end_mean_m"], seconds=secs)
                yield Row(case, "drift_end_max", s["drift_end_max_m"], seconds=secs)


def comma2k19_rows():
    from givnav import gins
    from givnav.evaluation import evaluate
    from givnav.fixes import GnssFixes
    from givnav.imulog import ImuLog
    from givnav.io import comma2k19

    seg = data_path("gins", "comma2k19_ex1")
    if seg is None or not seg.exists():
        yield _skip("comma2k19", f"data not found: {seg}")
        return
    t0 = time.perf_counter()
    t, g, a = comma2k19.read_imu(seg)
    fixes = GnssFixes.from_trajectory(comma2k19.read_ublox(seg), default_std_m=(2.0, 2.0, 30.0))
    r = gins.run(ImuLog.from_rates(t, g, a), fixes, _cfg(imu="bmi260"))
    truth = comma2k19.read_truth(seg)
    m = evaluate(r.trajectory(at=fixes.t), truth)
    yield Row("comma2k19", "rmse_h", m["rmse_m"]["h"], seconds=time.perf_counter() - t0)


def kfgins_rows():
    d = data_path("gins", "kfgins_matlab_ds2")
    if d is None or not d.exists():
        yield _skip("kfgins_ds2", f"data not found: {d}")
        return
    yield _skip("kfgins_ds2", "the set has GNSS and truth but no IMU log (PROVENANCE): nothing for the GNSS/IMU filter to run on")


def _run_jobs(job_fn, jobs: list, workers: int):
    """The rows of every job, across `workers` processes when more than one, in job order."""
    if workers > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(workers) as ex:
            for rows in ex.map(job_fn, jobs):
                yield from rows
    else:
        for j in jobs:
            yield from job_fn(j)


def walk_rows(seeds=range(1, 13), scenarios=WALK_SCENARIOS, workers: int = 2):
    """Simulated walks through `givnav run` (SPP -> GNSS/IMU, no camera), scored on the truth."""
    jobs = [(sc, int(s), dict(OVERRIDES), dict(SPP_OVERRIDES)) for sc in scenarios for s in seeds]
    yield from _run_jobs(_walk_job, jobs, workers)


def _walk_job(job) -> list:
    key, seed, overrides, spp = job
    t0 = time.perf_counter()
    m = _simulated_run(key, seed, overrides, None, spp)
    secs = time.perf_counter() - t0
    case = f"walk.{key}.s{seed}"
    rows = [Row(case, f"{sol}_rmse_h", m[sol], seconds=secs) for sol in ("gnss_imu", "spp") if sol in m]
    # the level apart from the shape: a causal filter holds the fixes' early error in its level
    # for as long as it takes to follow them, where the SPP's own mean error over the walk is
    # the level any estimate from these fixes shares
    rows += [Row(case, f"{sol}_offset_h", m["offset"][sol]) for sol in ("gnss_imu", "spp") if sol in m["offset"]]
    # the heading against the simulator's attitude: a filter whose position holds can still
    # have lost its heading (weakly observable on a walk at constant speed)
    rows += [Row(case, f"gnss_imu_yaw_{k}_deg", m[f"gnss_imu_yaw_{k}_deg"], unit="deg") for k in ("rmse", "max")
             if f"gnss_imu_yaw_{k}_deg" in m]
    return rows


def _simulated_run(key: str, seed: int, gins_overrides: dict, fusion: dict | None, spp_overrides: dict) -> dict:
    """{solution: horizontal RMSE [m]} (and the GNSS/IMU's yaw RMSE and largest error [deg],
    ``gnss_imu_yaw_rmse_deg`` / ``_max_deg``) of a simulated walk through `givnav run`: without the
    camera when `fusion` is None, else with the VO-level simulator's VO and these [fusion] keys;
    `gins_overrides` are set on its [gins] section, `spp_overrides` (SppConfig keys) on [gnss]."""
    from givnav.pipeline import load_config, run_chain
    from givnav.sim import scenario as sc

    with tempfile.TemporaryDirectory(prefix="givnav-acc-") as tmp:
        scenario = sc.SCENARIOS[key]()
        sim = sc.build(scenario, seed=seed)
        toml = sc.write(sim, Path(tmp), frames=False)
        cfg, base = load_config(toml)
        for section in ("vo", "fusion"):
            cfg.pop(section, None)
        if fusion is not None:
            cfg["vo"] = {"simulate": "dim" if key == "poor-camera" else "open", "seed": seed}
            cfg["fusion"] = {"mode": "akf", "smoothed": True, **fusion}
        cfg.setdefault("gins", {}).update(gins_overrides)
        cfg["gnss"].update(spp_overrides)  # the SPP's keys sit in [gnss]
        cfg.setdefault("run", {})["cache"] = ""
        res = run_chain(cfg, base, Path(tmp) / "out", plots=False)
    out = {k: v["rmse_m"]["h"] for k, v in res.metrics.items()}
    # the error's offset (its mean over the run), horizontal: rmse^2 = offset^2 + std^2 (eq. 14)
    out["offset"] = {k: float(np.sqrt(max(v["rmse_m"]["h"] ** 2 - v["std_m"]["h"] ** 2, 0.0))) for k, v in res.metrics.items()}
    att = res.metrics.get("gnss_imu", {}).get("attitude")
    if att:
        out["gnss_imu_yaw_rmse_deg"], out["gnss_imu_yaw_max_deg"] = att["rmse_deg"]["yaw"], att["max_deg"]["yaw"]
    return out


def fusion_rows(seeds=range(1, 13), scenarios=WALK_SCENARIOS, workers: int = 2):
    """The simulated walks with a VO-level VO through the visual AKF, causal and smoothed."""
    jobs = [(sc, int(s), dict(OVERRIDES), dict(FUSION_OVERRIDES), dict(SPP_OVERRIDES)) for sc in scenarios for s in seeds]
    yield from _run_jobs(_fusion_job, jobs, workers)


def _fusion_job(job) -> list:
    key, seed, overrides, fusion, spp = job
    t0 = time.perf_counter()
    m = _simulated_run(key, seed, overrides, fusion, spp)
    secs = time.perf_counter() - t0
    case = f"fusion.{key}.s{seed}"
    # gnss_imu_smoothed: the RTS-smoothed GNSS/IMU the smoothed fusion runs against
    rows = [Row(case, f"{sol}_rmse_h", m[sol], seconds=secs)
            for sol in ("fused", "fused_smoothed", "vo", "gnss_imu", "gnss_imu_smoothed") if sol in m]
    if {"fused", "fused_smoothed", "vo", "gnss_imu"} <= set(m):
        rows.append(Row(case, "fused_over_gnss_imu", m["fused"] / m["gnss_imu"], unit="ratio"))
        rows.append(Row(case, "smoothed_over_best", m["fused_smoothed"] / min(m["vo"], m["gnss_imu"]), unit="ratio"))
    # the level of each error apart from its shape: every one of these draws its level from
    # the same GNSS fixes (the alignment's translation, the filter's), and no fusion of them
    # removes what the fixes share over the walk
    rows += [Row(case, f"{sol}_offset_h", m["offset"][sol]) for sol in ("fused_smoothed", "vo", "gnss_imu", "gnss_imu_smoothed")
             if sol in m["offset"]]
    return rows


def drive_rows(duration_s: float = 1200.0, seed: int = 2):
    from givnav import gins, geodesy
    from givnav.gins.config import TACTICAL
    from givnav.sim.drive import DriveScenario, simulate_drive

    t0 = time.perf_counter()
    d = simulate_drive(DriveScenario(duration_s=duration_s), seed=seed)
    al = gins.Alignment(d.t[0], d.llh[0], d.v_ned[0], d.rpy[0], "given")
    cfg = _cfg(imu=TACTICAL, adaptive=False, gate_chi2=0.0, lever_arm_m=d.scenario.lever_arm_m,
               init_pos_std_m=(0.05, 0.05, 0.1), init_vel_std_mps=(0.05,) * 3, init_att_std_deg=(0.1, 0.1, 0.5))
    r = gins.run(d.imu, d.fixes, cfg, alignment=al)
    ref = d.llh[0]
    est = geodesy.ecef_to_enu(geodesy.llh_to_ecef(r.llh), ref)
    tru = geodesy.ecef_to_enu(geodesy.llh_to_ecef(d.llh), ref)
    err = est - np.column_stack([np.interp(r.t, d.t, tru[:, i]) for i in range(3)])
    yield Row("drive.sim", "rmse_h", float(np.sqrt(np.mean(err[:, 0] ** 2 + err[:, 1] ** 2))), seconds=time.perf_counter() - t0)
    yaw = np.unwrap(d.rpy[:, 2])
    dyaw = np.degrees(np.angle(np.exp(1j * (r.rpy[:, 2] - np.interp(r.t, d.t, yaw)))))
    yield Row("drive.sim", "yaw_rmse_deg", float(np.sqrt(np.mean(dyaw ** 2))), unit="deg")


GROUPS = {"rtkx": rtkx_rows, "comma2k19": comma2k19_rows, "kfgins": kfgins_rows, "walks": walk_rows, "fusion": fusion_rows,
          "drive": drive_rows}


def run_matrix(groups=None, seeds=range(1, 13), workers: int = 2, progress=None):
    """Every row of the chosen groups (default all)."""
    for g in groups or list(GROUPS):
        fn = GROUPS[g]
        rows = fn(seeds=seeds, workers=workers) if g in ("walks", "fusion") else fn()
        for row in rows:
            if progress:
                progress(row)
            yield row


def load_baseline(path=None) -> dict:
    p = Path(path) if path else BASELINE
    if not p.exists():
        return {}
    doc = json.loads(p.read_text())
    return {(r["case"], r["metric"]): r["value"] for r in doc.get("rows", [])}


def compare(rows: list, baseline: dict) -> list:
    """Rows as dicts with ``baseline`` and ``change_pct`` (worse is positive, for `accepted` too)."""
    out = []
    for r in rows:
        d = r.as_dict()
        b = baseline.get((r.case, r.metric))
        d["baseline"] = b
        if b is not None and r.value is not None and b != 0:
            ch = 100.0 * (r.value - b) / abs(b)
            d["change_pct"] = round(-ch if r.metric == "accepted" else ch, 2)
        else:
            d["change_pct"] = None
        out.append(d)
    return out


def regressions(compared: list, threshold_pct: float = 1.0) -> list:
    return [d for d in compared if d["change_pct"] is not None and d["change_pct"] > threshold_pct]


def format_table(compared: list) -> str:
    lines = ["| case | metric | value | baseline | change |", "|---|---|---|---|---|"]
    for d in compared:
        v = "-" if d["value"] is None else f"{d['value']:.4g}"
        b = "-" if d["baseline"] is None else f"{d['baseline']:.4g}"
        c = "-" if d["change_pct"] is None else f"{d['change_pct']:+.1f} %"
        lines.append(f"| {d['case']} | {d['metric']} | {v} | {b} | {c}{' ' + d['note'] if d['note'] else ''} |")
    return "\n".join(lines)


def _shape(rmse: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """The error about its mean (eq. 14's STD) from its RMSE and offset: rmse^2 = offset^2 + shape^2."""
    return np.sqrt(np.maximum(rmse ** 2 - offset ** 2, 0.0))


def summary(compared: list) -> dict:
    """Group means of the walks' GNSS/IMU (issue #24's targets; its error's offset -- the mean
    error over a walk -- and shape, beside the SPP's own offset) and the fusion rows' ratios
    (issue #26's: worst, mean, and the runs over its bound), and the fusion rows' errors split
    into offset (the mean error over a walk) and shape (the error about it): means of each, the
    share of the smoothed fused result's squared error that is offset, how many of its losses to
    the better input are the offset's alone, and its mean beside the RTS-smoothed GNSS/IMU's it
    runs on (and the runs it is worse than that input)."""
    s = {}
    for grp, keys in (("open", ("open", "field-open")), ("obstructed", ("obstructed", "field-obstructed"))):
        walks = [d for d in compared if d["case"].startswith("walk.") and d["metric"] == "gnss_imu_rmse_h"
                 and d["case"].split(".")[1] in keys]
        v = [d["value"] for d in walks]
        b = [d["baseline"] for d in walks if d["baseline"] is not None]
        if v:
            s[f"walks_{grp}_gnss_imu_mean"] = float(np.mean(v))
        off = {(d["case"], d["metric"]): d["value"] for d in compared if d["case"].startswith("walk.")
               and d["metric"] in ("gnss_imu_offset_h", "spp_offset_h") and d["case"].split(".")[1] in keys}
        cases = [d["case"] for d in walks]
        if v and all((c, f"{x}_offset_h") in off for c in cases for x in ("gnss_imu", "spp")):
            gi_off = np.array([off[(c, "gnss_imu_offset_h")] for c in cases])
            s[f"walks_{grp}_gnss_imu_offset_mean"] = float(gi_off.mean())
            s[f"walks_{grp}_gnss_imu_shape_mean"] = float(np.mean(_shape(np.asarray(v), gi_off)))
            s[f"walks_{grp}_spp_offset_mean"] = float(np.mean([off[(c, "spp_offset_h")] for c in cases]))
        if b and len(b) == len(v):
            s[f"walks_{grp}_gnss_imu_mean_baseline"] = float(np.mean(b))
    yaw_max = [d["value"] for d in compared if d["case"].startswith("walk.") and d["metric"] == "gnss_imu_yaw_max_deg"]
    if yaw_max:
        # a heading off by more than 30 deg is outside the error-state filter's small-angle model
        s["walks_gnss_imu_yaw_rmse_mean_deg"] = float(np.mean([d["value"] for d in compared if d["case"].startswith("walk.")
                                                               and d["metric"] == "gnss_imu_yaw_rmse_deg"]))
        s["walks_gnss_imu_yaw_over_30deg"] = int(np.sum(np.asarray(yaw_max) > 30.0))
    by = {(d["case"], d["metric"]): d["value"] for d in compared if d["case"].startswith("fusion.")}
    cases = sorted({c for c, m in by if m == "smoothed_over_best"})
    sols = ("fused_smoothed", "vo", "gnss_imu")
    if cases and all((c, f"{x}_offset_h") in by for c in cases for x in sols):
        # the smoothed fused result's squared error that is its offset, and the runs it loses to
        # the better input with a shape (the error about its mean) no worse than that input's:
        # lost on the offset alone
        # the RTS-smoothed GNSS/IMU too where its rows are there (baselines before it lack them)
        split = sols + tuple(x for x in ("gnss_imu_smoothed",)
                             if all((c, f"{x}_{m}_h") in by for c in cases for m in ("rmse", "offset")))
        rms = {x: np.array([by[(c, f"{x}_rmse_h")] for c in cases]) for x in split}
        off = {x: np.array([by[(c, f"{x}_offset_h")] for c in cases]) for x in split}
        shape = {x: _shape(rms[x], off[x]) for x in split}
        s["fusion_smoothed_offset_share"] = float(np.sum(off["fused_smoothed"] ** 2) / np.sum(rms["fused_smoothed"] ** 2))
        for x in split:
            s[f"fusion_{x}_offset_mean_m"] = float(off[x].mean())
            s[f"fusion_{x}_shape_mean_m"] = float(shape[x].mean())
        vo_better = rms["vo"] <= rms["gnss_imu"]
        best_shape = np.where(vo_better, shape["vo"], shape["gnss_imu"])
        lost = rms["fused_smoothed"] > np.minimum(rms["vo"], rms["gnss_imu"])
        s["fusion_smoothed_runs_over_best"] = int(lost.sum())
        s["fusion_smoothed_lost_on_offset_alone"] = int(np.sum(lost & (shape["fused_smoothed"] <= best_shape)))
        if "gnss_imu_smoothed" in off:
            # the level the batch answer's two inputs give, each from the same fixes: the smaller
            # of the two on each walk is what a fusion that always knew which was better would
            # reach; the walks where the smoothed fused level is below both are where the VO and
            # the smoothed navigation together pin the level better than either
            smaller = np.minimum(off["vo"], off["gnss_imu_smoothed"])
            s["fusion_smaller_input_offset_mean_m"] = float(smaller.mean())
            s["fusion_smoothed_offset_below_both_inputs"] = int(np.sum(off["fused_smoothed"] < smaller))
    if cases and all((c, "gnss_imu_smoothed_rmse_h") in by for c in cases):
        # the smoothed fusion against the input it runs on, the RTS-smoothed GNSS/IMU, which
        # draws on every fix as the smoother does: what the VO adds to the batch answer
        fs = np.array([by[(c, "fused_smoothed_rmse_h")] for c in cases])
        gis = np.array([by[(c, "gnss_imu_smoothed_rmse_h")] for c in cases])
        s["fusion_fused_smoothed_mean_m"] = float(fs.mean())
        s["fusion_gnss_imu_smoothed_mean_m"] = float(gis.mean())
        s["fusion_smoothed_runs_over_gnss_imu_smoothed"] = int(np.sum(fs > gis))
    for metric, bound in (("fused_over_gnss_imu", 1.0), ("smoothed_over_best", 1.05)):
        v = [d["value"] for d in compared if d["metric"] == metric and d["value"] is not None]
        if v:
            s[f"fusion_{metric}_worst"] = float(np.max(v))
            s[f"fusion_{metric}_mean"] = float(np.mean(v))
            # the bounds: causal fused below GNSS/IMU, smoothed within 5 % of the better input
            a = np.asarray(v)
            if bound == 1.0:
                s[f"fusion_{metric}_runs_not_below_1"] = int(np.sum(a >= bound))
            else:
                s[f"fusion_{metric}_runs_over_{bound:g}"] = int(np.sum(a > bound))
    return s
