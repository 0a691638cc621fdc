"""`givnav gins --imu IMU.csv --gnss FIXES.pos -o nav.csv`: the loosely coupled GNSS/IMU
adaptive filter (eq. 7-11) over whole logs, written at the GNSS epochs (or every IMU epoch)."""
from __future__ import annotations

import sys

import numpy as np

from givnav import gins
from givnav.errors import ConfigError
from givnav.gins import GinsConfig, GnssFixes, ImuLog
from givnav.io import load, save


def configure(p):
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--imu", help="IMU CSV: t [GPS s], gx, gy, gz [rad/s], ax, ay, az [m/s^2] (header line skipped)")
    src.add_argument("--comma2k19", metavar="SEGMENT", help="a comma2k19 segment: its IMU and u-blox fixes")
    p.add_argument("--gnss", help="GNSS positions: RTKLIB .pos, givnav CSV or KF-GINS .nav (required with --imu)")
    p.add_argument("-o", "--output", required=True, help="output trajectory (.csv, .kml, .gpx, .tum)")
    p.add_argument("--preset", default="bmi260", help="IMU error preset: bmi260 (paper), adis16465, tactical")
    p.add_argument("--fading-b", type=float, default=0.97, help="fading factor b of eq. (11) (0.9-0.999)")
    p.add_argument("--ekf", action="store_true", help="plain EKF: no adaptive R")
    p.add_argument("--gnss-std", type=float, nargs=3, default=(3.0, 3.0, 6.0), metavar=("N", "E", "D"),
                   help="position std [m] where the fixes carry none (default 3 3 6)")
    p.add_argument("--every-imu-epoch", action="store_true", help="write every IMU epoch, not only the GNSS epochs")


def run(args) -> int:
    if args.comma2k19:
        from givnav.io import comma2k19

        t, g, a = comma2k19.read_imu(args.comma2k19)
        imu = ImuLog.from_rates(t, g, a, name="comma2k19")
        fixes_tr = comma2k19.read_ublox(args.comma2k19)
    else:
        if not args.gnss:
            raise ConfigError("--gnss is required with --imu")
        try:
            arr = np.loadtxt(args.imu, delimiter=",", comments="#", skiprows=1)
        except (OSError, ValueError) as e:
            raise ConfigError(f"--imu {args.imu}: {e}") from None
        if arr.ndim != 2 or arr.shape[1] < 7:
            raise ConfigError(f"--imu {args.imu}: expected 7 columns t, gx, gy, gz, ax, ay, az; got shape {arr.shape}")
        imu = ImuLog.from_rates(arr[:, 0], arr[:, 1:4], arr[:, 4:7], name="imu")
        fixes_tr = load(args.gnss)
    fixes = GnssFixes.from_trajectory(fixes_tr, default_std_m=tuple(args.gnss_std))
    cfg = GinsConfig.from_dict({"imu": args.preset, "fading_b": args.fading_b, "adaptive": not args.ekf})
    res = gins.run(imu, fixes, cfg)
    print(f"gins: {res.summary()}", file=sys.stderr)
    for n in res.notes:
        print(f"gins: {n}", file=sys.stderr)
    save(res.trajectory(at=None if args.every_imu_epoch else fixes.t), args.output)
    print(f"wrote {args.output}", file=sys.stderr)
    return 0
