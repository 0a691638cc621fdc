"""The whole chain: readers -> SPP -> GNSS/IMU filter -> VO -> alignment -> visual fusion ->
evaluation, driven by one configuration table (``givnav run CONFIG.toml``).

Every stage that has its inputs runs; one whose stream is missing is skipped and named in the
report. Every stage's trajectory is written (CSV, TUM, KML), with ``report.md``,
``metrics.json`` and plots. Relative paths are taken from the configuration file's folder.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from givnav.errors import ConfigError, DataError, GivnavError
from givnav.progress import silent
from givnav.trajectory import Trajectory

SECTIONS = {"run", "gnss", "imu", "gins", "vo", "fusion", "truth"}


@dataclass
class ChainResult:
    name: str
    group: str
    out_dir: Path
    trajectories: dict = field(default_factory=dict)  # stage -> Trajectory
    metrics: dict = field(default_factory=dict)  # stage -> evaluate() output
    skipped: dict = field(default_factory=dict)  # stage -> reason
    notes: list = field(default_factory=list)
    seconds: dict = field(default_factory=dict)
    alignment: object = None
    record: dict | None = None


def _need(table: dict, key: str, section: str, what: str):
    if key not in table:
        raise ConfigError(f"[{section}] {key}: missing; expected {what}")
    return table[key]


def _path(base: Path, v, section: str, key: str) -> Path:
    if not isinstance(v, str):
        raise ConfigError(f"[{section}] {key}: expected a path string, got {type(v).__name__}")
    p = Path(v)
    p = p if p.is_absolute() else base / p
    if not p.exists():
        raise ConfigError(f"[{section}] {key}: {p} does not exist")
    return p


def load_config(path) -> tuple:
    """(config dict, base folder) from a TOML file; unknown sections are an error."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python < 3.11
        import tomli as tomllib
    p = Path(path)
    try:
        cfg = tomllib.loads(p.read_text())
    except OSError as e:
        raise ConfigError(f"{p}: cannot read: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{p}: not valid TOML: {e}") from None
    bad = set(cfg) - SECTIONS
    if bad:
        raise ConfigError(f"{p}: unknown section(s) {sorted(bad)}; expected some of {sorted(SECTIONS)}")
    return cfg, p.resolve().parent


def _stage_gnss(cfg, base, res, progress):
    from givnav.io import load

    g = cfg.get("gnss")
    if not g:
        res.skipped["spp"] = "no [gnss] section"
        return None
    if "solution" in g:
        tr = load(_path(base, g["solution"], "gnss", "solution"))
        tr.name = "spp"
        return tr
    if g.get("format") == "comma2k19":
        from givnav.io import comma2k19

        tr = comma2k19.read_ublox(_path(base, _need(g, "segment", "gnss", "a comma2k19 segment folder"), "gnss", "segment"))
        tr.name = "spp"
        return tr
    from givnav.gnss import SppConfig, read_nav, read_obs, solve_spp

    obs = _path(base, _need(g, "obs", "gnss", "a RINEX observation file (or 'solution' / format = 'comma2k19')"), "gnss", "obs")
    navs = g.get("nav")
    if navs is None:
        raise ConfigError("[gnss] nav: missing; expected a RINEX navigation file or a list of them")
    navs = [navs] if isinstance(navs, str) else list(navs)
    nav_paths = [_path(base, n, "gnss", "nav") for n in navs]
    from givnav.gnss.gnsslogger import is_gnsslogger, read_gnsslogger

    o = read_gnsslogger(obs) if is_gnsslogger(obs) else read_obs(obs)
    n = read_nav(*nav_paths)
    precise = None
    if g.get("sp3"):
        from givnav.gnss.sp3 import read_sp3

        precise = read_sp3(_path(base, g["sp3"], "gnss", "sp3"))
    scfg = (SppConfig.smartphone if g.get("phone", False) else SppConfig)(
        systems=g.get("systems", "GRECJ"), elevation_mask_deg=float(g.get("elevation_mask_deg", 10.0)))
    sol = solve_spp(o, n, scfg, precise=precise)
    res.notes.append(f"SPP [{sol.systems}]: {sol.summary()}")
    tr = sol.to_trajectory()
    tr.name = "spp"
    return tr


def _stage_imu(cfg, base, res, truth):
    from givnav.gins import ImuLog

    m = cfg.get("imu")
    if not m:
        return None, "no [imu] section"
    fmt = m.get("format", "csv")
    if fmt == "comma2k19":
        from givnav.io import comma2k19

        t, g, a = comma2k19.read_imu(_path(base, _need(m, "segment", "imu", "a comma2k19 segment folder"), "imu", "segment"))
        return ImuLog.from_rates(t, g, a, name="comma2k19"), None
    if fmt == "csv":
        p = _path(base, _need(m, "file", "imu", "a CSV with t, gx, gy, gz [rad/s], ax, ay, az [m/s^2]"), "imu", "file")
        try:
            a = np.loadtxt(p, delimiter=",", comments="#", skiprows=int(m.get("skip_rows", 1)))
        except ValueError as e:
            raise ConfigError(f"[imu] file {p}: {e}") from None
        if a.ndim != 2 or a.shape[1] < 7:
            raise ConfigError(f"[imu] file {p}: expected 7 columns t, gx, gy, gz, ax, ay, az; got shape {a.shape}")
        return ImuLog.from_rates(a[:, 0], a[:, 1:4], a[:, 4:7], name=p.stem), None
    raise ConfigError(f"[imu] format: {fmt!r} is not one of 'csv', 'comma2k19'")


def _stage_truth(cfg, base):
    from givnav.io import load

    t = cfg.get("truth")
    if not t:
        return None
    if t.get("format") == "comma2k19":
        from givnav.io import comma2k19

        return comma2k19.read_truth(_path(base, _need(t, "segment", "truth", "a comma2k19 segment folder"), "truth", "segment"))
    tr = load(_path(base, _need(t, "file", "truth", "a trajectory file (.csv, .pos, .nav, .tum)"), "truth", "file"))
    tr.name = "truth"
    return tr


def _stage_vo(cfg, base, res, truth, progress):
    v = cfg.get("vo")
    if not v:
        return None, "no [vo] section"
    if "file" in v:
        from givnav.io import load

        tr = load(_path(base, v["file"], "vo", "file"))
        from givnav.trajectory import Frame

        tr.frame = Frame.local("camera")
        return tr, None
    if "sequence" in v:
        from givnav.vo import VoConfig, load_camera, open_sequence, run_vo

        seq_dir = _path(base, v["sequence"], "vo", "sequence")
        seq = open_sequence(seq_dir, fps=float(v.get("fps", 30.0)))
        if "intrinsics" in v:
            cam = load_camera(_path(base, v["intrinsics"], "vo", "intrinsics"))
        else:
            from givnav.commands.vo import default_camera

            cam = default_camera(seq_dir, seq)
        vres = run_vo(seq, cam, VoConfig.from_dict(v.get("tracker", {})), progress=progress)
        res.notes.append(f"VO: {vres.summary()}")
        return vres.trajectory(), None
    if "simulate" in v:
        if truth is None:
            return None, "[vo] simulate needs a [truth] trajectory to follow"
        from givnav.sim.vo import VoErrorModel, simulate_vo

        model = {"open": VoErrorModel.xtion_open, "dim": VoErrorModel.xtion_dim}.get(v["simulate"])
        if model is None:
            raise ConfigError(f"[vo] simulate: {v['simulate']!r} is not 'open' or 'dim'")
        ref = tuple(truth.to_llh().pos[0])
        res.notes.append("VO simulated from the truth trajectory (VO-level model: keyframes, scale, heading drift)")
        return simulate_vo(truth.to_enu(ref), model(), seed=int(v.get("seed", 0))), None
    raise ConfigError("[vo]: expected one of 'sequence' (RGB-D frames), 'file' (VO/ORB-SLAM2 trajectory) or 'simulate'")


def run_chain(cfg: dict, base: Path, out_dir=None, progress=silent, plots: bool = True) -> ChainResult:
    """Runs every stage the configuration has inputs for and writes the output folder."""
    from givnav import gins
    from givnav.evaluation import evaluate
    from givnav.evaluation.report import run_record
    from givnav.fusion import VisualFusionConfig, align_segments, fuse, vo_velocity_updates
    from givnav.gins import GinsConfig, GnssFixes

    meta = cfg.get("run", {})
    out = Path(out_dir or meta.get("output", "givnav-run"))
    out = out if out.is_absolute() else Path.cwd() / out
    out.mkdir(parents=True, exist_ok=True)
    res = ChainResult(meta.get("name", out.name), meta.get("group", "default"), out)
    clock = time.perf_counter

    stage = _StageLog(progress)
    t0 = clock()
    stage("reading truth and GNSS; SPP")
    truth = _stage_truth(cfg, base)
    spp = _stage_gnss(cfg, base, res, progress)
    res.seconds["spp"] = clock() - t0
    if spp is not None:
        res.trajectories["spp"] = spp

    t0 = clock()
    stage("GNSS/IMU filter")
    imu, why = _stage_imu(cfg, base, res, truth)
    gi = None
    gi_cfg = GinsConfig.from_dict(cfg.get("gins", {}))
    if imu is None:
        res.skipped["gnss_imu"] = why
    elif spp is None:
        res.skipped["gnss_imu"] = "no GNSS positions"
    else:
        from givnav.fusion import check_overlap

        check_overlap(Trajectory(imu.t, np.zeros((len(imu.t), 3)), spp.frame, name="imu"), spp, "IMU log and GNSS fixes")
        std = tuple(cfg.get("gnss", {}).get("default_std_m", (3.0, 3.0, 6.0)))
        fixes = GnssFixes.from_trajectory(spp, default_std_m=std)
        gres = gins.run(imu, fixes, gi_cfg)
        res.notes.append(f"GNSS/IMU: {gres.summary()}")
        gi = gres.trajectory(at=spp.t)
        res.trajectories["gnss_imu"] = gi
    res.seconds["gnss_imu"] = clock() - t0

    t0 = clock()
    stage("visual odometry")
    vo, why = _stage_vo(cfg, base, res, truth, progress)
    res.seconds["vo"] = clock() - t0
    nav = gi if gi is not None else spp
    fcfg_d = dict(cfg.get("fusion", {}))
    mode = fcfg_d.pop("mode", "akf")
    align_mode = fcfg_d.pop("align", "se3")
    window = fcfg_d.pop("align_window_s", None)
    if mode not in ("akf", "vo_velocity", "both"):
        raise ConfigError(f"[fusion] mode: {mode!r} is not 'akf', 'vo_velocity' or 'both'")
    fcfg = VisualFusionConfig.from_dict(fcfg_d)
    t0 = clock()
    stage("alignment and visual fusion")
    if vo is None:
        res.skipped["fused"] = why
    elif nav is None:
        res.skipped["fused"] = "no navigation solution to align VO to"
    else:
        ref = tuple(nav.to_llh().pos[0])
        # align to the integrated navigation when there is one: it is smoother than SPP
        vo_enu, fits, skipped = align_segments(vo, nav, mode=align_mode, window_s=window, ref_llh=ref)
        for s, why_s in skipped.items():
            res.notes.append(f"VO segment {s} not aligned: {why_s}")
        res.alignment = next(iter(fits.values()))
        res.notes.append(f"VO alignment: {res.alignment.summary()}")
        res.trajectories["vo"] = vo_enu
        if mode in ("akf", "both"):
            fr = fuse(nav, vo_enu, fcfg, ref_llh=ref)
            res.notes.append(f"visual AKF: {fr.summary()}")
            res.trajectories["fused"] = fr.fused
        if mode in ("vo_velocity", "both"):
            if imu is None or spp is None:
                res.skipped["fused_vo_velocity"] = "needs the IMU and GNSS streams"
            else:
                extra = vo_velocity_updates(vo_enu)
                vres = gins.run(imu, GnssFixes.from_trajectory(spp), gi_cfg, velocity_updates=extra)
                res.trajectories["fused_vo_velocity"] = vres.trajectory(at=spp.t)
                res.notes.append(f"GNSS/IMU + VO velocity ({len(extra)} updates): {vres.summary()}")
    res.seconds["fusion"] = clock() - t0

    stage("evaluation, report and plots")
    _write_outputs(res, truth, plots)
    stage.done()
    return res


class _StageLog:
    """Reports 'stage k/5: what' through the progress callable."""

    N = 5

    def __init__(self, progress):
        self.progress = progress
        self.k = 0

    def __call__(self, what: str) -> None:
        self.progress(self.k, self.N, f"stage {self.k + 1}/{self.N}: {what}")
        self.k += 1

    def done(self) -> None:
        self.progress(self.N, self.N, "done")


def _write_outputs(res: ChainResult, truth, plots: bool):
    from givnav.evaluation import evaluate
    from givnav.evaluation.report import run_record
    from givnav.io import save

    out = res.out_dir
    for name, tr in res.trajectories.items():
        save(tr, out / f"{name}.csv")
        if tr.frame.kind != "local":
            save(tr, out / f"{name}.kml")
        save(tr, out / f"{name}.tum")
    if truth is not None:
        for name, tr in res.trajectories.items():
            try:
                res.metrics[name] = evaluate(tr, truth)
            except GivnavError as e:
                res.notes.append(f"{name} not evaluated: {e}")
        res.record = run_record(res.name, res.group, res.metrics)
    if plots and truth is not None and res.metrics:
        from givnav.evaluation import plots as pl

        evald = {k: v for k, v in res.trajectories.items() if k in res.metrics}
        pl.plot_trajectories(evald, truth, out / "trajectories.png", f"{res.name}: trajectories (Figure 4)")
        pl.plot_errors(evald, truth, out / "error_time.png", out / "error_cdf.png", f"{res.name}: horizontal error")
    if plots and res.alignment is not None:
        from givnav.evaluation import plots as pl

        pl.plot_alignment(res.alignment, out / "alignment_deviation.png")
    doc = {"name": res.name, "group": res.group, "metrics": res.metrics, "skipped": res.skipped, "notes": res.notes,
           "seconds": res.seconds, "improvement_pct": (res.record or {}).get("improvement_pct", {})}
    (out / "metrics.json").write_text(json.dumps(doc, indent=2, default=float))
    (out / "report.md").write_text(report_markdown(res))


def report_markdown(res: ChainResult) -> str:
    lines = [f"# givnav run: {res.name}", "", f"group: {res.group}", ""]
    if res.metrics:
        lines += ["## Accuracy against the truth (eq. 14, horizontal = sqrt(E^2 + N^2))", "",
                  "| solution | STD E | STD N | STD H | RMSE E | RMSE N | RMSE H | ATE 3D | epochs |", "|---|---|---|---|---|---|---|---|---|"]
        for k, m in res.metrics.items():
            s, r = m["std_m"], m["rmse_m"]
            lines.append(f"| {k} | {s['e']:.3f} | {s['n']:.3f} | {s['h']:.3f} | {r['e']:.3f} | {r['n']:.3f} | {r['h']:.3f} | "
                         f"{m.get('ate_rmse_m', float('nan')):.3f} | {m['n']} |")
        imp = (res.record or {}).get("improvement_pct", {})
        if imp:
            lines += ["", "Improvements [%]: " + ", ".join(f"{k} {v:.1f}" for k, v in imp.items())]
    else:
        lines += ["(no truth given: nothing evaluated)"]
    if res.skipped:
        lines += ["", "## Skipped stages", ""] + [f"- {k}: {v}" for k, v in res.skipped.items()]
    lines += ["", "## Notes", ""] + [f"- {n}" for n in res.notes]
    lines += ["", "## Time per stage [s]", ""] + [f"- {k}: {v:.2f}" for k, v in res.seconds.items()]
    pngs = sorted(p.name for p in res.out_dir.glob("*.png"))
    if pngs:
        lines += ["", "## Plots", ""] + [f"![{p}]({p})" for p in pngs]
    return "\n".join(lines) + "\n"
