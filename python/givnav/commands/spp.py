"""`givnav spp OBS NAV [NAV...] [--sp3 ORB.SP3] -o out.csv`: single point positioning to a
givnav CSV. OBS may be a RINEX observation file or an Android GnssLogger log (`Raw,` lines);
precise orbits (SP3, also recognised among the NAV arguments) replace broadcast orbits and
clocks and add constellations the navigation files lack."""
from __future__ import annotations

import sys
import time

from pathlib import Path

import numpy as np

from givnav.gnss import SppConfig, read_nav, solve_spp
from givnav.gnss.sp3 import read_sp3
from givnav.io import save


OUTPUT_SUFFIXES = (".csv", ".kml", ".gpx", ".tum", ".txt")


def configure(p):
    p.add_argument("obs", help="RINEX 2/3 observation file (plain, .gz, Hatanaka .crx), GnssLogger .txt or GSDC device_gnss.csv")
    p.add_argument("nav", nargs="+", help="RINEX navigation file(s), merged (an .sp3 here counts as --sp3)")
    p.add_argument("--sp3", action="append", default=[], help="precise orbits and clocks (SP3-c/d, .gz)")
    p.add_argument("-o", "--output", required=True, help="output trajectory (.csv, .kml, .gpx, .tum)")
    p.add_argument("--systems", default="GRECJ", help="constellations to use (default GRECJ: all with nav data)")
    p.add_argument("--phone", action="store_true", help="smartphone noise model (C/N0 weighting)")
    p.add_argument("--mask", type=float, default=10.0, help="elevation mask [deg] (default 10)")
    p.add_argument("--smooth", choices=("auto", "on", "off"), default="auto",
                   help="Doppler-aided position-velocity smoother over the whole log (forward filter + RTS); "
                        "auto: on with --phone (default auto)")
    p.add_argument("--accel-psd", type=float, default=1.0,
                   help="its white-acceleration PSD [m^2/s^3] (default 1: a vehicle's or walker's manoeuvres)")
    p.add_argument("--robust", choices=("none", "huber", "igg3"), default="none",
                   help="robust re-weighting of the code residuals after RAIM (default none)")
    p.add_argument("--l1-only", action="store_true", help="no L5/E5a pseudoranges even where logged (--phone uses them)")
    p.add_argument("--carrier-smoothing", action="store_true",
                   help="Hatch-filter the code with the carrier phase (100 s; see README before using on phones)")
    p.add_argument("--doppler-sigma-from-data", action="store_true",
                   help="state each Doppler velocity's std from the log's own range-rate residuals and write it "
                        "(vel_std_e/n/u columns, which `givnav gins` reads) instead of none")
    p.add_argument("--all-epochs", action="store_true", help="also write unsolved epochs (NaN, status 0)")


def run(args) -> int:
    t0 = time.perf_counter()
    obs = _read_observations(args.obs)
    is_sp3 = lambda p: ".sp3" in Path(p).name.lower()
    sp3 = [*args.sp3, *[p for p in args.nav if is_sp3(p)]]
    nav = read_nav(*[p for p in args.nav if not is_sp3(p)])
    precise = _merge_sp3([read_sp3(p) for p in sp3]) if sp3 else None
    extra = f"; precise {precise.systems} ({len(precise.sats)} satellites)" if precise else ""
    print(f"read {obs.summary()}; nav {nav.summary()}{extra} ({time.perf_counter() - t0:.2f} s)", file=sys.stderr)
    extra_cfg = dict(robust=args.robust, carrier_smoothing=args.carrier_smoothing, doppler_sigma_from_data=args.doppler_sigma_from_data)
    if args.l1_only:
        extra_cfg["dual_frequency"] = False
    cfg = (SppConfig.smartphone if args.phone else SppConfig)(systems=args.systems, elevation_mask_deg=args.mask, **extra_cfg)
    t1 = time.perf_counter()
    res = solve_spp(obs, nav, cfg, precise=precise)
    print(f"spp [{res.systems}]: {res.summary()} ({time.perf_counter() - t1:.2f} s)", file=sys.stderr)
    if args.smooth == "on" or (args.smooth == "auto" and args.phone):
        from dataclasses import replace

        from givnav.gnss.pv_smoother import smooth_pv

        fixes = np.where(res.solved[:, None], res.ecef, np.nan)
        e, c, v, used = smooth_pv(res.t, fixes, res.cov_ecef, res.vel_ecef, res.vel_cov_ecef, accel_psd=args.accel_psd)
        res = replace(res, ecef=np.where(res.solved[:, None], e, np.nan), cov_ecef=c, vel_ecef=v)
        print(f"smoothed: Doppler-aided PV filter + RTS, {used[res.solved].mean():.1%} of the fixes used "
              f"(--smooth off for plain SPP)", file=sys.stderr)
    save(res.to_trajectory(include_unsolved=args.all_epochs), args.output)
    print(f"wrote {args.output}", file=sys.stderr)
    return 0 if res.solved.any() else 1


def _read_observations(path):
    from givnav.gnss.observations import read_observations

    return read_observations(path)


def _merge_sp3(parts):
    if len(parts) == 1:
        return parts[0]
    from givnav.errors import ConfigError

    raise ConfigError("one SP3 file per run: merge consecutive days before (cat, keeping one header)")
