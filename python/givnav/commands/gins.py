"""`givnav gins`: the loosely coupled GNSS/IMU adaptive filter (eq. 7-11) over whole logs.

    givnav gins --imu IMU --gnss FIXES [--config FILE.toml] -o OUT
    givnav gins --kfgins kf-gins.yaml [-o OUT.nav]
    givnav gins --comma2k19 SEGMENT -o OUT

IMU: givnav CSV (t, gx, gy, gz [rad/s], ax, ay, az [m/s^2], one header line), KF-GINS text
increments (sow, dtheta xyz, dvel xyz; recognised by its whitespace columns), or an RTKLIB
demo5 IMU log (ax ay az [g], gx gy gz [deg/s], ms; recognised by the .tag file beside it). GNSS:
RTKLIB .pos, the SPP CSV of `givnav spp`, KF-GINS .nav, or KF-GINS GNSS text (.txt). Output:
.nav (KF-GINS columns, every IMU epoch), or .csv/.kml/.gpx/.tum at the GNSS epochs (every IMU
epoch with --every-imu-epoch). With --smooth the output is the smoothed solution and the
causal one is written beside it as OUT.forward.EXT."""
from __future__ import annotations

import sys
from pathlib import Path


from givnav import gins
from givnav.errors import ConfigError
from givnav.fixes import GnssFixes
from givnav.gins import GinsConfig
from givnav.io import kfgins, load, save
from givnav.io.imu import read_imu


OUTPUT_SUFFIXES = (".nav", ".csv", ".kml", ".gpx", ".tum", ".txt")


def configure(p):
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--imu", help="IMU file: givnav CSV of rates, KF-GINS text of increments, or an RTKLIB log (.tag beside it)")
    src.add_argument("--kfgins", metavar="CONFIG.yaml", help="run a KF-GINS YAML configuration as is")
    src.add_argument("--comma2k19", metavar="SEGMENT", help="a comma2k19 segment: its IMU and u-blox fixes")
    p.add_argument("--gnss", help="GNSS fixes: RTKLIB .pos, givnav SPP .csv, KF-GINS .nav or KF-GINS GNSS .txt")
    p.add_argument("-o", "--output", help="output (.nav, .csv, .kml, .gpx, .tum); with --kfgins defaults to "
                                          "<outputpath>/KF_GINS_Navresult.nav")
    p.add_argument("--config", metavar="FILE.toml", help="GNSS/IMU settings: the [gins] table of a givnav TOML "
                                                        "(any GinsConfig key; imu = preset name or table)")
    p.add_argument("--preset", default=None, help="IMU error preset: bmi260 (paper, default), icm45686, adis16465, tactical")
    p.add_argument("--fading-b", type=float, default=None, help="fading factor b of eq. (11) (0.9-0.999; default 0.97)")
    p.add_argument("--ekf", action="store_true", help="plain EKF: no adaptive R")
    p.add_argument("--adaptive-form", choices=("innovation", "residual"), default=None,
                   help="eq. (10) as printed on the innovations (default) or on the post-fit residuals")
    p.add_argument("--gnss-std", type=float, nargs=3, default=None, metavar=("N", "E", "D"),
                   help="position std [m] where the fixes carry none (default 3 3 6)")
    p.add_argument("--every-imu-epoch", action="store_true", help="write every IMU epoch, not only the GNSS epochs")
    p.add_argument("--mounting", type=float, nargs=3, metavar=("ROLL", "PITCH", "YAW"),
                   help="rotation of the IMU axes into the body FRD frame [deg] (x_body = R(roll, pitch, yaw) x_sensor)")
    p.add_argument("--lever", type=float, nargs=3, metavar=("F", "R", "D"), help="GNSS antenna in the body frame [m]")
    p.add_argument("--repair", choices=("drop", "interpolate"), default=None,
                   help="IMU samples with non-finite values: drop them (default) or interpolate them from their "
                        "neighbours; either way the reader says how many and where")
    p.add_argument("--imu-delay", type=float, default=None,
                   help="seconds added to the IMU time tags (RTKLIB logs: default -0.125, their author's logging delay)")
    clock = p.add_mutually_exclusive_group()
    clock.add_argument("--estimate-time-offset", action="store_true",
                       help="estimate the IMU clock's offset (around --imu-delay) and its rate against GNSS time from "
                            "the position innovations, and apply them (the rate where significant)")
    clock.add_argument("--time-offset-auto", action="store_true",
                       help="the default: estimate the IMU clock as --estimate-time-offset does, but apply the offset "
                            "and the rate only where the log determines them (3 sigma; logs up to 1 h)")
    clock.add_argument("--time-tags-as-given", action="store_true",
                       help="take the IMU time tags as given (after --imu-delay): no clock estimate")
    p.add_argument("--preset-priors", action="store_true",
                   help="the IMU preset's bias and scale-factor priors as they are (default: refined by the log "
                        "itself, one EM step on the smoothed start, logs up to 1 h)")
    p.add_argument("--nhc", action="store_true", help="non-holonomic constraint of a land vehicle (needs the mounting)")
    p.add_argument("--vehicle", type=float, nargs=3, metavar=("ROLL", "PITCH", "YAW"),
                   help="rotation of the body frame into the vehicle frame for the NHC [deg] (default 0 0 0)")
    p.add_argument("--no-zupt", action="store_true", help="no zero-velocity / zero-rate updates at standstill")
    p.add_argument("--smooth", action="store_true", help="RTS smoothing after the causal filter (post-processing)")
    p.add_argument("--cov-interval", type=float, default=None, metavar="S",
                   help="propagate the covariance once per S seconds with the summed increments (mechanization at "
                        "every sample; 0: every sample). Default 0.02, ~2.4x faster at 200 Hz than every sample with "
                        "the same accuracy; every sample with --smooth, whose outage bridging needs it")
    p.add_argument("--yaw", type=float, default=None, metavar="DEG", help="the initial heading, for a log that never moves")
    p.add_argument("--outages", metavar="SCHEDULE", help="simulate GNSS outages and report the drift of each against the "
                   "withheld fixes (written beside -o as .outages.md): EVERY:LENGTH, START:EVERY:LENGTH [s], or a file of "
                   "'start end' GPS-second windows")


#: options that only make sense where givnav reads the IMU and GNSS files itself; with --kfgins
#: the YAML names the files, the rate and the initial state, and the .nav holds every IMU epoch
NOT_WITH_KFGINS = {"gnss": "the YAML's gnsspath names the fixes", "gnss_std": "KF-GINS GNSS files carry their own std",
                   "every_imu_epoch": "a KF-GINS run writes every IMU epoch already",
                   "repair": "KF-GINS IMU text is read as KF-GINS reads it (damaged lines skipped and named)",
                   "imu_delay": "shift the IMU times in the file, or use --estimate-time-offset",
                   "yaw": "the YAML's initatt gives the heading", "outages": "run the outage report with --imu/--gnss"}

DEFAULT_GNSS_STD_M = (3.0, 3.0, 6.0)


def _overrides(args) -> dict:
    """GinsConfig keys set by --config and the command-line flags (flags win)."""
    d = {}
    if args.config:
        from givnav.pipeline import load_config

        table, _ = load_config(args.config)
        if "gins" not in table:
            raise ConfigError(f"{args.config}: no [gins] table")
        d = dict(table["gins"])
    flags = {
        "imu": args.preset, "fading_b": args.fading_b, "adaptive_form": args.adaptive_form,
        "mounting_rpy_deg": list(args.mounting) if args.mounting else None,
        "lever_arm_m": list(args.lever) if args.lever else None,
        "vehicle_rpy_deg": list(args.vehicle) if args.vehicle else None,
        "cov_interval_s": args.cov_interval, "yaw_deg": args.yaw,
        "adaptive": False if args.ekf else None, "nhc": True if args.nhc else None,
        "zupt": False if args.no_zupt else None, "smooth": True if args.smooth else None,
        "estimate_time_offset": (True if args.estimate_time_offset else "auto" if args.time_offset_auto
                                 else False if args.time_tags_as_given else None),
        "sensor_priors_from_data": False if args.preset_priors else None,
    }
    d.update({k: v for k, v in flags.items() if v is not None})
    return d


def _config(args) -> GinsConfig:
    return GinsConfig.from_dict(_overrides(args))


def _refuse_with_kfgins(args) -> None:
    given = [k for k in NOT_WITH_KFGINS if getattr(args, k, None) not in (None, False)]
    if given:
        flag = "--" + given[0].replace("_", "-")
        raise ConfigError(f"{flag} does not apply with --kfgins: {NOT_WITH_KFGINS[given[0]]}")


def _read_gnss(path, default_std) -> GnssFixes:
    if Path(path).suffix.lower() == ".txt":
        return kfgins.read_gnss(path)
    return GnssFixes.from_trajectory(load(path), default_std_m=tuple(default_std))


def _write(sol, path, at):
    path = Path(path)
    if path.suffix.lower() == ".nav":
        kfgins.write_nav(path, sol.t, sol.llh, sol.v_ned, sol.rpy)
    else:
        save(sol.trajectory(at=at), path)


def _write_result(res, out: Path, at):
    _write(res.solution(), out, at)
    written = [out]
    if res.smoothed is not None:
        fwd = out.with_name(f"{out.stem}.forward{out.suffix}")
        _write(res.forward, fwd, at)
        written.append(fwd)
    return written


def _report(res):
    print(f"gins: {res.summary()}", file=sys.stderr)
    for n in res.notes:
        print(f"gins: {n}", file=sys.stderr)


def run(args) -> int:
    if args.kfgins:
        from givnav.gins.kfgins_run import run_config

        _refuse_with_kfgins(args)
        overrides = _overrides(args)
        rep = run_config(args.kfgins, args.output, overrides=overrides)
        if overrides:
            print(f"gins: on top of {args.kfgins}: " + ", ".join(f"{k}={v}" for k, v in overrides.items()), file=sys.stderr)
        print(f"gins: {rep.summary()}", file=sys.stderr)
        for n in rep.notes:
            print(f"gins: {n}", file=sys.stderr)
        print(f"wrote {', '.join(map(str, rep.outputs))}", file=sys.stderr)
        return 0
    if not args.output:
        raise ConfigError("-o/--output is required with --imu and --comma2k19")
    cfg = _config(args)
    if args.comma2k19:
        from givnav.io import comma2k19
        from givnav.imulog import ImuLog

        t, g, a = comma2k19.read_imu(args.comma2k19)
        imu = ImuLog.from_rates(t, g, a, name="comma2k19")
        fixes = GnssFixes.from_trajectory(comma2k19.read_ublox(args.comma2k19), default_std_m=tuple(args.gnss_std or DEFAULT_GNSS_STD_M))
    else:
        if not args.gnss:
            raise ConfigError("--gnss is required with --imu")
        imu = read_imu(args.imu, delay_s=args.imu_delay, repair=args.repair or "drop")
        fixes = _read_gnss(args.gnss, args.gnss_std or DEFAULT_GNSS_STD_M)
    alignment = None
    at = None if args.every_imu_epoch else fixes.t
    if args.outages:
        from givnav.gins.outages import run_with_outages

        rep = run_with_outages(imu, fixes, cfg, schedule=args.outages, alignment=alignment)
        table = rep.table_markdown()
        print(table)
        out = Path(args.output)
        md = out.with_suffix(".outages.md")
        md.write_text(f"# GNSS outages: drift against the withheld fixes\n\n{table}\n")
        _report(rep.result)
        written = _write_result(rep.result, out, at)
        print(f"wrote {', '.join(map(str, written + [md]))}", file=sys.stderr)
        return 0
    res = gins.run(imu, fixes, cfg, alignment=alignment)
    _report(res)
    written = _write_result(res, Path(args.output), at)
    print(f"wrote {', '.join(map(str, written))}", file=sys.stderr)
    return 0
