"""The one orchestrator: readers -> SPP -> GNSS/IMU filter -> VO -> alignment -> visual
fusion -> evaluation, from one configuration (``givnav run CONFIG.toml``; `givnav demo` and
`givnav batch` run exactly this code).

Every stage that has its inputs runs; one whose stream is missing is skipped and named in the
report. Stage results are cached by a hash of their inputs and settings. Relative paths are
taken from the configuration file's folder."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from givnav.pipeline.config import RunConfig, load_config, parse
from givnav.pipeline.cache import StageCache
from givnav.progress import silent

__all__ = ["run_chain", "run_file", "load_config", "parse", "RunConfig", "ChainResult"]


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
    provenance: dict = field(default_factory=dict)
    #: VO poses (tracked frames) the VO stage gave, 0 without VO
    vo_poses: int = 0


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


def run_file(path, out_dir=None, progress=silent, plots: bool | None = None, sources: dict | None = None) -> ChainResult:
    """Runs the configuration file `path`."""
    table, base = load_config(path)
    return run_chain(table, base, out_dir, progress, plots, sources, source=path)


def run_chain(cfg, base=None, out_dir=None, progress=silent, plots: bool | None = None, sources: dict | None = None,
              source=None) -> ChainResult:
    """Runs every stage the configuration (a `RunConfig`, or its table with `base` for the
    relative paths) has inputs for, and writes the output folder. `sources` replaces an input
    by an object already in memory ({"vo.sequence": frames}), which is otherwise read alike."""
    from givnav import __version__
    from givnav.pipeline import stages
    from givnav.pipeline.report import write_outputs

    rc = cfg if isinstance(cfg, RunConfig) else parse(cfg, Path(base or "."), source)
    sources = sources or {}
    meta = rc.run
    out = Path(out_dir or meta.output)
    out = out if out.is_absolute() else Path.cwd() / out
    out.mkdir(parents=True, exist_ok=True)
    cache_dir = None
    if meta.cache:
        cache_dir = Path(meta.cache)
        cache_dir = cache_dir if cache_dir.is_absolute() else out / cache_dir
    cache = StageCache(cache_dir)
    res = ChainResult(meta.name, meta.group, out)
    keys: dict = {}
    clock = time.perf_counter
    stage = _StageLog(progress)

    def cached(name, key, make):
        """The stage's (value, notes) from the cache, or made, noted and stored."""
        if key is not None:
            hit = cache.get(name, key)
            if hit is not None:
                value, notes = hit
                res.notes.extend(notes)
                return value
        notes: list = []
        value = make(notes)
        res.notes.extend(notes)
        if key is not None:
            cache.put(name, key, (value, notes))
        return value

    t0 = clock()
    stage("reading truth and GNSS; SPP")
    truth = None
    if rc.truth is not None and (why := stages.input_missing(rc.truth, "truth")) is not None:
        res.skipped["evaluation"] = why
    else:
        truth = _truth(rc.truth)
    spp = None
    if rc.gnss is None:
        res.skipped["spp"] = "no [gnss] section"
    elif (why := stages.input_missing(rc.gnss, "gnss")) is not None:
        res.skipped["spp"] = why
    else:
        keys["spp"] = stages.gnss_key(rc.gnss)
        spp = cached("spp", keys["spp"], lambda n: stages.run_gnss(rc.gnss, n))
        res.trajectories["spp"] = spp
    res.seconds["spp"] = clock() - t0

    t0 = clock()
    stage("GNSS/IMU filter")
    imu = gi = gi_smoothed = None
    if rc.imu is None:
        res.skipped["gnss_imu"] = "no [imu] section"
    elif (why := stages.input_missing(rc.imu, "imu")) is not None:
        res.skipped["gnss_imu"] = why
    elif spp is None:
        res.skipped["gnss_imu"] = "no GNSS positions"
    else:
        keys["imu"] = stages.imu_key(rc.imu)
        imu = cached("imu", keys["imu"], lambda n: stages.run_imu(rc.imu, n))
        keys["gnss_imu"] = stages.gins_key(keys["spp"], keys["imu"], rc.gins, rc.gnss.default_std_m)
        gi = cached("gnss_imu", keys["gnss_imu"], lambda n: stages.run_gins(imu, spp, rc.gins, rc.gnss.default_std_m, n))
        res.trajectories["gnss_imu"] = gi
        if rc.fusion.smoothed and rc.vo is not None and rc.fusion.mode in ("akf", "both"):
            if rc.gins.smooth:
                gi_smoothed = gi
            else:
                keys["gnss_imu_smoothed"] = stages.gins_key(keys["spp"], keys["imu"], rc.gins.with_(smooth=True),
                                                            rc.gnss.default_std_m)
                gi_smoothed = cached("gnss_imu_smoothed", keys["gnss_imu_smoothed"],
                                     lambda n: stages.run_gins(imu, spp, rc.gins, rc.gnss.default_std_m, n, smoothed=True))
                res.trajectories["gnss_imu_smoothed"] = gi_smoothed
    res.seconds["gnss_imu"] = clock() - t0

    t0 = clock()
    stage("visual odometry")
    vo = None
    if rc.vo is None:
        res.skipped["fused"] = "no [vo] section"
    elif (why := stages.vo_input_missing(rc.vo, sources)) is not None:
        res.skipped["fused"] = why
    else:
        keys["vo"] = stages.vo_key(rc.vo, sources)
        try:
            vo = cached("vo", keys["vo"], lambda n: stages.run_vo(rc.vo, truth, sources, n, progress))
        except Exception as e:
            from givnav.errors import DataError

            if not isinstance(e, DataError):
                raise
            res.skipped["fused"] = str(e)
    res.vo_poses = 0 if vo is None else len(vo)
    res.seconds["vo"] = clock() - t0

    t0 = clock()
    stage("alignment and visual fusion")
    nav = gi if gi is not None else spp
    f = rc.fusion
    if vo is not None and nav is None:
        res.skipped["fused"] = "no navigation solution to align VO to"
    elif vo is not None:
        if f.mode in ("akf", "both"):
            res.alignment = stages.run_fusion(f, nav, spp, vo, res.notes, res.trajectories, nav_smoothed=gi_smoothed)
        if f.mode in ("vo_velocity", "both"):
            if imu is None or spp is None:
                res.skipped["fused_vo_velocity"] = "needs the IMU and GNSS streams"
            else:
                stages.run_vo_velocity(f, rc.gins, rc.gnss.default_std_m, imu, spp, nav, vo, res.notes, res.trajectories)
    res.seconds["fusion"] = clock() - t0

    stage("evaluation, report and plots")
    res.provenance = {"version": __version__, "stages": keys, "cache_hits": sorted(set(cache.hits)),
                      "config": rc.as_dict(), "source": str(rc.source) if rc.source else None}
    write_outputs(res, truth, meta.plots if plots is None else plots, res.provenance)
    stage.done()
    return res


def _truth(t):
    from givnav.io import load

    if t is None:
        return None
    if t.format == "comma2k19":
        from givnav.io import comma2k19

        return comma2k19.read_truth(t.segment)
    tr = load(t.file)
    tr.name = "truth"
    return tr
