"""KF-GINS YAML configurations as givnav runs: the file names, the time window, the initial
state and the IMU noise of a KF-GINS `kf-gins.yaml`, turned into a `GinsConfig` that runs the
filter as KF-GINS does (plain EKF, every fix taken, no constraints), with an optional
`givnav:` table of GinsConfig keys on top."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from givnav.errors import ConfigError, format_error
from givnav.gins.config import GinsConfig, ImuSpec
from givnav.units import nearest_key


@dataclass
class KfginsConfig:
    """A KF-GINS YAML configuration, in givnav terms."""

    path: Path
    imu_path: Path
    gnss_path: Path
    output_dir: Path
    imu_columns: int
    imu_rate_hz: float
    start_sow: float
    end_sow: float  # inf for "to the end" (-1 in the file)
    init: list  # lat, lon rad, h m, vN vE vD m/s, roll pitch yaw rad
    gins: GinsConfig
    notes: list = field(default_factory=list)


def _vec(d: dict, key: str, path: Path, default=None):
    v = d.get(key, default)
    if v is None:
        raise ConfigError(f"{path}: missing key '{key}'")
    try:
        a = np.asarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigError(f"{path}: '{key}' must be numbers, got {v!r}") from None
    if a.size != 3:
        raise ConfigError(f"{path}: '{key}' must hold 3 numbers, got {v!r}")
    return a


def _num(d: dict, key: str, path: Path, default=None) -> float:
    v = d.get(key, default)
    if v is None:
        raise ConfigError(f"{path}: missing key '{key}'")
    try:
        return float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"{path}: '{key}' must be a number, got {v!r}") from None


def _axis_value(a: np.ndarray, key: str, notes: list) -> float:
    """givnav models each noise term with one value for the three axes."""
    if np.ptp(a) > 1e-12 * max(1.0, np.abs(a).max()):
        notes.append(f"imunoise.{key} differs per axis {a.tolist()}: givnav uses their mean {a.mean():g} for all three")
    return float(a.mean())


def _resolve(p: str, base: Path) -> Path:
    """KF-GINS resolves paths against its working directory; try the YAML's folder first."""
    q = Path(p).expanduser()
    if q.is_absolute():
        return q
    beside = (base / q).resolve()
    return beside if beside.exists() or not q.exists() else q


def read_config(path) -> KfginsConfig:
    """Reads a KF-GINS YAML file: paths, imudatalen/imudatarate, starttime/endtime, the initial
    state and its std, imunoise, antlever. An optional ``givnav:`` table sets any GinsConfig key
    on top (e.g. ``adaptive: true``); without it the filter runs as KF-GINS does: plain EKF, no
    innovation gate, no GNSS velocity."""
    import yaml

    from givnav.units import G0

    path = Path(path)
    from givnav.errors import read_strict_text

    try:
        d = yaml.safe_load(read_strict_text(path))
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        raise format_error(path, line, f"not valid YAML: {getattr(e, 'problem', e)}") from None
    if not isinstance(d, dict):
        raise ConfigError(f"{path}: expected a YAML mapping of KF-GINS keys")
    base = path.parent
    for k in ("imupath", "gnsspath"):
        if not d.get(k):
            raise ConfigError(f"{path}: '{k}' is empty or missing")
    notes = []
    noise = d.get("imunoise")
    if not isinstance(noise, dict):
        raise ConfigError(f"{path}: missing 'imunoise' table (arw, vrw, gbstd, abstd, gsstd, asstd, corrtime)")
    mgal_to_mg = 1e-5 / G0 * 1e3
    spec = ImuSpec(
        "kf-gins yaml",
        gyro_arw_deg_per_sqrt_h=_axis_value(_vec(noise, "arw", path), "arw", notes),
        accel_vrw_m_s_per_sqrt_h=_axis_value(_vec(noise, "vrw", path), "vrw", notes),
        gyro_bias_deg_per_h=_axis_value(_vec(noise, "gbstd", path), "gbstd", notes),
        accel_bias_mg=_axis_value(_vec(noise, "abstd", path), "abstd", notes) * mgal_to_mg,
        gyro_scale_ppm=_axis_value(_vec(noise, "gsstd", path), "gsstd", notes),
        accel_scale_ppm=_axis_value(_vec(noise, "asstd", path), "asstd", notes),
        corr_time_h=_num(noise, "corrtime", path),
    )
    for key, nkey in (("initbgstd", "gbstd"), ("initbastd", "abstd"), ("initsgstd", "gsstd"), ("initsastd", "asstd")):
        if key in d and not np.allclose(_vec(d, key, path), _vec(noise, nkey, path)):
            notes.append(f"{key} differs from imunoise.{nkey}: givnav starts that covariance at imunoise.{nkey}")
    for key in ("initgyrscale", "initaccscale"):
        if key in d and np.any(_vec(d, key, path) != 0):
            notes.append(f"{key} is not zero: givnav starts the scale-factor estimates at zero")
    pos = _vec(d, "initpos", path)
    init = [np.radians(pos[0]), np.radians(pos[1]), pos[2], *_vec(d, "initvel", path, [0, 0, 0]),
            *np.radians(_vec(d, "initatt", path))]
    kw = dict(
        imu=spec,
        init_pos_std_m=tuple(_vec(d, "initposstd", path)),
        init_vel_std_mps=tuple(_vec(d, "initvelstd", path)),
        init_att_std_deg=tuple(_vec(d, "initattstd", path)),
        init_gyro_bias_deg_per_h=tuple(_vec(d, "initgyrbias", path, [0, 0, 0])),
        init_accel_bias_mg=tuple(_vec(d, "initaccbias", path, [0, 0, 0]) * mgal_to_mg),
        lever_arm_m=tuple(_vec(d, "antlever", path, [0, 0, 0])),
        # as KF-GINS runs: plain EKF, every fix taken, no standstill or vehicle constraints,
        # the configured noise, priors and time tags as is
        adaptive=False,
        estimate_time_offset=False,
        sensor_priors_from_data=False,
        gate_chi2=0.0,
        nis_reset=0.0,
        zupt=False,
        static_start=False,
        noise_from_static=False,
        velocity_consistency=False,
        heading_check=False,
        use_velocity=bool(d.get("usegnssvel", False)),
    )
    extra = d.get("givnav") or {}
    if not isinstance(extra, dict):
        raise ConfigError(f"{path}: 'givnav' must be a table of GinsConfig keys")
    known = set(GinsConfig.__dataclass_fields__) - {"imu"}
    for k in extra:
        if k not in known:
            raise ConfigError(f"{path}: unknown givnav key {k!r}{nearest_key(k, known)}")
    kw.update({k: tuple(v) if isinstance(v, list) else v for k, v in extra.items()})
    end = _num(d, "endtime", path, -1)
    return KfginsConfig(
        path=path,
        imu_path=_resolve(str(d["imupath"]), base),
        gnss_path=_resolve(str(d["gnsspath"]), base),
        output_dir=_resolve(str(d.get("outputpath") or "."), base),
        imu_columns=int(_num(d, "imudatalen", path, 7)),
        imu_rate_hz=_num(d, "imudatarate", path, 200),
        start_sow=_num(d, "starttime", path, 0),
        end_sow=np.inf if end < 0 else end,
        init=[float(v) for v in init],
        gins=GinsConfig(**kw),
        notes=notes,
    )
