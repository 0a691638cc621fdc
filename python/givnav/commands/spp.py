"""`givnav spp OBS NAV [NAV...] -o out.csv`: single point positioning to a givnav CSV."""
from __future__ import annotations

import sys
import time

from givnav.gnss import SppConfig, read_nav, read_obs, solve_spp
from givnav.io import save


def configure(p):
    p.add_argument("obs", help="RINEX 2/3 observation file (plain, .gz, Hatanaka .crx)")
    p.add_argument("nav", nargs="+", help="RINEX navigation file(s), merged")
    p.add_argument("-o", "--output", required=True, help="output trajectory (.csv, .kml, .gpx, .tum)")
    p.add_argument("--systems", default="GRECJ", help="constellations to use (default GRECJ: all with nav data)")
    p.add_argument("--phone", action="store_true", help="smartphone noise model (C/N0 weighting)")
    p.add_argument("--mask", type=float, default=10.0, help="elevation mask [deg] (default 10)")
    p.add_argument("--all-epochs", action="store_true", help="also write unsolved epochs (NaN, status 0)")


def run(args) -> int:
    t0 = time.perf_counter()
    obs = read_obs(args.obs)
    nav = read_nav(*args.nav)
    print(f"read {obs.summary()}; nav {nav.summary()} ({time.perf_counter() - t0:.2f} s)", file=sys.stderr)
    cfg = (SppConfig.smartphone if args.phone else SppConfig)(systems=args.systems, elevation_mask_deg=args.mask)
    t1 = time.perf_counter()
    res = solve_spp(obs, nav, cfg)
    print(f"spp [{res.systems}]: {res.summary()} ({time.perf_counter() - t1:.2f} s)", file=sys.stderr)
    save(res.to_trajectory(include_unsolved=args.all_epochs), args.output)
    print(f"wrote {args.output}", file=sys.stderr)
    return 0 if res.solved.any() else 1
