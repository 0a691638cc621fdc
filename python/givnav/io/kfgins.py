"""The KF-GINS file formats, so its users can switch without converting anything:

- IMU text: ``sow dtheta_x dtheta_y dtheta_z [rad] dvel_x dvel_y dvel_z [m/s]`` per line, body
  forward-right-down, increments over the interval ending at sow (more columns are ignored,
  as KF-GINS's ``imudatalen`` allows);
- GNSS text: ``sow lat lon [deg] h [m] std_N std_E std_D [m]``, or the 13-column
  KF-GINS-Matlab variant that adds ``vN vE vD [m/s] std_vN std_vE std_vD``;
- navigation results and references (``.nav``): 11 columns
  ``week sow lat lon [deg] h [m] vN vE vD [m/s] roll pitch yaw [deg]``. Week 0 (as KF-GINS
  writes when it does not know it) keeps the seconds of week as the time;
- the YAML configuration (`read_config`)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from givnav import _core
from givnav.errors import ConfigError, format_error
from givnav.units import nearest_key
from givnav.rotations import euler_to_dcm
from givnav.rotations import dcm_to_quat
from givnav.io.textrows import increasing, read_rows
from givnav.trajectory import Frame, Trajectory

NAV_DECIMALS = [-1, 6, 10, 10, 4, 4, 4, 4, 6, 6, 6]


def read_nav(path) -> Trajectory:
    path = Path(path)
    a, lines = read_rows(path, 11, "week sow lat lon h vN vE vD roll pitch yaw", with_lines=True)
    a = np.column_stack([a[:, 0] * 604800.0 + a[:, 1], a])
    a, _ = increasing(path, a, lines)
    t, a = a[:, 0], a[:, 1:]
    llh = np.column_stack([np.radians(a[:, 2]), np.radians(a[:, 3]), a[:, 4]])
    vel_enu = np.column_stack([a[:, 6], a[:, 5], -a[:, 7]])
    # attitude C_nb (NED) as a quaternion: the body-to-navigation rotation
    quat = dcm_to_quat(euler_to_dcm(np.radians(a[:, 8:11])))
    return Trajectory(t, llh, Frame.llh(), vel=vel_enu, quat=quat, extra={"week": a[:, 0]}, name=path.stem)


def nav_bytes(t_sow, llh_rad, v_ned, rpy_rad, week: int = 0) -> bytes:
    """KF-GINS `.nav` rows as text (yaw in [0, 360) as KF-GINS prints it)."""
    n = len(t_sow)
    yaw = np.mod(np.degrees(rpy_rad[:, 2]), 360.0)
    rows = np.column_stack([np.full(n, float(week)), t_sow, np.degrees(llh_rad[:, 0]), np.degrees(llh_rad[:, 1]), llh_rad[:, 2],
                            v_ned, np.degrees(rpy_rad[:, 0]), np.degrees(rpy_rad[:, 1]), yaw])
    return _core.format_table(np.ascontiguousarray(rows), NAV_DECIMALS)


def write_nav(path, t_sow, llh_rad, v_ned, rpy_rad, week: int = 0):
    """Writes KF-GINS `.nav` rows (whole or not at all)."""
    from givnav.io.atomic import write_bytes

    write_bytes(path, nav_bytes(t_sow, llh_rad, v_ned, rpy_rad, week))


def read_imu(path, columns: int = 7, notes: list | None = None, repair: str = "drop"):
    """An IMU increment file as an `ImuLog` (times in seconds of week); ``repair`` as in
    `givnav.io.imu.read_imu`."""
    from givnav.imulog import ImuLog

    path = Path(path)
    if columns < 7:
        raise ConfigError(f"imudatalen: KF-GINS IMU files have at least 7 columns, got {columns}")
    a, lines = read_rows(path, 7, "sow dtheta_x dtheta_y dtheta_z dvel_x dvel_y dvel_z", notes=notes, with_lines=True,
                         finite_cols=1 if repair == "interpolate" else None)
    a, lines = increasing(path, a, lines, notes=notes)
    if len(a) < 2:
        raise format_error(path, None, "fewer than two IMU samples with increasing times")
    from givnav.errors import Damaged
    from givnav.imulog import plausible

    dt = np.diff(a[:, 0], prepend=a[0, 0] - np.median(np.diff(a[:, 0])))[:, None]
    ok = plausible(a[:, 1:4] / dt, a[:, 4:7] / dt) | (repair == "interpolate")
    if not ok.all():
        if lines is None:
            lines = np.arange(1, len(a) + 1)
        dmg = Damaged(path)
        for k in np.flatnonzero(~ok):
            dmg.skip(int(lines[k]), "an increment no IMU measures")
        dmg.report(notes)
        a, lines = a[ok], lines[ok]
        if len(a) < 2:
            raise format_error(path, None, "fewer than two plausible IMU samples")
    imu = ImuLog(a[:, 0], a[:, 1:4], a[:, 4:7], name=path.stem)
    return imu.interpolated(path, lines, notes) if repair == "interpolate" else imu


def read_gnss(path):
    """A KF-GINS GNSS file (7 columns, or 13 with velocity) as `GnssFixes`. Fixes out of range
    (latitude/longitude not in degrees, standard deviations <= 0) or not increasing in time
    are skipped with one warning."""
    from givnav.errors import Damaged
    from givnav.fixes import GnssFixes

    path = Path(path)
    with_vel = _column_count(path) >= 13
    n = 13 if with_vel else 7
    layout = "sow lat lon h std_N std_E std_D" + (" vN vE vD std_vN std_vE std_vD" if with_vel else "")
    a, lines = read_rows(path, n, layout, with_lines=True)
    if lines is None or len(lines) != len(a):
        from givnav.io.textrows import data_line_numbers

        lines = data_line_numbers(path)
        lines = lines if len(lines) == len(a) else np.arange(1, len(a) + 1)
    dmg = Damaged(path)
    ok = np.ones(len(a), bool)
    for k in np.flatnonzero((np.abs(a[:, 1]) > 90) | (np.abs(a[:, 2]) > 360)):
        ok[k] = False
        dmg.skip(int(lines[k]), f"latitude/longitude {a[k, 1]!r} {a[k, 2]!r} out of range (KF-GINS gives degrees)")
    std_cols = [4, 5, 6] + ([10, 11, 12] if with_vel else [])
    for k in np.flatnonzero(ok & (a[:, std_cols] <= 0).any(axis=1)):
        ok[k] = False
        dmg.skip(int(lines[k]), "standard deviations must be > 0")
    if not ok.any():
        raise format_error(path, None, "no usable GNSS fix: " + dmg.message())
    dmg.report()
    a, _ = increasing(path, a[ok], lines[ok])
    llh = np.column_stack([np.radians(a[:, 1]), np.radians(a[:, 2]), a[:, 3]])
    if with_vel:
        return GnssFixes(a[:, 0], llh, a[:, 4:7].copy(), a[:, 7:10].copy(), a[:, 10:13].copy())
    return GnssFixes(a[:, 0], llh, a[:, 4:7].copy())


def _column_count(path: Path) -> int:
    with open(path, errors="replace") as f:
        for line in f:
            s = line.strip()
            if s and s[0] not in "#%":
                return len(s.split())
    return 0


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
    gins: object  # GinsConfig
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

    from givnav.gins.config import GinsConfig, ImuSpec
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
        # the configured noise as is
        adaptive=False,
        gate_chi2=0.0,
        nis_reset=0.0,
        zupt=False,
        static_start=False,
        noise_from_static=False,
        velocity_consistency=False,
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
