"""The run configuration, parsed once at the edge: a TOML file (or the same table as a dict)
becomes typed sections whose estimator settings are the estimators' own configuration types
(`SppConfig`, `GinsConfig`, `VoConfig`, `VisualFusionConfig`), every field settable. An unknown
section or key is an error that names it and the nearest known one. Input paths of the stages
(GNSS, IMU, VO, truth) may be missing: `run_chain` skips that stage with a note naming the
section, key and path, as a missing section is skipped."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, is_dataclass
from pathlib import Path

from givnav.errors import ConfigError
from givnav.units import nearest_key

SECTIONS = ("run", "gnss", "imu", "gins", "vo", "fusion", "truth")
#: tables a run file may hold: the sections, and [phone] (log = one GnssLogger text log that
#: supplies both [gnss] obs and [imu] file)
TABLES = SECTIONS + ("phone",)


def _check_keys(section: str, table: dict, known) -> None:
    for k in table:
        if k not in known:
            raise ConfigError(f"[{section}] unknown key {k!r}{nearest_key(k, known)}")


def _path(base: Path, v, section: str, key: str, must_exist: bool = True) -> Path:
    if not isinstance(v, str):
        raise ConfigError(f"[{section}] {key}: expected a path string, got {type(v).__name__}")
    p = Path(v)
    p = p if p.is_absolute() else base / p
    if must_exist and not p.exists():
        raise ConfigError(f"[{section}] {key}: {p} does not exist")
    return p


def _dataclass_from(cls, section: str, table: dict, **fixed):
    known = {f.name for f in fields(cls)}
    _check_keys(section, table, known)
    kw = {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
    kw.update(fixed)
    try:
        return cls(**kw)
    except TypeError as e:
        raise ConfigError(f"[{section}] {e}") from None


@dataclass
class RunSection:
    name: str = "run"
    group: str = "default"
    output: str = "givnav-run"
    #: reuse stage results whose inputs and settings have not changed (a folder; "" = off)
    cache: str = ".cache"
    plots: bool = True


@dataclass
class GnssSection:
    """SPP from RINEX (`obs` + `nav`, optional `sp3`), or an existing `solution`, or a
    comma2k19 `segment`; the SPP settings are `spp` (every `SppConfig` field)."""

    obs: Path | None = None
    nav: list = field(default_factory=list)
    sp3: Path | None = None
    solution: Path | None = None
    format: str | None = None
    segment: Path | None = None
    phone: bool = False
    default_std_m: tuple = (3.0, 3.0, 6.0)
    spp: object = None  # SppConfig


@dataclass
class ImuSection:
    format: str = "auto"  # auto (by content), csv, kfgins, rtklib, comma2k19, gnsslogger
    file: Path | None = None
    segment: Path | None = None
    #: seconds added to the IMU time tags (None: the reader's default)
    delay_s: float | None = None
    #: samples with non-finite values: "drop" or "interpolate" (the reader says what it did)
    repair: str = "drop"


@dataclass
class VoSection:
    sequence: Path | None = None
    intrinsics: Path | None = None
    fps: float = 30.0
    file: Path | None = None
    simulate: str | None = None
    seed: int = 0
    tracker: object = None  # VoConfig


@dataclass
class FusionSection:
    mode: str = "akf"  # akf, vo_velocity, both
    #: the paper's correction of the VO with satellite positioning: the reference (SPP fixes
    #: or the integrated navigation), the transform (se3, sim3, yaw), the fixes weighted by
    #: their covariance, the whole segment or a sliding window [s]
    align: str = "se3"
    align_reference: str = "spp"
    #: segments after a VO tracking loss: aligned to the integrated navigation (default) or to
    #: the same reference as the first
    realign_reference: str = "integrated"
    align_weighted: bool = True
    align_window_s: float | None = None
    #: where the whole-segment alignment's rotation comes from: "integrated" (default: the
    #: GNSS/IMU trajectory keeps its shape where metres of white SPP noise tilt a fitted yaw by
    #: degrees; the translation stays the reference's) or "reference" (all from the reference)
    align_rotation: str = "integrated"
    #: level an se3/sim3 alignment on the VO path's own plane (a walk or drive on the ground)
    #: instead of taking its tilt from the reference's heights, which for SPP fixes scatter by
    #: tens of metres (`fusion.align._levelled`); the VO's attitude is then level too, which the
    #: heading measurement (`heading_measurement`) needs. Off by default: a trade on the
    #: accuracy matrix's fusion rows (see README)
    align_level: bool = False
    #: also write the RTS-smoothed fusion (post-processing) beside the causal one
    smoothed: bool = False
    filter: object = None  # VisualFusionConfig


@dataclass
class TruthSection:
    file: Path | None = None
    format: str | None = None
    segment: Path | None = None


@dataclass
class RunConfig:
    base: Path
    run: RunSection
    gnss: GnssSection | None
    imu: ImuSection | None
    gins: object  # GinsConfig
    vo: VoSection | None
    fusion: FusionSection
    truth: TruthSection | None
    source: Path | None = None

    def as_dict(self) -> dict:
        """Every setting as plain values (for metrics.json and the cache keys)."""
        def plain(v):
            if is_dataclass(v):
                return {k: plain(x) for k, x in asdict(v).items()}
            if isinstance(v, Path):
                return str(v)
            if isinstance(v, (list, tuple)):
                return [plain(x) for x in v]
            if isinstance(v, dict):
                return {k: plain(x) for k, x in v.items()}
            return v

        return {s: plain(getattr(self, s)) for s in SECTIONS}


def load_config(path) -> tuple:
    """(the TOML table, its folder) -- the raw form `batch` sweeps over."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python < 3.11
        import tomli as tomllib
    from givnav.errors import read_strict_text

    p = Path(path)
    try:
        cfg = tomllib.loads(read_strict_text(p))
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{p}: not valid TOML: {e}") from None
    for s in cfg:
        if s not in TABLES:
            raise ConfigError(f"{p}: unknown section [{s}]{nearest_key(s, TABLES)}")
    return cfg, p.resolve().parent


def _phone_log(table: dict) -> dict:
    """[phone] log = F: F is [gnss] obs (phone defaults) and [imu] file (format gnsslogger),
    unless those tables name their own."""
    if "phone" not in table:
        return table
    ph = dict(table["phone"])
    _check_keys("phone", ph, {"log"})
    if "log" not in ph:
        raise ConfigError("[phone] log: missing; expected an Android GnssLogger text log")
    out = {k: v for k, v in table.items() if k != "phone"}
    g = dict(out.get("gnss", {}))
    g.setdefault("obs", ph["log"])
    g.setdefault("phone", True)
    out["gnss"] = g
    m = dict(out.get("imu", {}))
    if "file" not in m and "segment" not in m:
        m["file"] = ph["log"]
        m.setdefault("format", "gnsslogger")
    out["imu"] = m
    return out


def parse_fusion_section(table: dict) -> FusionSection:
    """The [fusion] section (its own alignment keys and VisualFusionConfig's), checked."""
    from givnav.fusion import VisualFusionConfig

    f = dict(table)
    vf_keys = {x.name for x in fields(VisualFusionConfig)}
    own = {x.name for x in fields(FusionSection)} - {"filter"}
    _check_keys("fusion", f, own | vf_keys)
    filt = VisualFusionConfig.from_dict({k: f.pop(k) for k in list(f) if k in vf_keys and k not in own})
    fusion = _dataclass_from(FusionSection, "fusion", f, filter=filt)
    if fusion.mode not in ("akf", "vo_velocity", "both"):
        raise ConfigError(f"[fusion] mode: {fusion.mode!r} is not 'akf', 'vo_velocity' or 'both'")
    for key in ("align_reference", "realign_reference"):
        if getattr(fusion, key) not in ("spp", "integrated"):
            raise ConfigError(f"[fusion] {key}: {getattr(fusion, key)!r} is not 'spp' or 'integrated'")
    if fusion.align not in ("se3", "sim3", "yaw"):
        raise ConfigError(f"[fusion] align: {fusion.align!r} is not 'se3', 'sim3' or 'yaw'")
    if fusion.align_rotation not in ("integrated", "reference"):
        raise ConfigError(f"[fusion] align_rotation: {fusion.align_rotation!r} is not 'integrated' or 'reference'")
    if filt.heading_measurement and not fusion.align_level and fusion.align != "yaw":
        raise ConfigError("[fusion] heading_measurement compares the VO camera's attitude with the navigation's, which needs "
                          "a level VO frame: set align_level = true (or align = 'yaw' for a VO already level)")
    if fusion.align_level and fusion.align == "yaw":
        raise ConfigError("[fusion] align_level levels an se3/sim3 alignment; align = 'yaw' takes the VO frame as level already")
    return fusion


def parse(table: dict, base, source=None) -> RunConfig:
    """The typed configuration of a run table (paths relative to `base`)."""
    from givnav.gins import GinsConfig
    from givnav.gnss import SppConfig
    from givnav.vo import VoConfig

    base = Path(base)
    for s in table:
        if s not in TABLES:
            raise ConfigError(f"unknown section [{s}]{nearest_key(s, TABLES)}")
    table = _phone_log(table)
    run = _dataclass_from(RunSection, "run", dict(table.get("run", {})))

    gnss = None
    if table.get("gnss"):
        g = dict(table["gnss"])
        spp_keys = {f.name for f in fields(SppConfig)}
        own = {f.name for f in fields(GnssSection)} - {"spp"}
        _check_keys("gnss", g, own | spp_keys)
        spp_kw = {k: g.pop(k) for k in list(g) if k in spp_keys and k not in own}
        phone = bool(g.get("phone", False))
        try:
            spp = (SppConfig.smartphone if phone else SppConfig)(**spp_kw)
            spp.validate()
        except TypeError as e:
            raise ConfigError(f"[gnss] {e}") from None
        navs = g.get("nav", [])
        navs = [navs] if isinstance(navs, str) else list(navs)
        gnss = GnssSection(
            obs=_path(base, g["obs"], "gnss", "obs", must_exist=False) if "obs" in g else None,
            nav=[_path(base, n, "gnss", "nav", must_exist=False) for n in navs],
            sp3=_path(base, g["sp3"], "gnss", "sp3", must_exist=False) if g.get("sp3") else None,
            solution=_path(base, g["solution"], "gnss", "solution", must_exist=False) if "solution" in g else None,
            format=g.get("format"),
            segment=_path(base, g["segment"], "gnss", "segment", must_exist=False) if "segment" in g else None,
            phone=phone,
            default_std_m=tuple(g.get("default_std_m", (3.0, 3.0, 6.0))),
            spp=spp,
        )
        if gnss.obs is None and gnss.solution is None and gnss.format != "comma2k19":
            raise ConfigError("[gnss]: expected obs + nav (RINEX), solution (a .pos/.csv trajectory) or format = 'comma2k19'")
        if gnss.obs is not None and not gnss.nav:
            raise ConfigError("[gnss] nav: missing; expected a RINEX navigation file or a list of them")
        if gnss.format == "comma2k19" and gnss.segment is None:
            raise ConfigError("[gnss] segment: missing; expected a comma2k19 segment folder")

    imu = None
    if table.get("imu"):
        m = dict(table["imu"])
        _check_keys("imu", m, {f.name for f in fields(ImuSection)} | {"skip_rows"})
        m.pop("skip_rows", None)  # the CSV reader finds its own header
        imu = ImuSection(
            format=m.get("format", "auto"),
            file=_path(base, m["file"], "imu", "file", must_exist=False) if "file" in m else None,
            segment=_path(base, m["segment"], "imu", "segment", must_exist=False) if "segment" in m else None,
            delay_s=m.get("delay_s"),
            repair=m.get("repair", "drop"),
        )
        if imu.repair not in ("drop", "interpolate"):
            raise ConfigError(f"[imu] repair: {imu.repair!r} is not 'drop' or 'interpolate'")
        if imu.format not in ("auto", "csv", "kfgins", "rtklib", "comma2k19", "gnsslogger"):
            raise ConfigError(f"[imu] format: {imu.format!r} is not one of 'auto', 'csv', 'kfgins', 'rtklib', 'comma2k19', 'gnsslogger'")
        if imu.format == "comma2k19" and imu.segment is None:
            raise ConfigError("[imu] segment: missing; expected a comma2k19 segment folder")
        if imu.format != "comma2k19" and imu.file is None:
            raise ConfigError("[imu] file: missing; expected an IMU log (givnav CSV, KF-GINS text or RTKLIB log)")

    gins = GinsConfig.from_dict(dict(table.get("gins", {})))

    vo = None
    if table.get("vo"):
        v = dict(table["vo"])
        vo_keys = {f.name for f in fields(VoConfig)}
        own = {f.name for f in fields(VoSection)}
        _check_keys("vo", v, own | vo_keys)
        tracker_kw = dict(v.pop("tracker", {}) or {})
        tracker_kw.update({k: v.pop(k) for k in list(v) if k in vo_keys and k not in own})
        tracker = VoConfig.from_dict(tracker_kw)
        vo = VoSection(
            sequence=_path(base, v["sequence"], "vo", "sequence", must_exist=False) if "sequence" in v else None,
            intrinsics=_path(base, v["intrinsics"], "vo", "intrinsics", must_exist=False) if "intrinsics" in v else None,
            fps=float(v.get("fps", 30.0)),
            file=_path(base, v["file"], "vo", "file") if "file" in v else None,
            simulate=v.get("simulate"),
            seed=int(v.get("seed", 0)),
            tracker=tracker,
        )
        if vo.sequence is None and vo.file is None and vo.simulate is None:
            raise ConfigError("[vo]: expected one of 'sequence' (RGB-D frames), 'file' (VO/ORB-SLAM2 trajectory) or 'simulate'")

    fusion = parse_fusion_section(table.get("fusion", {}))

    truth = None
    if table.get("truth"):
        t = dict(table["truth"])
        _check_keys("truth", t, {x.name for x in fields(TruthSection)})
        truth = TruthSection(
            file=_path(base, t["file"], "truth", "file", must_exist=False) if "file" in t else None,
            format=t.get("format"),
            segment=_path(base, t["segment"], "truth", "segment", must_exist=False) if "segment" in t else None,
        )
    return RunConfig(base, run, gnss, imu, gins, vo, fusion, truth, Path(source) if source else None)
