"""`givnav gins`: the loosely coupled GNSS/IMU adaptive filter (eq. 7-11) over whole logs.

    givnav gins --imu IMU --gnss FIXES [--config FILE.toml] -o OUT
    givnav gins --kfgins kf-gins.yaml [-o OUT.nav]
    givnav gins --comma2k19 SEGMENT -o OUT

IMU: givnav CSV (t, gx, gy, gz [rad/s], ax, ay, az [m/s^2], one header line), KF-GINS text
increments (sow, dtheta xyz, dvel xyz; recognised by its whitespace columns), or an RTKLIB
demo5 IMU log (ax ay az [g], gx gy gz [deg/s], ms; recognised by the .tag file beside it). GNSS: RTKLIB
.pos, the SPP CSV of `givnav spp`, KF-GINS .nav, or KF-GINS GNSS text (.txt). Output: .nav
(KF-GINS columns, every IMU epoch), or .csv/.kml/.gpx/.tum at the GNSS epochs (every IMU
epoch with --every-imu-epoch)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from givnav import gins
from givnav.errors import ConfigError
from givnav.gins import GinsConfig, GnssFixes, ImuLog
from givnav.io import kfgins, load, save


def configure(p):
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--imu", help="IMU file: givnav CSV of rates or KF-GINS text of increments")
    src.add_argument("--kfgins", metavar="CONFIG.yaml", help="run a KF-GINS YAML configuration as is")
    src.add_argument("--comma2k19", metavar="SEGMENT", help="a comma2k19 segment: its IMU and u-blox fixes")
    p.add_argument("--gnss", help="GNSS fixes: RTKLIB .pos, givnav SPP .csv, KF-GINS .nav or KF-GINS GNSS .txt")
    p.add_argument("-o", "--output", help="output (.nav, .csv, .kml, .gpx, .tum); with --kfgins defaults to "
                                          "<outputpath>/KF_GINS_Navresult.nav")
    p.add_argument("--config", metavar="FILE.toml", help="GNSS/IMU settings: the [gins] table of a givnav TOML "
                                                        "(any GinsConfig key; imu = preset name or table)")
    p.add_argument("--preset", default=None, help="IMU error preset: bmi260 (paper, default), adis16465, tactical")
    p.add_argument("--fading-b", type=float, default=None, help="fading factor b of eq. (11) (0.9-0.999; default 0.97)")
    p.add_argument("--ekf", action="store_true", help="plain EKF: no adaptive R")
    p.add_argument("--gnss-std", type=float, nargs=3, default=(3.0, 3.0, 6.0), metavar=("N", "E", "D"),
                   help="position std [m] where the fixes carry none (default 3 3 6)")
    p.add_argument("--every-imu-epoch", action="store_true", help="write every IMU epoch, not only the GNSS epochs")
    p.add_argument("--mounting", type=float, nargs=3, metavar=("ROLL", "PITCH", "YAW"),
                   help="rotation of the IMU axes into the body FRD frame [deg]")
    p.add_argument("--lever", type=float, nargs=3, metavar=("F", "R", "D"), help="GNSS antenna in the body frame [m]")
    p.add_argument("--imu-delay", type=float, default=-0.125, help="seconds added to RTKLIB IMU log times (default -0.125)")
    p.add_argument("--outages", metavar="EVERY:LENGTH", help="simulate GNSS outages (e.g. 60:15 s) and report the drift "
                                                           "of each against the withheld fixes (written beside -o as .outages.md)")


def _config(args) -> GinsConfig:
    d = {}
    if args.config:
        from givnav.pipeline import load_config

        table, _ = load_config(args.config)
        if "gins" not in table:
            raise ConfigError(f"{args.config}: no [gins] table")
        d = dict(table["gins"])
    if args.preset:
        d["imu"] = args.preset
    if args.fading_b is not None:
        d["fading_b"] = args.fading_b
    if args.ekf:
        d["adaptive"] = False
    if args.mounting:
        d["mounting_rpy_deg"] = list(args.mounting)
    if args.lever:
        d["lever_arm_m"] = list(args.lever)
    return GinsConfig.from_dict(d)


def _is_kfgins_text(path) -> bool:
    with open(path) as f:
        for line in f:
            s = line.strip()
            if s and s[0] not in "#%":
                return "," not in s and len(s.split()) >= 7
    return False


def _read_imu(path, delay_s: float) -> ImuLog:
    if not Path(path).is_file():
        raise ConfigError(f"--imu {path}: file does not exist")
    tag = Path(str(path) + ".tag")
    if tag.exists():
        from givnav.io import rtklib_imu

        return rtklib_imu.read_imu(path, tag, delay_s=delay_s)
    if _is_kfgins_text(path):
        return kfgins.read_imu(path)
    try:
        arr = np.loadtxt(path, delimiter=",", comments="#", skiprows=1, ndmin=2)
    except (OSError, ValueError) as e:
        raise ConfigError(f"--imu {path}: {e}") from None
    if arr.shape[1] < 7:
        raise ConfigError(f"--imu {path}: expected 7 columns t, gx, gy, gz, ax, ay, az; got shape {arr.shape}")
    return ImuLog.from_rates(arr[:, 0], arr[:, 1:4], arr[:, 4:7], name=Path(path).stem)


def _read_gnss(path, default_std) -> GnssFixes:
    if Path(path).suffix.lower() == ".txt":
        return kfgins.read_gnss(path)
    return GnssFixes.from_trajectory(load(path), default_std_m=tuple(default_std))


def _write(res, path, at):
    if Path(path).suffix.lower() == ".nav":
        kfgins.write_nav(path, res.t, res.llh, res.v_ned, res.rpy)
    else:
        save(res.trajectory(at=at), path)


def run(args) -> int:
    if args.kfgins:
        from givnav.gins.kfgins_run import run_config

        rep = run_config(args.kfgins, args.output)
        print(f"gins: {rep.summary()}", file=sys.stderr)
        for n in rep.result.notes:
            print(f"gins: {n}", file=sys.stderr)
        print(f"wrote {rep.output}", file=sys.stderr)
        return 0
    if not args.output:
        raise ConfigError("-o/--output is required with --imu and --comma2k19")
    if args.comma2k19:
        from givnav.io import comma2k19

        t, g, a = comma2k19.read_imu(args.comma2k19)
        imu = ImuLog.from_rates(t, g, a, name="comma2k19")
        fixes = GnssFixes.from_trajectory(comma2k19.read_ublox(args.comma2k19), default_std_m=tuple(args.gnss_std))
    else:
        if not args.gnss:
            raise ConfigError("--gnss is required with --imu")
        imu = _read_imu(args.imu, args.imu_delay)
        fixes = _read_gnss(args.gnss, args.gnss_std)
    cfg = _config(args)
    if args.outages:
        return _outages(args, imu, fixes, cfg)
    res = gins.run(imu, fixes, cfg)
    print(f"gins: {res.summary()}", file=sys.stderr)
    for n in res.notes:
        print(f"gins: {n}", file=sys.stderr)
    _write(res, args.output, None if args.every_imu_epoch else fixes.t)
    print(f"wrote {args.output}", file=sys.stderr)
    return 0


def _outages(args, imu, fixes, cfg) -> int:
    from givnav.gins.outages import run_with_outages

    try:
        every, length = (float(v) for v in args.outages.split(":"))
    except ValueError:
        raise ConfigError(f"--outages: expected EVERY:LENGTH in seconds (e.g. 60:15), got {args.outages!r}") from None
    rep = run_with_outages(imu, fixes, cfg, every_s=every, length_s=length)
    table = rep.table_markdown()
    print(table)
    out = Path(args.output)
    out.with_suffix(".outages.md").write_text(f"# GNSS outages: drift against the withheld fixes\n\n{table}\n")
    _write(rep.result, out, None if args.every_imu_epoch else fixes.t)
    print(f"wrote {out} and {out.with_suffix('.outages.md')}", file=sys.stderr)
    return 0
